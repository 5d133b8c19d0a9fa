"""MuJoCo's offscreen rendering for ``camp_warp.render``: the OpenGL backend that works here, kept renderers, and
frames (colour or segmentation) rendered in this process or in a fresh one.

``mujoco.Renderer`` needs an OpenGL backend chosen by the ``MUJOCO_GL`` environment variable when ``mujoco`` is first
imported. A set ``MUJOCO_GL`` is respected; when it is unset, ``egl`` and then ``osmesa`` are tried (headless).
``camp_warp`` imports ``mujoco`` itself, so when the backend that ``mujoco`` picked at import is not the one wanted,
the frames are rendered in a fresh Python process started with the wanted ``MUJOCO_GL``.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from camp_warp.errors import CampError

_GL_HELP = (
    "Headless rendering needs MUJOCO_GL=egl (Debian packages libegl1, libegl-mesa0 and libgl1-mesa-dri, or an "
    "NVIDIA driver) or MUJOCO_GL=osmesa (Debian package libosmesa6). Set it in the environment before Python "
    "starts, e.g. `MUJOCO_GL=egl python script.py`: MuJoCo reads it when mujoco is first imported"
)
_CONTEXT_FAILED = 3   # exit status of the rendering process when no OpenGL context could be made
# A rendering process that has not finished after this (a driver that hangs making its context) is stopped and its
# backend counts as one that cannot render: [s], and [s] more per frame of 640 x 480 pixels (larger frames more).
_PROCESS_SECONDS = 120.0
_PROCESS_SECONDS_PER_FRAME = 1.0
SEE_THROUGH = 5      # the geom group of translucent obstacles in a rendering model (segmentation looks through it)
_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)   # (a plain int: compared with an enum, NumPy would go pixel by pixel)
# The rendering process: ``_render_job`` on a folder written by ``_render_elsewhere``.
_JOB = f"""\
import sys
try:
    import mujoco
except Exception as e:   # with some backends a missing system library already breaks the import
    print(f"import mujoco: {{type(e).__name__}}: {{e}}", file=sys.stderr)
    sys.exit({_CONTEXT_FAILED})
from camp_warp.gl import _render_job
sys.exit(_render_job(sys.argv[1]))
"""


def _imported_backend() -> str | None:
    """The backend whose context ``mujoco.Renderer`` makes in this process (fixed when mujoco was imported)."""
    cls = getattr(mujoco, "GLContext", None)
    module = getattr(cls, "__module__", "")
    return module.rsplit(".", 1)[-1] if module.startswith("mujoco.") and "gl_context" not in module else None


def _candidates() -> list[str]:
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    if wanted:
        return [wanted]
    if platform.system() == "Linux":
        return ["egl", "osmesa"]
    return [_imported_backend() or "default"]   # macOS and Windows: MuJoCo's own default works headless


_working: list[str] = []   # the backend that last rendered, tried first next time


class _NoContext(Exception):
    """No OpenGL context could be made with one backend."""


def _free_camera(view: dict) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = view["lookat"]
    cam.distance, cam.azimuth, cam.elevation = view["distance"], view["azimuth"], view["elevation"]
    return cam


_RENDERERS: dict = {}   # (model, width, height) -> mujoco.Renderer: its OpenGL context made once
_RENDERERS_KEPT = 2


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A kept ``mujoco.Renderer`` of ``model`` at this size (the last ``_RENDERERS_KEPT`` are kept)."""
    key = (id(model), width, height)
    if key in _RENDERERS and _RENDERERS[key][0] is model:
        return _RENDERERS[key][1]
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:   # each backend fails its own way (ImportError, FatalError, AttributeError, ...)
        raise _NoContext(f"{type(e).__name__}: {e}") from e
    while len(_RENDERERS) >= _RENDERERS_KEPT:
        _RENDERERS.pop(next(iter(_RENDERERS)))[1].close()
    _RENDERERS[key] = (model, renderer)
    return renderer


def _render_here(model: mujoco.MjModel, qpos: np.ndarray, camera: dict, width: int, height: int,
                 segment: bool = False) -> np.ndarray:
    """Frames (F, height, width, 3) uint8 through ``mujoco.Renderer`` in this process; with ``segment``, two
    segmentation images per frame (F, 2, height, width) int32: the geom id seen at each pixel (-1 where no geom is),
    and the same with the translucent obstacles left out (what the frames show through them). ``camera`` is one
    view for every frame or ``{"frames": [view, ...]}``, a view per frame; rows of ``qpos`` equal to the one before
    are posed once."""
    renderer = _renderer(model, width, height)
    if segment:
        renderer.enable_segmentation_rendering()
    else:
        renderer.disable_segmentation_rendering()
    data = mujoco.MjData(model)
    views = camera.get("frames") or [camera] * len(qpos)
    cams = [view["name"] if "name" in view else _free_camera(view) for view in views]
    # Every geom group: robots whose collision geoms sit in a hidden group (Menagerie's use group 3) show too.
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1
    through = mujoco.MjvOption()
    through.geomgroup[:] = 1
    through.geomgroup[SEE_THROUGH] = 0
    if segment:
        frames = np.empty((len(qpos), 2, height, width), np.int32)
        seen = np.empty((height, width, 2), np.int32)
    else:
        frames = np.empty((len(qpos), height, width, 3), np.uint8)
    for i, qp in enumerate(qpos):
        if i == 0 or not np.array_equal(qp, qpos[i - 1]):
            data.qpos[:] = qp
            mujoco.mj_forward(model, data)
        if not segment:
            renderer.update_scene(data, camera=cams[i], scene_option=option)
            renderer.render(out=frames[i])
            continue
        for k, opt in enumerate((option, through)):
            renderer.update_scene(data, camera=cams[i], scene_option=opt)
            renderer.render(out=seen)
            frames[i, k] = np.where(seen[..., 1] == _GEOM, seen[..., 0], -1)
    return frames


def _render_elsewhere(backend: str, model: mujoco.MjModel, qpos: np.ndarray, camera: dict, width: int,
                      height: int, segment: bool = False) -> np.ndarray:
    """``_render_here`` in a fresh Python process whose mujoco is imported with ``MUJOCO_GL=backend``."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend in ("egl", "osmesa"):
        env["PYOPENGL_PLATFORM"] = backend
    env["PYTHONPATH"] = os.pathsep.join([p for p in sys.path if p] + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    with tempfile.TemporaryDirectory(prefix="camp_render_") as tmp:
        work = Path(tmp)
        mujoco.mj_saveModel(model, str(work / "model.mjb"), None)
        np.save(work / "qpos.npy", qpos)
        (work / "job.json").write_text(json.dumps({"camera": camera, "width": width, "height": height,
                                                   "segment": segment}))
        limit = _PROCESS_SECONDS + _PROCESS_SECONDS_PER_FRAME * len(qpos) * max(1.0, width * height / (640 * 480))
        try:
            proc = subprocess.run([sys.executable, "-c", _JOB, str(work)], env=env, capture_output=True, text=True,
                                  check=False, timeout=limit)
        except subprocess.TimeoutExpired:
            raise _NoContext(f"the rendering process did not finish within {limit:g} s and was stopped") from None
        if proc.returncode == _CONTEXT_FAILED:
            raise _NoContext(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "no message")
        if proc.returncode != 0:
            raise CampError(f"rendering with MUJOCO_GL={backend} in a separate process failed "
                            f"(exit status {proc.returncode}):\n{proc.stderr[-4000:]}")
        return np.load(work / "frames.npy")


def _render_job(work: str) -> int:
    """Entry point of the rendering process: reads a job written by ``_render_elsewhere``, writes its frames."""
    work = Path(work)
    job = json.loads((work / "job.json").read_text())
    model = mujoco.MjModel.from_binary_path(str(work / "model.mjb"))
    try:
        frames = _render_here(model, np.load(work / "qpos.npy"), job["camera"], job["width"], job["height"],
                              job.get("segment", False))
    except _NoContext as e:
        print(e, file=sys.stderr)
        return _CONTEXT_FAILED
    np.save(work / "frames.npy", frames)
    return 0


def _backend_order() -> list[str]:
    candidates = _candidates()
    return [b for b in _working if b in candidates] + [b for b in candidates if b not in _working]


def renders_here() -> bool:
    """Whether ``render_images`` renders in this process (not in a rendering process started per call)."""
    order = _backend_order()
    return bool(order) and (order[0] == _imported_backend() or order[0] == "default")


def render_images(model: mujoco.MjModel, qpos: np.ndarray, camera: dict, width: int, height: int,
            segment: bool = False) -> np.ndarray:
    """Frames (F, height, width, 3) uint8 (with ``segment``, ``_render_here``'s segmentation) with the first backend that works."""
    order = _backend_order()
    failures = []
    for backend in order:
        try:
            if backend == _imported_backend() or backend == "default":
                frames = _render_here(model, qpos, camera, width, height, segment)
            else:
                frames = _render_elsewhere(backend, model, qpos, camera, width, height, segment)
        except _NoContext as e:
            failures.append(f"MUJOCO_GL={backend}: {e}")
            continue
        _working[:] = [backend]
        return frames
    only = " (MUJOCO_GL is set, so no other backend was tried)" if os.environ.get("MUJOCO_GL", "").strip() else ""
    raise CampError("no OpenGL backend could render (" + "; ".join(failures) + ")" + only + ". " + _GL_HELP)


@functools.lru_cache(maxsize=1)
def gl_backend() -> str | None:
    """The ``MUJOCO_GL`` backend that rendering uses here, or None when none works (probed once per process)."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    try:
        render_images(model, model.qpos0[None], {"lookat": [0, 0, 0], "distance": 1, "azimuth": 0, "elevation": 0}, 8, 8)
    except CampError:
        return None
    return _working[0]
