"""Arm guides: OMPL RRT-Connect in the arm space with the fingers removed, in the worker processes.

A state is valid when the arm and palm capsules (every capsule whose body no hand joint moves) are clear of the
obstacles and of each other: a necessary condition for a non-empty hand fiber (``arm_checker``). Edges
are checked by one batched call per edge (``rrt_connect``'s motion validator), at a fixed joint resolution.
"""

from __future__ import annotations

import functools

import os
import time
from dataclasses import dataclass

import numpy as np

from camp_warp import workers
from camp_warp.checkers import Checker, arm_capsule_mask
from camp_warp.collision import scene_obstacles
from camp_warp.geometry import cross
from camp_warp.inputs import scene_key
from camp_warp.rrt_connect import RRTConnectSetup
from camp_warp.types import PlanOptions, Scene


@dataclass
class GuideResult:
    path: np.ndarray | None   # (M, n_arm) simplified path, or None
    solve_time: float         # [s] inside OMPL's solve
    simplify_time: float      # [s]
    seed: int
    worker: int = 0           # pid of the process that ran the search
    ended: float = 0.0        # time.time() when the search (simplification included) returned
    iterations: int = 0       # the search's planner iterations (its termination checks)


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
    return retreat_lines([(scene, q_end)])[0]


def retreat_lines(ends: list[tuple[Scene, np.ndarray]]) -> list[np.ndarray]:
    """``retreat_line`` of many (scene, end) pairs of one robot. Each line is its own IK chain, solved on MuJoCo's
    kinematics in float64 (``_RetreatIK``); the room of a line's steps is measured RETREAT_BLOCK steps at a time,
    all lines in one batch."""
    from camp_warp.checkers import Checker
    from camp_warp.io import put_obstacles

    if not ends:
        return []
    robot = ends[0][0].robot
    na = robot.n_arm
    q_end = np.array([np.asarray(q, float) for _, q in ends]).reshape(len(ends), robot.n)
    out = [q[None, :na].copy() for q in q_end]
    cluttered = [k for k, (sc, _) in enumerate(ends) if sc.obstacles]
    if not cluttered:
        return out
    check = Checker(robot, put_obstacles([ends[k][0].obstacles for k in cluttered], "cpu"), exact_below=np.inf,
                    backend="probe")
    index = np.arange(len(cluttered))
    tight = check.clearance(q_end[cluttered], index) < APPROACH_CLEARANCE
    rows, scene_index = np.array(cluttered)[tight], index[tight]
    if not len(rows):
        return out
    ik = _RetreatIK(robot)
    straight = np.clip(np.zeros(robot.n_hand), robot.lower[na:], robot.upper[na:])
    palm_body = robot.sites[robot.palm_site][0]
    hand = robot.body_dofs[robot.capsule_body][:, na:].any(axis=1) | (robot.capsule_body == palm_body)
    lines = [ik.start(q_end[r]) for r in rows]
    steps = int(np.ceil(APPROACH_MAX / APPROACH_STEP))
    going, done = list(range(len(rows))), 0
    while going and done < steps:
        block = min(RETREAT_BLOCK, steps - done)
        new = {j: ik.extend(lines[j], block) for j in going}   # each line's next steps, up to its IK's first miss
        grown = [j for j in going if len(new[j])]
        if not grown:
            break
        q = np.concatenate([new[j] for j in grown])
        room = check.clearance(np.c_[q, np.tile(straight, (len(q), 1))],
                               np.repeat(scene_index[grown], [len(new[j]) for j in grown]), hand)
        ends_at = np.cumsum([len(new[j]) for j in grown])
        going = []
        for j, stop in zip(grown, ends_at):
            fit = np.flatnonzero(room[stop - len(new[j]): stop] >= APPROACH_ROOM)
            lines[j].states += list(new[j][: fit[0] + 1] if len(fit) else new[j])
            if len(new[j]) == block and not len(fit):
                going.append(j)
        done += block
    for r, line in zip(rows, lines):
        out[r] = np.array(line.states)
    return out


RETREAT_BLOCK = 8          # steps of a retreat solved before their room is measured
RETREAT_ITERATIONS = 6     # Gauss-Newton iterations of each step's IK
RETREAT_DAMPING = 1e-3


class _RetreatIK:
    """The retreats' IK on MuJoCo's float64 kinematics (``mj_kinematics``), one configuration at a time: the palm
    site at its target and the palm's x and z axes held, the arm's joints only (the hand holds the end's posture),
    damped Gauss-Newton with a 0.2 rad trust region and the joint limits, RETREAT_ITERATIONS per 5 mm step from the
    step before.

    A step is kept while it meets the palm's line within a millimetre and its axes within 1e-4 (1 - cos), and no
    joint moves more than 0.1 rad; the capsule checks of the guide search see everything else."""

    def __init__(self, robot):
        import mujoco

        self.robot, self.mujoco = robot, mujoco
        self.data = mujoco.MjData(robot.model)
        na = robot.n_arm
        self.na = na
        self.palm, self.local = robot.sites[robot.palm_site]
        self.adr = robot.qpos_adr[:na]
        self.jnt = robot.joint_ids[:na]
        self.hinge = robot.model.jnt_type[self.jnt] == mujoco.mjtJoint.mjJNT_HINGE
        self.moves = robot.body_dofs[self.palm, :na]
        self.lo = np.maximum(robot.lower[:na], -2 * np.pi)
        self.hi = np.minimum(robot.upper[:na], 2 * np.pi)
        self.ahead = finger_axis(robot)
        self.damping = RETREAT_DAMPING * np.eye(na)
        self.arms = np.zeros((3, na, 3))   # what each joint turns: the palm point's lever, the x and the z axis

    def _pose(self, x: np.ndarray):
        d = self.data
        d.qpos[self.adr] = x
        self.mujoco.mj_kinematics(self.robot.model, d)
        rot = d.xmat[self.palm].reshape(3, 3)
        return d.xpos[self.palm] + rot @ self.local, rot

    def start(self, q_end: np.ndarray) -> _Line:
        p, rot = self._pose(q_end[: self.na])
        return _Line([q_end[: self.na].copy()], p, rot @ self.ahead, rot.copy())

    def extend(self, line: _Line, k: int) -> np.ndarray:
        """(k', n_arm): the next k steps of ``line`` from its last state, k' < k where a step misses."""
        d = self.data
        q = line.states[-1]
        out = []
        for i in range(len(line.states), len(line.states) + k):
            target = line.p0 - i * APPROACH_STEP * line.axis
            x = q.copy()
            for it in range(RETREAT_ITERATIONS + 1):
                p, rot = self._pose(x)
                r = np.concatenate([p - target, rot[:, 0] - line.rot[:, 0], rot[:, 2] - line.rot[:, 2]])
                if it == RETREAT_ITERATIONS:
                    break
                # d/dq_k of the palm point and of the palm's axes: axis_k x (lever or axis) for a hinge.
                axis = d.xaxis[self.jnt]
                self.arms[0] = p - d.xanchor[self.jnt]
                self.arms[1:] = rot[:, ::2].T[:, None]
                turn = cross(axis, self.arms)
                turn *= self.hinge[:, None]
                turn[0] += axis * ~self.hinge[:, None]                      # a slide moves the point along its axis
                jac = turn.transpose(0, 2, 1).reshape(9, self.na) * self.moves
                step = -np.linalg.solve(jac.T @ jac + self.damping, jac.T @ r)
                step *= min(1.0, 0.2 / max(np.abs(step).max(), 1e-12))
                x = np.clip(x + step, self.lo, self.hi)
            error = np.linalg.norm(r[:3])
            axis_error = max(1.0 - rot[:, 0] @ line.rot[:, 0], 1.0 - rot[:, 2] @ line.rot[:, 2])
            if error > 1e-3 or axis_error > 1e-4 or np.abs(x - q).max() > 0.1:
                break
            out.append(x)
            q = x
        return np.array(out).reshape(len(out), self.na)


@dataclass
class _Line:
    """A straight retreat being solved: its arm configurations so far, the palm's start and direction, and the
    palm's orientation to hold."""

    states: list
    p0: np.ndarray
    axis: np.ndarray
    rot: np.ndarray


def arm_checker(scene: Scene, hand: np.ndarray, margin: float = 0.0) -> Checker:
    """The guides' check of arm configurations (B, n_arm) of one scene on the CPU: the arm and palm capsules (the
    fingers ignored) with the hand held at ``hand``, keeping more than ``margin`` from the obstacles."""
    robot = scene.robot
    return Checker(robot, scene_obstacles(scene, "cpu"), margin, capsules=arm_capsule_mask(robot), hand=hand,
                   backend="probe")


def approach_path(scene: Scene, q_end: np.ndarray, checker: Checker, resolution: float = 0.02,
                  line: np.ndarray | None = None) -> np.ndarray:
    """The straight retreat from ``q_end`` (``retreat_line``, or ``line`` when given) up to its first segment that
    leaves the checker's free space, checked in one batch at the edge ``resolution``."""
    path = retreat_line(scene, q_end) if line is None else np.asarray(line, float)
    n = np.maximum(1, np.ceil(np.abs(np.diff(path, axis=0)).max(axis=1) / resolution).astype(int))
    seg = np.repeat(np.arange(len(path) - 1), n)
    u = np.concatenate([np.arange(1, k + 1) / k for k in n]) if len(n) else np.zeros(0)
    ok = checker.free(path[seg] + u[:, None] * (path[seg + 1] - path[seg])) if len(seg) else np.ones(0, bool)
    bad = seg[~ok]
    return path[: (bad.min() + 1 if len(bad) else len(path))]


def guide_margins(options: PlanOptions) -> np.ndarray:
    """(n_guides,) arm-and-palm clearance kept by each guide instance, from ``guide_margin`` down to 0."""
    n = options.n_guides
    return options.guide_margin * (np.linspace(1.0, 0.0, n) if n > 1 else np.ones(1))


@functools.lru_cache(maxsize=512)
def _edge_fractions(n: int) -> np.ndarray:
    """(n,) fractions along an edge checked at n points: every fourth point first (an early end), then the
    rest (read-only: shared by every edge of n points)."""
    s = np.linspace(0.0, 1.0, n)
    s = np.concatenate([s[::4], s[np.arange(n) % 4 != 0]])
    s.flags.writeable = False
    return s


def _solve_one(scene: Scene, options: PlanOptions, seed: int, margin: float,
               lines: tuple[np.ndarray, np.ndarray] | None = None, deadline: float | None = None,
               slots: tuple[int, int, int] | None = None, ends_clearance: float | None = None) -> GuideResult:
    """One search; it ends at its own limit (``guide_iterations``, else ``guide_time_limit`` or ``guide_budget``,
    whichever comes first) or at ``deadline``
    (``time.time()``: the plan call's ``PlanOptions.time_limit``), whichever comes first; with ``slots`` (this
    search's slot, and the first and the end of its scene's slots in the pool's shared flags) also once
    ``guide_enough`` of its scene's searches have found a path (and it does not start after that).
    ``ends_clearance``: ``ends_clearance(scene)``, where the caller has it."""

    flags = workers.shared()[0] if slots is not None else None
    if flags is not None:
        mine, first, end = slots

        def enough() -> bool:
            return sum(flags[first:end]) >= options.guide_enough

        if enough():
            return GuideResult(None, 0.0, 0.0, seed, os.getpid(), time.time())

    robot = scene.robot
    na = robot.n_arm
    # Capped where the start or the goal itself sits closer than the margin to an obstacle.
    if ends_clearance is None:
        ends_clearance = ends_clearance_of(scene)
    checker = arm_checker(scene, scene.q_start[na:], margin=float(min(margin, 0.8 * ends_clearance)))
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
        return checker.all_free(a + _edge_fractions(n)[:, None] * (b - a))

    if options.guide_direct and motion(lead[-1], tail[-1]):
        if flags is not None:
            flags[mine] = 1
        return GuideResult(np.concatenate([lead, tail[::-1]]), 0.0, 0.0, seed, os.getpid(), time.time(), 0)

    search = RRTConnectSetup(lo, hi, seed, lambda x: checker.free(x[None])[0], motion, options.guide_range,
                             lead[-1], tail[-1],   # OMPL's resolution is a fraction of the box diagonal
                             resolution / max(float(np.linalg.norm(hi - lo)), 1e-9))
    def stop() -> bool:
        return (deadline is not None and time.time() > deadline) or (flags is not None and enough())

    t0 = time.perf_counter()
    if options.guide_iterations is not None:
        found = search.solve(options.guide_iterations, stop=stop)
    else:
        seconds = float(options.guide_time_limit)
        if deadline is not None:
            seconds = max(0.0, min(seconds, deadline - time.time()))
        found = search.solve(options.guide_budget, seconds, stop=stop if flags is not None else None)
    solve_time = time.perf_counter() - t0
    if not found:
        return GuideResult(None, solve_time, 0.0, seed, os.getpid(), time.time(), search.iterations)
    if flags is not None:
        flags[mine] = 1
    t0 = time.perf_counter()
    # The simplification ends at the call's deadline too (a path past it stays as the search found it).
    states = search.simplified("ompl", None if deadline is None else deadline - time.time())
    states = np.concatenate([lead, states[1:-1], tail[::-1]])
    return GuideResult(states, solve_time, time.perf_counter() - t0, seed, os.getpid(), time.time(),
                       search.iterations)


def ends_clearance_of(scene: Scene):
    """The smaller arm-and-palm clearance of the start's and the goal's arm, the hand held at the start's: what
    caps every search's margin."""
    na = scene.robot.n_arm
    probe = arm_checker(scene, scene.q_start[na:], margin=-1.0)
    return probe.clearance(np.stack([scene.q_start[:na], scene.q_goal[:na]])).min()


def _worker(args):
    return _solve_one(*args)


def _line_worker(ends):
    """The straight retreats of (scene, end, is_start) triples, and ``ends_clearance_of`` the scene of each start."""
    return (retreat_lines([(s, q) for s, q, _ in ends]),
            [ends_clearance_of(s) if start else None for s, _, start in ends])


def plan_guides(scenes: list[Scene], options: PlanOptions, deadline: float | None = None, cancelled=None
                ) -> list[list[GuideResult]]:
    """``options.n_guides`` RRT-Connect searches per scene, each with its own seed and margin, in worker processes.

    The straight retreats from each scene's start and goal (margin-independent IK) are solved first, once per end,
    in the same workers; each search then cuts them to its own margin. ``deadline`` (``time.time()``, which every
    process shares) ends every search that is still running. With ``guide_scouts`` each scene's searches of the
    smallest margins run first, and its other searches only where one of them found a path (queued as soon as its
    scouts are in).
    """
    margins = guide_margins(options)
    ends = [(s, q, k == 0) for s in scenes for k, q in enumerate((s.q_start, s.q_goal))]
    n = options.n_guides
    nproc = workers.worker_count(len(scenes) * n, options.guide_processes)
    # The straight retreats of all ends, in one batch per worker.
    size = -(-len(ends) // max(nproc, 1))
    done = workers.run(nproc, _line_worker, [ends[k: k + size] for k in range(0, len(ends), size)])
    lines = [line for chunk, _ in done for line in chunk]
    clear = [c for _, chunk in done for c in chunk][::2]   # per scene (its start's entry)
    if cancelled is not None and cancelled.is_set():   # the call that asked for them has ended: no searches start
        return [[GuideResult(None, 0.0, 0.0, 0, os.getpid(), time.time()) for _ in range(n)] for _ in scenes]
    # With guide_enough, a search's slot in the pool's shared flags says that it found a path.
    early = options.guide_enough is not None and nproc > 1
    jobs = [(s, options, int(np.random.SeedSequence([options.seed, scene_key(s), g]).generate_state(1)[0]),
             float(margins[g]), (lines[2 * i], lines[2 * i + 1]), deadline,
             (i * n + g, i * n, (i + 1) * n) if early else None, clear[i])
            for i, s in enumerate(scenes) for g in range(n)]

    def skipped(k: int) -> GuideResult:
        return GuideResult(None, 0.0, 0.0, jobs[k][2], os.getpid(), time.time())

    found = [0] * len(scenes)

    def here(k: int) -> GuideResult:
        """Search k in this process; with guide_enough, a scene's searches after enough have found a path are
        skipped."""
        if options.guide_enough is not None and found[k // n] >= options.guide_enough:
            return skipped(k)
        result = _worker(jobs[k])
        found[k // n] += result.path is not None
        return result

    slots = len(scenes) * n if early else 0
    k = min(options.guide_scouts, n)
    if k in (0, n):
        results = [here(j) for j in range(len(jobs))] if nproc <= 1 else workers.run(nproc, _worker, jobs, slots)
        return [results[i * n: (i + 1) * n] for i in range(len(scenes))]
    # The scouts (the searches of the smallest margins) first; a scene's other searches only where one found a path.
    scouts, others = list(range(n - k, n)), list(range(n - k))
    scouting = [i * n + g for i in range(len(scenes)) for g in scouts]

    results: dict[int, GuideResult] = {}
    queued: set[int] = set()

    def then(j: int, result: GuideResult) -> list:
        """Scout j's result in: its scene's other searches, the first time one of its scouts has found a path."""
        results[scouting[j]] = result
        i = scouting[j] // n
        if result.path is None or i in queued:
            return []
        queued.add(i)
        return [jobs[i * n + g] for g in others]

    if nproc <= 1:
        for j in range(len(scouting)):
            then(j, here(scouting[j]))
        for i in sorted(queued):
            for g in others:
                results[i * n + g] = here(i * n + g)
    else:
        _, later = workers.run_then(nproc, _worker, [jobs[j] for j in scouting], then, slots)
        for j, found_later in enumerate(later):
            i = scouting[j] // n
            for g, result in zip(others, found_later):
                results[i * n + g] = result
    out = [[results.get(i * n + g) or skipped(i * n + g) for g in range(n)] for i in range(len(scenes))]
    return out


