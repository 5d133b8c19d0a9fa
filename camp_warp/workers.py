"""The one pool of worker processes for all OMPL work (the arm guides, the baselines' RRT-Connect searches).

OMPL's solve holds the GIL, so parallel searches need processes. The pool is started with ``spawn`` (a fork of a
process that has started Warp or CUDA is unsafe) through a context of our own, whose processes never import the
caller's ``__main__``: a script piped to Python, ``python -c`` and a script without the
``if __name__ == "__main__":`` guard all plan with several processes, and no worker runs the user's script again.
Every worker:

- watches its parent and exits within a quarter of a second of its death, whatever killed it (SIGKILL included);
- ignores SIGINT, which the terminal sends to the whole process group (blocked while it starts, so that one that
  comes then is dropped too): the parent stops the pool (``shutdown``),
  so that an interrupt ends with one line, not a traceback per worker;
- holds two arrays shared with every other worker (``shared()``): one flag byte and one start time per search
  instance, with which the instances of one search stop each other (the baselines' first-wins rule).

One pool at a time: a call that needs another size replaces the pool, so that no idle processes linger. The
pool serves one planning thread: two threads planning at once would share (and clear) its flags.

The blank ``__main__`` is in place only while a worker is launched, for a few milliseconds in the thread that
launches it; a thread of the caller's that reads ``sys.modules["__main__"]`` in that window sees the blank module.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import types
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from camp_warp.errors import CampError

WORKER_DIED_HINT = ("A worker process died (killed, out of memory, or a crash in a library); the pool was stopped "
                    "and the next call starts a new one.")
MIN_SLOTS = 1024           # shared flags and start times held by every pool
PARENT_POLL = 0.25         # [s] how often a worker looks for its parent


class _Spawned(mp.context.SpawnProcess):
    """A spawned process that does not import the parent's ``__main__``: the preparation data it gets is written
    while ``sys.modules["__main__"]`` is a blank module (the jobs are functions of camp_warp, which the worker
    imports by name)."""

    @staticmethod
    def _Popen(process_obj):
        from multiprocessing import popen_spawn_posix

        main = sys.modules["__main__"]
        sys.modules["__main__"] = types.ModuleType("__main__")
        # SIGINT blocked while the child starts (it inherits the mask): an interrupt that reaches the process group
        # then waits in the child until it ignores SIGINT (``ignore_interrupts``), instead of breaking its start-up.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        # A worker never renders: without MUJOCO_GL its `import mujoco` loads GLFW, whose library probe runs
        # helper processes of its own; an interrupt that stops the workers then left those printing tracebacks.
        gl = os.environ.get("MUJOCO_GL")
        if gl is None:
            os.environ["MUJOCO_GL"] = "disable"
        try:
            return popen_spawn_posix.Popen(process_obj)
        finally:
            if gl is None:
                os.environ.pop("MUJOCO_GL", None)
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            sys.modules["__main__"] = main


class _Context(mp.context.SpawnContext):
    Process = _Spawned


def context() -> mp.context.BaseContext:
    """The multiprocessing context of every camp_warp worker (the guide pool and the device workers): ``spawn``
    without the caller's ``__main__``. Plain ``spawn`` where the platform has no POSIX spawn (Windows)."""
    return _Context() if os.name == "posix" else mp.get_context("spawn")


def watch_parent(parent: int) -> None:
    """Ends this process soon after ``parent`` (a pid) has died: a daemon thread polls the parent's pid."""
    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="camp-warp parent watch", daemon=True).start()


_FLAGS = None   # in a worker: the pool's shared flags (one byte per search instance)
_STARTS = None  # and shared start times (time.time()), at the first instance of each search


def shared():
    """In a worker: the pool's shared (flags, start times); (None, None) in the parent."""
    return _FLAGS, _STARTS


def init_warp_quietly() -> None:
    """A worker's Warp start-up with its native messages on stderr silenced: on a machine without a GPU, Warp's
    library prints a CUDA driver warning at start-up, which every worker would repeat after the caller's own (the
    workers plan on the CPU). The caller starts Warp in the same environment and shows what it says."""
    import warp as wp

    try:
        if sys.stderr is not None:   # None where the process started with fd 2 closed
            sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):   # no stderr to silence (closed): Warp starts at the worker's first job
        return
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 2)
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(null)
    except Exception:   # noqa: BLE001  (an initializer that raises breaks the pool and hides why: the first job
        pass            # starts Warp again, and raises what went wrong there, to the caller)
    finally:
        os.close(saved)


def ignore_interrupts() -> None:
    """In a worker: SIGINT ignored, then unblocked (it was blocked while the worker started, so that one arriving
    then is dropped here rather than interrupting the start-up)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):   # (POSIX; elsewhere nothing was blocked)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _init_worker(parent: int, flags, starts) -> None:
    global _FLAGS, _STARTS
    _FLAGS, _STARTS = flags, starts
    ignore_interrupts()
    watch_parent(parent)
    init_warp_quietly()


@dataclass
class Pool:
    executor: ProcessPoolExecutor
    nproc: int
    flags: object      # multiprocessing RawArray("b", capacity)
    starts: object     # multiprocessing RawArray("d", capacity)
    capacity: int


_POOL: Pool | None = None


def pool(nproc: int, slots: int = 0) -> Pool:
    """The pool of ``nproc`` workers with room for ``slots`` search instances, started on first use; a pool of
    another size, or with less room, is stopped first."""
    global _POOL
    if _POOL is not None and (_POOL.nproc != nproc or _POOL.capacity < slots):
        shutdown()
    if _POOL is None:
        ctx = context()
        capacity = max(slots, MIN_SLOTS)
        flags, starts = ctx.RawArray("b", capacity), ctx.RawArray("d", capacity)
        executor = ProcessPoolExecutor(nproc, mp_context=ctx, initializer=_init_worker,
                                       initargs=(os.getpid(), flags, starts))
        _POOL = Pool(executor, nproc, flags, starts, capacity)
    return _POOL


def pool_sizes() -> tuple[int, ...]:
    """The size of the pool that is running (none: empty)."""
    return () if _POOL is None else (_POOL.nproc,)


def shutdown(kill: bool = False) -> None:
    """Stops the pool (if any). ``kill``: at once, for an interrupt (the workers' running jobs are lost)."""
    global _POOL
    if _POOL is None:
        return
    p, _POOL = _POOL, None
    if kill:
        for proc in list(getattr(p.executor, "_processes", {}).values()):   # the executor offers no kill
            proc.kill()
        p.executor.shutdown(wait=True, cancel_futures=True)
    else:
        p.executor.shutdown(wait=True)


def worker_count(n_jobs: int, processes: int | None) -> int:
    """Worker processes for ``n_jobs`` searches: ``processes`` when set, else one per job up to the CPU count, or
    the size of the running pool where it has that many: a warm pool of more workers than jobs runs them as well,
    and starting one of another size would stop it (one pool at a time)."""
    if processes:
        return processes
    need = min(n_jobs, os.cpu_count() or 1)
    larger = [n for n in pool_sizes() if n >= need]
    return min(larger) if need > 1 and larger else need


def _ready(until: float) -> int:
    """A warm-up job: loads what a worker's first search needs (OMPL, Warp and its CPU kernels), then waits until
    ``until`` (``time.time()``) so that every worker of the pool takes one such job. Returns the worker's pid."""
    import warp as wp
    from ompl import base, geometric  # noqa: F401

    import camp_warp.collision  # noqa: F401  (the kernels of the state and edge checks)

    wp.init()
    wp.force_load(device="cpu")
    time.sleep(max(0.0, until - time.time()))
    return os.getpid()


def start(nproc: int, slots: int = 0) -> set[int]:
    """Starts all ``nproc`` workers (with room for ``slots`` search instances) and loads their modules, so that no
    timed search pays for it; 1 or less: nothing to start. Returns the pids of the workers that ran a warm-up
    job."""
    if nproc <= 1:
        return set()
    executor = pool(nproc, slots).executor
    pids, hold = set(), 1.0
    while len(pids) < nproc and hold <= 8.0:   # a worker slower to start than ``hold`` leaves its job to another
        try:
            pids.update(executor.map(_ready, [time.time() + hold] * nproc))
        except BrokenProcessPool as e:
            shutdown()
            raise CampError(f"a worker process died while starting. {WORKER_DIED_HINT}") from e
        hold *= 2
    return pids


def run(nproc: int, fn, jobs: list, slots: int = 0) -> list:
    """``fn`` over ``jobs`` in the pool of ``nproc`` workers (``slots``: search instances that share its flags,
    cleared first), in order; in this process where ``nproc`` is 1 or less."""
    if nproc <= 1:
        return [fn(j) for j in jobs]
    if _POOL is None or _POOL.nproc != nproc or _POOL.capacity < slots:
        # Every worker started before the first job: the executor would otherwise start them one by one as jobs
        # queue up, and a worker started late (once quick searches are done) would be starting when an interrupt
        # reaches the process group, before it ignores SIGINT.
        start(nproc, slots)
    p = pool(nproc, slots)
    if slots:
        p.flags[0:slots] = bytes(slots)
        p.starts[0:slots] = [0.0] * slots
    try:
        return list(p.executor.map(fn, jobs))
    except BrokenProcessPool as e:
        shutdown()
        raise CampError(WORKER_DIED_HINT) from e


def run_then(nproc: int, fn, jobs: list, then, slots: int = 0) -> tuple[list, list[list]]:
    """``fn`` over ``jobs``, and over the jobs that ``then(k, result)`` gives for job k's result, queued as soon as
    that result is in (so that they run beside the first jobs still going). Returns the first jobs' results and,
    per first job, its follow-ups' results, in order; in this process where ``nproc`` is 1 or less (each job's
    follow-ups right after it)."""
    if nproc <= 1:
        first = []
        later = []
        for k, job in enumerate(jobs):
            first.append(fn(job))
            later.append([fn(j) for j in then(k, first[-1])])
        return first, later
    if _POOL is None or _POOL.nproc != nproc or _POOL.capacity < slots:
        start(nproc, slots)   # as in ``run``
    p = pool(nproc, slots)
    if slots:
        p.flags[0:slots] = bytes(slots)
        p.starts[0:slots] = [0.0] * slots
    try:
        futures = {p.executor.submit(fn, job): k for k, job in enumerate(jobs)}
        first, queued = [None] * len(jobs), [[] for _ in jobs]
        for future in as_completed(futures):
            k = futures[future]
            first[k] = future.result()
            queued[k] = [p.executor.submit(fn, j) for j in then(k, first[k])]
        return first, [[f.result() for f in fs] for fs in queued]
    except BrokenProcessPool as e:
        shutdown()
        raise CampError(WORKER_DIED_HINT) from e


def simplification_wall(outcomes) -> float:
    """Seconds of a search stage's wall time spent simplifying paths, which the paper's P.T. leaves out.

    A stage of searches in a pool ends with the worker whose last search ends last; the simplifications on that
    worker lie on the stage's clock, those of the other workers ran beside its searches. ``outcomes`` have
    ``worker``, ``ended`` and ``simplify_time``; in one process every simplification is on the clock."""
    outcomes = [o for o in outcomes if o is not None]
    if not outcomes:
        return 0.0
    last = max(outcomes, key=lambda o: o.ended).worker
    return float(sum(o.simplify_time for o in outcomes if o.worker == last))
