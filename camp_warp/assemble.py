"""An arm and a hand as one robot model, from MJCF or URDF.

``assemble(arm, hand, mount=...)`` (and ``camp-warp robot``) reads each model, deletes its purely visual geoms,
mounts the hand on the arm at a site or body with an explicit transform, and records the arm/hand joint split in the
model (the custom texts ``camp_arm_joints`` and ``camp_hand_joints``), so that ``load_robot`` of the file it writes
needs no joint lists. ``read_model`` reads a URDF the way ``load_robot`` does: ``package://`` mesh paths resolved,
fixed links kept (a flange or tool frame to mount on), and the joints' ``<limit velocity=...>`` kept as the
``camp_velocity_limit`` numeric.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

from camp_warp.errors import RobotModelError

ARM_TEXT, HAND_TEXT = "camp_arm_joints", "camp_hand_joints"
VELOCITY_NUMERIC = "camp_velocity_limit"
MOUNT_SITE = "camp_mount"
_MOVABLE = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
# MuJoCo's URDF compiler options for a robot to mount things on: keep the mesh paths as given (resolved here), keep
# fixed links as bodies (MuJoCo fuses them into their parents by default), keep the visual geoms (deleted later).
_URDF_COMPILER = '<mujoco><compiler strippath="false" fusestatic="false" discardvisual="false"/></mujoco>'


def is_urdf(path: str | Path) -> bool:
    """Whether a model file is URDF (its root element is ``<robot>``)."""
    try:
        for _, element in ET.iterparse(str(path), events=("start",)):
            return element.tag == "robot"
    except ET.ParseError as e:
        raise RobotModelError(f"{str(path)!r} is not well-formed XML: {e}") from e
    return False


def strip_visual_geoms(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Deletes the purely visual geoms (contype = conaffinity = 0) of ``spec`` and the meshes no geom uses any more
    (a Menagerie model's visual meshes, which a stripped copy does not ship); returns ``spec``."""
    for g in list(spec.geoms):
        if g.contype == 0 and g.conaffinity == 0:
            spec.delete(g)
    used = {g.meshname for g in spec.geoms}
    for m in list(spec.meshes):
        if m.name not in used:
            spec.delete(m)
    return spec


def _package_file(uri: str, package: str, rest: str, base: Path) -> Path:
    """The file of a ``package://PACKAGE/REST`` URI: under a folder of ROS_PACKAGE_PATH, or a folder named PACKAGE
    at or above the URDF's folder (or beside one of those), else REST relative to the URDF's folder."""
    roots = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    tried = []
    for root in roots:
        tried += [root / package / rest, root / rest]
    for folder in (base, *base.parents):
        tried += [folder / rest] if folder.name == package else []
        tried.append(folder / package / rest)
    tried.append(base / rest)
    for candidate in tried:
        if candidate.is_file():
            return candidate.resolve()
    raise RobotModelError(
        f"the URDF's mesh {uri!r}: no package {package!r} with {rest!r} in ROS_PACKAGE_PATH, at or above "
        f"{str(base)!r}, or beside the URDF; set ROS_PACKAGE_PATH to the folder that holds the package")


def _urdf_velocities(root: ET.Element) -> dict[str, float]:
    """Velocity limits of the URDF's moving joints that state one (``<limit velocity=...>``)."""
    out = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") in ("revolute", "continuous", "prismatic") and limit is not None \
                and limit.get("velocity") is not None and float(limit.get("velocity")) > 0:
            out[joint.get("name")] = float(limit.get("velocity"))
    return out


def read_model(path: str | Path) -> mujoco.MjSpec:
    """An MJCF or URDF file as an ``MjSpec``, its mesh files at absolute paths (so that the model can be written
    anywhere). A URDF keeps its fixed links as bodies and its joints' velocity limits (``camp_velocity_limit``,
    where every moving joint states one)."""
    path = Path(path)
    if not path.is_file():
        raise RobotModelError(f"robot model file not found: {str(path)!r}")
    if not is_urdf(path):
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as e:
            raise RobotModelError(f"MuJoCo rejected the MJCF {str(path)!r}: {e}") from e
        _absolute_meshes(spec, path.parent)
        return spec
    text = path.read_text()
    base = path.parent.resolve()
    text = re.sub(r"package://([^/\"']+)/([^\"']+)",
                  lambda m: str(_package_file(m.group(0), m.group(1), m.group(2), base)), text)
    # Plain relative mesh paths are relative to the URDF's folder (MuJoCo would read them from the working one).
    text = re.sub(r"(filename\s*=\s*[\"'])(?![/\\]|[A-Za-z]:|file://)([^\"']+)",
                  lambda m: m.group(1) + str((base / m.group(2)).resolve()), text)
    root = ET.fromstring(text)
    if root.find("mujoco") is None:
        text = re.sub(r"(<robot\b[^>]*>)", lambda m: m.group(1) + _URDF_COMPILER, text, count=1)
    try:
        spec = mujoco.MjSpec.from_string(text)
        spec.compile()
    except ValueError as e:
        raise RobotModelError(f"MuJoCo rejected the URDF {str(path)!r}: {e}") from e
    _absolute_meshes(spec, base)
    _set_velocities(spec, _urdf_velocities(root))
    return spec


def _absolute_meshes(spec: mujoco.MjSpec, folder: Path) -> None:
    meshdir = folder / spec.meshdir if spec.meshdir else folder
    for mesh in spec.meshes:
        if mesh.file and not Path(mesh.file).is_absolute():
            mesh.file = str((meshdir / mesh.file).resolve())
    spec.meshdir = ""


def _movable_joints(model: mujoco.MjModel) -> list[str]:
    return [model.joint(j).name for j in range(model.njnt) if int(model.jnt_type[j]) in _MOVABLE]


def _velocities(spec: mujoco.MjSpec) -> dict[str, float]:
    """Per joint name, the velocity limit the model's ``camp_velocity_limit`` numeric gives it (none: empty)."""
    model = spec.compile()
    try:
        data = np.asarray(model.numeric(VELOCITY_NUMERIC).data, float)
    except KeyError:
        return {}
    if len(data) != model.njnt:
        return {}
    return {model.joint(j).name: float(v) for j, v in enumerate(data)}


def _set_velocities(spec: mujoco.MjSpec, limits: dict[str, float]) -> None:
    """The ``camp_velocity_limit`` numeric from ``limits`` (by joint name), where it names every moving joint (a
    value for each of the model's joints, in its order); otherwise none, so that ``load_robot`` says it assumed
    them."""
    for numeric in list(spec.numerics):
        if numeric.name.endswith(VELOCITY_NUMERIC):
            spec.delete(numeric)
    model = spec.compile()
    names = [model.joint(j).name for j in range(model.njnt)]
    if not names or any(n not in limits for n in _movable_joints(model)):
        return
    spec.add_numeric(name=VELOCITY_NUMERIC, data=[limits.get(n, 1.0) for n in names])


def recorded_joints(model: mujoco.MjModel) -> tuple[list[str], list[str]] | None:
    """The arm and hand joints a model records (``assemble``'s custom texts), or None."""
    found = []
    for name in (ARM_TEXT, HAND_TEXT):
        k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
        if k < 0:
            return None
        adr, size = int(model.text_adr[k]), int(model.text_size[k])
        found.append(bytes(model.text_data[adr: adr + size]).split(b"\0")[0].decode().split())
    return found[0], found[1]


def _spec_of(model) -> mujoco.MjSpec:
    if isinstance(model, mujoco.MjSpec):
        return model.copy()
    return read_model(model)


def _mount_frame(arm: mujoco.MjSpec, mount: str | None):
    """The body the hand goes on and the mount's pose in it: a site's, or a body's own frame. Without ``mount``,
    the arm's one last body (the end of its chain)."""
    if mount is not None:
        for site in arm.sites:
            if site.name == mount:   # its pose as compiled (an euler, axisangle, xyaxes or zaxis orientation too)
                compiled = arm.compile().site(mount)
                return site.parent, np.array(compiled.pos, float), np.array(compiled.quat, float)
        for body in arm.bodies:
            if body.name == mount:
                return body, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        raise RobotModelError(f"the arm has no site or body {mount!r}; its sites are "
                              f"{[s.name for s in arm.sites if s.name]} and its bodies "
                              f"{[b.name for b in arm.bodies if b.name][1:]}")
    leaves = [b for b in arm.bodies if b.name != "world" and not b.bodies]
    if len(leaves) != 1:
        raise RobotModelError(f"the arm ends in {len(leaves)} bodies {[b.name for b in leaves]}: say which the "
                              "hand goes on with mount= (a site or body name)")
    return leaves[0], np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])


def assemble(arm, hand, mount: str | None = None, pos: Sequence[float] = (0.0, 0.0, 0.0),
             quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0), prefix: str = "hand/") -> mujoco.MjSpec:
    """One arm + hand model for ``load_robot``.

    Args:
        arm, hand: MJCF or URDF paths, or ``MjSpec`` (copied, not changed).
        mount: the arm's site or body the hand goes on (None: the arm's one last body).
        pos, quat: the hand's base frame in the mount's frame [m] and (w, x, y, z): the flange-to-hand transform.
        prefix: put before the hand's names (so that the two models' names cannot clash).

    Returns:
        The model as an ``MjSpec``: visual geoms deleted, the joint split recorded (``camp_arm_joints``,
        ``camp_hand_joints``), velocity limits kept where both models give every joint's.
    """
    arm_spec, hand_spec = (strip_visual_geoms(_spec_of(m)) for m in (arm, hand))
    quat = np.asarray(quat, float)
    pos = np.asarray(pos, float)
    if pos.shape != (3,) or quat.shape != (4,) or not (np.isfinite(pos).all() and np.isfinite(quat).all()) \
            or np.linalg.norm(quat) < 1e-9:
        raise RobotModelError(f"the mount transform needs pos (3 numbers) and a nonzero quat (w, x, y, z); got "
                              f"pos={pos.tolist()}, quat={quat.tolist()}")
    arm_model, hand_model = arm_spec.compile(), hand_spec.compile()
    arm_joints, hand_joints = _movable_joints(arm_model), [prefix + n for n in _movable_joints(hand_model)]
    if not arm_joints or not hand_joints:
        raise RobotModelError(f"the {'arm' if not arm_joints else 'hand'} has no hinge or slide joint")
    velocity = _velocities(arm_spec) | {prefix + k: v for k, v in _velocities(hand_spec).items()}
    body, site_pos, site_quat = _mount_frame(arm_spec, mount)
    frame_quat = np.zeros(4)
    mujoco.mju_mulQuat(frame_quat, site_quat, quat / np.linalg.norm(quat))
    frame_pos = np.zeros(3)
    mujoco.mju_rotVecQuat(frame_pos, pos, site_quat)
    taken = {s.name for s in arm_spec.sites}
    name = next(n for n in (MOUNT_SITE, *(f"{MOUNT_SITE}_{k}" for k in range(1, len(taken) + 2))) if n not in taken)
    site = body.add_site(name=name, pos=site_pos + frame_pos, quat=frame_quat)
    for numeric in list(hand_spec.numerics):          # merged below, by joint name
        if numeric.name == VELOCITY_NUMERIC:
            hand_spec.delete(numeric)
    # The simulation options are the arm's (a hand's own, such as a contact cone, matter to no plan): copied over, so
    # that attaching does not report each difference at every compile.
    for key in ("impratio", "cone", "timestep", "integrator", "jacobian", "solver", "iterations", "tolerance",
                "noslip_iterations", "ls_iterations", "gravity", "wind", "density", "viscosity"):
        if hasattr(arm_spec.option, key):
            setattr(hand_spec.option, key, getattr(arm_spec.option, key))
    arm_spec.attach(hand_spec, prefix=prefix, site=site)
    for text in list(arm_spec.texts):
        if text.name in (ARM_TEXT, HAND_TEXT):
            arm_spec.delete(text)
    arm_spec.add_text(name=ARM_TEXT, data=" ".join(arm_joints))
    arm_spec.add_text(name=HAND_TEXT, data=" ".join(hand_joints))
    try:
        _set_velocities(arm_spec, velocity)
    except ValueError as e:
        raise RobotModelError(f"MuJoCo rejected the assembled robot: {e}") from e
    return arm_spec
