"""Batched forward kinematics and capsule distances: launches of the Warp kernels, NumPy in and out.

Every function takes configurations of any batch shape (..., n) and runs one launch per kernel over the whole
batch. ``world_distance_batch`` covers several scenes at once (scenes x candidates x waypoints in one launch).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import warp as wp

from camp_warp.device import LAUNCHES, Replay, launch, resolve_device
from camp_warp.errors import InputError
from camp_warp.io import ObstacleArrays, RobotArrays, check_q, put_obstacles, put_robot
from camp_warp.kernels import distance as kd
from camp_warp.kernels import fk as kfk
from camp_warp.types import Robot, Scene


@dataclass
class Kinematics:
    """Device results of forward kinematics for B configurations."""

    xpos: wp.array     # (B, nbody) vec3 body positions
    xquat: wp.array    # (B, nbody) quat (x, y, z, w) body orientations
    janchor: wp.array  # (B, n) vec3 world anchor of each q entry's joint
    jaxis: wp.array    # (B, n) vec3 world axis of each q entry's joint
    p0: wp.array       # (B, ncapsule) vec3 world capsule endpoints
    p1: wp.array       # (B, ncapsule) vec3


def forward_kinematics_device(ra: RobotArrays, q: wp.array, ncapsule: int) -> Kinematics:
    """FK on device arrays: q (B, n) float32 -> ``Kinematics``."""
    return _forward_kinematics(ra, q, ncapsule, False)[0]


def forward_kinematics_recorded(ra: RobotArrays, q: wp.array, ncapsule: int) -> tuple[Kinematics, list]:
    """The arrays of ``forward_kinematics_device`` and its two launches, recorded (``wp.Launch``), not run: a
    caller that repeats the kinematics of the same rows replays them."""
    return _forward_kinematics(ra, q, ncapsule, True)


def _forward_kinematics(ra: RobotArrays, q: wp.array, ncapsule: int, record: bool) -> tuple[Kinematics, list]:
    """The arrays of ``forward_kinematics_device`` and its two launches (recorded, not run, with ``record``)."""
    nb = q.shape[0]
    dev = ra.device
    xpos = wp.empty((nb, ra.nbody), dtype=wp.vec3, device=dev)
    xquat = wp.empty((nb, ra.nbody), dtype=wp.quat, device=dev)
    janchor = wp.zeros((nb, ra.n), dtype=wp.vec3, device=dev)
    jaxis = wp.zeros((nb, ra.n), dtype=wp.vec3, device=dev)
    bodies = launch(kfk.fk_bodies_kernel,
        dim=nb,
        inputs=[ra.body_parent, ra.body_pos, ra.body_quat, ra.body_jntadr, ra.body_jntnum, ra.jnt_type,
                ra.jnt_qidx, ra.jnt_pos, ra.jnt_axis, ra.jnt_qpos0, q],
        outputs=[xpos, xquat, janchor, jaxis],
        device=dev, record=record,
    )
    p0 = wp.empty((nb, ncapsule), dtype=wp.vec3, device=dev)
    p1 = wp.empty((nb, ncapsule), dtype=wp.vec3, device=dev)
    capsules = launch(kfk.capsules_kernel, dim=(nb, ncapsule), inputs=[ra.capsule_body, ra.capsule_p0, ra.capsule_p1,
                      xpos, xquat], outputs=[p0, p1], device=dev, record=record)
    return Kinematics(xpos, xquat, janchor, jaxis, p0, p1), [bodies, capsules]


def _q_device(robot: Robot, q, device) -> tuple[wp.array, tuple[int, ...]]:
    a = check_q(robot, q)
    batch = a.shape[:-1]
    flat = np.ascontiguousarray(a.reshape(-1, robot.n), dtype=np.float32)
    return wp.array(flat, dtype=float, device=device), batch


def forward_kinematics(robot: Robot, q, device: str | None = None) -> dict[str, np.ndarray]:
    """Body, geom and capsule poses for configurations q (..., n).

    Returns a dict of NumPy arrays: ``xpos`` (..., nbody, 3), ``xquat`` (..., nbody, 4) in MuJoCo's (w, x, y, z)
    order, ``geom_xpos`` (..., ngeom, 3) and ``geom_xquat`` (..., ngeom, 4) for every geom of the model (geoms
    not on robot bodies stay at their model pose), ``capsule_p0``/``capsule_p1`` (..., ncapsule, 3).
    """
    device = resolve_device(device)
    ra = put_robot(robot, device)
    qd, batch = _q_device(robot, q, device)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    m = robot.model
    key = f"geom_frames:{device}"
    if key not in robot._cache:
        from camp_warp.io import wquat

        robot._cache[key] = (
            wp.array(m.geom_bodyid.astype(np.int32), dtype=int, device=device),
            wp.array(m.geom_pos.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(wquat(m.geom_quat), dtype=wp.quat, device=device),
        )
    gb, gp, gq = robot._cache[key]
    nb = qd.shape[0]
    gpos = wp.empty((nb, m.ngeom), dtype=wp.vec3, device=device)
    gquat = wp.empty((nb, m.ngeom), dtype=wp.quat, device=device)
    launch(kfk.frames_kernel, dim=(nb, m.ngeom), inputs=[gb, gp, gq, kin.xpos, kin.xquat],
              outputs=[gpos, gquat], device=device)

    def host(a, last):
        return a.numpy().reshape(batch + a.shape[1:2] + (last,))

    def mjq(a):
        x = a.numpy()
        return x[..., [3, 0, 1, 2]].reshape(batch + a.shape[1:2] + (4,))

    return {
        "xpos": host(kin.xpos, 3),
        "xquat": mjq(kin.xquat),
        "geom_xpos": host(gpos, 3),
        "geom_xquat": mjq(gquat),
        "capsule_p0": host(kin.p0, 3),
        "capsule_p1": host(kin.p1, 3),
    }


def site_positions(robot: Robot, q, names: Sequence[str] | None = None, device: str | None = None) -> np.ndarray:
    """World positions (..., nsite, 3) of the named robot sites (default: fingertips, then the palm)."""
    if isinstance(names, str):
        raise InputError(f"names takes a list of site names; got the string {names!r} (write [{names!r}])")
    names = list(names) if names is not None else list(robot.fingertip_sites) + [robot.palm_site]
    unknown = [n for n in names if n not in robot.sites]
    if unknown:
        raise InputError(f"unknown sites {unknown}; the robot's sites are {sorted(robot.sites)}")
    device = resolve_device(device)
    ra = put_robot(robot, device)
    qd, batch = _q_device(robot, q, device)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    sb = wp.array(np.array([robot.sites[n][0] for n in names], np.int32), dtype=int, device=device)
    sp = wp.array(np.array([robot.sites[n][1] for n in names], np.float32), dtype=wp.vec3, device=device)
    sq = wp.array(np.tile(np.array([0, 0, 0, 1], np.float32), (len(names), 1)), dtype=wp.quat, device=device)
    nb = qd.shape[0]
    pos = wp.empty((nb, len(names)), dtype=wp.vec3, device=device)
    quat = wp.empty((nb, len(names)), dtype=wp.quat, device=device)
    launch(kfk.frames_kernel, dim=(nb, len(names)), inputs=[sb, sp, sq, kin.xpos, kin.xquat],
              outputs=[pos, quat], device=device)
    return pos.numpy().reshape(batch + (len(names), 3))


def world_distance_device(ra: RobotArrays, obs: ObstacleArrays, item_scene: wp.array, kin: Kinematics,
                          ncapsule: int, grad: bool, record: bool = False, grad_below: float = np.inf,
                          exact_below: float = np.inf, exact_creases: bool = True):
    """Launch over (B, ncapsule): distances (B, ncapsule), nearest obstacle (B, ncapsule), gradient (B, ncapsule, n).
    With ``record`` the launch is recorded, not run, and returned after the three arrays. For a caller that reads
    only what lies below a margin: a distance above ``exact_below`` is only known to be above it (its nearest
    obstacle and gradient row may be another's), and the gradient rows of capsules at least ``grad_below`` away
    are left unwritten.

    ``exact_creases``: the gradient is the distance's own (True) everywhere; with False, where the closest point
    along a capsule sits on a crease of a box's or cylinder's SDF (inside it) or of a mesh's face planes, it is
    the SDF's normal there instead: a push straight out of the obstacle, which never vanishes where the exact
    gradient can (a capsule through the middle of a slab), for the steps that only push capsules out (IK, the hand
    search's repair)."""
    nb = kin.p0.shape[0]
    dev = ra.device
    dist = wp.empty((nb, ncapsule), dtype=float, device=dev)
    nearest = wp.empty((nb, ncapsule), dtype=int, device=dev)
    g = wp.empty((nb, ncapsule, ra.n) if grad else (1, 1, 1), dtype=float, device=dev)
    cmd = launch(kd.world_distance_kernel,
        dim=(nb, ncapsule),
        inputs=[ra.capsule_body, ra.capsule_radius, ra.body_dofs, ra.q_type, item_scene, obs.start, obs.type,
                obs.pos, obs.quat, obs.size, obs.plane_start, obs.planes, kin.p0, kin.p1, kin.janchor, kin.jaxis,
                int(grad), float(grad_below), float(exact_below), int(bool(exact_creases))],
        outputs=[dist, nearest, g],
        device=dev, record=record,
    )
    return (dist, nearest, g, cmd) if record else (dist, nearest, g)


def self_distance_device(ra: RobotArrays, kin: Kinematics, npair: int, grad: bool, record: bool = False,
                         pairs: wp.array | None = None, grad_below: float = np.inf):
    """Launch over (B, npair): distances (B, npair), gradient (B, npair, n); with ``record`` as above (the launch is
    None where there are no pairs). ``pairs``: the capsule pairs to measure (default: the robot's self pairs). The
    gradient rows of pairs at least ``grad_below`` apart are left unwritten, as above."""
    nb = kin.p0.shape[0]
    dev = ra.device
    dist = wp.empty((nb, npair), dtype=float, device=dev)
    g = wp.empty((nb, npair, ra.n) if grad else (1, 1, 1), dtype=float, device=dev)
    cmd = None
    if npair:
        cmd = launch(kd.self_distance_kernel,
            dim=(nb, npair),
            inputs=[ra.capsule_body, ra.capsule_radius, ra.body_dofs, ra.q_type, ra.pairs if pairs is None else pairs,
                    kin.p0, kin.p1, kin.janchor, kin.jaxis, int(grad), float(grad_below)],
            outputs=[dist, g],
            device=dev, record=record,
        )
    return (dist, g, cmd) if record else (dist, g)


class DistanceProbe:
    """Smallest-distance queries of many small batches on the CPU, for the searches' state and motion checks.

    OMPL asks for one state or one short motion at a time, and allocating the arrays and packing the arguments of
    four launches cost several times the kernels themselves. A probe keeps its arrays between calls (grown when a
    batch needs more rows) and replays the recorded launches over the first B rows. Same kernels, same inputs:
    the distances are those of ``forward_kinematics_device``, ``world_distance_device`` and
    ``self_distance_device`` bit for bit.

    Args:
        robot: the robot; ``ra`` and ``obs`` its arrays and the scenes' obstacles, on the CPU.
        capsules: measure the first this many capsules against the obstacles (default: all).
        pairs: indices of the robot's self pairs to measure (default: all).
        exact_below: obstacle distances above it are only known to be above it (``world_distance_device``), for
            a check against that margin.
    """

    def __init__(self, robot: Robot, ra: RobotArrays, obs: ObstacleArrays, capsules: int | None = None,
                 pairs: np.ndarray | None = None, capacity: int = 64, exact_below: float = np.inf):
        if ra.device != "cpu":
            raise InputError(f"DistanceProbe works on Warp's cpu device, not {ra.device!r}")
        self.ra, self.obs, self.ncapsule = ra, obs, robot.ncapsule
        self.nworld = robot.ncapsule if capsules is None else int(capsules)
        self.exact_below = float(exact_below)
        chosen = robot.self_pairs if pairs is None else robot.self_pairs[np.asarray(pairs, int)]
        self.npair = len(chosen)
        self._pairs = wp.array(np.ascontiguousarray(chosen, np.int32), dtype=wp.vec2i, device="cpu") \
            if self.npair else None
        self._allocate(capacity)

    def _allocate(self, capacity: int) -> None:
        ra = self.ra
        self.capacity, self._rows = capacity, None
        self._q = wp.zeros((capacity, ra.n), dtype=float, device="cpu")
        self._item = wp.zeros(capacity, dtype=int, device="cpu")
        kin, (bodies, capsules) = _forward_kinematics(ra, self._q, self.ncapsule, True)
        world, _, _, wcmd = world_distance_device(ra, self.obs, self._item, kin, self.nworld, False, True,
                                                  exact_below=self.exact_below)
        own, _, scmd = self_distance_device(ra, kin, self.npair, False, True, self._pairs)
        # Each launch with the trailing dimensions of its grid; the leading one is the batch.
        self._cmds = [(Replay(bodies), ()), (Replay(capsules), (self.ncapsule,)), (Replay(wcmd), (self.nworld,))]
        if scmd is not None:
            self._cmds.append((Replay(scmd), (self.npair,)))
        # On the CPU, .numpy() views the arrays' own memory: writes reach the kernels, results need no copy.
        self._q_np, self._item_np = self._q.numpy(), self._item.numpy()
        self._world_np, self._own_np = world.numpy(), own.numpy()

    def __call__(self, q: np.ndarray, scene_index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle distances (B, capsules) and self-pair distances (B, pairs) of q (B, n), per scene index
        (default 0). The arrays are views that the next call overwrites."""
        nb = len(q)
        if nb > self.capacity:
            self._allocate(max(nb, 2 * self.capacity))
        self._q_np[:nb] = q
        self._item_np[:nb] = 0 if scene_index is None else scene_index
        if nb != self._rows:
            for cmd, tail in self._cmds:
                cmd.set_dim((nb,) + tail)
            self._rows = nb
        for cmd, _ in self._cmds:
            cmd()
        LAUNCHES.add(len(self._cmds))
        return self._world_np[:nb], self._own_np[:nb]


class KinematicsProbe:
    """Forward kinematics and the obstacle and self distances with their gradients, for B configurations measured
    again and again (an IK loop).

    One FK serves all three, the arrays are kept between calls and the recorded launches replayed. Same kernels,
    same inputs: the results are those of ``kinematics_numpy``, ``world_distance(..., grad=True)`` and
    ``self_distance(..., grad=True)`` bit for bit.

    Args:
        robot: the robot.
        batch: B, the number of configurations of every call.
        scene: the obstacles to measure (none: no obstacle distances).
        exact_creases: False for the obstacle push of ``world_distance_device`` in place of the exact gradient.
    """

    def __init__(self, robot: Robot, batch: int, scene: Scene | None = None, device: str | None = None,
                 exact_creases: bool = True):
        device = resolve_device(device)
        ra = put_robot(robot, device)
        self.batch = int(batch)
        self._q = wp.zeros((self.batch, robot.n), dtype=float, device=device)
        self._kin, self._cmds = _forward_kinematics(ra, self._q, robot.ncapsule, True)
        self._replays = None
        self._world = self._own = None
        if scene is not None and scene.obstacles:
            self._item = wp.zeros(self.batch, dtype=int, device=device)
            d, _, g, cmd = world_distance_device(ra, scene_obstacles(scene, device), self._item, self._kin,
                                                 robot.ncapsule, True, True, exact_creases=exact_creases)
            self._world = (d, g)
            self._cmds.append(cmd)
        if robot.npair:
            d, g, cmd = self_distance_device(ra, self._kin, robot.npair, True, True)
            self._own = (d, g)
            self._cmds.append(cmd)

    def __call__(self, q: np.ndarray):
        """For q (B, n): the FK dict of ``kinematics_numpy``, the obstacle (distances (B, ncapsule), gradient
        (B, ncapsule, n)) or None without obstacles, and the self pairs' (distances (B, npair), gradient
        (B, npair, n)) or None without pairs. On the CPU the distance arrays view memory the next call overwrites."""
        q = np.asarray(q)
        if q.shape != tuple(self._q.shape):
            raise InputError(f"q has shape {q.shape}; this probe measures {tuple(self._q.shape)}")
        self._q.assign(np.ascontiguousarray(q, dtype=np.float32))
        if self._replays is None:
            self._replays = [Replay(cmd) for cmd in self._cmds]
        for cmd in self._replays:
            cmd()
        LAUNCHES.add(len(self._cmds))
        fk = _host_kinematics(self._kin)
        world = None if self._world is None else (self._world[0].numpy(), self._world[1].numpy())
        own = None if self._own is None else (self._own[0].numpy(), self._own[1].numpy())
        return fk, world, own


def scene_obstacles(scene: Scene, device: str) -> ObstacleArrays:
    """The scene's obstacles on ``device``, made once and kept with the scene."""
    key = f"obstacles:{device}"
    if key not in scene._cache:
        scene._cache[key] = put_obstacles([scene.obstacles], device)
    return scene._cache[key]


def world_distance(scene: Scene, q, device: str | None = None, grad: bool = False):
    """Signed distance from each robot capsule to the nearest obstacle of the scene.

    Args:
        scene: the scene whose obstacles are measured.
        q: configurations (..., n).
        device: Warp device (``None``: CUDA if available, else CPU).
        grad: also return the gradient with respect to q.

    Returns:
        distances (..., ncapsule) [m], negative when penetrating; +1e10 where the scene has no obstacle. With
        ``grad=True``, a tuple (distances, gradient (..., ncapsule, n)).
    """
    if not isinstance(scene, Scene):
        raise InputError(f"world_distance measures a Scene's obstacles; got {type(scene).__name__}"
                         + (" (self_distance takes the robot)" if isinstance(scene, Robot) else ""))
    device = resolve_device(device)
    robot = scene.robot
    ra = put_robot(robot, device)
    obs = scene_obstacles(scene, device)
    qd, batch = _q_device(robot, q, device)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    item_scene = wp.zeros(qd.shape[0], dtype=int, device=device)
    dist, _, g = world_distance_device(ra, obs, item_scene, kin, robot.ncapsule, grad)
    d = dist.numpy().reshape(batch + (robot.ncapsule,))
    if grad:
        return d, g.numpy().reshape(batch + (robot.ncapsule, robot.n))
    return d


def world_distance_batch(scenes: Sequence[Scene], q, device: str | None = None, grad: bool = False):
    """``world_distance`` for several scenes of one robot in one launch.

    Args:
        scenes: S scenes sharing one robot.
        q: configurations (S, ..., n): q[s] are measured against scene s.

    Returns:
        distances (S, ..., ncapsule), and the gradient (S, ..., ncapsule, n) when ``grad``.
    """
    device = resolve_device(device)
    robot = scenes[0].robot
    if any(s.robot is not robot for s in scenes):
        raise InputError("world_distance_batch needs scenes of one robot")
    a = check_q(robot, q)
    if a.ndim < 2 or a.shape[0] != len(scenes):
        raise InputError(f"q has shape {a.shape}; expected ({len(scenes)}, ..., {robot.n}) for {len(scenes)} scenes")
    ra = put_robot(robot, device)
    obs = put_obstacles([s.obstacles for s in scenes], device)
    per_scene = int(np.prod(a.shape[1:-1], dtype=int))
    qd = wp.array(np.ascontiguousarray(a.reshape(-1, robot.n), dtype=np.float32), dtype=float, device=device)
    item_scene = wp.array(np.repeat(np.arange(len(scenes), dtype=np.int32), per_scene), dtype=int, device=device)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    dist, _, g = world_distance_device(ra, obs, item_scene, kin, robot.ncapsule, grad)
    d = dist.numpy().reshape(a.shape[:-1] + (robot.ncapsule,))
    if grad:
        return d, g.numpy().reshape(a.shape[:-1] + (robot.ncapsule, robot.n))
    return d


def self_distance(robot: Robot, q, device: str | None = None, grad: bool = False):
    """Signed distance of each checked self-collision pair (``robot.self_pairs``).

    Returns distances (..., npair) [m], and with ``grad=True`` also the gradient (..., npair, n).
    """
    if not isinstance(robot, Robot):
        raise InputError(f"self_distance takes a Robot; got {type(robot).__name__}"
                         + (" (pass scene.robot)" if isinstance(robot, Scene) else ""))
    device = resolve_device(device)
    ra = put_robot(robot, device)
    qd, batch = _q_device(robot, q, device)
    kin = forward_kinematics_device(ra, qd, robot.ncapsule)
    dist, g = self_distance_device(ra, kin, robot.npair, grad)
    d = dist.numpy().reshape(batch + (robot.npair,)) if robot.npair else np.zeros(batch + (0,))
    if grad:
        gg = g.numpy().reshape(batch + (robot.npair, robot.n)) if robot.npair else np.zeros(batch + (0, robot.n))
        return d, gg
    return d


def kinematics_numpy(robot: Robot, q, device: str | None = None) -> dict[str, np.ndarray]:
    """FK for a flat batch q (B, n), as host arrays: ``xpos`` (B, nbody, 3), ``xmat`` (B, nbody, 3, 3),
    ``janchor`` and ``jaxis`` (B, n, 3). Used off the hot path (IK for scene generation)."""
    device = resolve_device(device)
    ra = put_robot(robot, device)
    qd, _ = _q_device(robot, np.asarray(q).reshape(-1, robot.n), device)
    return _host_kinematics(forward_kinematics_device(ra, qd, robot.ncapsule))


def _host_kinematics(kin: Kinematics) -> dict[str, np.ndarray]:
    """The host arrays of ``kinematics_numpy`` from device FK results."""
    from camp_warp.geometry import quat_to_mat

    xq = kin.xquat.numpy()[..., [3, 0, 1, 2]]
    return {"xpos": kin.xpos.numpy().astype(float), "xmat": quat_to_mat(xq),
            "janchor": kin.janchor.numpy().astype(float), "jaxis": kin.jaxis.numpy().astype(float)}
