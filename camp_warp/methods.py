"""The planning methods by name, on one device: CAMP (``camp.pipeline``) and the baselines of the paper's
comparison (``baselines``). ``api.plan_batch`` checks its arguments and calls ``plan_on_device``, on one device or
in each device's worker (``multi_device``)."""

from __future__ import annotations

from typing import Sequence

from camp_warp.types import PlanOptions, PlanResult, Scene

METHODS = ("camp", "rrt_connect", "a_then_h", "p_then_a_then_h", "chomp", "astar_chomp")


def plan_on_device(scenes: Sequence[Scene], options: PlanOptions, method: str, device: str,
                   baseline=None) -> list[PlanResult]:
    """``method`` on ``scenes`` on ``device`` (a resolved Warp device name); each result names the device and,
    where it succeeded, the duration its exact check held the velocity limits over."""
    if method == "camp":
        from camp_warp.camp.pipeline import plan_camp

        results = plan_camp(scenes, options, device)
    else:
        from camp_warp.baselines import BASELINES

        results = BASELINES[method](scenes, options, device, baseline)
    for r in results:
        r.device = device
        if r.success:
            r.duration = options.duration
    return results


def warm_here(device: str, options: PlanOptions, n_scenes: int) -> None:
    """``api.warm_up`` in this process: every imported Warp module loaded on ``device`` and the CPU, and the worker
    pool for ``n_scenes`` scenes started."""
    import warp as wp

    from camp_warp import workers

    wp.force_load(device=sorted({device, "cpu"}))
    workers.start(workers.worker_count(n_scenes * options.n_guides, options.guide_processes),
                  slots=n_scenes * options.n_guides)
