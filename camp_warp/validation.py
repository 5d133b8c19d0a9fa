"""Exact validation: MuJoCo's collision detection on every configuration of a densified trajectory.

On CUDA every configuration of every trajectory becomes a world of one MuJoCo-Warp batch (trajectories of the same
scene share a model; scenes are grouped by model). On the CPU the same check runs with plain ``mujoco``
(``mj_kinematics`` + ``mj_collision`` per configuration).

The validation model is the scene's MJCF with its contact filters rewritten: robot geoms collide with every
environment geom (and never with each other through the filters), and the robot's self pairs are added as
explicit ``<pair>``s, so that self-collision is exactly the planner's pair list. Every geom gets a margin so that
near misses come back as contacts with their distance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import mujoco
import numpy as np

from camp_warp import checks
from camp_warp.device import resolve_device
from camp_warp.errors import CampError, InputError
from camp_warp.export import Trajectory, checked_trajectory, in_robot_order
from camp_warp.io import check_q
from camp_warp.robot import qpos_from_q
from camp_warp.types import Robot, Scene, ValidationOptions, ValidationReport

_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 1, 2
_ENV_CONTYPE, _ENV_CONAFFINITY = 2, 1


def lever_bounds(robot: Robot) -> np.ndarray:
    """Upper bound (n,) on how far a robot point moves per unit of each joint (m/rad for hinges, 1 for slides).

    For a hinge it bounds the distance from the joint's anchor to any capsule point of the bodies it moves, by
    the triangle inequality along the body tree, so it holds in every configuration: a body's origin is within
    ``|body_pos|`` of where its parent puts it, moved by at most twice each anchor's offset by its rotating joints
    (a rotation about an anchor a moves the origin by at most 2|a|) and by each slide's largest travel from its
    reference position.
    """
    key = "lever_bounds"
    if key in robot._cache:
        return robot._cache[key]
    m = robot.model
    index = {int(j): k for k, j in enumerate(robot.joint_ids)}
    # shift[j]: how far joint j can move the origin of its body from where the parent and the body's other joints
    # put it.
    shift = np.zeros(m.njnt)
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
            k, ref = index.get(j), m.qpos0[m.jnt_qposadr[j]]
            travel = max(abs(robot.upper[k] - ref), abs(robot.lower[k] - ref)) if k is not None else np.inf
            shift[j] = travel if np.isfinite(travel) else 10.0
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE or m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            shift[j] = 2.0 * np.linalg.norm(m.jnt_pos[j])
    body_shift = np.bincount(m.jnt_bodyid, weights=shift, minlength=m.nbody)
    # reach[b]: bound on the distance from body b's origin to any capsule point of b or its descendants.
    reach = np.zeros(m.nbody)
    for c in range(robot.ncapsule):
        b = robot.capsule_body[c]
        ext = max(np.linalg.norm(robot.capsule_p0[c]), np.linalg.norm(robot.capsule_p1[c])) + robot.capsule_radius[c]
        reach[b] = max(reach[b], ext)
    for b in range(m.nbody - 1, 0, -1):   # children come after parents
        p = int(m.body_parentid[b])
        reach[p] = max(reach[p], np.linalg.norm(m.body_pos[b]) + body_shift[b] + reach[b])
    out = np.ones(robot.n)
    for k, j in enumerate(robot.joint_ids):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            b = m.jnt_bodyid[j]             # the body's origin: |a| from the anchor, moved by its other joints
            out[k] = np.linalg.norm(m.jnt_pos[j]) + body_shift[b] - shift[j] + reach[b]
    robot._cache[key] = out
    return out


def densify(robot: Robot, trajectory: np.ndarray, max_step: float,
            limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (N, n) such that no robot point moves more than ``max_step`` between neighbours.

    Returns them and, for each, the index of the waypoint that starts its segment. With ``limit``, an InputError
    instead of more than ``limit`` configurations, raised before any is built.
    """
    lever = lever_bounds(robot)
    dq = np.diff(trajectory, axis=0)
    motion = np.abs(dq) @ lever
    steps = np.maximum(1, np.ceil(motion / max_step)).astype(np.int64)
    if limit is not None and int(steps.sum()) + 1 > limit:
        raise InputError(f"the trajectory densifies to {int(steps.sum()) + 1} configurations (limit {limit}); is it "
                         "far longer than intended?")
    seg = np.repeat(np.arange(len(dq)), steps)
    offset = np.arange(len(seg)) - np.repeat(np.cumsum(steps) - steps, steps)
    s = (offset / np.repeat(steps, steps))[:, None]
    configs = trajectory[seg] + s * dq[seg]
    configs = np.vstack([configs, trajectory[-1:]])
    return configs, np.append(seg, len(dq) - 1)


@dataclass
class _ValidationModel:
    model: mujoco.MjModel
    robot_geom: np.ndarray      # (ngeom,) bool
    self_pair: dict             # frozenset(g1, g2) -> True for the explicit self pairs
    # device -> the model on that device (MuJoCo-Warp), made once and freed with the scene that caches this object
    device_models: dict = field(default_factory=dict)


_DSBL, _ENBL = mujoco.mjtDisableBit, mujoco.mjtEnableBit


def validation_model(scene: Scene, margin: float) -> _ValidationModel:
    """The scene's MJCF with rewritten filters, explicit self pairs and margins (cached per scene and margin)."""
    key = f"validation_model:{margin}"
    if key in scene._cache:
        return scene._cache[key]
    robot = scene.robot
    spec = scene.spec()
    # The check collides every pair it is given, whatever the robot's file sets for its own simulation: contacts or
    # constraints disabled, margins overridden, sleeping bodies or a small arena would each hide contacts.
    spec.option.disableflags &= ~int(_DSBL.mjDSBL_CONTACT | _DSBL.mjDSBL_CONSTRAINT)
    spec.option.enableflags &= ~int(_ENBL.mjENBL_OVERRIDE | _ENBL.mjENBL_SLEEP)
    spec.memory = spec.nconmax = spec.njmax = -1
    # A <contact><exclude> of the robot's file filters body pairs: one with the world body would hide every
    # obstacle (a world geom) from that link. Robot-robot contacts go only through the explicit self pairs below
    # (the planner's list, which already leaves the excluded pairs out), so no exclude is needed here.
    for e in list(spec.excludes):
        spec.delete(e)
    robot_names = {robot.model.geom(int(g)).name for g in robot.capsule_geom}
    for g in spec.geoms:
        if g.contype == 0 and g.conaffinity == 0:
            continue
        g.margin = margin
        g.gap = 0.0
        if g.name in robot_names:
            g.contype, g.conaffinity = _ROBOT_CONTYPE, _ROBOT_CONAFFINITY
        else:
            g.contype, g.conaffinity = _ENV_CONTYPE, _ENV_CONAFFINITY
    pairs = {frozenset((int(robot.capsule_geom[a]), int(robot.capsule_geom[b]))) for a, b in robot.self_pairs}
    for pr in sorted(tuple(sorted(p)) for p in pairs):
        p = spec.add_pair()
        p.geomname1 = robot.model.geom(pr[0]).name
        p.geomname2 = robot.model.geom(pr[1]).name
        p.margin = margin
        p.gap = 0.0
    # MuJoCo never collides two static geoms, so robot geoms welded to the world (a base) would miss the world's
    # obstacles: they get explicit pairs with every environment geom.
    base = robot.model.body_weldid[robot.model.geom_bodyid[robot.capsule_geom]] == 0
    env_names = [g.name for g in spec.geoms if g.name not in robot_names and (g.contype or g.conaffinity)]
    for gid in sorted(set(robot.capsule_geom[base].tolist())):
        for env_name in env_names:
            p = spec.add_pair()
            p.geomname1 = robot.model.geom(gid).name
            p.geomname2 = env_name
            p.margin = margin
            p.gap = 0.0
    model = spec.compile()
    names = [model.geom(g).name for g in range(model.ngeom)]
    robot_geom = np.array([n in robot_names for n in names])
    self_pairs = {frozenset((names.index(robot.model.geom(a).name), names.index(robot.model.geom(b).name)))
                  for a, b in (tuple(p) for p in pairs)}
    out = _ValidationModel(model, robot_geom, self_pairs)
    scene._cache[key] = out
    return out


def _check_trajectory(robot: Robot, trajectory) -> tuple[np.ndarray, np.ndarray | None]:
    """The positions (T, n) in the robot's order, and the time stamps (T,) of a ``Trajectory`` (None for an array)."""
    time = None
    if isinstance(trajectory, Trajectory):   # as load_trajectory returns it: its positions, in the robot's order
        t = trajectory                       # built in memory, it gets the checks that a loaded one had
        t = checked_trajectory("the trajectory", t.joint_names, t.time, t.positions, t.task, t.seed, t.scene_hash,
                               t.timing)
        time = t.time
        trajectory = in_robot_order(t, robot).positions
    traj = check_q(robot, trajectory, "trajectory")
    if traj.ndim != 2 or traj.shape[0] < 2:
        raise InputError(f"a trajectory has shape (T >= 2, {robot.n}); got {traj.shape}")
    return traj, time


# Pairs that MuJoCo (and MuJoCo-Warp) collide with closed-form primitives; the rest go through the general
# convex path, whose margin contacts are approximate (measured: up to 3.4 cm off for capsule-mesh, with verdicts
# flipped, and 4 mm for capsule-cylinder), so those distances are recomputed with mj_geomDistance.
_G = mujoco.mjtGeom
_ANALYTIC_PAIRS = [
    (_G.mjGEOM_SPHERE, _G.mjGEOM_SPHERE), (_G.mjGEOM_SPHERE, _G.mjGEOM_CAPSULE), (_G.mjGEOM_SPHERE, _G.mjGEOM_CYLINDER),
    (_G.mjGEOM_SPHERE, _G.mjGEOM_BOX), (_G.mjGEOM_CAPSULE, _G.mjGEOM_CAPSULE), (_G.mjGEOM_CAPSULE, _G.mjGEOM_BOX)]
# analytic[type1, type2]: a table, since the contacts to sort out number in the millions for a large batch.
_ANALYTIC = np.zeros((int(_G.mjNGEOMTYPES), int(_G.mjNGEOMTYPES)), bool)
for _a, _b in _ANALYTIC_PAIRS:
    _ANALYTIC[int(_a), int(_b)] = _ANALYTIC[int(_b), int(_a)] = True


def _needs_refinement(model: mujoco.MjModel, geom: np.ndarray) -> np.ndarray:
    t1, t2 = model.geom_type[geom[:, 0]], model.geom_type[geom[:, 1]]
    plane = int(_G.mjGEOM_PLANE)   # an int: NumPy compares with MuJoCo's enum object element by element, slowly
    return ~((t1 == plane) | (t2 == plane) | _ANALYTIC[t1, t2])


def _refine(vm: _ValidationModel, qpos: np.ndarray, world: np.ndarray, geom: np.ndarray, dist: np.ndarray,
            margin: float) -> np.ndarray:
    """Exact distances (mj_geomDistance) for the contacts of convex-path pairs."""
    idx = np.flatnonzero(_needs_refinement(vm.model, geom)) if len(geom) else np.zeros(0, int)
    if not len(idx):
        return dist
    dist = dist.copy()
    m = vm.model
    d = mujoco.MjData(m)
    last = -1
    for k in idx[np.argsort(world[idx], kind="stable")]:
        if world[k] != last:
            d.qpos[:] = qpos[world[k]]
            mujoco.mj_kinematics(m, d)
            last = world[k]
        dist[k] = mujoco.mj_geomDistance(m, d, int(geom[k, 0]), int(geom[k, 1]), margin, None)
    return dist


class CutShort(CampError):
    """The exact check stopped at its deadline before it had checked everything: no verdict, never a success."""


CLOCK_EVERY = 2048   # configurations between two readings of the clock on the CPU (a MuJoCo-Warp chunk on CUDA)


def _past(deadline: float | None) -> bool:
    import time

    return deadline is not None and time.perf_counter() > deadline


def _contacts_cpu(vm: _ValidationModel, qpos: np.ndarray, deadline: float | None = None):
    """Every contact within the margin, over configurations: (world (K,), geom pairs (K, 2), distance (K,))."""
    m = vm.model
    d = mujoco.MjData(m)
    full = d.warning[mujoco.mjtWarning.mjWARN_CONTACTFULL]
    worlds, geoms, dists = [], [], []
    for i in range(len(qpos)):
        if i % CLOCK_EVERY == 0 and _past(deadline):
            raise CutShort(f"the exact check stopped at its deadline after {i} of {len(qpos)} configurations")
        d.qpos[:] = qpos[i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if full.number:                        # MuJoCo dropped the contacts beyond its arena
            raise CampError(f"exact check: more contacts within the margin at one configuration than MuJoCo's "
                            f"arena holds ({d.ncon} kept, {m.narena} bytes); is the margin far larger than "
                            f"intended, or an obstacle overlapping the robot everywhere?")
        if d.ncon:
            worlds.append(np.full(d.ncon, i))
            geoms.append(d.contact.geom[: d.ncon].copy())
            dists.append(d.contact.dist[: d.ncon].copy())
    if not worlds:
        return np.zeros(0, int), np.zeros((0, 2), int), np.zeros(0)
    return np.concatenate(worlds), np.concatenate(geoms), np.concatenate(dists)


def _contacts_warp(vm: _ValidationModel, qpos: np.ndarray, device: str, chunk: int = 32768,
                   deadline: float | None = None):
    """The same contacts as ``_contacts_cpu``, with every configuration a world of one MuJoCo-Warp batch."""
    import mujoco_warp as mjw
    import warp as wp

    m = vm.model
    worlds, geoms, dists = [], [], []
    with wp.ScopedDevice(device):
        if device not in vm.device_models:
            vm.device_models[device] = mjw.put_model(m)
        mw = vm.device_models[device]
        per_world = 8
        for start in range(0, len(qpos), chunk):
            if _past(deadline):
                raise CutShort(f"the exact check stopped at its deadline after {start} of {len(qpos)} "
                               f"configurations")
            q = qpos[start: start + chunk]
            nw = len(q)
            while True:
                d = mjw.make_data(m, nworld=nw, naconmax=per_world * nw, njmax=1)
                d.qpos.assign(q.astype(np.float32))
                mjw.kinematics(mw, d)
                mjw.collision(mw, d)
                nacon = int(d.nacon.numpy()[0])
                # The broadphase's candidate pairs share the contact pool's size, and MuJoCo-Warp drops the pairs
                # beyond it without a word (so a deep penetration can go unseen): both counts must fit.
                needed = max(nacon, int(d.ncollision.numpy()[0]))
                if needed <= per_world * nw:
                    break
                per_world = max(2 * per_world, -(-needed // nw) + 1)   # grow the pool and redo this chunk
            worlds.append(d.contact.worldid.numpy()[:nacon] + start)
            geoms.append(d.contact.geom.numpy()[:nacon])
            dists.append(d.contact.dist.numpy()[:nacon].astype(float))
    return np.concatenate(worlds), np.concatenate(geoms), np.concatenate(dists)


def _per_configuration(vm: _ValidationModel, qpos: np.ndarray, device: str, margin: float,
                       backend: str | None = None, deadline: float | None = None):
    """Per configuration: min env distance, min self distance and the geom pair of each (-1 where none).

    ``backend`` defaults to plain MuJoCo on the CPU and MuJoCo-Warp on CUDA; "mujoco_warp" on ``"cpu"`` runs
    MuJoCo-Warp on Warp's CPU device (how the tests check that path without a GPU).
    """
    if (backend or ("mujoco" if device == "cpu" else "mujoco_warp")) == "mujoco":
        world, geom, dist = _contacts_cpu(vm, qpos, deadline)
    else:
        world, geom, dist = _contacts_warp(vm, qpos, device, deadline=deadline)
    dist = _refine(vm, qpos, world, geom, dist, margin)
    n = len(qpos)
    env, own = np.full(n, np.inf), np.full(n, np.inf)
    pair_env, pair_self = np.full((n, 2), -1), np.full((n, 2), -1)
    is_self = vm.robot_geom[geom[:, 0]] & vm.robot_geom[geom[:, 1]] if len(geom) else np.zeros(0, bool)
    for mask, best, pairs in ((~is_self, env, pair_env), (is_self, own, pair_self)):
        if not mask.any():
            continue
        dd, gg, ww = dist[mask], geom[mask], world[mask]
        order = np.lexsort((dd, ww))
        ww, dd, gg = ww[order], dd[order], gg[order]
        first = np.r_[True, ww[1:] != ww[:-1]]
        best[ww[first]] = dd[first]
        pairs[ww[first]] = gg[first]
    return env, own, pair_env, pair_self


def measure(scene: Scene, q, options: ValidationOptions | None = None, device: str | None = None):
    """Exact distances for configurations q (N, n): (environment (N,), self (N,)), each capped at the margin."""
    options = checks.settings("options", options, ValidationOptions)
    q = check_q(scene.robot, q).reshape(-1, scene.robot.n)
    vm = validation_model(scene, options.margin)
    qpos = qpos_from_q(scene.robot, q)
    device = resolve_device(device)
    env, own, _, _ = _per_configuration(vm, qpos, device, options.margin, _backend(options.backend, device))
    return np.minimum(env, options.margin), np.minimum(own, options.margin)


def validate_batch(items: Sequence[tuple[Scene, np.ndarray]], options: ValidationOptions | None = None,
                   device: str | None = None, deadline: float | None = None) -> list[ValidationReport]:
    """Validates many (scene, trajectory) pairs; on CUDA all configurations of a scene go in one batch.

    Args:
        items: pairs of a scene and a trajectory (T, n) for that scene's robot, or a ``Trajectory`` (as
            ``load_trajectory`` returns; its columns are matched to the robot's joints by name, and its time stamps
            are checked against the velocity limits unless ``options.duration`` retimes it).
        options: densification, clearance, margin, duration and goal tolerance.
        device: ``None`` (CUDA if available), ``"cpu"`` (plain MuJoCo) or a CUDA device (MuJoCo-Warp).
        deadline: a ``time.perf_counter()`` value: the check raises ``CutShort`` (no reports) once it has passed,
            reading the clock every CLOCK_EVERY configurations on the CPU and every chunk on CUDA.
    """
    options = checks.settings("options", options, ValidationOptions)
    device = resolve_device(device)
    prepared = []
    if isinstance(items, (str, bytes, Scene)) or not hasattr(items, "__iter__"):
        raise InputError(f"validate_batch takes a list of (scene, trajectory) pairs; got {type(items).__name__}")
    for i, item in enumerate(items):
        if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], Scene)):
            raise InputError(f"items[{i}] is not a (Scene, trajectory) pair; got {type(item).__name__}")
        scene, trajectory = item
        traj, time = _check_trajectory(scene.robot, trajectory)
        limits = _limits(scene.robot, traj, time, options)
        if limits.unchecked is None:
            configs, seg = densify(scene.robot, traj, options.max_step, options.max_configurations)
        else:   # refused before densifying: its verdict is already INVALID
            configs, seg = None, None
        prepared.append((scene, traj, limits, configs, seg))
    # Group by scene object: one model, one batch.
    groups: dict[int, list[int]] = {}
    for i, (scene, _traj, _limits_, configs, _seg) in enumerate(prepared):
        if configs is not None:
            groups.setdefault(id(scene), []).append(i)
    backend = _backend(options.backend, device)
    jobs = []
    for idx in groups.values():
        scene = prepared[idx[0]][0]
        jobs.append((validation_model(scene, options.margin),
                     np.vstack([qpos_from_q(scene.robot, prepared[i][3]) for i in idx])))
    outs = _measure_all(jobs, device, options.margin, backend, deadline)
    measured: dict[int, tuple] = {}
    for (vm, _), idx, out in zip(jobs, groups.values(), outs):
        bounds = np.cumsum([0] + [len(prepared[i][3]) for i in idx])
        for k, i in enumerate(idx):
            measured[i] = (vm,) + tuple(a[bounds[k]: bounds[k + 1]] for a in out)
    return [_report(prepared[i], measured.get(i), options, backend) for i in range(len(prepared))]


def _backend(name: str, device: str) -> str:
    """The exact check's backend for ``ValidationOptions.backend`` on ``device``. "auto" is plain MuJoCo
    everywhere: over the worker processes it checked more configurations per second than MuJoCo-Warp on the GPU
    (benchmarks/NOTES.md, "The exact check"), and it is the reference MuJoCo-Warp is tested against."""
    return "mujoco" if name == "auto" else name


CHUNK_MIN = 1024   # configurations: the smallest share of the exact check that goes to a worker process


def checks_in_workers(options: ValidationOptions, device: str) -> bool:
    """Whether ``validate_batch`` runs its checks in the worker processes (plain MuJoCo with the pool running),
    leaving the device and this process's thread free."""
    from camp_warp import workers

    return _backend(options.backend, device) == "mujoco" and max(workers.pool_sizes(), default=0) > 1


def _measure_all(jobs: list[tuple[_ValidationModel, np.ndarray]], device: str, margin: float, backend: str,
                 deadline: float | None) -> list[tuple]:
    """``_per_configuration`` of every (model, qpos) job. Plain MuJoCo runs over the worker processes when their
    pool is running (chunks of at least CHUNK_MIN configurations, about four per worker; each configuration's check
    is independent, so the chunks' results are those of one call), else in this process; MuJoCo-Warp runs job by
    job on the device."""
    from camp_warp import workers

    nproc = max(workers.pool_sizes(), default=0)
    total = sum(len(q) for _, q in jobs)
    if backend != "mujoco" or nproc <= 1 or total < 2 * CHUNK_MIN:
        return [_per_configuration(vm, q, device, margin, backend, deadline) for vm, q in jobs]
    import time

    size = max(CHUNK_MIN, -(-total // (4 * nproc)))
    left = None if deadline is None else deadline - time.perf_counter()
    chunks, owner = [], []
    for k, (vm, q) in enumerate(jobs):
        for start in range(0, len(q), size):
            chunks.append((vm.model, vm.robot_geom, q[start: start + size], margin, left))
            owner.append(k)
    parts = workers.run(nproc, _chunk_worker, chunks)
    out = []
    for k in range(len(jobs)):
        mine = [p for p, o in zip(parts, owner) if o == k]
        out.append(tuple(np.concatenate([p[i] for p in mine]) for i in range(4)))
    return out


def _chunk_worker(args) -> tuple:
    """In a worker process: plain MuJoCo's ``_per_configuration`` of one chunk (``left``: seconds to the caller's
    deadline when it was sent, or None)."""
    import time

    model, robot_geom, qpos, margin, left = args
    deadline = None if left is None else time.perf_counter() + left
    return _per_configuration(_ValidationModel(model, robot_geom, {}), qpos, "cpu", margin, "mujoco", deadline)


@dataclass(frozen=True)
class _Limits:
    joint_ok: bool
    velocity_ok: bool | None
    violation: str | None    # the first limit the trajectory breaks, in words
    unchecked: str | None    # why the collision check does not run (None: it runs)


def _limits(robot: Robot, traj: np.ndarray, time: np.ndarray | None, options: ValidationOptions) -> _Limits:
    """The joint and velocity limits, checked before anything is densified. A step longer than its joint's whole
    range, a waypoint farther outside its joint's range than the range is wide, or a step faster than its velocity
    limit, makes the trajectory invalid whatever it touches: it is not densified (a 1000 rad jump, or a walk to
    1000 rad in small steps, would be hundreds of thousands of configurations) and its collisions are not checked.
    Every other trajectory, one that leaves its joint range by less than the range's width included, is densified
    and checked."""
    names = robot.joint_names
    low, high = traj < robot.lower - 1e-9, traj > robot.upper + 1e-9
    joint_ok = not bool(low.any() or high.any())
    violation = None
    if not joint_ok:
        k, j = np.argwhere(low | high)[0]
        bound = robot.lower[j] if low[k, j] else robot.upper[j]
        violation = (f"joint {names[j]!r} at waypoint {k} is {float(traj[k, j]):.6g}, past its "
                     f"{'lower' if low[k, j] else 'upper'} limit {float(bound):.6g}")
    step = np.abs(np.diff(traj, axis=0))                          # (T - 1, n)
    span = robot.upper - robot.lower
    unchecked = None
    too_long = step > span + 2e-9                                 # the 1e-9 either side that the joint check allows
    if too_long.any():
        k, j = np.argwhere(too_long)[0]
        unchecked = (f"joint {names[j]!r} steps {float(step[k, j]):.6g} between waypoints {k} and {k + 1}, more "
                     f"than its whole range {float(span[j]):.6g}")
    too_far = (traj < robot.lower - span) | (traj > robot.upper + span)
    if unchecked is None and too_far.any():
        k, j = np.argwhere(too_far)[0]
        unchecked = (f"joint {names[j]!r} at waypoint {k} is {float(traj[k, j]):.6g}, farther outside its range "
                     f"[{float(robot.lower[j]):.6g}, {float(robot.upper[j]):.6g}] than the range is wide "
                     f"({float(span[j]):.6g})")
    velocity_ok = None
    if options.duration is not None or time is not None:   # a given duration retimes the waypoints uniformly
        dt = np.diff(time) if options.duration is None else np.full(len(traj) - 1, options.duration / (len(traj) - 1))
        speed = step / dt[:, None]
        over = speed > robot.velocity_limit + 1e-9
        velocity_ok = not bool(over.any())
        if not velocity_ok:
            k, j = np.argwhere(over)[0]
            fast = (f"joint {names[j]!r} moves at {float(speed[k, j]):.6g} between waypoints {k} and {k + 1}, over "
                    f"its velocity limit {float(robot.velocity_limit[j]):.6g}")
            violation = violation or fast
            unchecked = unchecked or fast
    violation = violation or unchecked
    return _Limits(joint_ok, velocity_ok, violation, unchecked)


def _report(prep, meas, options: ValidationOptions, backend: str) -> ValidationReport:
    scene, traj, limits, configs, seg = prep
    robot = scene.robot
    reaches = bool(np.all(np.abs(traj[0] - scene.q_start) <= options.goal_tolerance)
                   and np.all(np.abs(traj[-1] - scene.q_goal) <= options.goal_tolerance))
    common = dict(within_limits=limits.joint_ok and limits.velocity_ok is not False,
                  joint_limits_ok=limits.joint_ok, velocity_ok=limits.velocity_ok, reaches_goal=reaches,
                  backend=backend, limit_violation=limits.violation, unchecked_links=robot.unchecked_links)
    if meas is None:   # refused before densifying
        nan = float("nan")
        return ValidationReport(
            env_collision_free=None, self_collision_free=None, collision_free=None, min_distance=nan,
            min_env_distance=nan, min_self_distance=nan, first_bad_index=None, first_bad_waypoint=None,
            first_bad_geoms=None, n_checked=0, collision_unchecked=limits.unchecked, **common)
    vm, env, own, pair_env, pair_self = meas
    env_bad = env <= options.clearance
    self_bad = own <= options.clearance
    bad = env_bad | self_bad
    first = int(np.argmax(bad)) if bad.any() else None
    geoms = None
    if first is not None:
        pair = pair_env[first] if env_bad[first] else pair_self[first]
        geoms = (vm.model.geom(int(pair[0])).name, vm.model.geom(int(pair[1])).name)
    min_env = float(min(np.min(env), options.margin))
    min_self = float(min(np.min(own), options.margin))
    return ValidationReport(
        env_collision_free=not bool(env_bad.any()),
        self_collision_free=not bool(self_bad.any()),
        collision_free=not bool(bad.any()),
        min_distance=min(min_env, min_self),
        min_env_distance=min_env,
        min_self_distance=min_self,
        first_bad_index=first,
        first_bad_waypoint=int(seg[first]) if first is not None else None,
        first_bad_geoms=geoms,
        n_checked=len(configs),
        **common,
    )


def validate(scene: Scene, trajectory, options: ValidationOptions | None = None,
             device: str | None = None) -> ValidationReport:
    """Checks one trajectory (T, n) exactly; see ``validate_batch``. Collisions are reported, never raised."""
    if not isinstance(scene, Scene):
        raise InputError(f"validate takes a Scene and a trajectory; got a {type(scene).__name__} for the scene")
    return validate_batch([(scene, trajectory)], options, device)[0]
