"""Arm guides: OMPL RRT-Connect in the arm space with the fingers removed, in parallel processes.

A state is valid when the arm and palm capsules (every capsule whose body no hand joint moves) are clear of the
obstacles and of each other: a necessary condition for a non-empty hand fiber. Edges are checked by one batched
call per edge (a Python ``ob.MotionValidator``), at a fixed joint resolution. OMPL types stay in this module.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from camp_warp.errors import CampError
from camp_warp.types import PlanOptions, Scene

_POOLS: dict[int, ProcessPoolExecutor] = {}
MAIN_GUARD_HINT = ("Arm guides are planned in worker processes started with 'spawn', which import the main "
                   "script again: in a script, call plan/plan_batch under `if __name__ == \"__main__\":`, or pass "
                   "PlanOptions(guide_processes=1) to plan the guides in this process.")


@dataclass
class GuideResult:
    path: np.ndarray | None   # (M, n_arm) simplified path, or None
    solve_time: float         # [s] inside OMPL's solve
    simplify_time: float      # [s]
    seed: int
    worker: int = 0           # pid of the process that ran the search
    ended: float = 0.0        # time.time() when the search (simplification included) returned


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


def arm_capsule_mask(robot) -> np.ndarray:
    """(ncapsule,) bool: capsules that no hand joint moves (arm links, palm)."""
    return ~robot.body_dofs[robot.capsule_body][:, robot.n_arm:].any(axis=1)


APPROACH_CLEARANCE = 0.02   # [m] an end closer than this to an obstacle (whole robot) is left along the fingers ...
APPROACH_ROOM = 0.03        # [m] ... until the palm and the straight fingers are this far from every obstacle
APPROACH_MAX = 0.40         # [m] longest retreat
APPROACH_STEP = 0.005       # [m] palm step of the straight retreat


def finger_axis(robot) -> np.ndarray:
    """(3,) the direction the fingers point, in the palm site's body frame, from the hand at its zero posture
    (straight fingers): of the fingers' root-to-tip directions, the one that agrees best with the others (so the
    parallel fingers outvote the thumb)."""
    from camp_warp.collision import kinematics_numpy

    na = robot.n_arm
    q = np.clip(np.zeros((1, robot.n)), robot.lower, robot.upper)
    kin = kinematics_numpy(robot, q, "cpu")
    parent = robot.model.body_parentid
    dirs = []
    for name in robot.fingertip_sites:
        b, local = robot.sites[name]
        root = b
        while parent[root] != root and robot.body_dofs[parent[root], na:].any():
            root = parent[root]
        v = kin["xpos"][0, b] + kin["xmat"][0, b] @ local - kin["xpos"][0, root]
        if np.linalg.norm(v) > 1e-6:
            dirs.append(v / np.linalg.norm(v))
    if not dirs:
        return np.array([0.0, 0.0, 1.0])
    dirs = np.array(dirs)
    axis = dirs[np.argmax((dirs @ dirs.T).sum(axis=1))]
    return kin["xmat"][0, robot.sites[robot.palm_site][0]].T @ axis


def retreat_line(scene: Scene, q_end: np.ndarray) -> np.ndarray:
    """(k, n_arm) arm configurations that move the palm straight back along the fingers from ``q_end``, its
    orientation held, until the hand (palm and straight fingers) is APPROACH_ROOM from every obstacle; ``[0]`` is the
    end's arm. Empty of moves (k = 1) when the end has room (whole-robot clearance >= APPROACH_CLEARANCE). It stops
    early where IK misses the palm's line by more than a millimetre, a joint jumps, or after APPROACH_MAX.

    A palm-only guide may reach a tight end from any side, while the fingers ahead of the palm must come in along
    their own length (through a slot, into a tube or a box): the straight retreat is that approach, and the
    guide search connects to its far end (``approach_path``).
    """
    from camp_warp.collision import kinematics_numpy, world_distance
    from camp_warp.ik import AxisTarget, PointTarget, solve_ik

    robot = scene.robot
    na = robot.n_arm
    q_end = np.asarray(q_end, float)
    if not scene.obstacles or world_distance(scene, q_end[None], device="cpu").min() >= APPROACH_CLEARANCE:
        return q_end[None, :na].copy()
    palm_body, local = robot.sites[robot.palm_site]
    kin = kinematics_numpy(robot, q_end[None], "cpu")
    rot = kin["xmat"][0, palm_body]
    p0 = kin["xpos"][0, palm_body] + rot @ local
    axis = rot @ finger_axis(robot)
    body = robot.body_names[palm_body]
    keep = [AxisTarget(body, np.eye(3)[k], rot[:, k], weight=1.0) for k in (0, 2)]
    active = np.zeros(robot.n, bool)
    active[:na] = True
    straight = np.clip(np.zeros(robot.n_hand), robot.lower[na:], robot.upper[na:])
    hand = robot.body_dofs[robot.capsule_body][:, na:].any(axis=1) | (robot.capsule_body == palm_body)
    out, q = [q_end[:na].copy()], q_end.copy()
    for i in range(1, int(np.ceil(APPROACH_MAX / APPROACH_STEP)) + 1):
        target = PointTarget(robot.palm_site, p0 - i * APPROACH_STEP * axis)
        res = solve_ik(robot, q[None], [target], keep, active=active, iterations=6, device="cpu")
        nxt = res.q[0]
        if res.error[0] > 1e-3 or res.axis_error[0] > 1e-4 or np.abs(nxt[:na] - q[:na]).max() > 0.1:
            break
        out.append(nxt[:na].copy())
        q = nxt
        if world_distance(scene, np.r_[nxt[:na], straight][None], device="cpu")[0, hand].min() >= APPROACH_ROOM:
            break
    return np.array(out)


def approach_path(scene: Scene, q_end: np.ndarray, checker: "ArmChecker", resolution: float = 0.02,
                  line: np.ndarray | None = None) -> np.ndarray:
    """The straight retreat from ``q_end`` (``retreat_line``, or ``line`` when given) up to its first segment that
    leaves the checker's free space, checked in one batch at the edge ``resolution``."""
    path = retreat_line(scene, q_end) if line is None else np.asarray(line, float)
    n = np.maximum(1, np.ceil(np.abs(np.diff(path, axis=0)).max(axis=1) / resolution).astype(int))
    seg = np.repeat(np.arange(len(path) - 1), n)
    u = np.concatenate([np.arange(1, k + 1) / k for k in n]) if len(n) else np.zeros(0)
    ok = checker.valid(path[seg] + u[:, None] * (path[seg + 1] - path[seg])) if len(seg) else np.ones(0, bool)
    bad = seg[~ok]
    return path[: (bad.min() + 1 if len(bad) else len(path))]


class ArmChecker:
    """Batched validity of arm configurations for one scene (hand at a fixed posture, fingers ignored), on the CPU,
    where the guide searches run."""

    def __init__(self, scene: Scene, hand: np.ndarray, margin: float = 0.0):
        from camp_warp.collision import DistanceProbe
        from camp_warp.io import put_obstacles, put_robot

        self.scene = scene
        self.robot = scene.robot
        self.hand = np.asarray(hand, float)
        self.margin = margin
        mask = arm_capsule_mask(self.robot)
        self.caps = np.flatnonzero(mask)
        pairs = self.robot.self_pairs
        # Only the arm and palm are measured: obstacle distances up to the last of their capsules, and their pairs.
        # The checks read only whether a distance clears the margin; ``clearance`` has its own exact probe.
        self._probe_args = (self.robot, put_robot(self.robot, "cpu"), put_obstacles([scene.obstacles], "cpu"))
        self._probe_kw = dict(capsules=int(self.caps[-1]) + 1 if len(self.caps) else 0,
                              pairs=np.flatnonzero(mask[pairs[:, 0]] & mask[pairs[:, 1]]))
        self.probe = DistanceProbe(*self._probe_args, **self._probe_kw, exact_below=margin)
        self._exact: DistanceProbe | None = None
        self.calls = 0

    def _distances(self, arm: np.ndarray, probe: DistanceProbe | None = None) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty((len(arm), self.robot.n), np.float32)
        q[:, : self.robot.n_arm] = arm
        q[:, self.robot.n_arm:] = self.hand
        return (probe or self.probe)(q)

    def clearance(self, arm: np.ndarray) -> np.ndarray:
        """(B,) smallest distance of the arm and palm capsules to the obstacles."""
        from camp_warp.collision import DistanceProbe

        if self._exact is None:
            self._exact = DistanceProbe(*self._probe_args, **self._probe_kw)
        return self._distances(arm, self._exact)[0][:, self.caps].min(axis=1)

    def valid(self, arm: np.ndarray) -> np.ndarray:
        """(B,) bool for arm configurations (B, n_arm)."""
        arm = np.atleast_2d(arm)
        within = np.all((arm >= self.robot.lower[: self.robot.n_arm]) & (arm <= self.robot.upper[: self.robot.n_arm]),
                        axis=1)
        d, ds = self._distances(arm)
        self.calls += 1
        env_ok = d[:, self.caps].min(axis=1) > self.margin
        own_ok = ds.min(axis=1) > 0.0 if ds.shape[1] else np.ones(len(arm), bool)
        return within & env_ok & own_ok


def guide_margins(options: PlanOptions) -> np.ndarray:
    """(n_guides,) arm-and-palm clearance kept by each guide instance, from ``guide_margin`` down to 0."""
    n = options.n_guides
    return options.guide_margin * (np.linspace(1.0, 0.0, n) if n > 1 else np.ones(1))


def _state_reader(n: int):
    """``state -> (n,) array`` for OMPL states of n dimensions."""
    def to_np(state) -> np.ndarray:
        return np.array([state[i] for i in range(n)])
    return to_np


class RRTConnectSetup:
    """OMPL RRT-Connect over the box [lo, hi], seeded, between two states.

    ``valid(x)`` says whether a state (n,) is free and ``motion(a, b)`` whether the straight edge between two is;
    ``resolution`` is OMPL's state-checking resolution (a fraction of the space's extent), unused while ``motion``
    checks every edge. ``ss`` is the set-up ``og.SimpleSetup``, ``si`` its space information, ``to_np`` turns an
    OMPL state into an array. The motion validator lives as long as this object."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, seed: int, valid, motion, step_range: float,
                 start: np.ndarray, goal: np.ndarray, resolution: float = 0.01):
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        n = self.n = len(lo)
        ou.setLogLevel(ou.LOG_NONE)   # reseeding in a reused worker logs an error, yet runs repeat exactly
        ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        self.ss = og.SimpleSetup(space)
        self.si = self.ss.getSpaceInformation()
        # The callbacks OMPL keeps must not reach this object: OMPL's objects would then hold themselves through
        # them, beyond the reach of Python's garbage collector, and every search would stay in memory.
        to_np = self.to_np = _state_reader(n)

        class EdgeValidator(ob.MotionValidator):
            def checkMotion(self, s1, s2, *args):
                return bool(motion(to_np(s1), to_np(s2)))

        self.ss.setStateValidityChecker(lambda s: bool(valid(to_np(s))))
        self._validator = EdgeValidator(self.si)
        self.si.setMotionValidator(self._validator)
        self.si.setStateValidityCheckingResolution(resolution)
        planner = og.RRTConnect(self.si)
        planner.setRange(step_range)
        self.ss.setPlanner(planner)
        a, b = space.allocState(), space.allocState()
        for i in range(n):
            a[i] = float(start[i])
            b[i] = float(goal[i])
        self.ss.setStartAndGoalStates(a, b)
        self.ss.setup()

    def states(self, path=None) -> np.ndarray:
        """(M, n) states of ``path`` (an ``og.PathGeometric``; default: the solution path)."""
        path = self.ss.getSolutionPath() if path is None else path
        return np.array([self.to_np(s) for s in path.getStates()])


def _solve_one(scene: Scene, options: PlanOptions, seed: int, margin: float,
               lines: tuple[np.ndarray, np.ndarray] | None = None) -> GuideResult:
    import time

    from ompl import base as ob

    robot = scene.robot
    na = robot.n_arm
    # Capped where the start or the goal itself sits closer than the margin to an obstacle.
    probe = ArmChecker(scene, scene.q_start[na:], margin=-1.0)
    ends = probe.clearance(np.stack([scene.q_start[:na], scene.q_goal[:na]]))
    checker = ArmChecker(scene, scene.q_start[na:], margin=float(min(margin, 0.8 * ends.min())))
    lo = np.maximum(robot.lower[:na], -np.pi)
    hi = np.minimum(robot.upper[:na], np.pi)
    # Tight ends are left straight along the fingers first; the search connects the far ends of those retreats.
    lines = lines or (None, None)
    lead = approach_path(scene, scene.q_start, checker, options.guide_resolution, lines[0])
    tail = approach_path(scene, scene.q_goal, checker, options.guide_resolution, lines[1])
    ends = np.concatenate([lead, tail])
    lo = np.minimum(lo, ends.min(axis=0))
    hi = np.maximum(hi, ends.max(axis=0))
    resolution = options.guide_resolution

    def motion(a, b):
        n = max(2, int(np.ceil(np.abs(b - a).max() / resolution)) + 1)
        return bool(checker.valid(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)).all())

    search = RRTConnectSetup(lo, hi, seed, lambda x: checker.valid(x[None])[0], motion, options.guide_range,
                             lead[-1], tail[-1],   # OMPL's resolution is a fraction of the box diagonal
                             resolution / max(float(np.linalg.norm(hi - lo)), 1e-9))
    if options.guide_iterations is not None:
        budget = [int(options.guide_iterations)]

        def done():
            budget[0] -= 1
            return budget[0] < 0

        ptc = ob.PlannerTerminationCondition(done)
    else:
        ptc = ob.timedPlannerTerminationCondition(float(options.guide_time_limit))
    t0 = time.perf_counter()
    search.ss.solve(ptc)
    solve_time = time.perf_counter() - t0
    if not search.ss.haveExactSolutionPath():
        return GuideResult(None, solve_time, 0.0, seed, os.getpid(), time.time())
    t0 = time.perf_counter()
    search.ss.simplifySolution()
    states = search.states()
    states = np.concatenate([lead, states[1:-1], tail[::-1]])
    return GuideResult(states, solve_time, time.perf_counter() - t0, seed, os.getpid(), time.time())


def _worker(args):
    return _solve_one(*args)


def _line_worker(args):
    return retreat_line(*args)


def worker_count(n_jobs: int, processes: int | None, pools=()) -> int:
    """Worker processes for ``n_jobs`` searches: ``processes`` when set, else one per job up to the CPU count, or
    the smallest of ``pools`` (the sizes of the pools already started) that has that many: a warm pool of more
    workers than jobs runs them as well, and starting one of another size would stop it (one pool at a time)."""
    if processes:
        return processes
    need = min(n_jobs, os.cpu_count() or 1)
    larger = [n for n in pools if n >= need]
    return min(larger) if need > 1 and larger else need


def init_warp_quietly() -> None:
    """A worker's Warp start-up with its native messages on stderr silenced: on a machine without a GPU, Warp's
    library prints a CUDA driver warning at start-up, which every worker would repeat after the caller's own (the
    workers plan on the CPU). The caller starts Warp in the same environment and shows what it says."""
    import sys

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


def _ready(until: float) -> int:
    """A warm-up job: loads what a worker's first search needs (OMPL, Warp and its CPU kernels), then waits until
    ``until`` (``time.time()``) so that every worker of the pool takes one such job. Returns the worker's pid."""
    import time

    import warp as wp
    from ompl import base, geometric  # noqa: F401

    import camp_warp.collision  # noqa: F401  (the kernels of the state and edge checks)

    wp.init()
    wp.force_load(device="cpu")
    time.sleep(max(0.0, until - time.time()))
    return os.getpid()


def start_pool(pool: ProcessPoolExecutor, nproc: int) -> set[int]:
    """Starts all ``nproc`` workers of ``pool`` and loads their modules, so that no timed search pays for it.
    Returns the pids of the workers that ran a warm-up job."""
    import time
    from concurrent.futures.process import BrokenProcessPool

    pids, hold = set(), 1.0
    while len(pids) < nproc and hold <= 8.0:   # a worker slower to start than ``hold`` leaves its job to another
        try:
            pids.update(pool.map(_ready, [time.time() + hold] * nproc))
        except BrokenProcessPool as e:
            raise CampError(f"a worker process died while starting. {MAIN_GUARD_HINT}") from e
        hold *= 2
    return pids


def _pool(nproc: int) -> ProcessPoolExecutor:
    import multiprocessing as mp

    if getattr(mp.current_process(), "_inheriting", False):
        # A spawned worker is importing the user's script, and the script plans at import time.
        raise CampError(MAIN_GUARD_HINT)
    if nproc not in _POOLS:
        for other in list(_POOLS):   # one pool at a time: idle pools of other sizes would keep their processes
            _POOLS.pop(other).shutdown(wait=True)
        _POOLS[nproc] = ProcessPoolExecutor(nproc, mp_context=mp.get_context("spawn"), initializer=init_warp_quietly)
    return _POOLS[nproc]


def start_workers(nproc: int) -> None:
    """Starts the guide worker pool of ``nproc`` processes (see ``start_pool``); 1 or less: nothing to start."""
    if nproc > 1:
        start_pool(_pool(nproc), nproc)


def _map(nproc: int, fn, jobs: list) -> list:
    """``fn`` over ``jobs`` in a reused pool of ``nproc`` spawned worker processes."""
    from concurrent.futures.process import BrokenProcessPool

    pool = _pool(nproc)
    try:
        return list(pool.map(fn, jobs))
    except BrokenProcessPool as e:
        _POOLS.pop(nproc).shutdown(wait=False)
        raise CampError(f"an arm-guide worker process died. {MAIN_GUARD_HINT}") from e


def scene_key(scene: Scene) -> int:
    """A number that identifies a scene by its task and seed (not by its place in a batch)."""
    import zlib

    return zlib.crc32(scene.task.encode()) % 100_000 * 100_000 + int(scene.seed) % 100_000


def plan_guides(scenes: list[Scene], options: PlanOptions) -> list[list[GuideResult]]:
    """``options.n_guides`` RRT-Connect searches per scene, each with its own seed and margin, in worker processes.

    The straight retreats from each scene's start and goal (margin-independent IK) are solved first, once per end,
    in the same workers; each search then cuts them to its own margin.
    """
    margins = guide_margins(options)
    ends = [(s, q) for s in scenes for q in (s.q_start, s.q_goal)]
    nproc = worker_count(len(scenes) * options.n_guides, options.guide_processes, _POOLS)
    if nproc <= 1:
        lines = [_line_worker(e) for e in ends]
    else:
        lines = _map(nproc, _line_worker, ends)
    jobs = [(s, options, int(np.random.SeedSequence([options.seed, scene_key(s), g]).generate_state(1)[0]),
             float(margins[g]), (lines[2 * i], lines[2 * i + 1]))
            for i, s in enumerate(scenes) for g in range(options.n_guides)]
    results = [_worker(j) for j in jobs] if nproc <= 1 else _map(nproc, _worker, jobs)
    out, k = [], 0
    for _ in scenes:
        out.append(results[k: k + options.n_guides])
        k += options.n_guides
    return out


def layer_path(path: np.ndarray, n_layers: int) -> np.ndarray:
    """Resamples a path (M, n_arm) into ``n_layers`` configurations equally spaced in joint-space arc length."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 0:
        return np.repeat(path[:1], n_layers, axis=0)
    u = np.linspace(0.0, s[-1], n_layers)
    return np.stack([np.interp(u, s, path[:, j]) for j in range(path.shape[1])], axis=1)


LAYER_FLOOR = 0.01       # [m] clearances below this count as this, for the layer density
LAYER_UNIFORM_SHARE = 0.5  # share of the layers spread by arc length; the rest follow 1 / clearance


def layer_paths(paths: list[np.ndarray], clearance, n_layers: int, dense: int = 64) -> np.ndarray:
    """Layers of many guides, denser where the arm and palm pass close to obstacles.

    The paper places layers on an ordered grid of path progress. Uniform arc length leaves few layers where the
    hand has to change its posture in little space (entering a box, threading a slot), so half of the progress
    follows arc length and half the integral of 1 / max(clearance, LAYER_FLOOR) along the path.

    Args:
        paths: per guide, its (M, n_arm) path.
        clearance: a function (G * dense, n_arm) arm configurations -> (G * dense,) clearance [m], called once
            for all guides (one batched check); the planner measures the whole robot with the hand moving
            linearly from the start to the goal hand along each guide.
        n_layers: L.
    Returns:
        (G, L, n_arm); the first and last layers are the path's ends.
    """
    fine = np.stack([layer_path(p, dense) for p in paths])            # (G, dense, n_arm), uniform arc length
    d = np.asarray(clearance(fine.reshape(-1, fine.shape[2])), float).reshape(len(paths), dense)
    out = np.empty((len(paths), n_layers, fine.shape[2]))
    for g in range(len(paths)):
        seg = np.linalg.norm(np.diff(fine[g], axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        if s[-1] <= 0:
            out[g] = fine[g, :1]
            continue
        rho = 1.0 / np.maximum(d[g], LAYER_FLOOR)
        r = np.r_[0.0, np.cumsum(0.5 * (rho[1:] + rho[:-1]) * seg)]
        u = s / s[-1]
        if np.isfinite(r[-1]) and r[-1] > 0:
            u = LAYER_UNIFORM_SHARE * u + (1.0 - LAYER_UNIFORM_SHARE) * r / r[-1]
        at = np.interp(np.linspace(0.0, 1.0, n_layers), u, s)
        out[g] = np.stack([np.interp(at, s, fine[g, :, j]) for j in range(fine.shape[2])], axis=1)
        out[g, 0], out[g, -1] = paths[g][0], paths[g][-1]
    return out
