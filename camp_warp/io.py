"""Host-to-device conversion, in one place: robots and obstacle sets become Warp arrays on a device.

Inputs are checked here, before anything is launched, and rejected with a ``CampError`` that says what was found.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import warp as wp

from camp_warp.device import resolve_device
from camp_warp.errors import InputError
from camp_warp import checks
from camp_warp.obstacles import OBSTACLE_TYPES, Obstacle, check_obstacle
from camp_warp.types import Robot, Scene


def wquat(q_mj: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) to Warp (x, y, z, w)."""
    q = np.asarray(q_mj, float).reshape(-1, 4)
    return np.ascontiguousarray(q[:, [1, 2, 3, 0]], dtype=np.float32)


@dataclass
class RobotArrays:
    """The robot's kinematic tree and capsule model on one device."""

    device: str
    n: int
    nbody: int
    # Model: body tree
    body_parent: wp.array     # (nbody,)
    body_pos: wp.array        # (nbody,) vec3
    body_quat: wp.array       # (nbody,) quat (x, y, z, w)
    body_jntadr: wp.array     # (nbody,) first entry in the jnt_* arrays
    body_jntnum: wp.array     # (nbody,) number of group joints on the body
    jnt_type: wp.array        # (njnt,) mjtJoint
    jnt_qidx: wp.array        # (njnt,) index of the joint in q
    jnt_pos: wp.array         # (njnt,) vec3 anchor in the body frame
    jnt_axis: wp.array        # (njnt,) vec3 axis in the body frame
    jnt_qpos0: wp.array       # (njnt,) reference position
    q_type: wp.array          # (n,) mjtJoint of each q entry
    body_dofs: wp.array       # (nbody, n) uint8
    # Model: capsules
    capsule_body: wp.array    # (ncapsule,)
    capsule_p0: wp.array      # (ncapsule,) vec3
    capsule_p1: wp.array      # (ncapsule,) vec3
    capsule_radius: wp.array  # (ncapsule,)
    pairs: wp.array           # (npair,) vec2i


def put_robot(robot: Robot, device: str | None = None) -> RobotArrays:
    """The robot's arrays on ``device`` (cached on the robot per device)."""
    device = resolve_device(device)
    key = f"arrays:{device}"
    if key in robot._cache:
        return robot._cache[key]
    m = robot.model
    qidx_of_joint = {int(j): k for k, j in enumerate(robot.joint_ids)}
    jadr, jnum, jtype, jq, jpos, jaxis, jq0 = [], [], [], [], [], [], []
    for b in range(m.nbody):
        jadr.append(len(jtype))
        js = [j for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]) if j in qidx_of_joint]
        for j in js:
            jtype.append(int(m.jnt_type[j]))
            jq.append(qidx_of_joint[j])
            jpos.append(m.jnt_pos[j])
            jaxis.append(m.jnt_axis[j])
            jq0.append(m.qpos0[m.jnt_qposadr[j]])
        jnum.append(len(js))

    def arr(x, dtype):
        return wp.array(np.asarray(x), dtype=dtype, device=device)

    out = RobotArrays(
        device=device,
        n=robot.n,
        nbody=m.nbody,
        body_parent=arr(m.body_parentid.astype(np.int32), int),
        body_pos=arr(m.body_pos.astype(np.float32), wp.vec3),
        body_quat=arr(wquat(m.body_quat), wp.quat),
        body_jntadr=arr(np.array(jadr, np.int32), int),
        body_jntnum=arr(np.array(jnum, np.int32), int),
        jnt_type=arr(np.array(jtype, np.int32), int),
        jnt_qidx=arr(np.array(jq, np.int32), int),
        jnt_pos=arr(np.array(jpos, np.float32).reshape(-1, 3), wp.vec3),
        jnt_axis=arr(np.array(jaxis, np.float32).reshape(-1, 3), wp.vec3),
        jnt_qpos0=arr(np.array(jq0, np.float32), float),
        q_type=arr(m.jnt_type[robot.joint_ids].astype(np.int32), int),
        body_dofs=arr(robot.body_dofs.astype(np.uint8), wp.uint8),
        capsule_body=arr(robot.capsule_body.astype(np.int32), int),
        capsule_p0=arr(robot.capsule_p0.astype(np.float32), wp.vec3),
        capsule_p1=arr(robot.capsule_p1.astype(np.float32), wp.vec3),
        capsule_radius=arr(robot.capsule_radius.astype(np.float32), float),
        pairs=arr(robot.self_pairs.astype(np.int32).reshape(-1, 2), wp.vec2i),
    )
    robot._cache[key] = out
    return out


@dataclass
class ObstacleArrays:
    """Obstacles of several scenes, packed: scene s owns entries ``start[s]:start[s+1]``."""

    device: str
    nscene: int
    start: wp.array   # (nscene + 1,)
    type: wp.array    # (nobs,)
    pos: wp.array     # (nobs,) vec3
    quat: wp.array    # (nobs,) quat (x, y, z, w)
    size: wp.array    # (nobs,) vec3
    plane_start: wp.array  # (nobs + 1,) mesh obstacle o owns planes plane_start[o]:plane_start[o+1]
    planes: wp.array       # (nplane,) vec4 (n, d): n . x <= d inside, local frame
    radius: wp.array       # (nobs,) every point of obstacle o lies within radius[o] of pos[o] (planes: 1e10)


def check_scene(scene: Scene) -> None:
    """Rejects a scene whose task, seed or obstacles are not what a plan, a scene file and a trajectory file record:
    a non-empty task name, a seed >= 0 and a tuple (or list) of valid obstacles (``check_obstacle``)."""
    if not isinstance(scene, Scene):
        raise InputError(f"expected a Scene; got {type(scene).__name__}")
    if not isinstance(scene.task, str) or not scene.task:
        raise InputError(f"a scene's task must be a non-empty string; got {scene.task!r}")
    checks.seed(scene.seed, f"{scene.task}: the scene's seed")
    if not isinstance(scene.obstacles, (tuple, list)) or not all(isinstance(o, Obstacle) for o in scene.obstacles):
        got = (f"{type(scene.obstacles).__name__} of {sorted({type(o).__name__ for o in scene.obstacles})}"
               if isinstance(scene.obstacles, (list, tuple)) else type(scene.obstacles).__name__)
        raise InputError(f"{scene.task} seed {scene.seed}: obstacles must be a tuple (or list) of Obstacle; got {got}")
    for o in scene.obstacles:
        check_obstacle(o)


def put_obstacles(obstacle_sets: Sequence[Sequence[Obstacle]], device: str | None = None) -> ObstacleArrays:
    """Packs the obstacles of several scenes into one set of arrays."""
    device = resolve_device(device)
    start, types, pos, quat, size, radius = [0], [], [], [], [], []
    plane_start, planes = [0], []
    for obstacles in obstacle_sets:
        for o in obstacles:
            mesh = check_obstacle(o)
            if mesh is not None:
                planes.extend(mesh)
            plane_start.append(len(planes))
            types.append(OBSTACLE_TYPES.index(o.type))
            pos.append(o.pos)
            q = np.asarray(o.quat, float)
            quat.append(q / np.linalg.norm(q))
            size.append(o.size)
            radius.append(bounding_radius(o))
        start.append(len(types))
    n = len(types)
    return ObstacleArrays(
        device=device,
        nscene=len(obstacle_sets),
        start=wp.array(np.array(start, np.int32), dtype=int, device=device),
        type=wp.array(np.array(types, np.int32).reshape(n), dtype=int, device=device),
        pos=wp.array(np.array(pos, np.float32).reshape(n, 3), dtype=wp.vec3, device=device),
        quat=wp.array(wquat(np.array(quat).reshape(n, 4)), dtype=wp.quat, device=device),
        size=wp.array(np.array(size, np.float32).reshape(n, 3), dtype=wp.vec3, device=device),
        plane_start=wp.array(np.array(plane_start, np.int32), dtype=int, device=device),
        planes=wp.array(np.array(planes, np.float32).reshape(-1, 4), dtype=wp.vec4, device=device),
        radius=wp.array(np.array(radius, np.float32).reshape(n), dtype=float, device=device),
    )


def bounding_radius(o: Obstacle) -> float:
    """[m] a radius about the obstacle's origin that holds all of it (1e10 for a plane), rounded up a little so that
    the float32 copy bounds it too."""
    s = np.abs(np.asarray(o.size, float))
    if o.type == "plane":
        return 1e10
    r = {"box": lambda: np.linalg.norm(s), "sphere": lambda: s[0], "capsule": lambda: s[0] + s[1],
         "cylinder": lambda: np.hypot(s[0], s[1]),
         "mesh": lambda: np.linalg.norm(np.asarray(o.vertices, float), axis=1).max()}[o.type]()
    return float(r) * (1 + 1e-5) + 1e-6


def check_q(robot: Robot, q, name: str = "q") -> np.ndarray:
    """Validates a configuration array (..., n): real numbers, shape and finiteness. Returns it as float64."""
    try:
        raw = np.asarray(q)
        complex_ = np.iscomplexobj(raw)   # NumPy would drop the imaginary part with only a warning
        a = None if complex_ else np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be a numeric array of shape (..., {robot.n}): {e}") from e
    if complex_:
        raise InputError(f"{name} must hold real numbers (joint positions); got complex values (dtype {raw.dtype})")
    if a.ndim == 0 or a.shape[-1] != robot.n:
        raise InputError(
            f"{name} has shape {a.shape}; expected (..., {robot.n}) for this robot's {robot.n} joints "
            f"({robot.n_arm} arm + {robot.n_hand} hand)"
        )
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a.reshape(-1, robot.n)))[0]
        raise InputError(f"{name} holds a non-finite value (first at row {bad[0]}, joint "
                         f"{robot.joint_names[bad[1]]!r})")
    return a
