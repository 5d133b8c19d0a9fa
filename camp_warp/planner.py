"""CAMP (the paper's Algorithm 1) over a batch of scenes.

guides (OMPL, processes) -> layering -> layered Hand-RRT -> midpoint checks + arm relaxation -> candidates
-> hand shortcuts -> VMP encode -> coarse optimisation of all candidates -> rank, keep the top N_f per scene
-> fine optimisation -> decode -> one exact validation of every survivor -> the valid trajectory of best quality
per scene.

Every stage after the guides handles all scenes' candidates together: one launch per kernel covers them all.
"""

from __future__ import annotations

import logging
import time
from typing import Sequence

import numpy as np

from camp_warp import checks
from camp_warp.collision import self_distance
from camp_warp.device import LAUNCHES, resolve_device
from camp_warp.errors import InputError
from camp_warp.guides import layer_paths, plan_guides, scene_key, simplification_wall
from camp_warp.hand_search import BatchChecker, layered_hand_search, relax_and_assemble, shortcut_hands
from camp_warp.io import check_q, check_scene, put_obstacles, put_robot
from camp_warp.optimize import StageWeights, TrajectoryOptimizer
from camp_warp.types import PlanOptions, PlanResult, Scene, ValidationOptions, check_basis
from camp_warp.validation import validate_batch
from camp_warp.vmp import encode, make_basis, resample

METHODS = ("camp", "rrt_connect", "a_then_h", "p_then_a_then_h", "chomp", "astar_chomp")
LOG = logging.getLogger("camp_warp")


class PlanInputError(InputError):
    """A scene or option that planning cannot start from."""


def _scene_list(scenes) -> list[Scene]:
    """``scenes`` as a list of Scene objects, or a PlanInputError that says what was passed instead."""
    if isinstance(scenes, Scene):
        raise PlanInputError("plan_batch takes a list of scenes; for one scene call plan(scene)")
    if isinstance(scenes, (str, bytes)) or not hasattr(scenes, "__iter__"):
        raise PlanInputError(f"plan_batch takes a list of Scene objects; got {type(scenes).__name__}")
    scenes = list(scenes)
    for i, s in enumerate(scenes):
        if not isinstance(s, Scene):
            raise PlanInputError(f"scenes[{i}] is a {type(s).__name__}, not a Scene (make one with make_scene or "
                                 f"load_scene)")
    return scenes


def _check_inputs(scenes: Sequence[Scene], options: PlanOptions) -> None:
    if not scenes:
        raise PlanInputError("plan_batch needs at least one scene; got an empty list")
    for s in scenes:
        try:
            check_scene(s)
        except InputError as e:
            raise PlanInputError(str(e)) from e
    robot = scenes[0].robot
    for s in scenes:
        if s.robot is not robot:
            raise PlanInputError("every scene of one batch must use the same Robot object; load the robot once and "
                                 "pass it to make_scene(..., robot=robot) or load_scene(path, robot=robot)")
    if not robot.mjcf:
        raise PlanInputError("this robot was loaded from an MjModel, which keeps no MJCF, so the exact check that "
                             "ends every plan cannot build its scenes; load the robot from its MJCF file or an MjSpec")
    for s in scenes:
        for label, q in (("start", s.q_start), ("goal", s.q_goal)):
            q = check_q(robot, q, f"{s.task} seed {s.seed} {label}")
            if q.ndim != 1:
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} has shape {q.shape}; expected one "
                                     f"configuration, shape ({robot.n},)")
            bad = np.flatnonzero((q < robot.lower) | (q > robot.upper))
            if len(bad):
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} is outside the joint limits at "
                                     f"{[robot.joint_names[i] for i in bad]}")
            env, own, env_where, own_where = _closest_contacts(s, q)
            if env <= 0 or own <= 0:
                where = "; ".join(w for d, w in ((env, env_where), (own, own_where)) if d <= 0)
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} is in collision on the robot's capsule "
                                     f"model (environment {env * 1000:.1f} mm, self {own * 1000:.1f} mm; {where})")
            if env <= options.clearance or own <= options.clearance:
                where = "; ".join(w for d, w in ((env, env_where), (own, own_where)) if d <= options.clearance)
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} keeps {min(env, own) * 1000:.2f} mm "
                                     f"(environment {env * 1000:.2f} mm, self {own * 1000:.2f} mm; {where}), not "
                                     f"more than PlanOptions.clearance ({options.clearance * 1000:.2f} mm), so no "
                                     f"trajectory from it can pass the exact check; lower the clearance or move the "
                                     f"{label}")
        need = np.abs(np.asarray(s.q_goal, float) - np.asarray(s.q_start, float)) / robot.velocity_limit
        j = int(np.argmax(need))
        if need[j] > options.duration * (1 + 1e-9):
            raise PlanInputError(f"{s.task} seed {s.seed}: within PlanOptions.duration ({options.duration:g} s) "
                                 f"joint {robot.joint_names[j]!r} cannot move from start to goal under its velocity "
                                 f"limit ({robot.velocity_limit[j]:g}); that takes at least {need[j]:.4g} s")


def _closest_contacts(scene: Scene, q: np.ndarray) -> tuple[float, float, str, str]:
    """The smallest obstacle and self distances of ``q`` on the capsule model, and in words which capsule and
    obstacle, and which two capsules, they are between: what a message about a start or goal in collision names."""
    import warp as wp

    from camp_warp.collision import forward_kinematics_device, scene_obstacles, world_distance_device

    robot = scene.robot
    env, own, env_where, own_where = np.inf, np.inf, "", ""
    if scene.obstacles:
        ra = put_robot(robot, "cpu")
        kin = forward_kinematics_device(ra, wp.array(np.asarray(q, np.float32)[None], dtype=float, device="cpu"),
                                        robot.ncapsule)
        d, nearest, _ = world_distance_device(ra, scene_obstacles(scene, "cpu"),
                                              wp.zeros(1, dtype=int, device="cpu"), kin, robot.ncapsule, False)
        d, nearest = d.numpy()[0], nearest.numpy()[0]
        c = int(np.argmin(d))
        env = float(d[c])
        o = int(nearest[c])
        ob = scene.obstacles[o]
        env_where = (f"capsule {robot.capsule_name(c)} nearest obstacle {o} "
                     f"({ob.type}{' ' + repr(ob.name) if ob.name else ''})")
    if robot.npair:
        ds = self_distance(robot, q, device="cpu")
        k = int(np.argmin(ds))
        own = float(ds[k])
        a, b = robot.self_pairs[k]
        own_where = f"capsules {robot.capsule_name(a)} and {robot.capsule_name(b)} nearest each other"
    return env, own, env_where, own_where


def _quality(q: np.ndarray) -> np.ndarray:
    """Trajectory quality of decoded candidates (C, T, n): adjacent differences + five-point accelerations."""
    dq = np.diff(q, axis=1)
    acc = (-q[:, :-4] + 16 * q[:, 1:-3] - 30 * q[:, 2:-2] + 16 * q[:, 3:-1] - q[:, 4:]) / 12.0
    return np.sum(dq ** 2, axis=(1, 2)) + np.sum(acc ** 2, axis=(1, 2))


def pinned(scene: Scene, q: np.ndarray) -> np.ndarray:
    """A decoded float32 trajectory (T, n) as float64, at the scene's exact start and goal (the decoded ends equal
    them up to float32 rounding) and within the exact joint limits (a waypoint that the decoding held at a limit
    sits at the float32 limit, which can lie a few 1e-9 rad outside)."""
    q = np.clip(np.asarray(q, np.float64), scene.robot.lower, scene.robot.upper)
    q[0], q[-1] = scene.q_start, scene.q_goal
    return q


def _violation(robot, ra, obs, scene_of, q) -> np.ndarray:
    """Largest constraint violation per candidate on the capsule model (penetration [m] plus joint-limit excess
    [rad]); one launch per kernel for all candidates of all scenes."""
    import warp as wp

    from camp_warp.collision import forward_kinematics_device, self_distance_device, world_distance_device

    c, t, n = q.shape
    dev = ra.device
    qd = wp.array(np.ascontiguousarray(q.reshape(-1, n), np.float32), dtype=float, device=dev)
    item = wp.array(np.repeat(scene_of.astype(np.int32), t), dtype=int, device=dev)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    d, _, _ = world_distance_device(ra, obs, item, kin, robot.ncapsule, False)
    ds, _ = self_distance_device(ra, kin, robot.npair, False)
    worst = np.maximum(-d.numpy().reshape(c, -1).min(axis=1), 0.0)
    if robot.npair:
        worst = np.maximum(worst, np.maximum(-ds.numpy().reshape(c, -1).min(axis=1), 0.0))
    lim = np.maximum(q - robot.upper, 0).max(axis=(1, 2)) + np.maximum(robot.lower - q, 0).max(axis=(1, 2))
    return worst + lim


def warm_up(device: str | None = None, options: PlanOptions | None = None, n_scenes: int = 1,
            baselines: bool = False) -> float:
    """Does the one-time setup of the first plan ahead of it; returns the seconds it took.

    Compiles (or loads from Warp's kernel cache) every imported Warp module on ``device`` and on the CPU, the
    device of the guide workers, and starts the arm-guide worker processes that ``plan_batch`` of ``n_scenes`` scenes
    with ``options`` uses, each with OMPL and its kernels loaded; with ``baselines``, also the baselines' RRT-Connect
    workers. Without it the first plan pays for these (on a fresh machine, seconds to minutes); benchmarks call it
    before their first timed batch. MuJoCo-Warp's validation kernels compile at the first validation.
    """
    import warp as wp

    from camp_warp import baselines as bl
    from camp_warp.guides import _POOLS, start_workers, worker_count

    options = checks.settings("options", options, PlanOptions)
    n = checks.integer("n_scenes", n_scenes, low=1)
    t0 = time.perf_counter()
    wp.force_load(device=sorted({resolve_device(device), "cpu"}))
    start_workers(worker_count(n * options.n_guides, options.guide_processes, _POOLS))
    if baselines:
        bl.start_workers(worker_count(n * options.n_guides, options.guide_processes, bl._POOLS))
    return time.perf_counter() - t0


def plan_batch(scenes: Sequence[Scene], options: PlanOptions | None = None, method: str = "camp",
               device: str | None = None, baseline=None, devices=None) -> list[PlanResult]:
    """Plans every scene; all stages after the arm guides run the scenes' candidates together.

    Args:
        scenes: scenes of one robot.
        options: the planner's settings (``PlanOptions()``: the paper's).
        method: ``"camp"``, or a baseline of ``camp_warp.baselines`` (``"rrt_connect"``, ``"a_then_h"``,
            ``"p_then_a_then_h"``, ``"chomp"``, ``"astar_chomp"``), judged by the same exact validator.
        device: Warp device (``None``: CUDA if available, else the CPU).
        baseline: ``BaselineOptions`` for the baselines (their own budgets and settings).
        devices: instead of ``device``, several devices: ``"all"`` (every visible GPU) or a list of names. The
            scenes are split into contiguous shards, one worker process per device (``camp_warp.multi_device``);
            each scene's result is the one a single device gives it, except where ``options.time_limit`` binds:
            it bounds each device's shard, so a batch that runs out of time on one device may not on several.

    Returns:
        One ``PlanResult`` per scene, in input order; a trajectory is returned only when the exact validator
        passes it.
    """
    from camp_warp.baselines import BaselineOptions

    scenes = _scene_list(scenes)
    options = checks.settings("options", options, PlanOptions)
    if baseline is not None:
        checks.settings("baseline", baseline, BaselineOptions)
    if method not in METHODS:
        raise PlanInputError(f"unknown method {method!r}; available: {METHODS}")
    if method == "camp":
        check_basis(options)
    if devices is not None:
        if device is not None:
            raise PlanInputError("give device or devices, not both")
        from camp_warp.multi_device import plan_sharded

        return plan_sharded(scenes, options, method, devices, baseline)
    device = resolve_device(device)
    if method != "camp":
        from camp_warp.baselines import BASELINES

        results = BASELINES[method](scenes, options, device, baseline)
    else:
        results = _plan_camp(scenes, options, device)
    for r in results:
        r.device = device
        if r.success:   # the duration its exact check held the velocity limits over
            r.duration = options.duration
    return results


def _plan_camp(scenes: Sequence[Scene], options: PlanOptions, device: str) -> list[PlanResult]:
    """CAMP (Algorithm 1) on one device."""
    scenes = list(scenes)
    _check_inputs(scenes, options)
    robot = scenes[0].robot
    na = robot.n_arm
    times: dict[str, float] = {}
    count_keys = ("n_guides_found", "n_hand_connected", "n_windows_blocked", "n_windows_repaired", "n_valid_initial",
                  "n_candidates", "n_dropped_invalid", "n_fine", "n_valid_final")
    counts = [dict.fromkeys(count_keys, 0) for _ in scenes]
    failures: list[str | None] = [None] * len(scenes)
    t_start = time.perf_counter()
    deadline = t_start + options.time_limit

    def solver_time() -> float:
        """The paper's P.T. so far: wall time since the start, less the guides' path simplification."""
        return time.perf_counter() - t_start - times.get("guides_simplify", 0.0)

    def out_of_time(stage: str) -> list[PlanResult] | None:
        """Failures for every scene once the time limit has passed (checked between stages)."""
        if time.perf_counter() <= deadline:
            return None
        why = f"time limit: {options.time_limit:g} s passed during {stage} ({time.perf_counter() - t_start:.1f} s)"
        LOG.info(why)
        total = solver_time()
        return [PlanResult(False, None, total, dict(times), failures[i] or why, counts[i])
                for i in range(len(scenes))]

    LAUNCHES.counts = {}
    # 1. Arm guides.
    LAUNCHES.stage = "guides"
    t0 = time.perf_counter()
    LOG.info("arm guides: %d RRT-Connect searches for %d scene(s) ...", options.n_guides * len(scenes), len(scenes))
    guides = plan_guides(scenes, options)
    times["guides"] = time.perf_counter() - t0
    times["guides_simplify"] = simplification_wall([g for gs in guides for g in gs])   # not in P.T.
    LOG.info("arm guides: %d found in %.1f s", sum(g.path is not None for gs in guides for g in gs), times["guides"])
    for si, gs in enumerate(guides):
        counts[si]["n_guides_found"] = sum(g.path is not None for g in gs)
    if (late := out_of_time("the arm guides")) is not None:
        return late
    paths, scene_of, h0, h1, rngs = [], [], [], [], []
    for si, (s, gs) in enumerate(zip(scenes, guides)):
        if all(g.path is None for g in gs):
            failures[si] = "arm guides: no RRT-Connect search found an arm path"
        for k, g in enumerate(gs):
            if g.path is None:
                continue
            # Each guide's random stream depends on the scene and the guide only, not on the batch around it or
            # on which other guides found a path.
            rngs.append(np.random.default_rng([options.seed, scene_key(s), k]))
            path = g.path.copy()
            path[0], path[-1] = s.q_start[:na], s.q_goal[:na]
            paths.append(path)
            scene_of.append(si)
            h0.append(s.q_start[na:])
            h1.append(s.q_goal[na:])

    ra = put_robot(robot, device)
    obs = put_obstacles([s.obstacles for s in scenes], device)
    checker = BatchChecker(robot, ra, obs)
    scene_of = np.array(scene_of, int)
    LAUNCHES.stage = "layering"
    t0 = time.perf_counter()
    layers = []
    if paths:
        # Layers denser where the robot passes close to obstacles; one clearance check for every guide.
        dense = 64
        # The whole robot, with the hand moving linearly from the start to the goal hand along the guide: near the
        # ends this is the hand the layered search must hold there (a pointing finger in a bezel, fingers in a
        # slot), so layers crowd where the fingers, not only the palm, pass close to obstacles. Measured on
        # display seeds 1-3 and ball-in-box seeds 10-12 against the arm and palm with the start hand: complete
        # initial candidates 6/4/1 against 5/2/0 and 12/14/5 against 11/14/4.
        u = np.linspace(0.0, 1.0, dense)[None, :, None]
        hands_dense = ((1 - u) * np.stack(h0)[:, None] + u * np.stack(h1)[:, None]).reshape(-1, robot.n_hand)
        every = np.ones(robot.ncapsule, bool)
        layers = layer_paths(paths, lambda qa: checker.clearance(np.concatenate([qa, hands_dense], axis=1),
                                                                 np.repeat(scene_of, dense), every),
                             options.n_layers, dense)
    times["layering"] = time.perf_counter() - t0

    # 2-3. Layered Hand-RRT, midpoint checks, local arm relaxation.
    LAUNCHES.stage = "hand_search"
    t0 = time.perf_counter()
    if len(layers):
        layers_a = layers
        hands = layered_hand_search(layers_a, scene_of, np.stack(h0), np.stack(h1), robot, checker, options, rngs,
                                    deadline)
        times["hand_search"] = time.perf_counter() - t0
        LOG.info("layered hand search: %d of %d guides connected in %.1f s", sum(h is not None for h in hands),
                 len(hands), times["hand_search"])
        LAUNCHES.stage = "arm_relaxation"
        t0 = time.perf_counter()
        assembled = relax_and_assemble(layers_a, hands, scene_of, robot, checker, options, rngs)
        times["arm_relaxation"] = time.perf_counter() - t0
        LOG.info("midpoint checks and arm relaxation: %d windows blocked, %d repaired, %d complete candidates "
                 "(%.1f s)", assembled.blocked.sum(), assembled.repaired.sum(),
                 sum(p is not None for p in assembled.nodes), times["arm_relaxation"])
        paths = assembled.nodes
    else:
        times["hand_search"] = times["arm_relaxation"] = 0.0
        paths, assembled = [], None
    if (late := out_of_time("the hand search")) is not None:
        return late
    cand, cand_scene = [], []
    for si in range(len(scenes)):
        mine = [g for g in range(len(paths)) if scene_of[g] == si]
        complete = [g for g in mine if paths[g] is not None]
        counts[si]["n_hand_connected"] = int(sum(assembled.layer_success[g] for g in mine)) if mine else 0
        counts[si]["n_windows_blocked"] = int(sum(assembled.blocked[g] for g in mine)) if mine else 0
        counts[si]["n_windows_repaired"] = int(sum(assembled.repaired[g] for g in mine)) if mine else 0
        counts[si]["n_valid_initial"] = len(complete)
        if not complete and failures[si] is None:
            failures[si] = "initialisation: no guide gave a complete collision-free arm-hand candidate"
        for g in complete[: options.max_candidates]:
            cand.append(paths[g])
            cand_scene.append(si)
    if not cand:
        total = solver_time()
        return [PlanResult(False, None, total, dict(times), failures[i], counts[i]) for i in range(len(scenes))]
    cand_scene = np.array(cand_scene, int)
    if options.hand_shortcut:
        LAUNCHES.stage = "shortcut"
        t0 = time.perf_counter()
        cand = shortcut_hands(cand, cand_scene, checker, na)
        times["shortcut"] = time.perf_counter() - t0

    # 4. VMP encode.
    t0 = time.perf_counter()
    n_nodes = cand[0].shape[0]
    traj0 = resample(np.stack(cand), np.linspace(0.0, 1.0, n_nodes), options.n_waypoints)
    basis = make_basis(na, robot.n_hand, options.n_waypoints, options.arm_basis, options.hand_basis,
                       options.representation)
    w0 = encode(traj0, basis, options.encode_weight_reg, options.encode_smooth_reg)
    times["encode"] = time.perf_counter() - t0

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

    # 5. Coarse optimisation of every candidate, ranking, fine optimisation of the best N_f per scene.
    all_idx = np.arange(len(cand))
    LAUNCHES.stage = "coarse"
    t0 = time.perf_counter()
    if options.optimization == "coarse_to_fine":
        opt = optimizer(all_idx, w0, coarse)
        opt.run(options.coarse_iterations)
        w_coarse = opt.weights()
        q_coarse = opt.decoded()
    else:
        w_coarse, q_coarse = w0, traj0
    times["coarse"] = time.perf_counter() - t0
    if (late := out_of_time("the coarse optimisation")) is not None:
        return late
    LOG.info("coarse optimisation of %d candidates: %.1f s", len(cand), times["coarse"])
    LAUNCHES.stage = "ranking"
    finite = np.isfinite(w_coarse).all(axis=(1, 2)) & np.isfinite(q_coarse).all(axis=(1, 2))
    viol = _violation(robot, ra, obs, cand_scene, np.nan_to_num(q_coarse))
    qual = _quality(np.nan_to_num(q_coarse))
    keep = []
    for si in range(len(scenes)):
        mine = np.flatnonzero((cand_scene == si) & finite)
        order = mine[np.lexsort((qual[mine], viol[mine] > 0))]
        keep.extend(order[: options.fine_candidates].tolist())
        counts[si]["n_candidates"] = int(np.sum(cand_scene == si))
        counts[si]["n_dropped_invalid"] = int(np.sum((cand_scene == si) & ~finite))
    keep = np.array(keep, int)
    LAUNCHES.stage = "fine"
    t0 = time.perf_counter()
    opt = optimizer(keep, w_coarse[keep], fine)
    opt.run(options.fine_iterations)
    q_fine = opt.decoded()
    times["fine"] = time.perf_counter() - t0
    LOG.info("fine optimisation of %d candidates: %.1f s", len(keep), times["fine"])
    # The paper's P.T.: the solver's wall time, every stage up to the exact check (path simplification, validation
    # and I/O excluded).
    planning_time = solver_time()

    # 6. One exact validation of every survivor, then the valid one of best quality per scene.
    LAUNCHES.stage = "validation"
    t0 = time.perf_counter()
    vopts = ValidationOptions(clearance=options.clearance, duration=options.duration)
    items = [(scenes[cand_scene[k]], pinned(scenes[cand_scene[k]], q_fine[i])) for i, k in enumerate(keep)]
    reports = validate_batch(items, vopts, device=device)
    times["validation"] = time.perf_counter() - t0
    fine_quality = _quality(q_fine)
    launches = dict(LAUNCHES.counts)
    LAUNCHES.stage = "other"
    results = []
    for si, s in enumerate(scenes):
        mine = [i for i, k in enumerate(keep) if cand_scene[k] == si]
        valid = [i for i in mine if reports[i].success]
        counts[si]["n_fine"] = len(mine)
        counts[si]["n_valid_final"] = len(valid)
        stage_times = dict(times)
        if valid:
            best = min(valid, key=lambda i: fine_quality[i])
            results.append(PlanResult(True, items[best][1], planning_time, stage_times, None, counts[si],
                                      reports[best], launches))
        else:
            why = failures[si]
            if why is None and not mine:
                why = (f"optimisation: all {counts[si]['n_dropped_invalid']} candidates became NaN or infinite in "
                       f"the coarse optimisation, so none reached the exact check (learning rate "
                       f"{options.learning_rate:g}: try a smaller PlanOptions.learning_rate)")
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
            results.append(PlanResult(False, None, planning_time, stage_times, why, counts[si],
                                      reports[mine[0]] if mine else None, launches))
    return results


def plan(scene: Scene, options: PlanOptions | None = None, method: str = "camp",
         device: str | None = None, baseline=None) -> PlanResult:
    """Plans one scene; see ``plan_batch``."""
    if not isinstance(scene, Scene):
        raise PlanInputError(f"plan takes one Scene; got {type(scene).__name__}"
                             + (" (for several scenes call plan_batch)" if isinstance(scene, (list, tuple)) else ""))
    return plan_batch([scene], options, method, device, baseline)[0]


def normalized_trajectory_length(trajectory) -> float:
    """The paper's eq. (14): summed joint-space step lengths over the start-goal distance (1 for a straight line)."""
    q = np.asarray(trajectory, float)
    if q.ndim != 2 or len(q) < 2:
        raise InputError(f"a trajectory has shape (T >= 2, n); got {q.shape}")
    if not np.isfinite(q).all():
        raise InputError("the trajectory holds NaN or infinite values")
    direct = np.linalg.norm(q[-1] - q[0])
    if direct <= 0:
        raise InputError("start and goal coincide: the normalised length is undefined")
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum() / direct)
