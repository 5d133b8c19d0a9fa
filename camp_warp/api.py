"""The planner's entry points: ``plan``, ``plan_batch``, ``warm_up`` and ``normalized_trajectory_length``. They check
their arguments and dispatch: to one device (``methods.plan_on_device``) or to several (``multi_device``)."""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from camp_warp import budget, checks
from camp_warp.baselines import BaselineOptions
from camp_warp.device import resolve_device
from camp_warp.errors import InputError
from camp_warp.inputs import PlanInputError, scene_list
from camp_warp.methods import METHODS, plan_on_device, warm_here
from camp_warp.multi_device import plan_sharded
from camp_warp.progress import make as make_progress
from camp_warp.types import PlanOptions, PlanResult, Scene, check_basis

__all__ = ["METHODS", "normalized_trajectory_length", "plan", "plan_batch", "warm_up"]


def warm_up(device: str | None = None, options: PlanOptions | None = None, n_scenes: int = 1,
            baselines: bool = False, lanes: int | None = None) -> float:
    """Does the one-time setup of the first plan ahead of it; returns the seconds it took.

    Compiles (or loads from Warp's kernel cache) every imported Warp module on ``device`` and on the CPU, the
    device of the guide workers, and starts the worker processes that ``plan_batch`` of ``n_scenes`` scenes with
    ``options`` uses, each with OMPL and its kernels loaded (the arm guides and the baselines' RRT-Connect searches
    share them; ``baselines`` is kept for callers that name it). Without it the first plan pays for these (on a
    fresh machine, seconds to minutes); benchmarks call it before their first timed batch. MuJoCo-Warp's validation
    kernels compile at the first validation. Where a batch of ``n_scenes`` plans from lanes (``lanes``, or its
    default, as in ``plan_batch``), it also starts them on ``device`` and warms each up for its share.
    """
    options = checks.settings("options", options, PlanOptions)
    n = checks.integer("n_scenes", n_scenes, low=1)
    checks.flag("baselines", baselines)
    device = resolve_device(device)
    count = lane_count(lanes, device, n)
    t0 = time.perf_counter()
    if count > 1:
        from camp_warp.lanes import warm_lanes

        warm_lanes(device, count, options, n)
    warm_here(device, options, n)
    return time.perf_counter() - t0


def lane_count(lanes, device: str, n_scenes: int) -> int:
    """The number of lanes ``lanes`` asks for (None: ``lanes.auto_lanes``)."""
    from camp_warp.lanes import auto_lanes

    return auto_lanes(device, n_scenes) if lanes is None else checks.integer("lanes", lanes, low=1)


def plan_batch(scenes: Sequence[Scene], options: PlanOptions | None = None, method: str = "camp",
               device: str | None = None, baseline=None, devices=None, progress=None,
               lanes: int | None = None) -> list[PlanResult]:
    """Plans every scene; all stages after the arm guides run the scenes' candidates together.

    Args:
        scenes: scenes of one robot.
        options: the planner's settings (``PlanOptions()``: the paper's).
        method: ``"camp"``, or a baseline of ``camp_warp.baselines`` (``"rrt_connect"``, ``"a_then_h"``,
            ``"p_then_a_then_h"``, ``"chomp"``, ``"astar_chomp"``), judged by the same exact validator.
        device: Warp device (``None``: CUDA if available, else the CPU).
        baseline: ``BaselineOptions`` for the baselines (their own budgets and settings).
        devices: instead of ``device``, several devices: ``"all"`` (every visible GPU) or a list of names. The
            scenes are split into contiguous shards, one worker process per device (``camp_warp.multi_device``);
            each scene's result is the one a single device gives it, except where ``options.time_limit`` binds:
            it bounds each device's shard, so a batch that runs out of time on one device may not on several.
        progress: None or False (quiet, the default); True: a tqdm bar on stderr with the stage and the number of
            scenes; or a function called as ``progress(stage, step, steps, n_scenes)`` when each stage starts and
            with ``"done"`` at the end (``camp_warp.progress``). Several devices report their start and end only.
        lanes: plan the batch from this many kept processes on ``device`` at once (``camp_warp.lanes``), each a
            contiguous shard of the scenes with its share of the host's cores; 1: in this process; None: 2 on a
            CUDA device for a batch of 16 scenes or more, 1 on the CPU (``lanes.auto_lanes``).
            Speed only: each scene's result is the one it gets alone, where ``options.time_limit`` does not bind.
            Lanes report their start and end only.

    Returns:
        One ``PlanResult`` per scene, in input order; a trajectory is returned only when the exact validator
        passes it.
    """
    scenes = scene_list(scenes)
    options = checks.settings("options", options, PlanOptions)
    if baseline is not None:
        checks.settings("baseline", baseline, BaselineOptions)
    if method not in METHODS:
        raise PlanInputError(f"unknown method {method!r}; available: {METHODS}")
    if method == "camp":
        check_basis(options)
    if devices is not None:
        if device is not None:
            raise PlanInputError("give device or devices, not both")
        if lanes is not None:
            raise PlanInputError("lanes plan on one device: give device and lanes, or devices")
        report = make_progress(progress, len(scenes), "sharded")
        return _reported(report, lambda: plan_sharded(scenes, options, method, devices, baseline))
    device = resolve_device(device)
    count = min(lane_count(lanes, device, len(scenes)), len(scenes))
    report = make_progress(progress, len(scenes), method if count == 1 else "sharded")
    if count > 1:
        from camp_warp.inputs import check_inputs
        from camp_warp.lanes import plan_in_lanes

        check_inputs(scenes, options)
        return _reported(report, lambda: plan_in_lanes(scenes, options, method, device, count, baseline))
    budget.check_plan(scenes, options, method, device)
    return _reported(report, lambda: plan_on_device(scenes, options, method, device, baseline))


def _reported(report, planning):
    """``planning()`` with ``report`` as the process's active progress (its stages reported as they start)."""
    from camp_warp import progress

    if report is None:
        return planning()
    outer, progress.active = progress.active, report
    try:
        if report.stages == ("planning",):
            report.stage("planning")
        return planning()
    finally:
        progress.active = outer
        report.done()


def plan(scene: Scene, options: PlanOptions | None = None, method: str = "camp",
         device: str | None = None, baseline=None, progress=None) -> PlanResult:
    """Plans one scene; see ``plan_batch``."""
    if not isinstance(scene, Scene):
        raise PlanInputError(f"plan takes one Scene; got {type(scene).__name__}"
                             + (" (for several scenes call plan_batch)" if isinstance(scene, (list, tuple)) else ""))
    return plan_batch([scene], options, method, device, baseline, progress=progress)[0]


def normalized_trajectory_length(trajectory) -> float:
    """The paper's eq. (14): summed joint-space step lengths over the start-goal distance (1 for a straight line)."""
    q = np.asarray(trajectory, float)
    if q.ndim != 2 or len(q) < 2:
        raise InputError(f"a trajectory has shape (T >= 2, n); got {q.shape}")
    if not np.isfinite(q).all():
        raise InputError("the trajectory holds NaN or infinite values")
    direct = np.linalg.norm(q[-1] - q[0])
    if direct <= 0:
        raise InputError("start and goal coincide: the normalised length is undefined")
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum() / direct)
