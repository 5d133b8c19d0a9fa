"""Batched inverse kinematics on the FK and distance kernels (damped Gauss-Newton).

Residuals: site positions, body axes aligned with world directions, and a hinge penalty on every capsule distance
(environment and self) below a margin. Joint limits are enforced by projection after each step. Many seeds are
solved at once, in the spirit of IK-Beam: one FK launch per iteration covers the whole batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from camp_warp.collision import KinematicsProbe
from camp_warp.geometry import cross
from camp_warp.types import Robot, Scene


@dataclass(frozen=True)
class PointTarget:
    """Site ``site`` should be at ``position`` (3,) [m] (or one position per configuration, (B, 3))."""

    site: str
    position: np.ndarray
    weight: float = 1.0


@dataclass(frozen=True)
class AxisTarget:
    """The unit vector ``local_axis`` of ``body`` should point along ``direction`` (3,) in the world (or one
    direction per configuration, (B, 3))."""

    body: str
    local_axis: np.ndarray
    direction: np.ndarray
    weight: float = 0.3


@dataclass
class IKResult:
    q: np.ndarray           # (B, n)
    error: np.ndarray       # (B,) largest point-target error [m]
    axis_error: np.ndarray  # (B,) largest axis-target error (1 - cos)
    clearance: np.ndarray   # (B,) smallest capsule distance to obstacles and self [m]
    info: dict = field(default_factory=dict)


PROBES_KEPT = 8   # obstacle-free kinematics probes kept per robot, by batch size (short solves repeated)


def _probe(robot: Robot, nb: int, scene: Scene | None, device: str | None) -> KinematicsProbe:
    """The kinematics probe of a solve: without obstacles, one kept per robot, device and batch size (a caller may
    solve one short IK after another); with a scene, a new one."""
    if scene is not None:
        return KinematicsProbe(robot, nb, scene, device, exact_creases=False)
    kept = robot._cache.setdefault("ik_probes", {})
    key = (device, nb)
    probe = kept.pop(key, None)
    if probe is None:
        while len(kept) >= PROBES_KEPT:
            kept.pop(next(iter(kept)))
        probe = KinematicsProbe(robot, nb, None, device, exact_creases=False)
    kept[key] = probe
    return probe


def _point_jacobian(kin, robot: Robot, body: int, p: np.ndarray) -> np.ndarray:
    """dp/dq (B, 3, n) for world points p (B, 3) fixed in ``body``."""
    qtype = robot.model.jnt_type[robot.joint_ids]
    lever = p[:, None, :] - kin["janchor"]
    v = np.where((qtype == 3)[None, :, None], cross(kin["jaxis"], lever), kin["jaxis"])
    v = v * robot.body_dofs[body][None, :, None]
    return np.transpose(v, (0, 2, 1))


def solve_ik(
    robot: Robot,
    q_init: np.ndarray,
    points: Sequence[PointTarget] = (),
    axes: Sequence[AxisTarget] = (),
    scene: Scene | None = None,
    active: np.ndarray | None = None,
    iterations: int = 120,
    margin: float = 0.01,
    collision_weight: float = 3.0,
    damping: float = 1e-3,
    self_margin: float = 0.0005,
    device: str | None = "cpu",
) -> IKResult:
    """Solves a batch of IK problems from the initial guesses ``q_init`` (B, n).

    Args:
        active: (n,) bool, the joints IK may move (default all).
        scene: obstacles for the collision penalty (the self penalty always applies).
        margin: capsule distances below this are penalised.
    """
    q = np.array(q_init, float).reshape(-1, robot.n)
    nb = len(q)
    active = np.ones(robot.n, bool) if active is None else np.asarray(active, bool)
    lo, hi = np.maximum(robot.lower, -2 * np.pi), np.minimum(robot.upper, 2 * np.pi)
    body_id = {n: i for i, n in enumerate(robot.body_names)}
    # The collision penalty pushes capsules out along the obstacle's normal, which never vanishes inside it
    # (``world_distance_device``'s exact_creases=False); the benchmark scenes were generated with this push.
    probe = _probe(robot, nb, scene, device)
    for it in range(iterations + 1):
        kin, world, own = probe(q)
        rows, jacs = [], []
        perr = np.zeros(nb)
        aerr = np.zeros(nb)
        for t in points:
            b, local = robot.sites[t.site]
            p = kin["xpos"][:, b] + np.einsum("bij,j->bi", kin["xmat"][:, b], local)
            r = p - np.asarray(t.position)
            perr = np.maximum(perr, np.linalg.norm(r, axis=1))
            rows.append(t.weight * r)
            jacs.append(t.weight * _point_jacobian(kin, robot, b, p))
        for t in axes:
            b = body_id[t.body]
            v = np.einsum("bij,j->bi", kin["xmat"][:, b], np.asarray(t.local_axis, float))
            d = np.asarray(t.direction, float)
            if d.ndim == 1:
                d = d / np.linalg.norm(d)
                aerr = np.maximum(aerr, 1.0 - v @ d)
            else:                               # a direction per configuration (B, 3)
                d = d / np.linalg.norm(d, axis=1, keepdims=True)
                aerr = np.maximum(aerr, 1.0 - np.einsum("bi,bi->b", v, d))
            rows.append(t.weight * (v - d))
            # d(R u)/dq_k = axis_k x (R u) for hinges above the body, zero for slides.
            qtype = robot.model.jnt_type[robot.joint_ids]
            dv = cross(kin["jaxis"], v[:, None, :]) * ((qtype == 3) * robot.body_dofs[b])[None, :, None]
            jacs.append(t.weight * np.transpose(dv, (0, 2, 1)))
        clearance = np.full(nb, np.inf)
        penalties = []
        if world is not None:
            d, g = world
            clearance = np.minimum(clearance, d.min(axis=1))
            penalties.append((margin - d, g))
        if own is not None:
            # Self pairs only need to stay apart: adjacent fingers sit a millimetre apart by design.
            d, g = own
            clearance = np.minimum(clearance, d.min(axis=1))
            penalties.append((self_margin - d, g))
        if it == iterations:
            break
        for short, g in penalties:
            pen = np.maximum(short, 0.0)
            rows.append(collision_weight * pen)
            jacs.append(-collision_weight * g * (pen > 0)[..., None])
        r = np.concatenate(rows, axis=1)
        jac = np.concatenate(jacs, axis=1)[:, :, active]
        jtj = np.einsum("bri,brj->bij", jac, jac) + damping * np.eye(jac.shape[2])
        step = -np.linalg.solve(jtj, np.einsum("bri,br->bi", jac, r)[..., None])[..., 0]
        # Trust region: no joint moves more than 0.2 rad per iteration.
        scale = np.minimum(1.0, 0.2 / np.maximum(np.abs(step).max(axis=1, keepdims=True), 1e-12))
        q[:, active] = np.clip(q[:, active] + scale * step, lo[active], hi[active])
    return IKResult(q=q, error=perr, axis_error=aerr, clearance=clearance)
