"""RRT-Connect searches of the baselines in the worker pool: the full space (``rrt_connect``) or the arm space
with the hand held (A->H, P->A->H), several seeded instances per scene, the first to find a path (or the
lowest-numbered one, for repeatable iteration-limited runs) winning.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from camp_warp import workers
from camp_warp.checkers import Checker
from camp_warp.inputs import scene_key
from camp_warp.rrt_connect import RRTConnectSetup
from camp_warp.types import PlanOptions, Scene
from camp_warp.workers import simplification_wall
from camp_warp.baselines.options import BaselineOptions


@dataclass
class SearchJob:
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
class SearchOutcome:
    path: np.ndarray | None    # (M, dims) or None
    solve_time: float          # [s] inside OMPL's solve
    simplify_time: float       # [s]
    found_at: float            # time.time() when the solve returned
    slot: int
    worker: int                # pid of the process that ran the instance
    ended: float               # time.time() when the instance (simplification included) returned


def _search(job: SearchJob, flags=None, starts=None) -> SearchOutcome:
    """One instance. Its time limit is the search's wall time: it runs out ``job.time_limit`` after the search's
    first instance started (recorded in ``starts``, shared by the processes; none: this instance's start), so a
    search ends near its limit however many instances share a core, or at the call's deadline if that comes first.
    """
    scene, robot = job.scene, job.scene.robot
    na = robot.n_arm
    dims = robot.n if job.hand is None else na
    checker = Checker.exact([scene], job.margin, job.edge_step, "cpu")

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
    g0, g1 = job.group
    others = [k for k in range(g0, g1) if k != job.slot] if job.first_wins else list(range(g0, job.slot))
    now = time.time()
    if starts is not None:
        if starts[g0] == 0.0:
            starts[g0] = now
        now = starts[g0]
    deadline = min(now + job.time_limit, job.call_deadline)

    def stop() -> bool:   # the search's wall time (unless iteration-limited), or another instance's win
        if job.iterations is None and time.time() > deadline:
            return True
        return flags is not None and any(flags[k] for k in others)

    t0 = time.perf_counter()
    found = search.solve(job.iterations, stop=stop)
    solve_time = time.perf_counter() - t0
    found_at = time.time()
    if not found:
        return SearchOutcome(None, solve_time, 0.0, found_at, job.slot, os.getpid(), time.time())
    if flags is not None:
        flags[job.slot] = 1
    t0 = time.perf_counter()
    states = search.simplified("reduce" if job.simplify else "none")
    return SearchOutcome(states, solve_time, time.perf_counter() - t0, found_at, job.slot, os.getpid(), time.time())


def _search_worker(job: SearchJob) -> SearchOutcome:
    return _search(job, *workers.shared())


def run_searches(groups: list[list[SearchJob]], processes: int | None
                 ) -> tuple[list[tuple[SearchOutcome | None, int]], float]:
    """Runs every group's instances; per group the winning outcome (or None) and the number of instances that
    found a path, and the seconds of the stage's wall time spent simplifying (``simplification_wall``).
    Deterministic (iteration-limited) runs: the lowest-numbered instance with a path wins and higher-numbered ones
    stop once it has; time-limited runs: the first to find one wins and stops the rest."""
    jobs = [j for g in groups for j in g]
    if not jobs:
        return [(None, 0) for _ in groups], 0.0
    nproc = workers.worker_count(len(jobs), processes)
    outcomes: dict[int, SearchOutcome] = {}
    if nproc <= 1:
        starts = [0.0] * (max(j.slot for j in jobs) + 1)
        for g in groups:
            for j in g:   # in order; the first instance with a path wins
                out = _search(j, None, starts)
                outcomes[j.slot] = out
                if out.path is not None:
                    break
    else:
        for out in workers.run(nproc, _search_worker, jobs, slots=len(jobs)):
            outcomes[out.slot] = out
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


def search_margins(scenes: Sequence[Scene], hands: Sequence[np.ndarray | None], options: PlanOptions,
                    baseline: BaselineOptions) -> tuple[list[float | None], list[str | None]]:
    """Per scene the capsule margin of its search, ``clearance + check_margin`` capped at 80 % of the room that
    its start and goal (with the held hand, for an arm search) leave; None and the end that fails ("start" or
    "goal") where one of them collides or leaves no room beyond the required clearance."""
    robot = scenes[0].robot
    na = robot.n_arm
    ends = np.concatenate([np.stack([s.q_start, s.q_goal]) if h is None
                           else np.stack([np.r_[s.q_start[:na], h], np.r_[s.q_goal[:na], h]])
                           for s, h in zip(scenes, hands)])
    checker = Checker.exact(scenes, 0.0, baseline.edge_step, "cpu")
    env, own = checker.distances(ends, np.repeat(np.arange(len(scenes)), 2))
    within = np.all((ends >= robot.lower) & (ends <= robot.upper), axis=1)
    room = (env - options.clearance).reshape(-1, 2)
    ok = (room > 0) & (own.reshape(-1, 2) > 0) & within.reshape(-1, 2)
    margins, bad_end = [], []
    for (a, b), r in zip(ok, room):
        margins.append(options.clearance + min(baseline.check_margin, 0.8 * float(r.min())) if a and b else None)
        bad_end.append(None if a and b else "start" if not a else "goal")
    return margins, bad_end


def search_groups(scenes: Sequence[Scene], hands: Sequence[np.ndarray | None], margins: Sequence[float | None],
                   options: PlanOptions, baseline: BaselineOptions, tag: int, t_start: float
                   ) -> list[list[SearchJob]]:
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
            group.append(SearchJob(s, None if hand is None else np.asarray(hand, float), seed, limit,
                                    options.guide_iterations, step, margin, baseline.edge_step, baseline.simplify,
                                    slot + k, (slot, slot + n), options.guide_iterations is None, call_deadline))
        slot += n
        groups.append(group)
    return groups
