"""The baselines of the paper's comparison (section V), on the same scenes, starts, goals and exact check as CAMP.

- ``rrt_connect``: OMPL RRT-Connect directly in the full joint space (all arm and hand joints), every robot capsule
  checked against the obstacles and the self pairs.
- ``a_then_h`` (A->H): RRT-Connect in the arm space with the start hand held fixed (the whole robot checked), then
  the hand interpolated linearly from the start hand to the goal hand along the arm path, by its arc length.
- ``p_then_a_then_h`` (P->A->H): the hand moves to a task preshape at the start arm, the arm is planned holding the
  preshape, then the hand moves to the goal hand at the goal arm.
- ``chomp``: CHOMP on the full waypoint trajectory from the straight joint-space line and a few smooth random
  perturbations of it, all scenes' candidates in the same kernel launches.
- ``astar_chomp``: A* over palm positions on a workspace grid, IK of waypoints along its path to arm anchors,
  the hand interpolated linearly, then CHOMP from that initialisation (and perturbations of it).

Every method returns one ``PlanResult`` per scene: a (T, n) float64 trajectory (T = ``PlanOptions.n_waypoints``)
whose first and last rows are the scene's start and goal; success only when ``validate_batch`` (one call for every
scene's trajectories) passes it; ``planning_time`` the solver's wall time up to that check, less the simplification
of the paths found (the paper's P.T.). A search's time limit is wall time from its start, and once
``PlanOptions.time_limit`` has passed every scene of the call fails with a "time limit" failure, as in CAMP. Random
streams depend on ``PlanOptions.seed`` and ``scene_key(scene)`` only, so a scene plans the same alone or in a batch,
and RRT-Connect searches repeat exactly when ``PlanOptions.guide_iterations`` replaces their time limits. OMPL types
stay here.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import warp as wp

from camp_warp import checks
from camp_warp.collision import (
    DistanceProbe,
    forward_kinematics_device,
    kinematics_numpy,
    self_distance_device,
    world_distance_device,
)
from camp_warp.device import resolve_device
from camp_warp.errors import CampError, InputError
from camp_warp.geometry import quat_to_mat
from camp_warp.guides import (
    MAIN_GUARD_HINT, RRTConnectSetup, init_warp_quietly, scene_key, simplification_wall, start_pool, worker_count,
)
from camp_warp.io import put_obstacles, put_robot
from camp_warp.obstacles import mesh_planes
from camp_warp.scenes.tasks import POSTURES
from camp_warp.types import Obstacle, PlanOptions, PlanResult, Scene, ValidationOptions
from camp_warp.validation import lever_bounds, validate_batch

# Task -> POSTURES name of the P->A->H preshape. The paper's choices for the four constrained tasks are an open hand
# for the narrow passage and the display button and a compact hand for the ball in the box and the cabinet. This
# project's display bezel admits only the pointing hand: at the goal arm the "open" posture sits 27-30 mm inside the
# bezel (seeds 0-2), so the button task holds "point". The slot of the narrow passage is sized to the flat hand, the
# open hand with its fingers straight: in the slot it leaves 8-9.5 mm (seeds 0-2), where the grasp-open posture
# "open" (thumb spread) leaves 4-5 mm, so the passage holds "flat". The two unconstrained tasks take the posture
# with the most room at their witness over seeds 0-2: "flat" for the wall opening (33 mm; "compact" collides
# there), "compact" between the spheres (16 mm; "flat" collides).
PRESHAPES = (
    ("wall_traversal", "flat"),
    ("multi_sphere_avoidance", "compact"),
    ("narrow_passage_traversal", "flat"),
    ("ball_in_box_pregrasp", "compact"),
    ("display_button_press", "point"),
    ("cabinet_cylinder_pregrasp", "compact"),
)


@checks.named_fields
@dataclass(frozen=True)
class BaselineOptions:
    """Settings of the baselines that ``PlanOptions`` does not hold.

    From ``PlanOptions`` the baselines take ``n_guides`` (parallel RRT-Connect instances per search),
    ``guide_processes`` (worker processes; 1 plans in this process), ``guide_iterations`` (when set, every search
    stops after that many planner iterations instead of its time limit: reproducible runs), ``guide_time_limit``
    and ``guide_range`` (the arm searches of A->H and P->A->H, as CAMP's guides), ``n_waypoints`` (T),
    ``duration``, ``clearance``, ``time_limit`` and ``seed``.
    """

    # RRT-Connect.
    rrt_time_limit: float = 50.0       # [s] per full-space instance (the paper's failures end near 50 s)
    rrt_range: float = 1.0             # [rad] full-space RRT-Connect step (Euclidean over all joints)
    arm_time_limit: float | None = None  # [s] per arm instance of A->H and P->A->H; None: guide_time_limit
    arm_range: float | None = None     # [rad] arm RRT-Connect step; None: guide_range
    edge_step: float = 0.004           # [m] no robot point moves more than this between checked configurations
    check_margin: float = 0.002        # [m] capsule clearance of every checked configuration, beyond ``clearance``
    simplify: bool = True              # OMPL vertex reduction (fixed step counts, so repeatable) of found paths
    preshapes: tuple[tuple[str, str], ...] = PRESHAPES   # task -> POSTURES name, for P->A->H
    default_preshape: str = "compact"  # tasks not in ``preshapes``: the smallest hand envelope
    # CHOMP (Zucker et al. 2013), on the waypoints of the full joint trajectory. Step, smoothness and trust region
    # were measured on seeds 0-2 of the six tasks (T = 100, the straight line alone): (2, 0.02, 0.05) solved 10 of
    # 18, (10, 0.005, 0.1) and (10, 0, 0.1) 12 each; the default keeps the small pull towards the smoothest path.
    chomp_candidates: int = 8          # trajectories per scene: the initialisation and perturbations of it
    chomp_iterations: int = 300        # largest number of covariant steps
    chomp_step: float = 10.0           # 1/eta: covariant step on the obstacle gradient
    chomp_smoothness: float = 0.005    # lambda/eta: share of the deviation from the smoothest path removed per step
    chomp_max_step: float = 0.1        # [rad] largest joint change of one step (a trust region)
    chomp_epsilon: float = 0.03        # [m] epsilon: the obstacle cost is zero beyond this capsule distance
    chomp_self_epsilon: float = 0.001  # [m] the same band for self pairs (adjacent fingers sit 1 mm apart)
    chomp_self_weight: float = 1.0     # weight of the self-pair cost (a time integral) against the obstacle cost
    chomp_perturbation: float = 0.15   # [rad] standard deviation at the middle waypoint of the smooth perturbations
    chomp_clear_margin: float = 0.003  # [m] a candidate is done when waypoints and midpoints keep this clearance
    chomp_check_every: int = 5         # steps between the done checks
    # A* over palm positions.
    astar_cell: float = 0.025          # [m] grid cell
    astar_radius: float = 0.05         # [m] a cell is blocked where this sphere around the palm meets an obstacle
    astar_padding: float = 0.25        # [m] the grid spans the start and goal palm positions plus this
    astar_anchors: int = 12            # IK waypoints along the A* path
    ik_iterations: int = 100
    ik_tolerance: float = 0.01         # [m] largest palm position error of an anchor that is kept
    ik_orientation_weight: float = 0.3  # weight of the two palm frame points against the palm position
    ik_damping: float = 0.05           # Levenberg damping: keeps each anchor near the previous one's joints

    def __post_init__(self):
        positive = partial(checks.real, strict=True)
        checks.fields(self, {
            **dict.fromkeys(("rrt_time_limit", "rrt_range", "edge_step", "chomp_step", "chomp_max_step",
                             "chomp_epsilon", "chomp_self_epsilon", "astar_cell", "ik_tolerance", "ik_damping"),
                            positive),
            **dict.fromkeys(("arm_time_limit", "arm_range"), partial(checks.real, strict=True, none_ok=True)),
            **dict.fromkeys(("chomp_candidates", "chomp_check_every"), partial(checks.integer, low=1)),
            **dict.fromkeys(("chomp_iterations", "astar_anchors", "ik_iterations"), checks.integer),
            **dict.fromkeys(("check_margin", "chomp_clear_margin", "chomp_perturbation", "chomp_self_weight",
                             "astar_radius", "astar_padding", "ik_orientation_weight", "chomp_smoothness"),
                            checks.real),
            "simplify": checks.flag})
        if not self.chomp_smoothness < 1:
            raise InputError(f"BaselineOptions.chomp_smoothness must be in [0, 1), got {self.chomp_smoothness!r}")
        pairs = self.preshapes.items() if isinstance(self.preshapes, dict) else self.preshapes
        try:
            pairs = tuple((task, posture) for task, posture in pairs)
        except (TypeError, ValueError):
            pairs = None
        if pairs is None or not all(isinstance(x, str) for pair in pairs for x in pair):
            raise InputError(f"BaselineOptions.preshapes maps task names to posture names, as a dict or (task, "
                             f"posture) pairs; got {self.preshapes!r}")
        object.__setattr__(self, "preshapes", pairs)
        unknown = sorted(({p for _, p in self.preshapes} | {self.default_preshape}) - set(POSTURES))
        if unknown:
            raise InputError(f"unknown preshape postures {unknown}; the postures are {sorted(POSTURES)}")

    def preshape(self, task: str) -> str:
        return dict(self.preshapes).get(task, self.default_preshape)


def _prepare(scenes: Sequence[Scene], options: PlanOptions | None, baseline: BaselineOptions | None):
    from camp_warp.planner import _check_inputs

    options = checks.settings("options", options, PlanOptions)
    baseline = checks.settings("baseline", baseline, BaselineOptions)
    scenes = list(scenes)
    _check_inputs(scenes, options)
    return scenes, options, baseline


# --- capsule-model checks -----------------------------------------------------------------------------------------


class CapsuleChecker:
    """Collision-free test of full configurations of several scenes on the capsule model, one launch per kernel.

    A configuration is free when it is within the joint limits, every capsule keeps ``margin`` from the obstacles
    of its scene and every self pair is apart. Motions are densified so that no robot point moves more than
    ``step`` between checked configurations (joint steps bounded by each joint's lever arm, as the exact check).
    """

    def __init__(self, scenes: Sequence[Scene], margin: float, step: float, device: str = "cpu"):
        self.robot = scenes[0].robot
        self.ra = put_robot(self.robot, device)
        self.obs = put_obstacles([s.obstacles for s in scenes], device)
        self.margin, self.step, self.device = float(margin), float(step), device
        self.lever = lever_bounds(self.robot)
        self.calls = 0
        # The searches' one-state and one-motion checks run on the CPU; there a probe keeps the arrays.
        self._probe = DistanceProbe(self.robot, self.ra, self.obs) if device == "cpu" else None

    def distances(self, q: np.ndarray, scene_index: np.ndarray | None = None):
        """Smallest obstacle distance (B,) and smallest self-pair distance (B,) of configurations q (B, n)."""
        r = self.robot
        self.calls += 1
        if self._probe is not None:
            d, ds = self._probe(q, scene_index)
        else:
            qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=self.device)
            if scene_index is None:
                item = wp.zeros(len(q), dtype=int, device=self.device)
            else:
                item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=self.device)
            kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
            d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False)
            ds, _ = self_distance_device(self.ra, kin, r.npair, False)
            d, ds = d.numpy(), ds.numpy()
        own = ds.min(axis=1) if r.npair else np.full(len(q), np.inf)
        return d.min(axis=1), own

    def free(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> np.ndarray:
        q = np.atleast_2d(q)
        if not len(q):
            return np.zeros(0, bool)
        r = self.robot
        within = np.all((q >= r.lower) & (q <= r.upper), axis=1)
        env, own = self.distances(q, scene_index)
        return within & (env > self.margin) & (own > 0.0)

    def motion_free(self, a: np.ndarray, b: np.ndarray, scene: int = 0) -> bool:
        """Whether the straight motion from a (free) to b is free: every eighth point first, then the rest."""
        n = max(1, int(np.ceil(np.abs(b - a) @ self.lever / self.step)))
        s = np.arange(1, n + 1) / n
        pts = a + s[:, None] * (b - a)
        coarse = np.zeros(n, bool)
        coarse[n - 1:: -8] = True
        index = np.full(n, scene)
        if not self.free(pts[coarse], index[coarse]).all():
            return False
        return bool(self.free(pts[~coarse], index[~coarse]).all())


# --- OMPL RRT-Connect in worker processes --------------------------------------------------------------------------


@dataclass
class _SearchJob:
    """One RRT-Connect instance: the full space (``hand`` None) or the arm space with ``hand`` held fixed."""

    scene: Scene
    hand: np.ndarray | None
    seed: int
    time_limit: float
    iterations: int | None
    step_range: float
    margin: float
    edge_step: float
    simplify: bool
    slot: int                  # this instance's flag
    group: tuple[int, int]     # flags of the instances of the same search
    first_wins: bool           # stop once any instance of the group solved (else once a lower-numbered one did)
    call_deadline: float       # time.time() at which the plan call's PlanOptions.time_limit runs out


@dataclass
class _SearchOutcome:
    path: np.ndarray | None    # (M, dims) or None
    solve_time: float          # [s] inside OMPL's solve
    simplify_time: float       # [s]
    found_at: float            # time.time() when the solve returned
    slot: int
    worker: int                # pid of the process that ran the instance
    ended: float               # time.time() when the instance (simplification included) returned


_FLAGS = None                  # shared solved-flags of the worker pool (one byte per instance)
_STARTS = None                 # shared start times (time.time()) of the searches, at their first instance's flag
_POOLS: dict[int, tuple[ProcessPoolExecutor, object, object, int]] = {}


def _init_worker(flags, starts) -> None:
    global _FLAGS, _STARTS
    _FLAGS, _STARTS = flags, starts
    init_warp_quietly()


def _search(job: _SearchJob, flags=None, starts=None) -> _SearchOutcome:
    """One instance. Its time limit is the search's wall time: it runs out ``job.time_limit`` after the search's
    first instance started (recorded in ``starts``, shared by the processes; none: this instance's start), so a
    search ends near its limit however many instances share a core, or at the call's deadline if that comes first.
    """
    from ompl import base as ob
    from ompl import geometric as og

    scene, robot = job.scene, job.scene.robot
    na = robot.n_arm
    dims = robot.n if job.hand is None else na
    checker = CapsuleChecker([scene], job.margin, job.edge_step, "cpu")

    def lift(x: np.ndarray) -> np.ndarray:
        if job.hand is None:
            return x
        return np.concatenate([x, np.broadcast_to(job.hand, x.shape[:-1] + job.hand.shape)], axis=-1)

    # Joint limits; the arm's +-2 pi narrowed to +-pi (the wider range only adds wraps of the same poses), widened
    # where the start or the goal lies outside. The motion validator densifies by robot-point motion.
    lo = np.minimum(np.maximum(robot.lower[:dims], -np.pi), np.minimum(scene.q_start[:dims], scene.q_goal[:dims]))
    hi = np.maximum(np.minimum(robot.upper[:dims], np.pi), np.maximum(scene.q_start[:dims], scene.q_goal[:dims]))
    search = RRTConnectSetup(lo, hi, job.seed, lambda x: checker.free(lift(x[None]))[0],
                             lambda a, b: checker.motion_free(lift(a), lift(b)), job.step_range,
                             scene.q_start[:dims], scene.q_goal[:dims])
    ss, si = search.ss, search.si
    g0, g1 = job.group
    others = [k for k in range(g0, g1) if k != job.slot] if job.first_wins else list(range(g0, job.slot))
    calls = [0]
    now = time.time()
    if starts is not None:
        if starts[g0] == 0.0:
            starts[g0] = now
        now = starts[g0]
    deadline = min(now + job.time_limit, job.call_deadline)

    def stop() -> bool:
        calls[0] += 1
        if job.iterations is not None:
            if calls[0] > job.iterations:
                return True
        elif time.time() > deadline:
            return True
        return flags is not None and any(flags[k] for k in others)

    t0 = time.perf_counter()
    ss.solve(ob.PlannerTerminationCondition(stop))
    solve_time = time.perf_counter() - t0
    found_at = time.time()
    if not ss.haveExactSolutionPath():
        return _SearchOutcome(None, solve_time, 0.0, found_at, job.slot, os.getpid(), time.time())
    if flags is not None:
        flags[job.slot] = 1
    t0 = time.perf_counter()
    path = ss.getSolutionPath()
    if job.simplify:
        simplifier = og.PathSimplifier(si)
        simplifier.reduceVertices(path)
        simplifier.collapseCloseVertices(path)
        simplifier.reduceVertices(path)
    states = search.states(path)
    return _SearchOutcome(states, solve_time, time.perf_counter() - t0, found_at, job.slot, os.getpid(), time.time())


def _search_worker(job: _SearchJob) -> _SearchOutcome:
    return _search(job, _FLAGS, _STARTS)


def _pool(nproc: int, slots: int):
    import multiprocessing as mp

    if getattr(mp.current_process(), "_inheriting", False):
        # A spawned worker is importing the user's script, and the script plans at import time.
        raise CampError(MAIN_GUARD_HINT)
    if nproc in _POOLS and _POOLS[nproc][3] < slots:
        _POOLS.pop(nproc)[0].shutdown(wait=True)
    if nproc not in _POOLS:
        for other in list(_POOLS):   # one pool at a time: idle pools of other sizes would keep their processes
            _POOLS.pop(other)[0].shutdown(wait=True)
        ctx = mp.get_context("spawn")
        capacity = max(slots, 1024)
        flags, starts = ctx.RawArray("b", capacity), ctx.RawArray("d", capacity)
        _POOLS[nproc] = (ProcessPoolExecutor(nproc, mp_context=ctx, initializer=_init_worker,
                                             initargs=(flags, starts)), flags, starts, capacity)
    return _POOLS[nproc]


def start_workers(nproc: int) -> None:
    """Starts the RRT-Connect worker pool of ``nproc`` processes (``guides.start_pool``); 1 or less: nothing."""
    if nproc > 1:
        pool = _pool(nproc, 1)[0]
        start_pool(pool, nproc)


def _run_searches(groups: list[list[_SearchJob]], processes: int | None
                  ) -> tuple[list[tuple[_SearchOutcome | None, int]], float]:
    """Runs every group's instances; per group the winning outcome (or None) and the number of instances that
    found a path, and the seconds of the stage's wall time spent simplifying (``simplification_wall``).
    Deterministic (iteration-limited) runs: the lowest-numbered instance with a path wins and higher-numbered ones
    stop once it has; time-limited runs: the first to find one wins and stops the rest."""
    jobs = [j for g in groups for j in g]
    if not jobs:
        return [(None, 0) for _ in groups], 0.0
    nproc = worker_count(len(jobs), processes, _POOLS)
    outcomes: dict[int, _SearchOutcome] = {}
    if nproc <= 1:
        starts = [0.0] * (max(j.slot for j in jobs) + 1)
        for g in groups:
            for j in g:   # in order; the first instance with a path wins
                out = _search(j, None, starts)
                outcomes[j.slot] = out
                if out.path is not None:
                    break
    else:
        from concurrent.futures.process import BrokenProcessPool

        pool, flags, starts, _ = _pool(nproc, len(jobs))
        flags[0:len(jobs)] = bytes(len(jobs))
        starts[0:len(jobs)] = [0.0] * len(jobs)
        try:
            for out in pool.map(_search_worker, jobs):
                outcomes[out.slot] = out
        except BrokenProcessPool as e:
            _POOLS.pop(nproc)[0].shutdown(wait=False)
            raise CampError(f"an RRT-Connect worker process died. {MAIN_GUARD_HINT}") from e
    result = []
    for g in groups:
        found = [outcomes[j.slot] for j in g if j.slot in outcomes and outcomes[j.slot].path is not None]
        if not found:
            result.append((None, 0))
            continue
        if g[0].first_wins:
            best = min(found, key=lambda o: (o.found_at, o.slot))
        else:
            best = min(found, key=lambda o: o.slot)
        result.append((best, len(found)))
    return result, simplification_wall(list(outcomes.values()))


def _search_margins(scenes: Sequence[Scene], hands: Sequence[np.ndarray | None], options: PlanOptions,
                    baseline: BaselineOptions) -> tuple[list[float | None], list[str | None]]:
    """Per scene the capsule margin of its search, ``clearance + check_margin`` capped at 80 % of the room that
    its start and goal (with the held hand, for an arm search) leave; None and the end that fails ("start" or
    "goal") where one of them collides or leaves no room beyond the required clearance."""
    robot = scenes[0].robot
    na = robot.n_arm
    ends = np.concatenate([np.stack([s.q_start, s.q_goal]) if h is None
                           else np.stack([np.r_[s.q_start[:na], h], np.r_[s.q_goal[:na], h]])
                           for s, h in zip(scenes, hands)])
    checker = CapsuleChecker(scenes, 0.0, baseline.edge_step, "cpu")
    env, own = checker.distances(ends, np.repeat(np.arange(len(scenes)), 2))
    within = np.all((ends >= robot.lower) & (ends <= robot.upper), axis=1)
    room = (env - options.clearance).reshape(-1, 2)
    ok = (room > 0) & (own.reshape(-1, 2) > 0) & within.reshape(-1, 2)
    margins, bad_end = [], []
    for (a, b), r in zip(ok, room):
        margins.append(options.clearance + min(baseline.check_margin, 0.8 * float(r.min())) if a and b else None)
        bad_end.append(None if a and b else "start" if not a else "goal")
    return margins, bad_end


def _search_groups(scenes: Sequence[Scene], hands: Sequence[np.ndarray | None], margins: Sequence[float | None],
                   options: PlanOptions, baseline: BaselineOptions, tag: int, t_start: float
                   ) -> list[list[_SearchJob]]:
    """``options.n_guides`` instances per scene with a margin (an empty group for the others), seeded per scene;
    ``t_start`` (``time.perf_counter()``) is when the plan call started, from which its time limit runs."""
    call_deadline = time.time() - (time.perf_counter() - t_start) + options.time_limit
    groups, slot = [], 0
    for s, hand, margin in zip(scenes, hands, margins):
        if margin is None:
            groups.append([])
            continue
        if hand is None:
            limit, step = baseline.rrt_time_limit, baseline.rrt_range
        else:
            limit = baseline.arm_time_limit or options.guide_time_limit
            step = baseline.arm_range or options.guide_range
        limit = min(limit, options.time_limit)
        n = options.n_guides
        group = []
        for k in range(n):
            seed = int(np.random.SeedSequence([options.seed, scene_key(s), tag, k]).generate_state(1)[0])
            group.append(_SearchJob(s, None if hand is None else np.asarray(hand, float), seed, limit,
                                    options.guide_iterations, step, margin, baseline.edge_step, baseline.simplify,
                                    slot + k, (slot, slot + n), options.guide_iterations is None, call_deadline))
        slot += n
        groups.append(group)
    return groups


# --- trajectories from paths ---------------------------------------------------------------------------------------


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


def _hand_along(arm_path: np.ndarray, h0: np.ndarray, h1: np.ndarray) -> np.ndarray:
    """(M, n) polyline: the arm path with the hand linear from h0 to h1 in the arm path's arc length."""
    seg = np.linalg.norm(np.diff(arm_path, axis=0), axis=1)
    u = np.r_[0.0, np.cumsum(seg)]
    u = u / u[-1] if u[-1] > 0 else np.linspace(0.0, 1.0, len(arm_path))
    return np.concatenate([arm_path, h0 + u[:, None] * (h1 - h0)], axis=1)


def _validate(items: list[tuple[Scene, np.ndarray]], options: PlanOptions, device: str):
    for s, q in items:
        q[0], q[-1] = s.q_start, s.q_goal
    vopts = ValidationOptions(clearance=options.clearance, duration=options.duration)
    return validate_batch(items, vopts, device=device) if items else []


def _why(report, phases: Callable[[int], str] | None = None) -> str:
    if report.collision_free is not False and not report.within_limits:
        return f"limits violated ({report.limit_violation})"
    where = f" at waypoint {report.first_bad_waypoint}"
    if phases is not None and report.first_bad_waypoint is not None:
        where += f" ({phases(report.first_bad_waypoint)})"
    return f"collision {report.first_bad_geoms}{where}"


# --- RRT-Connect in the full space ---------------------------------------------------------------------------------


def plan_batch_rrt_connect(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                           baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """OMPL RRT-Connect in the full joint space (joint limits as bounds), ``n_guides`` instances per scene.

    Every state and edge is checked on the whole robot's capsules (obstacles with ``check_margin``, self pairs)
    in one batched call per state or edge; the first instance to find a path wins (the lowest-numbered one in
    iteration-limited runs). Its path is reduced by OMPL's vertex reduction and resampled to T waypoints with every
    vertex kept.
    """
    scenes, options, baseline = _prepare(scenes, options, baseline)
    device = resolve_device(device)
    robot = scenes[0].robot
    t_start = time.perf_counter()
    margins, bad_end = _search_margins(scenes, [None] * len(scenes), options, baseline)
    groups = _search_groups(scenes, [None] * len(scenes), margins, options, baseline, 1, t_start)
    outcomes, simplify = _run_searches(groups, options.guide_processes)
    t_search = time.perf_counter() - t_start
    if (late := _out_of_time(scenes, options, t_start, "the RRT-Connect searches", simplify)) is not None:
        return late
    trajs = [None if o is None else resample_polyline(o.path, options.n_waypoints, robot.velocity_limit)
             for o, _ in outcomes]
    wall = time.perf_counter() - t_start
    planning_time = wall - simplify
    t0 = time.perf_counter()
    items = [(s, q) for s, q in zip(scenes, trajs) if q is not None]
    reports = iter(_validate(items, options, device))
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
                                  None if ok else f"exact check: {_why(rep)}", counts, rep))
    return results


# --- decoupled arm-then-hand baselines -----------------------------------------------------------------------------


def _arm_searches(scenes, hands, options, baseline, tag, held: Callable[[int], str], t_start: float):
    """Arm RRT-Connect per scene holding ``hands[i]`` (named ``held(i)`` in messages); start and goal checked
    first. Returns per scene (arm path, instances with a path) or None, a failure reason or None, and the seconds
    of the stage's wall time spent simplifying."""
    margins, bad_end = _search_margins(scenes, hands, options, baseline)
    reasons = [None if end is None else f"arm planning: the {end} arm with {held(i)} is in collision"
               for i, end in enumerate(bad_end)]
    groups = _search_groups(scenes, hands, margins, options, baseline, tag, t_start)
    outcomes, simplify = _run_searches(groups, options.guide_processes)
    paths = []
    for i, (o, found) in enumerate(outcomes):
        if o is None and reasons[i] is None:
            reasons[i] = "arm planning: no RRT-Connect instance found an arm path"
        paths.append(None if o is None else (o.path, found))
    return paths, reasons, simplify


def _out_of_time(scenes, options: PlanOptions, t_start: float, stage: str, untimed: float = 0.0
                 ) -> list[PlanResult] | None:
    """Failures for every scene once ``options.time_limit`` has passed since ``t_start``, as CAMP's; ``untimed``
    seconds (path simplification) are left out of their P.T."""
    wall = time.perf_counter() - t_start
    if wall <= options.time_limit:
        return None
    why = f"time limit: {options.time_limit:g} s passed during {stage} ({wall:.1f} s)"
    return [PlanResult(False, None, wall - untimed, {}, why, {}) for _ in scenes]


def plan_batch_a_then_h(scenes: Sequence[Scene], options: PlanOptions | None = None, device: str | None = None,
                        baseline: BaselineOptions | None = None) -> list[PlanResult]:
    """A->H: the arm planned with the start hand held (whole robot checked), then the hand linear from the start
    hand to the goal hand along the arm path, parametrised by the arm path's arc length."""
    scenes, options, baseline = _prepare(scenes, options, baseline)
    device = resolve_device(device)
    robot = scenes[0].robot
    na = robot.n_arm
    t_start = time.perf_counter()
    arms, reasons, simplify = _arm_searches(scenes, [s.q_start[na:] for s in scenes], options, baseline, 2,
                                            lambda i: "the start hand", t_start)
    t_arm = time.perf_counter() - t_start
    if (late := _out_of_time(scenes, options, t_start, "the arm searches", simplify)) is not None:
        return late
    trajs = []
    for s, a in zip(scenes, arms):
        if a is None:
            trajs.append(None)
            continue
        poly = _hand_along(a[0], s.q_start[na:], s.q_goal[na:])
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
    scenes, options, baseline = _prepare(scenes, options, baseline)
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
    if (late := _out_of_time(scenes, options, t_start, "the arm searches", simplify)) is not None:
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
    reports = iter(_validate([(s, q) for s, q in zip(scenes, trajs) if q is not None], options, device))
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
                                  None if ok else f"exact check: {_why(rep, phase)}", counts, rep))
    return results


# --- CHOMP ---------------------------------------------------------------------------------------------------------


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
    checker = CapsuleChecker(scenes, 0.0, baseline.edge_step, device)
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


def _chomp_results(scenes, init, options, baseline, device, t_start, times, counts) -> list[PlanResult]:
    """CHOMP from ``init`` (S, C, T, n); per scene the ``options.fine_candidates`` best candidates (clear on the
    capsule model first, then the smoothest; the number CAMP validates) go into one exact validation of all
    scenes, and the smoothest that passes wins."""
    t0 = time.perf_counter()
    state = _chomp(scenes, init, options, baseline, device, t_start + options.time_limit)
    times["chomp"] = time.perf_counter() - t0
    if (late := _out_of_time(scenes, options, t_start, "the CHOMP iterations")) is not None:
        return late
    planning_time = time.perf_counter() - t_start
    s_count, c_count = init.shape[:2]
    energy = np.sum(np.diff(state.trajectories, axis=2) ** 2, axis=(2, 3))   # (S, C)
    t0 = time.perf_counter()
    # Clear candidates by smoothness, then the others by their clearance.
    rank = np.where(state.clear, energy, -state.env)
    picked = [np.lexsort((rank[i], ~state.clear[i]))[: max(1, options.fine_candidates)] for i in range(s_count)]
    items = [(scenes[i], state.trajectories[i, c].copy()) for i in range(s_count) for c in picked[i]]
    reports = _validate(items, options, device)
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
        why = "chomp: no candidate passed the exact check (best: " + _why(reports[best]) + ")"
        if counts[i].get("astar_fallback"):
            why = "astar: no palm path, straight-line initialisation; " + why
        results.append(PlanResult(False, None, planning_time, dict(times), why, cnt, reports[best]))
    return results


def _candidates(scenes, base: np.ndarray, options: PlanOptions, baseline: BaselineOptions, tag: int) -> np.ndarray:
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
    scenes, options, baseline = _prepare(scenes, options, baseline)
    device = resolve_device(device)
    t_start = time.perf_counter()
    phase = np.linspace(0.0, 1.0, options.n_waypoints)[None, :, None]
    start = np.stack([s.q_start for s in scenes])[:, None]
    goal = np.stack([s.q_goal for s in scenes])[:, None]
    line = start + phase * (goal - start)
    line[:, 0], line[:, -1] = start[:, 0], goal[:, 0]
    init = _candidates(scenes, line, options, baseline, tag=4)
    times = {"initialisation": time.perf_counter() - t_start}
    return _chomp_results(scenes, init, options, baseline, device, t_start, times, [{} for _ in scenes])


# --- A* over palm positions, then CHOMP -----------------------------------------------------------------------------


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
    scenes, options, baseline = _prepare(scenes, options, baseline)
    device = resolve_device(device)
    t_start = time.perf_counter()
    base, counts, times = [], [], {"astar": 0.0, "ik": 0.0}
    for s in scenes:   # graph search and anchor IK per scene, sequential by nature; CHOMP covers all scenes
        traj, info, cnt = astar_initialisation(s, options, baseline)
        base.append(traj)
        counts.append(cnt)
        times["astar"] += info["astar"]
        times["ik"] += info["ik"]
        if (late := _out_of_time(scenes, options, t_start, "the A* and IK initialisation")) is not None:
            return late
    init = _candidates(scenes, np.stack(base), options, baseline, tag=5)
    return _chomp_results(scenes, init, options, baseline, device, t_start, times, counts)


BASELINES: dict[str, Callable[..., list[PlanResult]]] = {
    "rrt_connect": plan_batch_rrt_connect,
    "a_then_h": plan_batch_a_then_h,
    "p_then_a_then_h": plan_batch_p_then_a_then_h,
    "chomp": plan_batch_chomp,
    "astar_chomp": plan_batch_astar_chomp,
}
