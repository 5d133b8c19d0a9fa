"""CHOMP on the full waypoint trajectory, all scenes' candidates in the same kernel launches.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from camp_warp.checkers import Checker
from camp_warp.collision import forward_kinematics_device, self_distance_device, world_distance_device
from camp_warp.device import resolve_device
from camp_warp.inputs import scene_key
from camp_warp.io import put_obstacles, put_robot
from camp_warp.types import PlanOptions, PlanResult, Scene
from camp_warp.baselines.options import BaselineOptions, failure_reason, out_of_time, prepare, validate_paths


def smoothness_metric(n_waypoints: int) -> np.ndarray:
    """A (T-2, T-2): the finite-difference metric K^T K of the interior waypoints (K: first differences)."""
    m = n_waypoints - 2
    return 2.0 * np.eye(m) - np.eye(m, k=1) - np.eye(m, k=-1)


def chomp_cost_slope(d: np.ndarray, epsilon: float) -> np.ndarray:
    """dc/dd of CHOMP's obstacle cost: c = -d + eps/2 inside, (d - eps)^2 / (2 eps) in the band, 0 beyond."""
    return np.where(d < 0.0, -1.0, np.where(d < epsilon, (d - epsilon) / epsilon, 0.0))


@dataclass
class _ChompState:
    trajectories: np.ndarray   # (S, C, T, n)
    clear: np.ndarray          # (S, C) bool: keeps the clearance margin on the capsule model (waypoints, midpoints)
    env: np.ndarray            # (S, C) [m] smallest obstacle distance over waypoints and midpoints
    iterations: np.ndarray     # (S,) steps taken per scene


def _chomp(scenes: Sequence[Scene], init: np.ndarray, options: PlanOptions, baseline: BaselineOptions,
           device: str, deadline: float) -> _ChompState:
    """CHOMP of every candidate of every scene together: each step is one FK, one obstacle-distance-with-gradient
    and one self-distance launch over the C x T waypoints of every scene still running (plus a self gradient for
    the few waypoints whose fingers touch the self band).

    Obstacle cost: the sum over waypoints and capsules of c(d), d the capsule's distance to the nearest obstacle
    (the environment's signed distance field at the capsule's closest point), times the capsule's workspace speed
    (the CHOMP functional's arc-length weighting, held fixed within a step; its curvature term is left out). Self
    pairs add the same hinge over ``chomp_self_epsilon``. Step (covariant, metric A = (T-1) K^T K):
    xi <- xi - (1/eta) A^-1 grad F_obs - (lambda/eta) (xi - xi_line), the obstacle part capped at
    ``chomp_max_step``, then joint limits by projection; (lambda/eta) (xi - xi_line) is A^-1 times the gradient
    of the smoothness term, xi_line its minimiser. A scene stops once one of its candidates keeps the clearance
    margin at every waypoint and midpoint; its candidates keep their last iterate.
    """
    robot = scenes[0].robot
    s_count, c_count, t_count, n = init.shape
    ra = put_robot(robot, device)
    obs = put_obstacles([s.obstacles for s in scenes], device)
    xi = np.array(init, float)
    line = xi[:, :, :1] + np.linspace(0.0, 1.0, t_count)[None, None, :, None] * (xi[:, :, -1:] - xi[:, :, :1])
    a_inv = np.linalg.inv(smoothness_metric(t_count)) / (t_count - 1) if t_count > 2 else np.zeros((0, 0))
    # Clearance a candidate must keep, capped where the start or goal itself sits closer than that.
    checker = Checker.exact(scenes, 0.0, baseline.edge_step, device)
    ends = np.concatenate([np.stack([s.q_start, s.q_goal]) for s in scenes])
    env_ends, _ = checker.distances(ends, np.repeat(np.arange(s_count), 2))
    need = options.clearance + np.minimum(baseline.chomp_clear_margin, 0.5 * np.maximum(
        env_ends.reshape(-1, 2).min(axis=1) - options.clearance, 0.0))
    active = np.ones(s_count, bool)
    clear = np.zeros((s_count, c_count), bool)
    env_min = np.full((s_count, c_count), -np.inf)
    iterations = np.zeros(s_count, int)
    for it in range(baseline.chomp_iterations + 1):
        # Only the scenes still running are measured: stopped scenes cost nothing.
        act = np.flatnonzero(active)
        x = xi[act]
        a_count = len(act)
        flat = np.ascontiguousarray(x.reshape(-1, n), np.float32)
        item = wp.array(np.repeat(act.astype(np.int32), c_count * t_count), dtype=int, device=device)
        kin = forward_kinematics_device(ra, wp.array(flat, dtype=float, device=device), robot.ncapsule)
        d, _, g = world_distance_device(ra, obs, item, kin, robot.ncapsule, True)
        ds, _ = self_distance_device(ra, kin, robot.npair, False)
        d = d.numpy().astype(float)
        ds = ds.numpy().astype(float) if robot.npair else np.full((len(flat), 1), np.inf)
        last = it == baseline.chomp_iterations or time.perf_counter() > deadline
        if last or it % baseline.chomp_check_every == 0:
            mids = 0.5 * (x[:, :, 1:] + x[:, :, :-1])
            env_mid, own_mid = checker.distances(mids.reshape(-1, n), np.repeat(act, c_count * (t_count - 1)))
            env = np.minimum(d.min(axis=1).reshape(a_count, c_count, t_count).min(axis=2),
                             env_mid.reshape(a_count, c_count, -1).min(axis=2))
            own = np.minimum(ds.min(axis=1).reshape(a_count, c_count, t_count).min(axis=2),
                             own_mid.reshape(a_count, c_count, -1).min(axis=2))
            ok = (env >= need[act, None]) & (own > 0.0)
            clear[act], env_min[act] = ok, env
            active[act] = ~ok.any(axis=1)
        if last or not active.any():
            break
        go = active[act]            # scenes of this batch that take the step
        # Obstacle gradient, weighted by each capsule's workspace speed (central differences of its midpoint).
        mid = 0.5 * (kin.p0.numpy() + kin.p1.numpy()).astype(float).reshape(a_count, c_count, t_count, -1, 3)
        speed = np.zeros(mid.shape[:-1])
        speed[:, :, 1:-1] = 0.5 * np.linalg.norm(mid[:, :, 2:] - mid[:, :, :-2], axis=-1)
        slope = chomp_cost_slope(d, baseline.chomp_epsilon) * speed.reshape(len(flat), -1)
        grad = np.einsum("bc,bcj->bj", slope, g.numpy())
        if robot.npair:
            near = np.flatnonzero(ds.min(axis=1) < baseline.chomp_self_epsilon)
            if len(near):
                kin_s = forward_kinematics_device(ra, wp.array(flat[near], dtype=float, device=device),
                                                  robot.ncapsule)
                ds_s, gs = self_distance_device(ra, kin_s, robot.npair, True)
                slope_s = chomp_cost_slope(ds_s.numpy().astype(float), baseline.chomp_self_epsilon)
                grad[near] += baseline.chomp_self_weight / (t_count - 1) * np.einsum("bp,bpj->bj", slope_s,
                                                                                     gs.numpy())
        grad = grad.reshape(a_count, c_count, t_count, n)[:, :, 1:-1]
        step = baseline.chomp_step * np.einsum("ij,scjn->scin", a_inv, grad)
        big = np.abs(step).max(axis=(2, 3), keepdims=True)
        step *= np.minimum(1.0, baseline.chomp_max_step / np.maximum(big, 1e-12))
        new = x[:, :, 1:-1] - step - baseline.chomp_smoothness * (x[:, :, 1:-1] - line[act, :, 1:-1])
        xi[act[go], :, 1:-1] = np.clip(new, robot.lower, robot.upper)[go]
        iterations[act[go]] += 1
    return _ChompState(xi, clear, env_min, iterations)


def smooth_perturbations(rng: np.random.Generator, count: int, n_waypoints: int, n: int, scale: float) -> np.ndarray:
    """(count, T, n) smooth random deviations, zero at both ends: samples of N(0, A^-1) per joint, scaled to a
    standard deviation of ``scale`` at the middle waypoint."""
    out = np.zeros((count, n_waypoints, n))
    if n_waypoints <= 2 or count == 0:
        return out
    cov = np.linalg.inv(smoothness_metric(n_waypoints))
    chol = np.linalg.cholesky(cov) / np.sqrt(cov.diagonal().max())
    out[:, 1:-1] = scale * np.einsum("ij,cjn->cin", chol, rng.standard_normal((count, n_waypoints - 2, n)))
    return out


def chomp_results(scenes, init, options, baseline, device, t_start, times, counts) -> list[PlanResult]:
    """CHOMP from ``init`` (S, C, T, n); per scene the ``options.fine_candidates`` best candidates (clear on the
    capsule model first, then the smoothest; the number CAMP validates) go into one exact validation of all
    scenes, and the smoothest that passes wins."""
    t0 = time.perf_counter()
    state = _chomp(scenes, init, options, baseline, device, t_start + options.time_limit)
    times["chomp"] = time.perf_counter() - t0
    if (late := out_of_time(scenes, options, t_start, "the CHOMP iterations")) is not None:
        return late
    planning_time = time.perf_counter() - t_start
    s_count, c_count = init.shape[:2]
    energy = np.sum(np.diff(state.trajectories, axis=2) ** 2, axis=(2, 3))   # (S, C)
    t0 = time.perf_counter()
    # Clear candidates by smoothness, then the others by their clearance.
    rank = np.where(state.clear, energy, -state.env)
    picked = [np.lexsort((rank[i], ~state.clear[i]))[: max(1, options.fine_candidates)] for i in range(s_count)]
    items = [(scenes[i], state.trajectories[i, c].copy()) for i in range(s_count) for c in picked[i]]
    reports = validate_paths(items, options, device)
    times["validation"] = time.perf_counter() - t0
    results, k = [], 0
    for i, s in enumerate(scenes):
        mine = list(range(k, k + len(picked[i])))
        k += len(picked[i])
        valid = [j for j in mine if reports[j].success]
        cnt = dict(counts[i], n_candidates=c_count, n_clear=int(state.clear[i].sum()), n_validated=len(mine),
                   n_valid_final=len(valid), iterations=int(state.iterations[i]))
        if valid:
            best = min(valid, key=lambda j: float(np.sum(np.diff(items[j][1], axis=0) ** 2)))
            results.append(PlanResult(True, items[best][1], planning_time, dict(times), None, cnt, reports[best]))
            continue
        best = max(mine, key=lambda j: (reports[j].collision_free is True,
                                        np.nan_to_num(reports[j].min_distance, nan=-np.inf)))
        why = "chomp: no candidate passed the exact check (best: " + failure_reason(reports[best]) + ")"
        if counts[i].get("astar_fallback"):
            why = "astar: no palm path, straight-line initialisation; " + why
        results.append(PlanResult(False, None, planning_time, dict(times), why, cnt, reports[best]))
    return results


def perturbed_candidates(scenes, base: np.ndarray, options: PlanOptions, baseline: BaselineOptions, tag: int) -> np.ndarray:
    """(S, C, T, n): each scene's initial trajectory and C - 1 smooth perturbations of it within the limits."""
    robot = scenes[0].robot
    c = baseline.chomp_candidates
    out = np.repeat(base[:, None], c, axis=1)
    for i, s in enumerate(scenes):
        rng = np.random.default_rng([options.seed, scene_key(s), tag])
        out[i, 1:] += smooth_perturbations(rng, c - 1, options.n_waypoints, robot.n, baseline.chomp_perturbation)
    return np.clip(out, robot.lower, robot.upper)


def plan_batch_chomp(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                     baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """CHOMP on the full joint trajectory (endpoints fixed) from the straight joint-space line and
    ``chomp_candidates - 1`` smooth random perturbations of it; every candidate of every scene in the same launches;
    the smoothest candidate that passes the exact check wins."""
    scenes, options, baseline = prepare(scenes, options, baseline)
    device = resolve_device(device)
    t_start = time.perf_counter()
    phase = np.linspace(0.0, 1.0, options.n_waypoints)[None, :, None]
    start = np.stack([s.q_start for s in scenes])[:, None]
    goal = np.stack([s.q_goal for s in scenes])[:, None]
    line = start + phase * (goal - start)
    line[:, 0], line[:, -1] = start[:, 0], goal[:, 0]
    init = perturbed_candidates(scenes, line, options, baseline, tag=4)
    times = {"initialisation": time.perf_counter() - t_start}
    return chomp_results(scenes, init, options, baseline, device, t_start, times, [{} for _ in scenes])
