"""Pictures of a trajectory in its scene: MuJoCo frames (PNG) and animations (GIF), and a matplotlib plot of the
wrist and fingertip traces over the obstacles (the paper's Fig. 5).

Frames go through MuJoCo's offscreen renderer (``camp_warp.gl``: the OpenGL backend that works here, in this process
or a fresh one); the default camera is chosen by MuJoCo's segmentation rendering so that it frames the hand. The
trace plot needs no OpenGL.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from camp_warp import checks
from camp_warp.collision import forward_kinematics, site_positions
from camp_warp.errors import InputError
from camp_warp.export import Trajectory, in_robot_order
from camp_warp.gl import SEE_THROUGH, gl_backend, render_images, renders_here  # noqa: F401 (gl_backend: public here)
from camp_warp.types import Robot, Scene

_FLOOR = "camp_render_floor"
_VIEW_KEYS = ("lookat", "distance", "azimuth", "elevation")
_SIDE_ANGLE = 60.0    # [deg] default views look this far off the line from the robot's base to the obstacles
_ELEVATION = 25.0     # [deg] and from this far above the horizon
# ---------------------------------------------------------------------------------------------------------------
# Trajectory input


def _joint_path(robot: Robot, trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T, n) in the robot's joint order and times (T,) of an array or a ``Trajectory``."""
    time = None
    if isinstance(trajectory, Trajectory):   # built by load_trajectory, or by hand: checked as an array is
        time = trajectory.time
        trajectory = in_robot_order(trajectory, robot).positions
    try:
        q = np.asarray(trajectory, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"a trajectory must be a numeric array (T, {robot.n}): {e}") from e
    if q.ndim == 1:
        q = q[None]
    if q.ndim != 2 or q.shape[1] != robot.n or q.shape[0] < 1:
        raise InputError(f"a trajectory has shape (T, {robot.n}) for this robot's {robot.n} joints; got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError("the trajectory holds a non-finite value")
    if time is None:
        return q, np.arange(q.shape[0], dtype=float)
    try:
        time = np.asarray(time, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"the trajectory's time stamps must be numbers: {e}") from e
    if time.shape != (q.shape[0],):
        raise InputError(f"the trajectory has {q.shape[0]} waypoints but time stamps of shape {time.shape}")
    if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
        raise InputError("the trajectory's time stamps must be finite and strictly increasing")
    return q, time


def _resample(q: np.ndarray, time: np.ndarray, count: int) -> np.ndarray:
    """``count`` configurations (count, n) at evenly spaced times, linear in joint space between waypoints."""
    if q.shape[0] == 1:
        return np.repeat(q, count, axis=0)
    t = np.linspace(time[0], time[-1], count)
    return np.stack([np.interp(t, time, q[:, j]) for j in range(q.shape[1])], axis=1)


def _count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer; got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------------------------------
# The rendering model and its camera


def _render_model(scene: Scene, width: int, height: int) -> mujoco.MjModel:
    """The scene's MJCF with a sky, a floor (drawn only), a light and an offscreen buffer of the image size."""
    key = f"render_model:{width}x{height}"
    if key in scene._cache:
        return scene._cache[key]
    model = _compiled_for_pictures(scene.spec(), scene.robot, scene.obstacles, width, height)
    scene._cache[key] = model
    return model


def _compiled_for_pictures(spec: mujoco.MjSpec, robot: Robot, obstacles, width: int, height: int) -> mujoco.MjModel:
    """``spec`` with a sky, a floor (drawn only, where the obstacles have no plane), a light (where it has none) and
    an offscreen buffer of the image size, compiled."""
    spec.visual.global_.offwidth = max(width, spec.visual.global_.offwidth)
    spec.visual.global_.offheight = max(height, spec.visual.global_.offheight)
    spec.add_texture(name="camp_render_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.93, 0.95, 0.98], rgb2=[0.72, 0.78, 0.86],
                     width=256, height=1536)
    if not any(o.type == "plane" for o in obstacles):
        spec.add_texture(name="camp_render_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.86, 0.87, 0.88],
                         rgb2=[0.78, 0.79, 0.81], width=256, height=256)
        mat = spec.add_material(name="camp_render_grid", texrepeat=[4, 4], texuniform=True)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "camp_render_grid"
        reach = [float(np.abs(o.pos[:2]).max() + np.linalg.norm(o.size)) for o in obstacles]
        half = 1.2 * max([robot.model.stat.extent, *reach])
        floor = spec.worldbody.add_geom(name=_FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, half, 0.05],
                                        material="camp_render_grid")
        floor.contype = 0      # drawn only: the floor takes no part in any contact
        floor.conaffinity = 0
    if not spec.lights:   # no shadows: software OpenGL (llvmpipe) speckles the floor with shadow-map acne
        spec.worldbody.add_light(name="camp_render_light", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                                 pos=[0.0, 0.0, 3.0], dir=[0.3, 0.2, -1.0], diffuse=[0.6, 0.6, 0.6],
                                 castshadow=False)
    model = spec.compile()
    # Translucent world geoms (the obstacles) in a group of their own, which a segmentation pass can look through.
    model.geom_group[(model.geom_bodyid == 0) & (model.geom_rgba[:, 3] < 1.0)] = SEE_THROUGH
    return model


def _qpos(model: mujoco.MjModel, robot: Robot, q: np.ndarray) -> np.ndarray:
    qpos = np.tile(model.qpos0, (q.shape[0], 1))
    qpos[:, robot.qpos_adr] = q
    return qpos


def _default_view(model: mujoco.MjModel, robot: Robot, qpos: np.ndarray, width: int, height: int) -> dict:
    """A free camera that sees every non-plane geom in every configuration, from beside the robot.

    The camera looks at the centre of the geoms' bounding box from far enough that its bounding sphere fits the
    narrower field of view, and from ``_SIDE_ANGLE`` off the line from the robot's base to the obstacles, so that
    the obstacles are seen at an angle rather than edge-on or face-on.
    """
    data = mujoco.MjData(model)
    nonplane = model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    box_center, box_half = model.geom_aabb[nonplane, :3], model.geom_aabb[nonplane, 3:]   # local frames
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for qp in qpos[np.unique(np.linspace(0, len(qpos) - 1, min(len(qpos), 16)).astype(int))]:
        data.qpos[:] = qp
        mujoco.mj_kinematics(model, data)
        rot = data.geom_xmat[nonplane].reshape(-1, 3, 3)
        c = data.geom_xpos[nonplane] + np.einsum("gij,gj->gi", rot, box_center)
        r = np.einsum("gij,gj->gi", np.abs(rot), box_half)
        lo, hi = np.minimum(lo, (c - r).min(axis=0)), np.maximum(hi, (c + r).max(axis=0))
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.1)
    half_fovy = math.radians(model.vis.global_.fovy) / 2
    half_fov = min(half_fovy, math.atan(math.tan(half_fovy) * width / height))
    base = data.xpos[robot.model.jnt_bodyid[robot.joint_ids[0]]]
    robot_geom = np.isin(model.geom_bodyid, np.flatnonzero(robot.body_dofs.any(axis=1)))
    obstacle = nonplane & ~robot_geom & (model.geom_bodyid == 0)
    azimuth = _side_azimuth(base, data.geom_xpos[obstacle])
    return {"lookat": center.tolist(), "distance": radius / math.sin(half_fov), "azimuth": azimuth,
            "elevation": -_ELEVATION}


def _side_azimuth(base: np.ndarray, obstacles: np.ndarray) -> float:
    """[deg] MuJoCo's azimuth (the viewing direction) of the default view, from the robot base (3,) and the
    obstacle positions (k, 3)."""
    if len(obstacles) == 0:
        return 135.0
    toward = np.mean(obstacles, axis=0) - base
    return math.degrees(math.atan2(toward[1], toward[0])) + _SIDE_ANGLE


def hand_geoms(model: mujoco.MjModel, robot: Robot) -> np.ndarray:
    """Geom ids of the rendering model that belong to the hand: the palm's body and every body a hand joint moves."""
    hand = robot.body_dofs[:, robot.n_arm:].any(axis=1)
    hand[robot.sites[robot.palm_site][0]] = True
    names = [robot.body_names[b] for b in np.flatnonzero(hand)]
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in names]
    return np.flatnonzero(np.isin(model.geom_bodyid, [i for i in ids if i >= 0]))


def _geom_boxes(model: mujoco.MjModel, geoms: np.ndarray, qpos: np.ndarray) -> np.ndarray:
    """(F, 2, 3) world axis-aligned bounds (low, high) of ``geoms`` in each configuration."""
    data = mujoco.MjData(model)
    center, half = model.geom_aabb[geoms, :3], model.geom_aabb[geoms, 3:]
    out = np.empty((len(qpos), 2, 3))
    for i, qp in enumerate(qpos):
        data.qpos[:] = qp
        mujoco.mj_kinematics(model, data)
        rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
        c = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, center)
        r = np.einsum("gij,gj->gi", np.abs(rot), half)
        out[i] = (c - r).min(axis=0), (c + r).max(axis=0)
    return out


def _half_fov(model: mujoco.MjModel, width: int, height: int) -> float:
    half_fovy = math.radians(model.vis.global_.fovy) / 2
    return min(half_fovy, math.atan(math.tan(half_fovy) * width / height))


def hand_coverage(model: mujoco.MjModel, robot: Robot, qpos: np.ndarray, view: dict, width: int,
                  height: int) -> np.ndarray:
    """(F,) the fraction of each frame's pixels that show the hand, from MuJoCo's segmentation rendering: pixels
    where the hand is the nearest geom, or is seen through translucent obstacles only (as the frames show it).
    ``view`` may hold several views per frame (``{"frames": [...]}`` of k x F views for qpos tiled k times)."""
    hand = hand_geoms(model, robot)
    seen = render_images(model, qpos, view, width, height, segment=True)
    clear = np.isin(seen[:, 0], np.concatenate([hand, np.flatnonzero(model.geom_group == SEE_THROUGH)]))
    return (clear & np.isin(seen[:, 1], hand)).mean(axis=(1, 2))


MIN_HAND = 0.05        # the hand covers at least this fraction of every frame of a framed view ...
_CHOICE_PIXELS = 80    # ... judged on frames this wide (a small render of each candidate view), ...
_CHOICE_FRAMES = 6     # ... on at most this many of the frames (the first, the last and between) ...
_CHOICE_BATCH = 4      # ... and this many candidates a render call
_FOLLOW = (1.4, 1.0)   # a following camera's distances: the hand's bounding sphere spans 1 / _FOLLOW of the view


def _framed_view(model: mujoco.MjModel, robot: Robot, qpos: np.ndarray, width: int, height: int) -> dict:
    """The default free camera: one that frames the hand, chosen by how much of every frame the hand covers.

    Candidates, in order: views of the hand's whole motion (the bounding box of the hand's geoms over every frame)
    from the scene-wide view's side and three others; cameras that follow the hand (each frame looks at that
    frame's hand from a fixed distance) from the same sides, from behind the palm along the fingers of the last
    frame (where a hand that reached into a box or a slot came in) and from above; the same closer; the
    scene-wide view. They are judged in that order on small renders of a few frames: the first whose hand covers
    ``MIN_HAND`` (and a margin) of every frame is taken, else the one whose worst frame is best. A hand behind an
    opaque geom (the arm, say) covers nothing there; one seen through translucent obstacles counts, as the frames
    show it (``hand_coverage``).
    """
    whole = _default_view(model, robot, qpos, width, height)
    hand = hand_geoms(model, robot)
    boxes = _geom_boxes(model, hand, qpos)
    half_fov = _half_fov(model, width, height)
    lo, hi = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
    motion = max(float(np.linalg.norm(hi - lo)) / 2, 0.02)
    own = max(float(np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1).max()) / 2, 0.02)
    sides = [whole["azimuth"] + a for a in (0.0, 90.0, -90.0, 180.0)]
    level = whole["elevation"]
    # Along the fingers at the last frame, from behind the palm: where a hand that reached into something came in.
    from camp_warp.camp.guides import finger_axis

    data = mujoco.MjData(model)
    data.qpos[:] = qpos[-1]
    mujoco.mj_kinematics(model, data)
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.body_names[robot.sites[robot.palm_site][0]])
    ahead = data.xmat[palm].reshape(3, 3) @ finger_axis(robot)
    along = math.degrees(math.atan2(ahead[1], ahead[0]))
    steep = math.degrees(math.asin(float(np.clip(ahead[2], -1.0, 1.0))))
    approach = [(along + da, float(np.clip(steep + de, -85.0, 85.0))) for da, de in
                ((30.0, -20.0), (-30.0, -20.0), (30.0, 20.0), (-30.0, 20.0))]
    tiers = [
        [{"lookat": ((lo + hi) / 2).tolist(), "distance": 1.1 * motion / math.sin(half_fov), "azimuth": a,
          "elevation": level} for a in sides],
        *[[{"frames": [{"lookat": ((b[0] + b[1]) / 2).tolist(), "distance": near * own / math.sin(half_fov),
                        "azimuth": a, "elevation": e} for b in boxes]}
           for a, e in [(a, level) for a in sides] + approach + [(a, -60.0) for a in sides]] for near in _FOLLOW],
        [whole],
    ]
    w = min(width, _CHOICE_PIXELS)
    h = max(1, round(height * w / width))
    judged = np.unique(np.linspace(0, len(qpos) - 1, min(len(qpos), _CHOICE_FRAMES)).round().astype(int))
    # In this process a few candidates a render call, stopping at the first good one; where every call starts a
    # rendering process, all of them in one call.
    ordered = [c for tier in tiers for c in tier]
    step = _CHOICE_BATCH if renders_here() else len(ordered)
    best, best_worst = whole, -1.0
    for k in range(0, len(ordered), step):
        some = ordered[k: k + step]
        # Frame by frame, every candidate's view of it: each frame posed once.
        views = [c["frames"][j] if "frames" in c else c for j in judged for c in some]
        covered = hand_coverage(model, robot, np.repeat(qpos[judged], len(some), axis=0), {"frames": views}, w, h)
        worst = covered.reshape(len(judged), len(some)).min(axis=0)
        good = np.flatnonzero(worst >= MIN_HAND * 1.2)
        if len(good):
            return some[int(good[0])]
        if worst.max() > best_worst:
            best, best_worst = some[int(np.argmax(worst))], float(worst.max())
    return best


def _camera(model: mujoco.MjModel, robot: Robot, qpos: np.ndarray, camera, width: int, height: int) -> dict:
    """The camera as plain data: ``{"name": ...}`` for a model camera, else a free camera's view (or a view per
    frame: ``{"frames": [...]}``)."""
    if isinstance(camera, str):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise InputError(f"unknown camera {camera!r}; the scene's cameras are {names}")
        return {"name": camera}
    if camera is None:
        return _framed_view(model, robot, qpos, width, height)
    view = _default_view(model, robot, qpos, width, height)
    if isinstance(camera, mujoco.MjvCamera):
        return {"lookat": list(map(float, camera.lookat)), "distance": float(camera.distance),
                "azimuth": float(camera.azimuth), "elevation": float(camera.elevation)}
    if isinstance(camera, Mapping):
        unknown = set(camera) - set(_VIEW_KEYS)
        if unknown:
            raise InputError(f"unknown camera keys {sorted(unknown)}; a camera mapping takes {list(_VIEW_KEYS)}")
        for k, v in camera.items():
            try:
                value = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                value = np.array(np.nan)
            if value.shape != ((3,) if k == "lookat" else ()) or not np.all(np.isfinite(value)):
                raise InputError(f"camera {k!r} takes {'three numbers (a point)' if k == 'lookat' else 'a number'}; "
                                 f"got {v!r}")
            view[k] = value.tolist()
        if view["distance"] <= 0:
            raise InputError(f"camera 'distance' must be > 0; got {view['distance']!r}")
        return view
    raise InputError(f"camera must be None, a camera name, a mujoco.MjvCamera or a mapping with keys "
                     f"{list(_VIEW_KEYS)}; got {type(camera).__name__}")


# ---------------------------------------------------------------------------------------------------------------
# Public functions


def _shot(scene: Scene, trajectory, n_frames: int, width: int, height: int, camera):
    """The rendering model, the frames' qpos and the camera of a trajectory's frames."""
    n_frames = _count("n_frames", n_frames)
    width, height = _count("width", width), _count("height", height)
    q, time = _joint_path(scene.robot, trajectory)
    model = _render_model(scene, width, height)
    qpos = _qpos(model, scene.robot, _resample(q, time, n_frames))
    return model, qpos, _camera(model, scene.robot, qpos, camera, width, height)


def _frames(scene: Scene, trajectory, n_frames: int, width: int, height: int, camera) -> np.ndarray:
    model, qpos, view = _shot(scene, trajectory, n_frames, width, height, camera)
    return render_images(model, qpos, view, width, height)


COVER_RGBA = (0.15, 0.55, 1.0, 0.35)   # the capsule covers in ``render_covers`` ...
GEOM_RGBA = (0.85, 0.62, 0.38, 1.0)    # ... over the robot's own geoms


def covers_model(robot: Robot, width: int, height: int) -> mujoco.MjModel:
    """The robot's MJCF for ``render_covers``: its geoms in one colour, and a translucent capsule geom per cover
    (named ``camp_cover_<i>``, in no contact) in the body it belongs to."""
    spec = mujoco.MjSpec.from_string(robot.mjcf)
    for g in spec.geoms:
        g.material = ""
        g.rgba = list(GEOM_RGBA)
    for c in range(robot.ncapsule):
        body = spec.body(robot.body_names[robot.capsule_body[c]])
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[float(robot.capsule_radius[c]), 0.0, 0.0],
                             rgba=list(COVER_RGBA), contype=0, conaffinity=0)
        geom.fromto = np.r_[robot.capsule_p0[c], robot.capsule_p1[c]].astype(float)
        geom.name = f"camp_cover_{c}"
    return _compiled_for_pictures(spec, robot, (), width, height)


def render_covers(robot: Robot, path, q=None, width: int = 640, height: int = 480, camera=None) -> Path:
    """A PNG of the robot with its capsule covers drawn over it, translucent: what the planner checks instead of
    the robot's own geoms.

    Args:
        robot: the robot (``load_robot``).
        path: the PNG file.
        q: joint positions (n,) in ``robot.joint_names`` order (default: the model's reference pose, clipped into
            the joint limits).
        camera: as for ``render_frames``; None: a view of the whole robot.
    """
    from PIL import Image

    width, height = _count("width", width), _count("height", height)
    path = checks.path("path", path)
    model = covers_model(robot, width, height)
    if q is None:
        q = np.clip(robot.model.qpos0[robot.qpos_adr], robot.lower, robot.upper)
    q = np.asarray(q, float)
    if q.shape != (robot.n,) or not np.isfinite(q).all():
        raise InputError(f"q takes {robot.n} finite joint positions in robot.joint_names order; got shape {q.shape}")
    qpos = _qpos(model, robot, q[None])
    view = _default_view(model, robot, qpos, width, height) if camera is None else _camera(
        model, robot, qpos, camera, width, height)
    frame = render_images(model, qpos, view, width, height)[0]
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frame).save(path)
    return path


def frame_coverage(scene: Scene, trajectory, n_frames: int = 8, width: int = 640, height: int = 480,
                   camera=None) -> np.ndarray:
    """(n_frames,) the fraction of each of ``render_frames``' frames (same arguments) that shows the hand (its
    palm and fingers), from MuJoCo's segmentation rendering of the same view: what the default camera is chosen
    by (at least ``MIN_HAND`` wherever a view can give it). A hand hidden behind an obstacle covers nothing."""
    model, qpos, view = _shot(scene, trajectory, n_frames, width, height, camera)
    return hand_coverage(model, scene.robot, qpos, view, width, height)


def render_frames(scene: Scene, trajectory, out_dir, n_frames: int = 8, width: int = 640, height: int = 480,
                  camera=None) -> list[Path]:
    """Renders ``n_frames`` pictures of the trajectory in its scene as PNG files.

    Args:
        scene: the scene (robot and obstacles) the trajectory moves in.
        trajectory: joint positions (T, n) in ``scene.robot.joint_names`` order, or a ``Trajectory`` (whose time
            stamps are then used).
        out_dir: folder for ``frame_000.png``, ``frame_001.png``, ...; created if missing.
        n_frames: pictures at evenly spaced times from start to end, interpolated linearly between waypoints.
        width, height: image size in pixels.
        camera: None for a free camera that frames the hand (its whole motion, or following it, from the side
            where it is seen best: at least ``MIN_HAND`` of every frame where a view gives that, see
            ``frame_coverage``); a camera name of the scene's MJCF; a ``mujoco.MjvCamera``; or a mapping with some
            of ``lookat``, ``distance``, ``azimuth``, ``elevation`` that overrides the scene-wide view (every
            obstacle and the robot in every frame; ``{}`` gives it as it is; MuJoCo's free-camera conventions,
            degrees).

    Returns:
        The paths of the PNG files, in time order. Frames that an earlier call wrote to ``out_dir``
        (``frame_<number>.png``) are removed first, so the folder holds this trajectory's frames only.

    Raises:
        CampError: no OpenGL backend works (the message says how to set ``MUJOCO_GL``).
        InputError: a malformed trajectory, size or camera.
    """
    from PIL import Image

    frames = _frames(scene, trajectory, n_frames, width, height, camera)
    out_dir = checks.path("out_dir", out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"out_dir {out_dir} is a file; the frames go into a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.glob("frame_*.png"):   # an earlier call's frames: the folder shows this trajectory only
        if old.stem[len("frame_"):].isdigit():
            old.unlink()
    digits = max(3, len(str(len(frames) - 1)))
    paths = []
    for i, frame in enumerate(frames):
        path = out_dir / f"frame_{i:0{digits}d}.png"
        Image.fromarray(frame).save(path)
        paths.append(path)
    return paths


def render_animation(scene: Scene, trajectory, path, n_frames: int = 40, width: int = 320, height: int = 240,
                     camera=None, fps: float = 10.0) -> Path:
    """Renders the trajectory as an animated GIF that loops.

    Arguments as for ``render_frames``; ``path`` is the GIF file and ``fps`` its frame rate. The GIF format
    merges consecutive frames that are identical into one frame shown for longer.

    Returns:
        ``path``.
    """
    from PIL import Image

    # A GIF stores each frame's delay in hundredths of a second, as a 16-bit number, and viewers slow delays
    # under 2/100 s: 0.002 to 50 frames per second.
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) or not 0.002 <= fps <= 50:
        raise InputError(f"fps must be a number from 0.002 to 50 (a GIF's frame delays); got {fps!r}")
    path = checks.path("path", path)
    frames = _frames(scene, trajectory, n_frames, width, height, camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(20, round(1000 / fps)), loop=0)
    return path


def _rotation(quat) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)


def _sphere_grid(radius: float, n: int = 13):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, (n + 1) // 2))
    return radius * np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)


def _obstacle_surfaces(o) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """An obstacle as polygons (each (k, 3)) and grids (each (a, b, 3)) in its local frame."""
    polys, grids = [], []
    size = np.asarray(o.size, float)
    if o.type == "box":
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
        faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
        polys += [corners[f] for f in faces]
    elif o.type == "sphere":
        grids.append(_sphere_grid(size[0]))
    elif o.type in ("cylinder", "capsule"):
        r, h = size[0], size[1]
        u, z = np.meshgrid(np.linspace(0, 2 * np.pi, 17), np.array([-h, h]))
        grids.append(np.stack([r * np.cos(u), r * np.sin(u), z], axis=-1))
        if o.type == "capsule":
            grids += [_sphere_grid(r) + [0, 0, s * h] for s in (-1, 1)]
        else:
            ring = np.stack([r * np.cos(u[0]), r * np.sin(u[0]), np.zeros_like(u[0])], axis=-1)
            polys += [ring + [0, 0, s * h] for s in (-1, 1)]
    elif o.type == "mesh":
        v = np.asarray(o.vertices, float)
        polys += [v[f] for f in np.asarray(o.faces, int)]
    return polys, grids


def plot_traces(scene: Scene, trajectory, path, n_samples: int = 200, width: int = 800, height: int = 640,
                title: str | None = None, device: str | None = None) -> Path:
    """A 3-D plot of the wrist (palm site) and fingertip traces over the scene's obstacles, with the robot's
    capsules at the start and at the goal drawn as ghost segments (like Fig. 5 of the CAMP paper).

    Args:
        scene: the scene the trajectory moves in.
        trajectory: joint positions (T, n) or a ``Trajectory``.
        path: the image file; its suffix picks the format (``.png``, ``.pdf``, ``.svg``, ...).
        n_samples: configurations along the trajectory whose site positions make the traces.
        width, height: figure size in pixels (at 100 dpi).
        title: the figure's title (default: task and seed).
        device: Warp device for the kinematics (``None``: CUDA if available, else the CPU).

    Returns:
        ``path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    path = checks.path("path", path)
    formats = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if path.is_dir() or path.suffix.lower().lstrip(".") not in formats:
        raise InputError(f"plot_traces writes an image file named with its format's suffix, one of "
                         f"{', '.join('.' + f for f in sorted(formats))}; got {str(path)!r}")
    robot = scene.robot
    q, time = _joint_path(robot, trajectory)
    dense = _resample(q, time, _count("n_samples", n_samples))
    names = [robot.palm_site, *robot.fingertip_sites]
    traces = site_positions(robot, dense, names=names, device=device)       # (S, nsite, 3)
    kin = forward_kinematics(robot, np.stack([q[0], q[-1]]), device=device)
    ghosts = np.stack([kin["capsule_p0"], kin["capsule_p1"]], axis=2)   # (2, ncapsule, 2, 3)

    fig = Figure(figsize=(_count("width", width) / 100, _count("height", height) / 100), dpi=100,
                 layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    points = [traces.reshape(-1, 3), ghosts.reshape(-1, 3)]
    planes = []
    for o in scene.obstacles:
        rot, pos = _rotation(o.quat), np.asarray(o.pos, float)
        color = tuple(o.rgba[:3])
        if o.type == "plane":
            planes.append((rot, pos, color))
            continue
        polys, grids = _obstacle_surfaces(o)
        polys = [p @ rot.T + pos for p in polys]
        grids = [g @ rot.T + pos for g in grids]
        if polys:
            ax.add_collection3d(Poly3DCollection(polys, facecolors=color + (0.18,), edgecolors=color + (0.8,),
                                                 linewidths=0.6))
        for g in grids:
            ax.plot_surface(g[..., 0], g[..., 1], g[..., 2], color=color + (0.18,), edgecolor=color + (0.5,),
                            linewidth=0.3, shade=False)
        points += polys + [g.reshape(-1, 3) for g in grids]
    pts = np.concatenate(points)
    center = (pts.min(axis=0) + pts.max(axis=0)) / 2
    half = max(float((pts.max(axis=0) - pts.min(axis=0)).max()) / 2, 0.05) * 1.05
    for rot, pos, color in planes:   # a half-space's surface, clipped to the plotted cube
        local = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]) * 2 * half
        ax.add_collection3d(Poly3DCollection([local @ rot.T + pos], facecolors=color + (0.12,),
                                             edgecolors=color + (0.4,)))

    for k, (label, color) in enumerate([("start", "0.45"), ("goal", "tab:green")]):
        ax.add_collection3d(Line3DCollection(ghosts[k], colors=color, linewidths=2.0, alpha=0.7, label=label))
    palette = ["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]
    for s, name in enumerate(names):   # the palm first, drawn as the wrist
        color = "tab:blue" if s == 0 else palette[(s - 1) % len(palette)]
        ax.plot(traces[:, s, 0], traces[:, s, 1], traces[:, s, 2], color=color, linewidth=2.4 if s == 0 else 1.2,
                label=f"{name} (wrist)" if s == 0 else name)
        ax.scatter(*traces[[0, -1], s].T, color=color, s=10)

    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title if title is not None else f"{scene.task}, seed {scene.seed}")
    fig.legend(loc="outside right upper", fontsize=7)
    # The side view of the rendered frames: matplotlib's azimuth is where the camera is, MuJoCo's where it looks.
    base = kin["xpos"][0, robot.model.jnt_bodyid[robot.joint_ids[0]]]
    obstacles = np.array([o.pos for o in scene.obstacles if o.type != "plane"], float).reshape(-1, 3)
    ax.view_init(elev=_ELEVATION, azim=_side_azimuth(base, obstacles) + 180.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
