"""A* over palm positions on a workspace grid, IK of waypoints along its path, then CHOMP (A*+CHOMP).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from camp_warp.collision import kinematics_numpy
from camp_warp.device import resolve_device
from camp_warp.geometry import quat_to_mat
from camp_warp.obstacles import mesh_planes
from camp_warp.types import Obstacle, PlanOptions, PlanResult, Scene
from camp_warp.baselines.chomp import chomp_results, perturbed_candidates
from camp_warp.baselines.options import BaselineOptions, out_of_time, prepare
from camp_warp.baselines.rrt import resample_polyline


def obstacle_sdf(obstacles: Sequence[Obstacle], points: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from world points (N, 3) to the nearest obstacle (+inf without obstacles). Convex
    meshes use their face planes, as the planning kernels do (exact inside and in front of a face, smaller near
    edges and corners outside)."""
    p = np.asarray(points, float)
    out = np.full(len(p), np.inf)
    for o in obstacles:
        local = (p - np.asarray(o.pos, float)) @ quat_to_mat(np.asarray(o.quat, float))
        size = np.asarray(o.size, float)
        if o.type == "box":
            q = np.abs(local) - size
            d = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        elif o.type == "sphere":
            d = np.linalg.norm(local, axis=1) - size[0]
        elif o.type == "capsule":
            axis = np.zeros_like(local)
            axis[:, 2] = np.clip(local[:, 2], -size[1], size[1])
            d = np.linalg.norm(local - axis, axis=1) - size[0]
        elif o.type == "cylinder":
            dr = np.linalg.norm(local[:, :2], axis=1) - size[0]
            dz = np.abs(local[:, 2]) - size[1]
            d = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)) + np.minimum(np.maximum(dr, dz), 0.0)
        elif o.type == "plane":
            d = local[:, 2]
        else:
            planes = mesh_planes(o)
            d = (local @ planes[:, :3].T - planes[:, 3]).max(axis=1)
        out = np.minimum(out, d)
    return out


_NEIGHBOURS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) != (0, 0, 0)])


def astar(free: np.ndarray, start: tuple[int, int, int], goal: tuple[int, int, int]
          ) -> list[tuple[int, int, int]] | None:
    """A* on a 26-connected grid of free cells (bool (nx, ny, nz)), Euclidean steps and heuristic; the cells of
    a shortest path from start to goal, or None."""
    import heapq

    shape = free.shape
    flat_free = free.ravel()
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    offsets = [(tuple(o), int(o @ strides), float(np.linalg.norm(o))) for o in _NEIGHBOURS]
    s_idx, g_idx = int(np.dot(start, strides)), int(np.dot(goal, strides))
    gx, gy, gz = goal
    cost = {s_idx: 0.0}
    parent = {s_idx: -1}
    closed = bytearray(free.size)
    heap = [(float(np.linalg.norm(np.subtract(start, goal))), 0.0, s_idx, tuple(start))]
    while heap:
        _, c, idx, cell = heapq.heappop(heap)
        if closed[idx]:
            continue
        if idx == g_idx:
            out = []
            while idx >= 0:
                out.append(tuple(int(x) for x in np.unravel_index(idx, shape)))
                idx = parent[idx]
            return out[::-1]
        closed[idx] = 1
        x, y, z = cell
        for (dx, dy, dz), di, w in offsets:
            nx_, ny_, nz_ = x + dx, y + dy, z + dz
            if not (0 <= nx_ < shape[0] and 0 <= ny_ < shape[1] and 0 <= nz_ < shape[2]):
                continue
            j = idx + di
            if closed[j] or not flat_free[j]:
                continue
            nc = c + w
            if nc < cost.get(j, np.inf):
                cost[j] = nc
                parent[j] = idx
                h = ((nx_ - gx) ** 2 + (ny_ - gy) ** 2 + (nz_ - gz) ** 2) ** 0.5
                heapq.heappush(heap, (nc + h, nc, j, (nx_, ny_, nz_)))
    return None


def _shortcut(points: np.ndarray, visible: Callable[[np.ndarray, np.ndarray], bool]) -> np.ndarray:
    """Greedy line-of-sight shortening of a polyline (M, 3)."""
    out, i = [points[0]], 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1 and not visible(points[i], points[j]):
            j -= 1
        out.append(points[j])
        i = j
    return np.array(out)


def palm_path(obstacles: Sequence[Obstacle], p_start: np.ndarray, p_goal: np.ndarray, baseline: BaselineOptions
              ) -> tuple[np.ndarray | None, float]:
    """A* palm path (M, 3) from p_start to p_goal on a grid whose cells are blocked where a sphere of
    ``astar_radius`` around the palm meets an obstacle; where no path exists the radius is halved, down to 0 (the
    cell centre outside every obstacle). The start and goal cells are always free. Returns the line-of-sight
    shortened path and the radius used, or (None, 0) when no radius connects them."""
    cell = baseline.astar_cell
    lo = np.minimum(p_start, p_goal) - baseline.astar_padding
    hi = np.maximum(p_start, p_goal) + baseline.astar_padding
    shape = np.maximum(np.ceil((hi - lo) / cell).astype(int) + 1, 2)
    axes = [lo[k] + cell * np.arange(shape[k]) for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    sdf = obstacle_sdf(obstacles, centres).reshape(tuple(shape))
    s_cell = tuple(np.clip(np.round((p_start - lo) / cell).astype(int), 0, shape - 1))
    g_cell = tuple(np.clip(np.round((p_goal - lo) / cell).astype(int), 0, shape - 1))
    radius = baseline.astar_radius
    radii = [radius / 2 ** k for k in range(4)] + [0.0] if radius > 0 else [0.0]
    for r in radii:
        free = sdf > r
        free[s_cell] = free[g_cell] = True
        cells = astar(free, s_cell, g_cell)
        if cells is None:
            continue
        pts = lo + cell * np.array(cells, float)
        pts[0], pts[-1] = p_start, p_goal

        def visible(a, b, free=free):
            m = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * cell))) + 1)
            x = a + np.linspace(0.0, 1.0, m)[:, None] * (b - a)
            idx = np.clip(np.round((x - lo) / cell).astype(int), 0, shape - 1)
            return bool(free[idx[:, 0], idx[:, 1], idx[:, 2]].all())

        return _shortcut(pts, visible), r
    return None, 0.0


def _palm_frames(robot, q: np.ndarray, device: str) -> tuple[np.ndarray, np.ndarray]:
    """World positions (B, 3) of the palm site and rotations (B, 3, 3) of its body for configurations q (B, n)."""
    body, local = robot.sites[robot.palm_site]
    kin = kinematics_numpy(robot, q, device)
    rot = kin["xmat"][:, body]
    return kin["xpos"][:, body] + rot @ np.asarray(local, float), rot


FRAME_ARM = 0.05   # [m] the palm frame points IK matches sit this far from the palm site along its x and z axes


def _frame_robot(robot):
    """The robot with two sites on the palm site's body, FRAME_ARM along the body's x and z axes from the palm
    site: three point targets then fix the palm's position and orientation, and batch over many anchors."""
    body, local = robot.sites[robot.palm_site]
    local = np.asarray(local, float)
    sites = dict(robot.sites)
    sites["_palm_frame_x"] = (body, local + FRAME_ARM * np.array([1.0, 0.0, 0.0]))
    sites["_palm_frame_z"] = (body, local + FRAME_ARM * np.array([0.0, 0.0, 1.0]))
    return replace(robot, sites=sites)


def astar_initialisation(scene: Scene, options: PlanOptions, baseline: BaselineOptions):
    """The A*+CHOMP initial trajectory (T, n) of one scene and facts about it.

    A* palm path, ``astar_anchors`` points equally spaced along it, each with the palm orientation slerped between
    the start and goal palm orientations (by arc length) and the hand linear from start to goal; IK of the arm
    joints (collision penalty on) to the palm position and, softer (``ik_orientation_weight``), the orientation.
    The anchors are solved in order, each from the last kept one: that keeps one IK branch along the path (solved
    all at once from the straight arm line, neighbouring anchors traded the shoulder pan against the wrist and the
    initialisation came out up to three times longer). Anchors whose palm misses its position by more than
    ``ik_tolerance`` are dropped. The anchors with the start and goal, resampled to T. One anchor at a time is
    small work: it runs on Warp's CPU device whatever device plans.
    """
    from scipy.spatial.transform import Rotation, Slerp

    from camp_warp.ik import PointTarget, solve_ik

    robot = scene.robot
    na = robot.n_arm
    device = "cpu"
    t0 = time.perf_counter()
    pos, rot = _palm_frames(robot, np.stack([scene.q_start, scene.q_goal]), device)
    path, radius = palm_path(scene.obstacles, pos[0], pos[1], baseline)
    info = {"astar": time.perf_counter() - t0}
    counts = {"astar_fallback": int(path is None), "n_anchors": 0}
    t0 = time.perf_counter()
    vertices = [scene.q_start, scene.q_goal]
    if path is not None and baseline.astar_anchors > 0:
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        u = np.arange(1, baseline.astar_anchors + 1) / (baseline.astar_anchors + 1)
        target = np.stack([np.interp(u * s[-1], s, path[:, k]) for k in range(3)], axis=1)
        frames = Slerp([0.0, 1.0], Rotation.from_matrix(rot))(u).as_matrix()
        hands = scene.q_start[na:] + u[:, None] * (scene.q_goal[na:] - scene.q_start[na:])
        w = baseline.ik_orientation_weight
        frame_robot = _frame_robot(robot)
        anchors, last = [], scene.q_start
        for k in range(len(u)):
            points = [PointTarget(robot.palm_site, target[k]),
                      PointTarget("_palm_frame_x", target[k] + FRAME_ARM * frames[k][:, 0], w),
                      PointTarget("_palm_frame_z", target[k] + FRAME_ARM * frames[k][:, 2], w)]
            res = solve_ik(frame_robot, np.r_[last[:na], hands[k]][None], points, scene=scene,
                           active=np.arange(robot.n) < na, iterations=baseline.ik_iterations,
                           damping=baseline.ik_damping, device=device)
            reached, _ = _palm_frames(robot, res.q, device)
            if np.linalg.norm(reached[0] - target[k]) <= baseline.ik_tolerance:
                last = res.q[0]
                anchors.append(last)
        counts["n_anchors"] = len(anchors)
        vertices = [scene.q_start, *anchors, scene.q_goal]
    info["ik"] = time.perf_counter() - t0
    counts["astar_radius_mm"] = round(radius * 1000)
    traj = resample_polyline(np.array(vertices), options.n_waypoints, robot.velocity_limit)
    traj[0], traj[-1] = scene.q_start, scene.q_goal
    return traj, info, counts


def plan_batch_astar_chomp(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                           baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """A*+CHOMP: each scene's A* palm path through IK anchors (``astar_initialisation``) initialises CHOMP, with
    ``chomp_candidates - 1`` smooth perturbations of it; then as ``plan_batch_chomp``. A scene without a palm path
    starts from the straight joint line (``counts["astar_fallback"]``)."""
    scenes, options, baseline = prepare(scenes, options, baseline)
    device = resolve_device(device)
    t_start = time.perf_counter()
    base, counts, times = [], [], {"astar": 0.0, "ik": 0.0}
    for s in scenes:   # graph search and anchor IK per scene, sequential by nature; CHOMP covers all scenes
        traj, info, cnt = astar_initialisation(s, options, baseline)
        base.append(traj)
        counts.append(cnt)
        times["astar"] += info["astar"]
        times["ik"] += info["ik"]
        if (late := out_of_time(scenes, options, t_start, "the A* and IK initialisation")) is not None:
            return late
    init = perturbed_candidates(scenes, np.stack(base), options, baseline, tag=5)
    return chomp_results(scenes, init, options, baseline, device, t_start, times, counts)
