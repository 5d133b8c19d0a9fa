"""How far a robot's capsule covers reach beyond the geoms they cover, measured by MuJoCo (``mj_geomDistance``).

A cover holds its geom (the planner never misses a collision), so it can only be too large: ``cover_tightness``
samples the outer surface of each geom's cover (the capsules' surfaces, less what lies inside another capsule of the
same cover) and measures each sample's distance to the geom with MuJoCo. The issue's bound for a tight cover is
max(3 mm, 10 % of the geom's smallest extent).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from camp_warp.errors import RobotModelError
from camp_warp.types import Robot

BOUND_ABS = 0.003      # [m]
BOUND_REL = 0.10       # of the geom's smallest extent
PROBE = "camp_tightness_probe"


@dataclass(frozen=True)
class CoverTightness:
    """One covered geom: its name, its cover's capsules, the farthest sampled point of the cover from it [m], and
    the bound max(3 mm, 10 % of its smallest extent) [m]."""

    geom: str
    capsules: int
    overshoot: float
    bound: float

    @property
    def within(self) -> bool:
        return self.overshoot <= self.bound


def _surface(p0: np.ndarray, p1: np.ndarray, r: float, n: int, rng) -> np.ndarray:
    """n points uniform on a capsule's surface (its cylinder side and its two hemispheres)."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    e3 = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(e3, [1.0, 0.0, 0.0] if abs(e3[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    side = rng.random(n) < (2 * np.pi * r * length) / (2 * np.pi * r * length + 4 * np.pi * r * r)
    theta = rng.uniform(0.0, 2 * np.pi, n)
    ring = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    end = np.where((u @ e3 > 0)[:, None], p1, p0)
    along = p0 + rng.random(n)[:, None] * axis
    return np.where(side[:, None], along + r * ring, end + r * u)


def _segment_distance(x: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    axis = p1 - p0
    t = np.clip(((x - p0) @ axis) / max(float(axis @ axis), 1e-300), 0.0, 1.0)
    return np.linalg.norm(x - (p0 + t[:, None] * axis), axis=1)


def cover_tightness(robot: Robot, samples: int = 2000, seed: int = 0) -> list[CoverTightness]:
    """Per geom the robot covers with capsules (spheres and capsules are held exactly, so their overshoot is 0 up
    to rounding): the farthest of ``samples`` points of its cover's outer surface from the geom, by MuJoCo. The
    cover is the fitted one: ``load_robot(padding=...)`` is not counted."""
    if not robot.mjcf:
        raise RobotModelError("the robot keeps no MJCF (it was loaded from an MjModel): load it from a file, text or "
                              "MjSpec to measure its covers")
    spec = mujoco.MjSpec.from_string(robot.mjcf)
    spec.worldbody.add_geom(name=PROBE, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[1e-6, 0, 0], contype=0,
                            conaffinity=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    probe = model.geom(PROBE).id
    rng = np.random.default_rng(seed)
    out = []
    for g in np.unique(robot.capsule_geom):
        name = robot.model.geom(int(g)).name
        mine = np.flatnonzero(robot.capsule_geom == g)
        body = int(robot.capsule_body[mine[0]])          # a geom added to the world shifts no body's id
        rot, pos = data.xmat[body].reshape(3, 3), data.xpos[body]
        p0 = robot.capsule_p0[mine] @ rot.T + pos
        p1 = robot.capsule_p1[mine] @ rot.T + pos
        radius = robot.capsule_radius[mine] - robot.padding    # the fitted cover, without load_robot's padding
        area = 2 * np.pi * radius * np.linalg.norm(p1 - p0, axis=1) + 4 * np.pi * radius ** 2
        counts = np.maximum(1, np.round(samples * area / area.sum())).astype(int)
        points = []
        for k, (a, b, r, n) in enumerate(zip(p0, p1, radius, counts)):
            x = _surface(a, b, float(r), int(n), rng)
            inside = np.zeros(len(x), bool)
            for j in range(len(mine)):           # what another capsule of the cover holds is not its surface
                if j != k:
                    inside |= _segment_distance(x, p0[j], p1[j]) < radius[j] * (1 - 1e-9)
            points.append(x[~inside])
        geom = model.geom(name).id
        worst = 0.0
        for x in np.concatenate(points):
            data.geom_xpos[probe] = x
            worst = max(worst, mujoco.mj_geomDistance(model, data, geom, probe, 1.0, None) + 1e-6)
        extent = 2 * float(model.geom_aabb[geom, 3:].min())
        out.append(CoverTightness(name, len(mine), worst, max(BOUND_ABS, BOUND_REL * extent)))
    return out
