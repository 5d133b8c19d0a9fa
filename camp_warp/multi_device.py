"""``plan_batch`` over several devices: the scenes in contiguous shards, one worker process per device.

Each worker runs the whole single-device plan (``methods.plan_on_device``) on its shard, arm guides included, with its share of the
host's CPU cores for OMPL. Every scene's random streams depend on the scene and the seed only (``scene_key``), not
on the batch around it, so a scene gets the same plan on whichever shard it lands. Results come back in input
order; an error on one device fails that device's scenes, with the error in their ``failure``, and no others.
"""

from __future__ import annotations

import os
import traceback
from collections.abc import Sequence
from dataclasses import replace

from camp_warp import budget, workers
from camp_warp.device import init_warp, resolve_device
from camp_warp.errors import CampError, InputError
from camp_warp.inputs import check_inputs
from camp_warp.methods import plan_on_device
from camp_warp.types import PlanOptions, PlanResult, Scene


def resolve_devices(devices: str | Sequence[str]) -> list[str]:
    """``"all"``: every CUDA device Warp sees (the CPU when there is none); otherwise the named devices, in order.

    A device may be named more than once (``["cpu", "cpu"]`` runs two CPU workers: a dry run of the sharding).
    """
    import warp as wp

    init_warp()
    if isinstance(devices, str):
        if devices == "all":
            return [str(d) for d in wp.get_cuda_devices()] or ["cpu"]
        devices = [devices]
    elif not isinstance(devices, (list, tuple)):
        raise InputError(f"devices must be 'all', a device name or a list of names such as ['cuda:0', 'cuda:1']; "
                         f"got {devices!r}")
    bad = [d for d in devices if not isinstance(d, str)]
    if bad:
        raise InputError(f"devices lists device names such as 'cuda:0'; got {bad[0]!r} among them")
    out = [resolve_device(d) for d in devices]
    if not out:
        raise InputError("devices is empty: name at least one device, or pass devices='all'")
    return out


def shards(n_scenes: int, n_devices: int) -> list[range]:
    """Contiguous, balanced index ranges, one per device that gets a scene (the first devices take the remainder)."""
    if n_devices < 1:
        raise InputError("at least one device is needed")
    base, extra = divmod(n_scenes, n_devices)
    out, start = [], 0
    for k in range(n_devices):
        size = base + (k < extra)
        if size:
            out.append(range(start, start + size))
        start += size
    return out


def warp_settings() -> dict:
    """This process's ``wp.config`` settings of plain values (deterministic mode, debug mode, kernel cache folder,
    ...): what a device worker sets before its Warp starts, so that it plans as the calling process would. Called
    after this process's Warp has started (``resolve_devices`` starts it), when the cache folder is the resolved one."""
    import enum

    import warp as wp

    plain = (bool, int, float, str, type(None), enum.Enum)
    out = {k: os.fspath(v) if isinstance(v, os.PathLike) else v for k, v in vars(wp.config).items()
           if not k.startswith("_") and k != "version" and isinstance(v, (*plain, os.PathLike))}
    # Once Warp has started it holds the resolved kernel cache folder, which ends in its version; set before the
    # worker's Warp starts, the folder is taken as the base and the version added again: pass the base.
    folder = out.get("kernel_cache_dir")
    if folder and os.path.basename(os.path.normpath(folder)) == wp.config.version:
        out["kernel_cache_dir"] = os.path.dirname(os.path.normpath(folder))
    return out


def plan_shard(device: str, scenes: list[Scene], options: PlanOptions, method: str, baseline, settings: dict):
    """A worker process's shard: ``(results, None)``, or ``(None, the error as text)``."""
    import warp as wp

    for key, value in settings.items():
        setattr(wp.config, key, value)
    try:
        return plan_on_device(scenes, options, method, resolve_device(device), baseline), None
    except Exception as e:  # the error travels back as text: exceptions of other libraries may not pickle
        return None, f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=4)}"


def _child(conn, parent: int, *job) -> None:
    """A device's worker process: says it has started (its arguments unpickled), then sends its shard's outcome;
    it ends with its parent, whatever ended that, and leaves an interrupt to its parent, which stops it."""
    workers.ignore_interrupts()
    workers.watch_parent(parent)
    conn.send(("started", None))
    conn.send(("done", plan_shard(*job)))
    conn.close()


SHARD_HINT = ("The device workers are spawned processes that import camp_warp and start Warp on their device (not "
              "the caller's script); see the error of that device's worker, or run plan_batch(..., device=NAME) "
              "on it alone.")


def plan_sharded(scenes: Sequence[Scene], options: PlanOptions, method: str, devices, baseline=None
                 ) -> list[PlanResult]:
    """``plan_batch`` of ``scenes`` with the scenes split over ``devices`` (see ``resolve_devices``).

    One process per device: a process that dies while planning (killed, out of memory, a crash in a library)
    fails its own scenes only; one that dies before it starts (a script that plans at import) raises, with the
    fix. An interrupt (Ctrl-C) stops every worker at once.
    """
    scenes = list(scenes)
    check_inputs(scenes, options)
    names = resolve_devices(devices)
    parts = shards(len(scenes), len(names))
    resolved = [resolve_device(name) for name in names[: len(parts)]]
    for part, name in zip(parts, resolved):   # the shards on one device share its memory
        budget.check_plan([scenes[i] for i in part], options, method, name, share=resolved.count(name))
    if len(parts) == 1:
        return plan_on_device(scenes, options, method, resolve_device(names[0]), baseline)
    if options.guide_processes is None:   # the host's cores shared among the workers' OMPL searches
        options = replace(options, guide_processes=max(1, (os.cpu_count() or 1) // len(parts)))
    settings = warp_settings()
    ctx = workers.context()
    children = []   # (process, receiving end) per shard
    outcomes: list = [None] * len(parts)
    started = [False] * len(parts)
    try:
        for k, part in enumerate(parts):
            receive, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(send, os.getpid(), names[k], [scenes[i] for i in part], options,
                                                    method, baseline, settings), name=f"camp-warp {names[k]}")
            proc.start()
            send.close()
            children.append((proc, receive))
        gather({children[k][1]: k for k in range(len(parts))}, [p for p, _ in children], started, outcomes,
               [f"worker process for device {name}" for name in names], "worker process")
    finally:   # after the results, or on an error or interrupt: no worker outlives the call
        done = all(o is not None for o in outcomes)
        for proc, conn in children:
            if done:
                proc.join(timeout=10.0)   # it has sent its result and is exiting
            if proc.is_alive():
                proc.terminate()
                proc.join()
            conn.close()
    return collect(len(scenes), parts, names, outcomes)


def gather(pending: dict, procs: list, started: list[bool], outcomes: list, who: list[str], kind: str) -> None:
    """Reads each process's ``("started", _)`` and ``("done", outcome)`` messages from ``pending`` (its receiving
    end -> its index) into ``started`` and ``outcomes`` until every one has sent its outcome. One that ends without
    an outcome fails its own entry, ``(None, "the <kind> died ...")``, or raises, naming ``who[k]``, where it had
    not yet said that it started (a script that plans at import)."""
    from multiprocessing.connection import wait

    while pending:
        for conn in wait(list(pending)):
            k = pending[conn]
            try:
                tag, payload = conn.recv()
            except EOFError:   # the process ended without a result
                procs[k].join()
                if not started[k]:
                    raise CampError(f"the {who[k]} died while starting (exit code {procs[k].exitcode}). "
                                    f"{SHARD_HINT}") from None
                outcomes[k] = (None, f"the {kind} died (exit code {procs[k].exitcode})")
                del pending[conn]
                continue
            if tag == "started":
                started[k] = True
            else:
                outcomes[k] = payload
                del pending[conn]


def collect(n_scenes: int, parts: list[range], names: list[str], outcomes) -> list[PlanResult]:
    """The shards' results in input order; the scenes of a shard whose device failed get that failure."""
    results: list[PlanResult | None] = [None] * n_scenes
    for part, name, (out, error) in zip(parts, names, outcomes):
        if out is None:
            first = error.splitlines()[0] if error else "no result"
            for i in part:
                results[i] = PlanResult(False, None, 0.0, {}, f"device {name}: {first}", device=name)
            continue
        if len(out) != len(part):
            raise CampError(f"device {name} returned {len(out)} results for {len(part)} scenes")
        for i, r in zip(part, out):
            results[i] = r
    if any(r is None for r in results):
        raise CampError("some scenes were not assigned to any device")
    return results
