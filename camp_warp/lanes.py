"""Planning lanes: ``plan_batch`` on one device from several kept processes at once.

A batch's stages after the arm guides run in one Python thread per process (the hand search's sweeps, the
relaxation's rounds, the optimiser's launches): on a GPU that thread, not the device, sets the pace (the device is
busy for a fraction of a batch's wall time). ``lanes=k`` splits the batch into k contiguous shards, each planned by
its own process on the same device, so k threads feed the device at once, each with its own share of the host's
cores for its guide searches and exact checks.

A lane is started once and kept (``warm_up(..., lanes=k)`` starts and warms them ahead of the first batch): Warp, its
kernels, the device's context and the lane's own worker pool stay loaded between calls. Every scene's random streams
depend on the scene and the seed only, so a scene gets the same result in any lane, and with any number of lanes,
as in one process. A lane that dies fails its own scenes, and is started again by the next call.
"""

from __future__ import annotations

import atexit
import os
import time
from dataclasses import replace

from camp_warp import budget, workers
from camp_warp.errors import CampError
from camp_warp.methods import warm_here
from camp_warp.multi_device import collect, gather, plan_shard, shards, warp_settings
from camp_warp.types import PlanOptions, PlanResult, Scene


def _serve(conn, parent: int, settings: dict) -> None:
    """A lane's loop: plans (or warms up) what it is sent, until told to stop or its parent ends."""
    import warp as wp

    workers.ignore_interrupts()
    workers.watch_parent(parent)
    for key, value in settings.items():
        setattr(wp.config, key, value)
    conn.send(("started", os.getpid()))
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job[0] == "stop":
            return
        if job[0] == "warm":
            _, device, options, n_scenes = job
            try:
                conn.send(("done", (warm_here(device, options, n_scenes), None)))
            except Exception as e:
                conn.send(("done", (None, f"{type(e).__name__}: {e}")))
            continue
        _, device, scenes, options, method, baseline = job
        conn.send(("done", plan_shard(device, scenes, options, method, baseline, {})))


class _Lane:
    """One kept lane process and the parent's end of its pipe."""

    def __init__(self, device: str, index: int):
        ctx = workers.context()
        self.device = device
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_serve, args=(child, os.getpid(), warp_settings()),
                                name=f"camp-warp lane {index} {device}")   # not daemonic: it has a worker pool
        self.proc.start()
        child.close()
        self.started = False

    def alive(self) -> bool:
        return self.proc.is_alive()

    def stop(self, kill: bool = False) -> None:
        if self.proc.is_alive() and not kill:
            try:
                self.conn.send(("stop",))
            except (BrokenPipeError, OSError):
                pass
            self.proc.join(timeout=5.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


_LANES: dict[str, list[_Lane]] = {}

CUDA_LANES = 2        # lanes a CUDA device plans a batch from by default (benchmarks/NOTES.md, "lanes")
SCENES_PER_LANE = 8   # ... where the batch gives each at least this many scenes


def auto_lanes(device: str, n_scenes: int) -> int:
    """The default number of lanes: on CUDA, ``CUDA_LANES`` where the batch has ``SCENES_PER_LANE`` scenes for
    each and the host 4 cores for each (fewer where not); on the CPU 1 (there the planning thread is not the
    bottleneck: the device is that same CPU)."""
    if not device.startswith("cuda"):
        return 1
    return max(1, min(CUDA_LANES, (os.cpu_count() or 1) // 4, n_scenes // SCENES_PER_LANE))


def lanes(device: str, count: int) -> list[_Lane]:
    """``count`` live lanes on ``device`` (kept ones first; dead ones replaced, surplus ones left running)."""
    kept = [lane for lane in _LANES.get(device, []) if lane.alive()]
    for lane in _LANES.get(device, []):
        if not lane.alive():
            lane.stop(kill=True)
    while len(kept) < count:
        kept.append(_Lane(device, len(kept)))
    _LANES[device] = kept
    return kept[:count]


def shutdown(kill: bool = False) -> None:
    """Stops every lane (``kill``: at once)."""
    for kept in list(_LANES.values()):
        for lane in kept:
            lane.stop(kill)
    _LANES.clear()


atexit.register(shutdown)   # before multiprocessing's own exit handler, which would wait for them


def lane_options(options: PlanOptions, count: int) -> PlanOptions:
    """The options a lane plans its shard with: the host's cores shared among the lanes' guide searches (where
    ``guide_processes`` is not set). Speed only: results do not depend on it."""
    if options.guide_processes is None and count > 1:
        options = replace(options, guide_processes=max(2, (os.cpu_count() or 1) // count))
    return options


def _exchange(active: list[_Lane], jobs: list[tuple]) -> list[tuple]:
    """Sends each lane its job and gathers ``(outcome, error)`` per lane; a lane that dies fails its own job (and
    raises where it died before it started: a script that plans at import). An interrupt kills every lane."""
    outcomes: list = [None] * len(active)
    try:
        pending = {}
        for k, (lane, job) in enumerate(zip(active, jobs)):
            try:
                lane.conn.send(job)
                pending[lane.conn] = k
            except (BrokenPipeError, ConnectionResetError):
                lane.proc.join()
                outcomes[k] = (None, f"the lane process died (exit code {lane.proc.exitcode})")
        started = [lane.started for lane in active]
        try:
            gather(pending, [lane.proc for lane in active], started, outcomes,
                   [f"lane process on {lane.device}" for lane in active], "lane process")
        finally:
            for lane, said in zip(active, started):
                lane.started = said
    except BaseException:
        shutdown(kill=True)
        raise
    return outcomes


def warm_lanes(device: str, count: int, options: PlanOptions, n_scenes: int) -> None:
    """Starts ``count`` lanes on ``device`` and runs ``warm_up`` in each, for its share of ``n_scenes``."""
    active = lanes(device, count)
    share = -(-n_scenes // count)
    outcomes = _exchange(active, [("warm", device, lane_options(options, count), share) for _ in active])
    for lane, (_, error) in zip(active, outcomes):
        if error is not None:
            raise CampError(f"warming up a lane on {device} failed: {error}")


def plan_in_lanes(scenes: list[Scene], options: PlanOptions, method: str, device: str, count: int,
                  baseline=None) -> list[PlanResult]:
    """``plan_on_device`` of ``scenes`` in ``count`` lanes on ``device``: contiguous shards, results in input order.
    ``options.time_limit`` holds for the whole call: each lane gets what is left of it when its shard is sent."""
    t0 = time.time()
    parts = shards(len(scenes), count)
    for part in parts:   # the shards share the device's memory
        budget.check_plan([scenes[i] for i in part], options, method, device, share=len(parts))
    active = lanes(device, len(parts))
    shard_options = lane_options(options, len(parts))
    jobs = [("plan", device, [scenes[i] for i in part],
             replace(shard_options, time_limit=max(1e-3, options.time_limit - (time.time() - t0))), method, baseline)
            for part in parts]
    outcomes = _exchange(active, jobs)
    return collect(len(scenes), parts, [device] * len(parts), outcomes)
