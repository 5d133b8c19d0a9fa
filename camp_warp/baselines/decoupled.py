"""The decoupled baselines: A->H (the arm planned with the start hand held, then the hand interpolated) and
P->A->H (a task preshape, the arm holding it, then the goal hand).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from camp_warp.device import resolve_device
from camp_warp.errors import InputError
from camp_warp.scenes.tasks import POSTURES
from camp_warp.types import PlanOptions, PlanResult, Scene
from camp_warp.baselines.options import BaselineOptions, failure_reason, out_of_time, prepare, validate_paths
from camp_warp.baselines.rrt import resample_polyline
from camp_warp.baselines.search import run_searches, search_groups, search_margins


def hand_along(arm_path: np.ndarray, h0: np.ndarray, h1: np.ndarray) -> np.ndarray:
    """(M, n) polyline: the arm path with the hand linear from h0 to h1 in the arm path's arc length."""
    seg = np.linalg.norm(np.diff(arm_path, axis=0), axis=1)
    u = np.r_[0.0, np.cumsum(seg)]
    u = u / u[-1] if u[-1] > 0 else np.linspace(0.0, 1.0, len(arm_path))
    return np.concatenate([arm_path, h0 + u[:, None] * (h1 - h0)], axis=1)


def _arm_searches(scenes, hands, options, baseline, tag, held: Callable[[int], str], t_start: float):
    """Arm RRT-Connect per scene holding ``hands[i]`` (named ``held(i)`` in messages); start and goal checked
    first. Returns per scene (arm path, instances with a path) or None, a failure reason or None, and the seconds
    of the stage's wall time spent simplifying."""
    margins, bad_end = search_margins(scenes, hands, options, baseline)
    reasons = [None if end is None else f"arm planning: the {end} arm with {held(i)} is in collision"
               for i, end in enumerate(bad_end)]
    groups = search_groups(scenes, hands, margins, options, baseline, tag, t_start)
    outcomes, simplify = run_searches(groups, options.guide_processes)
    paths = []
    for i, (o, found) in enumerate(outcomes):
        if o is None and reasons[i] is None:
            reasons[i] = "arm planning: no RRT-Connect instance found an arm path"
        paths.append(None if o is None else (o.path, found))
    return paths, reasons, simplify


def plan_batch_a_then_h(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                        baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """A->H: the arm planned with the start hand held (whole robot checked), then the hand linear from the start
    hand to the goal hand along the arm path, parametrised by the arm path's arc length."""
    scenes, options, baseline = prepare(scenes, options, baseline)
    device = resolve_device(device)
    robot = scenes[0].robot
    na = robot.n_arm
    t_start = time.perf_counter()
    arms, reasons, simplify = _arm_searches(scenes, [s.q_start[na:] for s in scenes], options, baseline, 2,
                                            lambda i: "the start hand", t_start)
    t_arm = time.perf_counter() - t_start
    if (late := out_of_time(scenes, options, t_start, "the arm searches", simplify)) is not None:
        return late
    trajs = []
    for s, a in zip(scenes, arms):
        if a is None:
            trajs.append(None)
            continue
        poly = hand_along(a[0], s.q_start[na:], s.q_goal[na:])
        trajs.append(resample_polyline(poly, options.n_waypoints, robot.velocity_limit))
    wall = time.perf_counter() - t_start
    planning_time = wall - simplify
    return _arm_results(scenes, trajs, arms, reasons,
                        {"arm_rrt": t_arm, "arm_simplify_wall": simplify, "hand": wall - t_arm},
                        planning_time, options, device)


def plan_batch_p_then_a_then_h(scenes: Sequence[Scene], options: PlanOptions | None = None,
                               device: str | None = None, baseline: BaselineOptions | None = None
                               ) -> list[PlanResult]:
    """P->A->H: the hand moves linearly to the task's preshape at the start arm (``BaselineOptions.preshapes``),
    the arm is planned holding the preshape (whole robot checked), then the hand moves linearly to the goal hand at
    the goal arm. The three phases share the T waypoints in proportion to their durations at the velocity limits."""
    scenes, options, baseline = prepare(scenes, options, baseline)
    device = resolve_device(device)
    robot = scenes[0].robot
    na = robot.n_arm
    if robot.n_hand != len(POSTURES[baseline.default_preshape]):
        raise InputError(f"the preshapes pose the default hand's {len(POSTURES[baseline.default_preshape])} "
                         f"joints; this robot has {robot.n_hand} hand joints")
    t_start = time.perf_counter()
    pre = [np.array(POSTURES[baseline.preshape(s.task)], float) for s in scenes]
    t_pre = time.perf_counter() - t_start
    arms, reasons, simplify = _arm_searches(scenes, pre, options, baseline, 3,
                                            lambda i: f"the {baseline.preshape(scenes[i].task)!r} preshape", t_start)
    t_arm = time.perf_counter() - t_start - t_pre
    if (late := out_of_time(scenes, options, t_start, "the arm searches", simplify)) is not None:
        return late
    trajs, phase_end = [], []
    for s, a, h in zip(scenes, arms, pre):
        if a is None:
            trajs.append(None)
            phase_end.append(None)
            continue
        path = a[0]
        poly = np.vstack([s.q_start, np.concatenate([path, np.tile(h, (len(path), 1))], axis=1), s.q_goal])
        q = resample_polyline(poly, options.n_waypoints, robot.velocity_limit)
        trajs.append(q)
        # Phase of each waypoint: hand at the preshape and arm moving after the first phase's last waypoint.
        at_pre = np.all(np.abs(q[:, na:] - h) < 1e-9, axis=1)
        idx = np.flatnonzero(at_pre)
        phase_end.append((int(idx[0]) if len(idx) else 0, int(idx[-1]) if len(idx) else len(q) - 1))
    wall = time.perf_counter() - t_start
    planning_time = wall - simplify

    def phases(ends):
        return lambda w: ("hand to the preshape" if w < ends[0] else "arm with the preshape" if w < ends[1]
                          else "hand to the goal")

    return _arm_results(scenes, trajs, arms, reasons,
                        {"preshape": t_pre, "arm_rrt": t_arm, "arm_simplify_wall": simplify,
                         "hand": wall - t_pre - t_arm},
                        planning_time, options, device, [None if e is None else phases(e) for e in phase_end])


def _arm_results(scenes, trajs, arms, reasons, times, planning_time, options, device, phases=None):
    """Results of the arm-search baselines: every trajectory validated in one batch, failures named."""
    t0 = time.perf_counter()
    reports = iter(validate_paths([(s, q) for s, q in zip(scenes, trajs) if q is not None], options, device))
    times = dict(times, validation=time.perf_counter() - t0)
    results = []
    for k, (q, a, why) in enumerate(zip(trajs, arms, reasons)):
        counts = {"n_instances": options.n_guides if why is None or "no RRT" in why else 0,
                  "n_found": 0 if a is None else a[1]}
        if q is None:
            results.append(PlanResult(False, None, planning_time, dict(times), why, counts))
            continue
        rep = next(reports)
        ok = rep.success
        phase = phases[k] if phases is not None else None
        results.append(PlanResult(ok, q if ok else None, planning_time, dict(times),
                                  None if ok else f"exact check: {failure_reason(rep, phase)}", counts, rep))
    return results
