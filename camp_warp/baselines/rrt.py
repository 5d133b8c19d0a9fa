"""RRT-Connect in the full joint space (all arm and hand joints) and the trajectory of its path.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from camp_warp.device import resolve_device
from camp_warp.types import PlanOptions, PlanResult, Scene
from camp_warp.baselines.options import BaselineOptions, failure_reason, out_of_time, prepare, validate_paths
from camp_warp.baselines.search import run_searches, search_groups, search_margins


def resample_polyline(vertices: np.ndarray, n_waypoints: int, velocity_limit: np.ndarray) -> np.ndarray:
    """(T, n) waypoints on the polyline through ``vertices`` (M, n).

    When M <= T every vertex is kept, so the trajectory is the polyline itself (its checked edges, no cut corners).
    The T - 1 intervals are shared out in proportion to each segment's duration at the velocity limits
    (max_k |dq_k| / v_k), so one uniform time step suits the whole trajectory; a longer polyline is sampled
    uniformly in that duration.
    """
    v = np.asarray(vertices, float)
    keep = np.r_[True, np.any(np.abs(np.diff(v, axis=0)) > 1e-12, axis=1)]
    v = v[keep]
    if len(v) == 1:
        return np.repeat(v, n_waypoints, axis=0)
    tau = np.max(np.abs(np.diff(v, axis=0)) / velocity_limit, axis=1)
    nseg = len(tau)
    if nseg <= n_waypoints - 1:
        extra = n_waypoints - 1 - nseg
        share = tau / tau.sum() * extra
        k = np.floor(share).astype(int)
        k[np.argsort(-(share - k), kind="stable")[: extra - int(k.sum())]] += 1
        k += 1
        parts = [v[i] + (np.arange(k[i]) / k[i])[:, None] * (v[i + 1] - v[i]) for i in range(nseg)]
        return np.vstack(parts + [v[-1:]])
    s = np.r_[0.0, np.cumsum(tau)]
    u = np.linspace(0.0, s[-1], n_waypoints)
    out = np.stack([np.interp(u, s, v[:, j]) for j in range(v.shape[1])], axis=1)
    out[0], out[-1] = v[0], v[-1]
    return out


def plan_batch_rrt_connect(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                           baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """OMPL RRT-Connect in the full joint space (joint limits as bounds), ``n_guides`` instances per scene.

    Every state and edge is checked on the whole robot's capsules (obstacles with ``check_margin``, self pairs)
    in one batched call per state or edge; the first instance to find a path wins (the lowest-numbered one in
    iteration-limited runs). Its path is reduced by OMPL's vertex reduction and resampled to T waypoints with every
    vertex kept.
    """
    scenes, options, baseline = prepare(scenes, options, baseline)
    device = resolve_device(device)
    robot = scenes[0].robot
    t_start = time.perf_counter()
    margins, bad_end = search_margins(scenes, [None] * len(scenes), options, baseline)
    groups = search_groups(scenes, [None] * len(scenes), margins, options, baseline, 1, t_start)
    outcomes, simplify = run_searches(groups, options.guide_processes)
    t_search = time.perf_counter() - t_start
    if (late := out_of_time(scenes, options, t_start, "the RRT-Connect searches", simplify)) is not None:
        return late
    trajs = [None if o is None else resample_polyline(o.path, options.n_waypoints, robot.velocity_limit)
             for o, _ in outcomes]
    wall = time.perf_counter() - t_start
    planning_time = wall - simplify
    t0 = time.perf_counter()
    items = [(s, q) for s, q in zip(scenes, trajs) if q is not None]
    reports = iter(validate_paths(items, options, device))
    t_val = time.perf_counter() - t0
    results = []
    for s, q, (o, found), end in zip(scenes, trajs, outcomes, bad_end):
        times = {"rrt": t_search, "rrt_simplify_wall": simplify, "resample": wall - t_search,
                 "validation": t_val}
        counts = {"n_instances": options.n_guides if end is None else 0, "n_found": found}
        if q is None:
            limit = (f"{options.guide_iterations} iterations" if options.guide_iterations is not None
                     else f"{min(baseline.rrt_time_limit, options.time_limit):g} s")
            why = (f"rrt_connect: the {end} is within the required clearance of an obstacle" if end
                   else f"rrt_connect: no instance found a path within {limit}")
            results.append(PlanResult(False, None, planning_time, times, why, counts))
            continue
        times["rrt_solve"], times["rrt_simplify"] = o.solve_time, o.simplify_time
        rep = next(reports)
        ok = rep.success
        results.append(PlanResult(ok, q if ok else None, planning_time, times,
                                  None if ok else f"exact check: {failure_reason(rep)}", counts, rep))
    return results
