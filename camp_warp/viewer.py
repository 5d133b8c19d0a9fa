"""A web viewer of a plan: ``camp-warp view plan.npz`` (the ``[viewer]`` extra, viser).

The page shows the scene's obstacles, the robot's geoms at the waypoint a slider picks (a play button runs through
them), transparent ghosts of the start and the goal, and the fingertips' traces. Every geom is drawn from the same
MuJoCo model the exact check uses (the robot's MJCF with the scene's obstacles), posed by MuJoCo's kinematics.
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from camp_warp.errors import InputError
from camp_warp.types import Scene

ROBOT_COLOR = (90, 140, 220)
OBSTACLE_COLOR = (200, 120, 70)
GHOST_OPACITY = 0.25
TRACE_COLORS = ((220, 40, 40), (40, 160, 40), (40, 80, 220), (200, 160, 20), (160, 40, 200))


def geom_mesh(model: mujoco.MjModel, g: int):
    """(vertices, faces) of geom ``g`` in its own frame, or None for a type not drawn (a plane: drawn as a large
    thin box instead)."""
    import trimesh

    t, size = int(model.geom_type[g]), model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        m = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif t == G.mjGEOM_CAPSULE:
        m = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 8])
    elif t == G.mjGEOM_CYLINDER:
        m = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    elif t == G.mjGEOM_BOX:
        m = trimesh.creation.box(extents=2 * size)
    elif t == G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(size)
    elif t == G.mjGEOM_PLANE:
        m = trimesh.creation.box(extents=(4.0, 4.0, 0.002))
    elif t == G.mjGEOM_MESH:
        k = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[k]), int(model.mesh_vertnum[k])
        f0, nf = int(model.mesh_faceadr[k]), int(model.mesh_facenum[k])
        return np.asarray(model.mesh_vert[v0: v0 + nv], np.float32), np.asarray(model.mesh_face[f0: f0 + nf], np.int32)
    else:
        return None
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.int32)


class PlanViewer:
    """A viser server showing ``trajectory`` (T, n) in ``scene``; ``show(k)`` poses the robot at waypoint k (the
    slider does the same). ``stop()`` ends the server."""

    def __init__(self, scene: Scene, trajectory: np.ndarray, host: str = "127.0.0.1", port: int = 8080,
                 fps: float = 20.0):
        try:
            import viser
        except ImportError as e:
            raise InputError("the viewer needs viser: pip install 'camp-warp[viewer]'") from e
        from camp_warp.obstacles import spec_with_obstacles
        from camp_warp.robot import qpos_from_q

        q = np.asarray(trajectory, float)
        robot = scene.robot
        if q.ndim != 2 or q.shape[1] != robot.n or len(q) < 1 or not np.isfinite(q).all():
            raise InputError(f"the trajectory must be (T, {robot.n}) finite joint values; got shape {q.shape}")
        if not robot.mjcf:
            raise InputError("this robot keeps no MJCF (loaded from an MjModel): the viewer draws its MJCF")
        self.scene, self.q, self.fps = scene, q, float(fps)
        self.model = spec_with_obstacles(robot.mjcf, scene.obstacles).compile()
        self.data = mujoco.MjData(self.model)
        self._lock = threading.Lock()        # one MjData: the slider's callback, the player and the caller pose it
        self._qpos = qpos_from_q(robot, q)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        drawn = [g for g in range(self.model.ngeom) if self.model.geom_contype[g] or self.model.geom_conaffinity[g]]
        self._robot_geoms = [g for g in drawn if int(self.model.geom_bodyid[g]) != 0]
        static = [g for g in drawn if int(self.model.geom_bodyid[g]) == 0]
        self._meshes = {g: geom_mesh(self.model, g) for g in drawn}
        self._pose(0)
        for g in static:                                   # the obstacles, once
            if self._meshes[g] is not None:
                v, f = self._meshes[g]
                self.server.scene.add_mesh_simple(f"/obstacles/{g}", v, f, color=OBSTACLE_COLOR,
                                                  position=self.data.geom_xpos[g], wxyz=self._wxyz(g))
        for label, k in (("start", 0), ("goal", len(q) - 1)):   # ghosts
            self._pose(k)
            for g in self._robot_geoms:
                if self._meshes[g] is not None:
                    v, f = self._meshes[g]
                    self.server.scene.add_mesh_simple(f"/{label}/{g}", v, f, color=ROBOT_COLOR, opacity=GHOST_OPACITY,
                                                      position=self.data.geom_xpos[g], wxyz=self._wxyz(g))
        self._traces(robot)
        self._handles = {}
        self._pose(0)
        for g in self._robot_geoms:
            if self._meshes[g] is not None:
                v, f = self._meshes[g]
                self._handles[g] = self.server.scene.add_mesh_simple(
                    f"/robot/{g}", v, f, color=ROBOT_COLOR, position=self.data.geom_xpos[g], wxyz=self._wxyz(g))
        # The camera frames the palm's whole motion, from the side and above.
        path = np.array([self.palm(k) for k in range(len(q))])
        centre = 0.5 * (path.min(axis=0) + path.max(axis=0))
        reach = max(float(np.linalg.norm(path.max(axis=0) - path.min(axis=0))), 0.3)
        self.camera = {"look_at": centre, "position": centre + reach * np.array([1.6, -1.6, 1.2]), "fov": 0.9}
        self.server.initial_camera.look_at = self.camera["look_at"]
        self.server.initial_camera.position = self.camera["position"]
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.server.initial_camera.fov = self.camera["fov"]
        self.slider = self.server.gui.add_slider("waypoint", min=0, max=max(len(q) - 1, 1), step=1, initial_value=0)
        self.slider.on_update(lambda _: self.show(int(self.slider.value)))
        self.playing = self.server.gui.add_checkbox("play", initial_value=False)
        self._alive = True
        self._player = threading.Thread(target=self._play, name="camp-warp viewer", daemon=True)
        self._player.start()

    def _pose(self, k: int) -> None:
        self.data.qpos[:] = self.model.qpos0
        self.data.qpos[: len(self._qpos[k])] = self._qpos[k]
        mujoco.mj_kinematics(self.model, self.data)

    def _wxyz(self, g: int) -> np.ndarray:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.data.geom_xmat[g])
        return quat

    def _traces(self, robot) -> None:
        """Each fingertip's path over the trajectory, as a line."""
        for i, site in enumerate(getattr(robot, "fingertip_sites", ())):
            k = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
            if k < 0:
                continue
            points = []
            for w in range(len(self.q)):
                self._pose(w)
                points.append(self.data.site_xpos[k].copy())
            points = np.array(points)
            if len(points) > 1:
                seg = np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)
                self.server.scene.add_line_segments(f"/traces/{site}", seg, TRACE_COLORS[i % len(TRACE_COLORS)],
                                                    thickness=2.0, thickness_units="screen")

    def show(self, k: int) -> None:
        """The robot at waypoint ``k``."""
        k = int(np.clip(k, 0, len(self.q) - 1))
        with self._lock:
            self._pose(k)
            poses = {g: (self.data.geom_xpos[g].copy(), self._wxyz(g)) for g in self._handles}
        with self.server.atomic():
            for g, (position, wxyz) in poses.items():
                self._handles[g].position, self._handles[g].wxyz = position, wxyz

    def palm(self, k: int) -> np.ndarray:
        """The palm site's world position at waypoint ``k``."""
        robot = self.scene.robot
        body, local = robot.sites[robot.palm_site]
        b = self.model.body(robot.model.body(int(body)).name).id
        with self._lock:
            self._pose(int(k))
            return self.data.xpos[b] + self.data.xmat[b].reshape(3, 3) @ local

    def _play(self) -> None:
        while self._alive:
            if self.playing.value:
                self.slider.value = (int(self.slider.value) + 1) % len(self.q)
            time.sleep(1.0 / self.fps)

    def stop(self) -> None:
        self._alive = False
        self._player.join(timeout=5.0)
        self.server.stop()
