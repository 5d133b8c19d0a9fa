"""Writing a scene (robot + obstacles) as one MJCF."""

from __future__ import annotations

import mujoco
import numpy as np

from camp_warp.errors import InputError
from camp_warp.types import Scene

_OBSTACLE_GEOMS = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "plane": mujoco.mjtGeom.mjGEOM_PLANE,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}


def scene_spec(scene: Scene) -> mujoco.MjSpec:
    """The robot's MJCF with every obstacle added as a static collidable geom of the world body."""
    if not scene.robot.mjcf:
        raise InputError("this robot was loaded from an MjModel, which keeps no MJCF; load it from a file or MjSpec")
    spec = mujoco.MjSpec.from_string(scene.robot.mjcf)
    for i, o in enumerate(scene.obstacles):
        g = spec.worldbody.add_geom()
        g.name = f"obstacle_{i}_{o.name}" if o.name else f"obstacle_{i}"
        g.type = _OBSTACLE_GEOMS[o.type]
        g.pos = np.asarray(o.pos, float)
        g.quat = np.asarray(o.quat, float)
        size = np.asarray(o.size, float).copy()
        if o.type == "plane":
            size = np.array([0.0, 0.0, 1.0])
        if o.type == "mesh":
            from camp_warp.io import check_obstacle

            check_obstacle(o)   # rejects a non-convex mesh, which MuJoCo would replace by its hull
            mesh = spec.add_mesh()
            mesh.name = f"{g.name}_mesh"
            mesh.uservert = np.asarray(o.vertices, float).ravel().tolist()
            mesh.userface = np.asarray(o.faces, int).ravel().tolist()
            g.meshname = mesh.name
        else:
            g.size = size
        g.rgba = list(o.rgba)
        g.contype = 1
        g.conaffinity = 1
    return spec


def scene_to_mjcf(scene: Scene) -> str:
    return scene_spec(scene).to_xml()
