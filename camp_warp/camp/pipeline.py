"""CAMP (the paper's Algorithm 1) over a batch of scenes, one short call per stage:

guides (OMPL, worker processes) -> layering -> layered Hand-RRT -> midpoint checks + arm relaxation -> candidates
-> hand shortcuts -> VMP encode -> coarse optimisation of all candidates -> rank, keep the top N_f per scene
-> fine optimisation -> decode -> one exact validation of every survivor -> the valid trajectory of best quality
per scene.

Every stage after the guides handles all scenes' candidates together: one launch per kernel covers them all.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from camp_warp import progress, workers
from camp_warp.camp.arm_relaxation import relax_and_assemble
from camp_warp.camp.guides import plan_guides
from camp_warp.camp.hand_rrt import MAX_NODES_PER_LAYER, layered_hand_search
from camp_warp.camp.layering import layer_paths
from camp_warp.camp.ranking import quality, rank
from camp_warp.camp.shortcut import shortcut_hands
from camp_warp.checkers import NODE_MARGIN, Checker
from camp_warp.device import LAUNCHES
from camp_warp.inputs import check_inputs, scene_key
from camp_warp.io import put_obstacles, put_robot
from camp_warp.optimize import StageWeights, TrajectoryOptimizer
from camp_warp.types import PlanOptions, PlanResult, Scene, ValidationOptions
from camp_warp.validation import CutShort, checks_in_workers, validate_batch
from camp_warp.vmp import encode, make_basis, resample
from camp_warp.workers import simplification_wall

LOG = logging.getLogger("camp_warp")
COUNT_KEYS = ("n_guides_found", "n_hand_connected", "n_windows_blocked", "n_windows_repaired", "n_valid_initial",
              "n_candidates", "n_dropped_invalid", "n_fine", "n_valid_final")
LAYERING_SAMPLES = 64   # configurations per guide at which the layering measures clearance


def pinned(scene: Scene, q: np.ndarray) -> np.ndarray:
    """A decoded float32 trajectory (T, n) as float64, at the scene's exact start and goal (the decoded ends equal
    them up to float32 rounding) and within the exact joint limits (a waypoint that the decoding held at a limit
    sits at the float32 limit, which can lie a few 1e-9 rad outside)."""
    q = np.clip(np.asarray(q, np.float64), scene.robot.lower, scene.robot.upper)
    q[0], q[-1] = scene.q_start, scene.q_goal
    return q


@dataclass
class _Run:
    """What the stages of one call share: its scenes and options, the clock, and per scene the counts and the
    first failure."""

    scenes: list[Scene]
    options: PlanOptions
    t_start: float = field(default_factory=time.perf_counter)
    times: dict[str, float] = field(default_factory=dict)
    counts: list[dict] = field(default_factory=list)
    failures: list[str | None] = field(default_factory=list)
    part: int = 0                    # the chunk of the call's scenes (chunk_bounds) that this run plans
    simplify_before: float = 0.0     # off P.T.'s clock in the chunks before this one: simplification, checks

    def __post_init__(self):
        self.counts = [dict.fromkeys(COUNT_KEYS, 0) for _ in self.scenes]
        self.failures = [None] * len(self.scenes)
        self.deadline = self.t_start + self.options.time_limit

    def simplify_on_clock(self) -> float:
        """This chunk's path simplification that the call waited for: all of it where the guides ran in this
        thread; of guides searched ahead, beside the chunk before, at most the time spent waiting for them."""
        return min(self.times.get("guides_simplify", 0.0), self.times.get("guides_waited", np.inf))

    def solver_time(self) -> float:
        """The paper's P.T. so far: wall time since the call's start, less the guides' path simplification."""
        return time.perf_counter() - self.t_start - self.simplify_before - self.simplify_on_clock()

    def stage(self, name: str) -> None:
        LAUNCHES.stage = name
        progress.stage(name, self.part)

    def timed(self, key: str, t0: float) -> float:
        self.times[key] = time.perf_counter() - t0
        return self.times[key]

    def failed(self, why: str | None = None) -> list[PlanResult]:
        """A failure for every scene: its own first failure, else ``why``."""
        total = self.solver_time()
        return [PlanResult(False, None, total, dict(self.times), self.failures[i] or why, self.counts[i])
                for i in range(len(self.scenes))]

    def out_of_time(self, stage: str) -> list[PlanResult] | None:
        """Failures for every scene once the time limit has passed (checked between stages)."""
        if time.perf_counter() <= self.deadline:
            return None
        why = (f"time limit: {self.options.time_limit:g} s passed during {stage} "
               f"({time.perf_counter() - self.t_start:.1f} s)")
        LOG.info(why)
        return self.failed(why)


@dataclass
class _Guides:
    """The guides that found a path, one row each, with what the hand search needs of them."""

    paths: list[np.ndarray]     # (M, n_arm) each, ends at the scene's start and goal arm
    scene_of: np.ndarray        # (G,) scene index
    h0: list[np.ndarray]        # (n_hand,) start hand of each guide's scene
    h1: list[np.ndarray]        # (n_hand,) goal hand
    rngs: list                  # one random generator per guide


def _arm_guides(run: _Run) -> list:
    """Stage 1: the arm guides (OMPL, in the worker processes): per scene its ``n_guides`` GuideResults."""
    run.stage("guides")
    return _search_guides(run)


def _search_guides(run: _Run, cancelled=None) -> list:
    """The arm guides of ``run``'s scenes, with the stage's time, the simplification's and the counts recorded
    (``cancelled``: see ``plan_guides``)."""
    scenes, options = run.scenes, run.options
    t0 = time.perf_counter()
    LOG.info("arm guides: %d RRT-Connect searches for %d scene(s) ...", options.n_guides * len(scenes), len(scenes))
    # The call's time limit as wall-clock time, which the worker processes share.
    guides = plan_guides(scenes, options, time.time() + (run.deadline - time.perf_counter()), cancelled)
    run.timed("guides", t0)
    run.times["guides_simplify"] = simplification_wall([g for gs in guides for g in gs])   # not in P.T.
    flat = [g for gs in guides for g in gs]
    limit = options.guide_time_limit
    LOG.info("arm guides: %d found in %.1f s; %d searches ran to their limit (%g s, guide_budget %s), the slowest "
             "success took %.2f s",
             sum(g.path is not None for g in flat), run.times["guides"],
             sum(g.path is None and (g.solve_time >= 0.95 * limit or g.iterations >= (options.guide_budget or np.inf))
                 for g in flat), limit, options.guide_budget,
             max((g.solve_time for g in flat if g.path is not None), default=0.0))
    for si, gs in enumerate(guides):
        run.counts[si]["n_guides_found"] = sum(g.path is not None for g in gs)
    return guides


class _Beside:
    """``work()`` in a background thread while this thread goes on (the worker processes do the work: the next
    chunk's guide searches, a chunk's exact check); ``result()`` waits for it and raises what it raised."""

    def __init__(self, work, name: str):
        self._work, self._out, self._error = work, None, None
        self._cancelled = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"camp-warp {name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._out = self._work(self._cancelled)
        except BaseException as e:   # noqa: BLE001  (raised again in the planning thread, by result())
            self._error = e

    def cancel(self) -> None:
        """Sets the event ``work`` was given, which it reads to begin no more than it has."""
        self._cancelled.set()

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._out


def _guides_ahead(run: _Run) -> _Beside:
    """The arm guides of ``run`` (the next chunk), searched beside the device stages of the chunk before."""
    return _Beside(lambda cancelled: _search_guides(run, cancelled), "guides ahead")


def _waited_guides(run: _Run, ahead: _Beside) -> list:
    run.stage("guides")
    t0 = time.perf_counter()
    found = ahead.result()
    run.times["guides_waited"] = time.perf_counter() - t0
    return found


def _found(run: _Run, guides: list) -> _Guides:
    """The guides that found a path, with the random stream of each; scenes without any fail here."""
    scenes, options = run.scenes, run.options
    na = scenes[0].robot.n_arm
    out = _Guides([], np.zeros(0, int), [], [], [])
    scene_of = []
    for si, (s, gs) in enumerate(zip(scenes, guides)):
        if all(g.path is None for g in gs):
            run.failures[si] = "arm guides: no RRT-Connect search found an arm path"
        for k, g in enumerate(gs):
            if g.path is None:
                continue
            # Each guide's random stream depends on the scene and the guide only, not on the batch around it or
            # on which other guides found a path.
            out.rngs.append(np.random.default_rng([options.seed, scene_key(s), k]))
            path = g.path.copy()
            path[0], path[-1] = s.q_start[:na], s.q_goal[:na]
            out.paths.append(path)
            scene_of.append(si)
            out.h0.append(s.q_start[na:])
            out.h1.append(s.q_goal[na:])
    out.scene_of = np.array(scene_of, int)
    return out


def _layers(run: _Run, guides: _Guides, checker: Checker) -> np.ndarray:
    """Stage 2: L layers per guide, denser where the robot passes close to obstacles: the whole robot, with the
    hand moving linearly from the start to the goal hand along the guide. Near the ends this is the hand the layered
    search must hold there (a pointing finger in a bezel, fingers in a slot), so layers crowd where the fingers, not
    only the palm, pass close to obstacles. Measured on display seeds 1-3 and ball-in-box seeds 10-12 against the
    arm and palm with the start hand: complete initial candidates 6/4/1 against 5/2/0 and 12/14/5 against 11/14/4.
    """
    robot = run.scenes[0].robot
    run.stage("layering")
    t0 = time.perf_counter()
    layers = []
    if guides.paths:
        dense = LAYERING_SAMPLES
        u = np.linspace(0.0, 1.0, dense)[None, :, None]
        hands = ((1 - u) * np.stack(guides.h0)[:, None] + u * np.stack(guides.h1)[:, None]).reshape(-1, robot.n_hand)
        every = np.ones(robot.ncapsule, bool)
        layers = layer_paths(guides.paths,
                             lambda qa: checker.clearance(np.concatenate([qa, hands], axis=1),
                                                          np.repeat(guides.scene_of, dense), every),
                             run.options.n_layers, dense)
    run.timed("layering", t0)
    return layers


def _hand_search(run: _Run, guides: _Guides, layers: np.ndarray, checker: Checker):
    """Stage 3: the layered Hand-RRT: per guide its joined layer path (None where the trees did not meet), and the
    search's statistics; None where no guide reached the hand search."""
    robot, options = run.scenes[0].robot, run.options
    run.stage("hand_search")
    t0 = time.perf_counter()
    if not len(layers):
        run.times["hand_search"] = 0.0
        return None
    stats: dict = {}
    hands = layered_hand_search(layers, guides.scene_of, np.stack(guides.h0), np.stack(guides.h1), robot, checker,
                                options, guides.rngs, run.deadline, stats)
    run.timed("hand_search", t0)
    LOG.info("layered hand search: %d of %d guides connected in %.1f s", sum(h is not None for h in hands),
             len(hands), run.times["hand_search"])
    return hands, stats


def _relaxation(run: _Run, guides: _Guides, layers: np.ndarray, searched, checker: Checker):
    """Stage 4: midpoint checks and local arm relaxation of the hand search's paths: the assembled candidates
    (``arm_relaxation.HandSearchResult``; None where no guide reached the hand search)."""
    run.stage("arm_relaxation")
    t0 = time.perf_counter()
    if searched is None:
        run.times["arm_relaxation"] = 0.0
        return None
    hands, stats = searched
    assembled = relax_and_assemble(layers, hands, guides.scene_of, run.scenes[0].robot, checker, run.options,
                                   guides.rngs, run.deadline)
    assembled.stats.update(stats)
    run.timed("arm_relaxation", t0)
    LOG.info("midpoint checks and arm relaxation: %d windows blocked, %d repaired, %d complete candidates "
             "(%.1f s)", assembled.blocked.sum(), assembled.repaired.sum(),
             sum(p is not None for p in assembled.nodes), run.times["arm_relaxation"])
    return assembled


def _candidates(run: _Run, assembled, scene_of: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Up to ``max_candidates`` complete candidates per scene, in guide order, and the scene of each; each
    scene's counts of the hand search."""
    nodes = [] if assembled is None else assembled.nodes
    cand, cand_scene = [], []
    for si in range(len(run.scenes)):
        mine = np.flatnonzero(scene_of == si) if len(nodes) else np.zeros(0, int)
        for key, per_guide in (("n_hand_connected", "layer_success"), ("n_windows_blocked", "blocked"),
                               ("n_windows_repaired", "repaired")):
            run.counts[si][key] = int(getattr(assembled, per_guide)[mine].sum()) if len(mine) else 0
        complete = [g for g in mine if nodes[g] is not None]
        run.counts[si]["n_valid_initial"] = len(complete)
        if not complete and run.failures[si] is None:
            run.failures[si] = "initialisation: no guide gave a complete collision-free arm-hand candidate"
            full = int(assembled.stats["pool_full"][mine].sum()) if len(mine) and assembled is not None else 0
            if full:
                run.failures[si] += (f" ({full} of {len(mine)} guides' hand searches filled a layer's pool of "
                                     f"{MAX_NODES_PER_LAYER} nodes before their trees met)")
        for g in complete[: run.options.max_candidates]:
            cand.append(nodes[g])
            cand_scene.append(si)
    return cand, np.array(cand_scene, int)


def _optimise(run: _Run, cand: list[np.ndarray], cand_scene: np.ndarray, ra, obs, checker: Checker):
    """Stages 5-7: VMP encoding, the coarse optimisation of every candidate, the ranking and the fine optimisation
    of the best N_f per scene. Returns the kept candidates' indices and their decoded waypoints, or failures once
    the time limit has passed."""
    robot, options = run.scenes[0].robot, run.options
    t0 = time.perf_counter()
    traj0 = resample(np.stack(cand), np.linspace(0.0, 1.0, cand[0].shape[0]), options.n_waypoints)
    basis = make_basis(robot.n_arm, robot.n_hand, options.n_waypoints, options.arm_basis, options.hand_basis,
                       options.representation)
    w0 = encode(traj0, basis, options.encode_weight_reg, options.encode_smooth_reg)
    run.timed("encode", t0)
    coarse = StageWeights(options.quality_weight_coarse, options.collision_weight, options.limit_weight,
                          options.arm_anchor_coarse, options.hand_anchor)
    fine = StageWeights(options.quality_weight_fine, options.collision_weight, options.limit_weight,
                        options.arm_anchor_fine, options.hand_anchor)

    def optimizer(idx, w_start, stage):
        opt = TrajectoryOptimizer(robot, ra, obs, basis, cand_scene[idx], traj0[idx, 0], traj0[idx, -1], w0[idx],
                                  [stage] * len(idx), options.collision_margin, options.duration,
                                  options.learning_rate)
        opt.w.assign(np.ascontiguousarray(w_start, np.float32))
        return opt

    run.stage("coarse")
    t0 = time.perf_counter()
    if options.optimization == "coarse_to_fine":
        opt = optimizer(np.arange(len(cand)), w0, coarse)
        opt.run(options.coarse_iterations, run.deadline)
        w_coarse, q_coarse = opt.weights(), opt.decoded()
    else:
        w_coarse, q_coarse = w0, traj0
    run.timed("coarse", t0)
    if (late := run.out_of_time("the coarse optimisation")) is not None:
        return None, None, late
    LOG.info("coarse optimisation of %d candidates: %.1f s", len(cand), run.times["coarse"])
    run.stage("ranking")
    finite = np.isfinite(w_coarse).all(axis=(1, 2)) & np.isfinite(q_coarse).all(axis=(1, 2))
    keep = rank(cand_scene, len(run.scenes), finite, checker.violation(np.nan_to_num(q_coarse), cand_scene),
                quality(np.nan_to_num(q_coarse)), options.fine_candidates)
    for si in range(len(run.scenes)):
        run.counts[si]["n_candidates"] = int(np.sum(cand_scene == si))
        run.counts[si]["n_dropped_invalid"] = int(np.sum((cand_scene == si) & ~finite))
    run.stage("fine")
    t0 = time.perf_counter()
    opt = optimizer(keep, w_coarse[keep], fine)
    opt.run(options.fine_iterations, run.deadline)
    q_fine = opt.decoded()
    run.timed("fine", t0)
    if (late := run.out_of_time("the fine optimisation")) is not None:
        return None, None, late
    LOG.info("fine optimisation of %d candidates: %.1f s", len(keep), run.times["fine"])
    return keep, q_fine, None


def _failure(run: _Run, si: int, mine: list[int], reports) -> str:
    why = run.failures[si]
    if why is None and not mine:
        why = (f"optimisation: all {run.counts[si]['n_dropped_invalid']} candidates became NaN or infinite in "
               f"the coarse optimisation, so none reached the exact check (learning rate "
               f"{run.options.learning_rate:g}: try a smaller PlanOptions.learning_rate)")
    if why is None:
        checked = [reports[i] for i in mine if reports[i].collision_free is not None]
        r = max(checked, key=lambda r: r.min_distance) if checked else None
        why = "optimisation: no optimised candidate passed the exact check"
        if r is not None and not r.collision_free:
            why += f" (best: first collision {r.first_bad_geoms} at waypoint {r.first_bad_waypoint})"
        elif r is not None and not r.within_limits:
            why += f" (best: limits violated: {r.limit_violation})"
        elif r is None and mine:
            why += f" (limits violated: {reports[mine[0]].limit_violation})"
    return why


def _validate(run: _Run, keep: np.ndarray, cand_scene: np.ndarray, q_fine: np.ndarray, device: str,
              planning_time: float, launches: dict | None = None) -> list[PlanResult]:
    """Stage 8: the exact check, best candidate first: in round k, every scene without a valid trajectory yet has
    its k-th best survivor by quality checked, all scenes' in one batch; a scene's result is its first valid one
    (the valid survivor of best quality, as if all were checked), or a failure that says which stage failed.

    ``launches``: the call's kernel launches so far, given where the check runs beside the planning thread (which
    then names the stages); None: read after the check, in the planning thread."""
    scenes, options = run.scenes, run.options
    t0 = time.perf_counter()
    vopts = ValidationOptions(clearance=options.clearance, duration=options.duration)
    items = [(scenes[cand_scene[k]], pinned(scenes[cand_scene[k]], q_fine[i])) for i, k in enumerate(keep)]
    fine_quality = quality(q_fine)
    ranked = [sorted((i for i, k in enumerate(keep) if cand_scene[k] == si), key=lambda i: fine_quality[i])
              for si in range(len(scenes))]
    reports: list = [None] * len(items)
    try:
        for r in range(max((len(m) for m in ranked), default=0)):
            now = [m[r] for m in ranked if len(m) > r and not any(reports[i] and reports[i].success for i in m)]
            if not now:
                break
            for i, report in zip(now, validate_batch([items[i] for i in now], vopts, device=device,
                                                     deadline=run.deadline)):
                reports[i] = report
    except CutShort:   # a check cut short is no verdict: every scene fails on the time limit
        run.timed("validation", t0)
        return run.out_of_time("the exact check") or run.failed("time limit: the exact check was cut short")
    run.timed("validation", t0)
    if (late := run.out_of_time("the exact check")) is not None:   # a check that ended late is no success either
        return late
    if launches is None:
        launches = dict(LAUNCHES.counts)
        run.stage("other")
    results = []
    for si, mine in enumerate(ranked):
        valid = [i for i in mine if reports[i] is not None and reports[i].success]
        run.counts[si]["n_fine"] = len(mine)
        run.counts[si]["n_valid_final"] = len(valid)   # at most one: the check stops at a scene's first valid
        if valid:
            best = valid[0]
            results.append(PlanResult(True, items[best][1], planning_time, dict(run.times), None, run.counts[si],
                                      reports[best], launches))
        else:
            mine = sorted(mine)
            results.append(PlanResult(False, None, planning_time, dict(run.times), _failure(run, si, mine, reports),
                                      run.counts[si], reports[mine[0]] if mine else None, launches))
    return results


CHUNK_SCENES = 32   # the largest chunk of a batch when PlanOptions.chunk_scenes is None


def chunk_bounds(n: int, chunk: int | None = None) -> list[tuple[int, int]]:
    """(start, stop) of each chunk of ``n`` scenes: as few chunks as hold at most ``chunk`` (None: CHUNK_SCENES)
    scenes each, as equal in size as can be."""
    parts = max(1, -(-n // (chunk or CHUNK_SCENES)))
    edges = [k * n // parts for k in range(parts + 1)]
    return list(zip(edges[:-1], edges[1:]))


def plan_camp(scenes: Sequence[Scene], options: PlanOptions, device: str) -> list[PlanResult]:
    """CAMP (Algorithm 1) on one device, in chunks of scenes (``chunk_bounds``): while the device runs a chunk's
    stages after the guides, the worker processes search the next chunk's guides. Every result carries the call's
    stage times, summed over the chunks (``guides_waited``: how long the call waited for guides searched ahead)."""
    scenes = list(scenes)
    check_inputs(scenes, options)
    t_start = time.perf_counter()
    LAUNCHES.counts = {}
    runs = [_Run(scenes[a:b], options, t_start, part=k)
            for k, (a, b) in enumerate(chunk_bounds(len(scenes), options.chunk_scenes))]
    progress.split(len(runs))
    ra = put_robot(scenes[0].robot, device)
    # One pool for the whole call, sized for its largest chunk: the guides searched ahead and a chunk's exact check
    # share it from two threads, so no chunk may ask for a pool of another size.
    nproc = workers.worker_count(max(len(r.scenes) for r in runs) * options.n_guides, options.guide_processes)
    if len(runs) > 1 and nproc > 1 and nproc not in workers.pool_sizes():
        workers.start(nproc)
    parts: list = []     # per chunk its results, or its exact check running beside the next chunk
    ahead = None
    try:
        for k, run in enumerate(runs):
            if ahead is None and time.perf_counter() > run.deadline:   # no chunk starts past the time limit
                parts.append(run.out_of_time("the arm guides"))
                continue
            found = _arm_guides(run) if ahead is None else _waited_guides(run, ahead)
            # The next chunk's guides beside this chunk where worker processes search them (in this process they
            # would share its Warp CPU device with the stages below), unless the time limit has passed.
            ahead = None
            if k + 1 < len(runs) and nproc > 1 and time.perf_counter() <= run.deadline:
                ahead = _guides_ahead(runs[k + 1])
            parts.append(_plan_chunk(run, found, ra, device, beside=ahead is not None))
            if k + 1 < len(runs):
                # Off P.T.'s clock: path simplification, and an exact check run here rather than beside.
                checked_here = 0.0 if isinstance(parts[-1], _Beside) else run.times.get("validation", 0.0)
                runs[k + 1].simplify_before = run.simplify_before + run.simplify_on_clock() + checked_here
    except BaseException:
        # Raised here (an error, an interrupt): what runs beside is not waited for (a search may have seconds left),
        # but the guides searched ahead start no searches after their retreats.
        if ahead is not None:
            ahead.cancel()
        raise
    results = [r for part in parts for r in (part.result() if isinstance(part, _Beside) else part)]
    if len(runs) > 1:
        times: dict[str, float] = {}
        for run in runs:
            for key, value in run.times.items():
                times[key] = times.get(key, 0.0) + value
        launches = dict(LAUNCHES.counts)
        for r in results:
            r.stage_times, r.launches = dict(times), dict(launches)
    return results


def _plan_chunk(run: _Run, found: list, ra, device: str, beside: bool = False) -> list[PlanResult] | _Beside:
    """The stages after the arm guides, for the scenes of ``run``. ``beside``: a chunk follows, so that the exact
    check, where the worker processes run it (plain MuJoCo), goes on in a background thread while this thread
    plans the next chunk; returned as a ``_Beside`` then."""
    if (late := run.out_of_time("the arm guides")) is not None:
        return late
    scenes, options = run.scenes, run.options
    guides = _found(run, found)
    robot = scenes[0].robot
    obs = put_obstacles([s.obstacles for s in scenes], device)
    checker = Checker(robot, obs, NODE_MARGIN, backend="batch")
    layers = _layers(run, guides, checker)
    searched = _hand_search(run, guides, layers, checker)
    if (late := run.out_of_time("the hand search")) is not None:
        return late
    assembled = _relaxation(run, guides, layers, searched, checker)
    if (late := run.out_of_time("the arm relaxation")) is not None:
        return late
    cand, cand_scene = _candidates(run, assembled, guides.scene_of)
    if not cand:
        return run.failed()
    if options.hand_shortcut:
        run.stage("shortcut")
        t0 = time.perf_counter()
        cand = shortcut_hands(cand, cand_scene, checker, robot.n_arm)
        run.timed("shortcut", t0)
    keep, q_fine, late = _optimise(run, cand, cand_scene, ra, obs, checker)
    if late is not None:
        return late
    # The paper's P.T.: the solver's wall time, every stage up to the exact check (path simplification, validation
    # and I/O excluded).
    planning_time = run.solver_time()
    run.stage("validation")
    if beside and checks_in_workers(ValidationOptions(), device):
        launches = dict(LAUNCHES.counts)
        return _Beside(lambda _: _validate(run, keep, cand_scene, q_fine, device, planning_time, launches),
                       "exact check")
    return _validate(run, keep, cand_scene, q_fine, device, planning_time)
