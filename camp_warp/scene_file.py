"""Scenes described in a small TOML or JSON file: the robot, obstacle primitives or meshes, start and goal.

Example (TOML; JSON takes the same keys)::

    name = "shelf"                 # the scene's task name in results
    seed = 0

    [robot]                        # optional: the default robot when absent
    mjcf = "ur5e_allegro.xml"      # relative to this file; without it, the default robot's model
    arm_joints = ["shoulder_pan_joint", ...]   # q's order (required with mjcf)
    hand_joints = ["ffj0", ...]
    velocity_limit = 3.14          # optional: one value or one per joint [rad/s or m/s]
    unchecked_links = ["camera"]   # optional: links without collision geoms, accepted unchecked (load_robot)
    acceleration_limit = 6.0       # optional: one value or one per joint [rad/s^2 or m/s^2], for retiming
    exclude_pairs = [["link_a", "link_b"]]   # optional: link pairs never checked against each other (load_robot)
    padding = -0.001                         # optional: [m] added to every capsule's radius (load_robot)

    [start]
    q = [0.0, ...]                 # all joints, in the robot's order, or:
    arm = [1.09, -2.77, ...]       #   the arm joints, and
    hand = "relaxed"               #   hand joints as numbers or a posture name of the default robot

    [goal]
    arm = [...]                    # the initial guess when fingertip targets are given
    hand = "open"
    targets = { index_tip = [0.55, 0.0, 0.30] }   # site -> world position [m], solved by batched IK

    [[obstacles]]
    type = "box"                   # box | sphere | capsule | cylinder | plane | mesh
    pos = [0.6, 0.0, 0.2]
    size = [0.1, 0.2, 0.01]        # as camp_warp.Obstacle documents per type
    quat = [1, 0, 0, 0]            # optional
    rgba = [0.9, 0.5, 0.6, 0.6]    # optional: the colour in renders

    [[obstacles]]
    type = "mesh"
    file = "bracket.stl"           # read by trimesh; a non-convex mesh becomes its convex parts (CoACD)
    pos = [0.5, 0.2, 0.1]
    scale = 0.001                  # optional (mm -> m)

    [witness]                      # optional (default: the start): a configuration at the task's key place, as
    q = [...]                      #   [start]; save_scene writes it, planning does not read it

    [info]                         # optional: notes on the scene (scene.info); "file" is set on loading to
    source = "shelf survey 3"      #   the file's path, and save_scene writes dates as text
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from camp_warp import checks
from camp_warp.errors import CampError, InputError, JointNameError
from camp_warp.export import write_atomically
from camp_warp.io import check_scene
from camp_warp.obstacles import OBSTACLE_TYPES, Obstacle, check_obstacle, convex_parts
from camp_warp.types import Robot, Scene

IK_SEEDS = 32              # IK restarts per target set
# What trimesh's loaders raise on a file they cannot read: a damaged header or body, an unknown format, an
# index past the end, a binary file read as text.
_UNREADABLE_MESH = (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError, NotImplementedError,
                    EOFError, struct.error, zlib.error)
IK_TOLERANCE = 0.005       # [m] largest accepted target error


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InputError(f"scene file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise InputError(f"scene file {path}: use a .toml or .json file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"scene file {path}: not UTF-8 text ({e.reason} at byte {e.start})") from e
    try:
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except (ValueError, TypeError) as e:   # tomllib.TOMLDecodeError and json.JSONDecodeError are ValueErrors
        raise InputError(f"scene file {path}: {e}") from e
    except RecursionError:                 # "[[[[..." nested deeper than the parser recurses
        raise InputError(f"scene file {path}: nested too deeply to read (a scene file holds tables and lists of "
                         f"numbers a few levels deep)") from None
    if not isinstance(data, dict):         # TOML is always a table; JSON may hold a list or a number
        raise InputError(f"scene file {path}: the file must hold one JSON object (name, seed, robot, start, goal, "
                         f"obstacles); got a {type(data).__name__}")
    return data


def _numbers(where: str, value, n: int | None = None) -> np.ndarray:
    """A list of numbers from a file (not strings or booleans, which NumPy would turn into numbers), or one of the
    defaults, which are arrays."""
    if not isinstance(value, np.ndarray) and not (
            isinstance(value, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
        raise InputError(f"{where}: expected {n if n is not None else 'a list of'} numbers, got {value!r}")
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError, OverflowError) as e:
        raise InputError(f"{where}: expected numbers, got {value!r}") from e
    if a.ndim != 1 or (n is not None and len(a) != n) or not np.all(np.isfinite(a)):
        raise InputError(f"{where}: expected {n if n is not None else 'a list of'} finite numbers, got {value!r}")
    return a


def _robot(spec: dict | None, base: Path) -> Robot:
    from camp_warp.robot import load_robot

    if spec is None or spec == {}:
        return load_robot()
    if not isinstance(spec, dict):
        raise InputError(f"robot must be a table ([robot] with mjcf = \"path/to/model.xml\"), got {spec!r}")
    unknown = set(spec) - {"mjcf", "arm_joints", "hand_joints", "velocity_limit", "acceleration_limit",
                           "unchecked_links", "exclude_pairs", "padding"}
    if unknown:
        raise InputError(f"[robot]: unknown keys {sorted(unknown)}")
    for key in ("arm_joints", "hand_joints", "unchecked_links"):
        if key in spec and not (isinstance(spec[key], list) and all(isinstance(n, str) for n in spec[key])):
            raise InputError(f"[robot] {key} must be a list of {'link' if key == 'unchecked_links' else 'joint'} "
                         f"names, got {spec[key]!r}")
    limit = spec.get("velocity_limit")
    if limit is not None:
        limit = float(_numbers("[robot] velocity_limit", [limit])[0]) if np.ndim(limit) == 0 else \
            _numbers("[robot] velocity_limit", limit)
    acc = spec.get("acceleration_limit")
    if acc is not None:
        acc = float(_numbers("[robot] acceleration_limit", [acc])[0]) if np.ndim(acc) == 0 else \
            _numbers("[robot] acceleration_limit", acc)
    pairs = spec.get("exclude_pairs", [])
    if not (isinstance(pairs, list) and all(isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) for n in p)
                                            for p in pairs)):
        raise InputError(f"[robot] exclude_pairs must be a list of [link, link] name pairs, got {pairs!r}")
    padding = spec.get("padding", 0.0)
    if isinstance(padding, bool) or not isinstance(padding, (int, float)):
        raise InputError(f"[robot] padding must be a number of metres, got {padding!r}")
    extra = {"unchecked_links": spec.get("unchecked_links", ()), "acceleration_limit": acc,
             "exclude_pairs": [tuple(p) for p in pairs], "padding": float(padding)}
    if "mjcf" not in spec:   # the default robot, with its joints chosen or ordered as the file says
        return load_robot(None, spec.get("arm_joints"), spec.get("hand_joints"), limit, **extra)
    if not isinstance(spec["mjcf"], str):
        raise InputError(f"[robot] mjcf must be a path, got {spec['mjcf']!r}")
    return load_robot(str(base / spec["mjcf"]), spec.get("arm_joints"), spec.get("hand_joints"), limit, **extra)


def _joint_order(spec) -> tuple[str, ...] | None:
    """The joint order a file's [robot] records (arm joints, then hand joints), or None where it lists none."""
    if not isinstance(spec, dict) or "arm_joints" not in spec or "hand_joints" not in spec:
        return None
    return tuple(spec["arm_joints"]) + tuple(spec["hand_joints"])


def _is_default_order(robot: Robot, group: str) -> bool:
    """Whether ``robot`` is the default model with the default joints of ``group`` ("arm" or "hand") in their
    default order: where the default robot's named postures and home arm apply."""
    from camp_warp.robots.default_robot import ARM_JOINTS, hand_joint_names

    names = robot.arm_joint_names if group == "arm" else robot.hand_joint_names
    return robot.source == "default" and tuple(names) == tuple(ARM_JOINTS if group == "arm" else hand_joint_names())


# What a primitive's size lists in a file: these numbers alone, or three as save_scene writes them (the entries a
# type does not use are then ignored, as Obstacle ignores them; a plane's size may be MuJoCo's drawing size).
SIZES = {"box": (3, "hx, hy, hz half-extents"), "sphere": (1, "the radius"), "capsule": (2, "radius, half-length"),
         "cylinder": (2, "radius, half-height"), "plane": (0, "nothing")}


def _obstacle(i: int, spec: dict, base: Path) -> tuple[str, tuple[Obstacle, ...]]:
    if not isinstance(spec, dict):
        raise InputError(f"obstacle {i} must be a table ([[obstacles]] with type = ...), got {spec!r}")
    where = f"obstacle {i} ({spec.get('name', spec.get('type', '?'))})"
    kind = spec.get("type")
    if not isinstance(kind, str):
        raise InputError(f"{where}: type must be one of {OBSTACLE_TYPES}, got {kind!r}")
    allowed = {"type", "name", "pos", "quat", "rgba"} | ({"file", "scale"} if kind == "mesh" else {"size"})
    unknown = set(spec) - allowed
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)}; a {kind} takes {sorted(allowed)}")
    name = str(spec.get("name", f"{kind}_{i}"))
    pos = _numbers(f"{where} pos", spec.get("pos", [0, 0, 0]), 3)
    quat = _numbers(f"{where} quat", spec.get("quat", [1, 0, 0, 0]), 4)
    rgba = tuple(float(x) for x in _numbers(f"{where} rgba", spec["rgba"], 4)) if "rgba" in spec else \
        Obstacle.rgba
    if not all(0 <= x <= 1 for x in rgba):
        raise InputError(f"{where}: rgba takes four numbers in [0, 1], got {spec['rgba']!r}")
    if kind == "mesh":
        import trimesh

        if not isinstance(spec.get("file"), str):
            raise InputError(f"{where}: a mesh needs file = \"part.stl\", got {spec.get('file')!r}")
        file = base / spec["file"]
        if not file.is_file():
            raise InputError(f"{where}: mesh file {file} does not exist")
        try:
            mesh = trimesh.load(file, force="mesh")
        except _UNREADABLE_MESH as e:   # what trimesh's loaders raise on damaged or foreign files
            raise InputError(f"{where}: trimesh could not read {file}: {e}") from e
        scale = checks.real(f"{where} scale", spec.get("scale", 1.0), strict=True)
        v = np.asarray(mesh.vertices, float) * scale
        o = Obstacle("mesh", pos, quat, np.zeros(3), name, rgba, vertices=v, faces=np.asarray(mesh.faces, int))
        return name, convex_parts(o)   # a non-convex mesh as its convex parts (name[k]), which MuJoCo collides exactly
    elif kind in SIZES:
        n, what = SIZES[kind]
        given = _numbers(f"{where} size", spec.get("size", [] if kind == "plane" else None))
        if len(given) not in (n, 3):
            raise InputError(f"{where}: a {kind}'s size gives {what} ({n} numbers), got {spec['size']!r}")
        size = np.zeros(3)
        size[: len(given)] = given
        o = Obstacle(kind, pos, quat, size, name, rgba)
    else:
        raise InputError(f"{where}: type {kind!r} is not supported; supported: {OBSTACLE_TYPES}")
    check_obstacle(o)
    return name, (o,)


def _posture(robot: Robot, where: str, spec: dict, key: str, n: int, default) -> np.ndarray:
    value = spec.get(key, default)
    if isinstance(value, str):
        from camp_warp.scenes.tasks import POSTURES

        if not _is_default_order(robot, "hand"):
            raise InputError(f"{where}: posture names ({value!r}) are for the default robot's hand joints in their "
                             f"default order; give {n} numbers")
        if value not in POSTURES:
            raise InputError(f"{where}: unknown posture {value!r}; known: {sorted(POSTURES)}")
        return np.asarray(POSTURES[value], float)
    return _numbers(f"{where} {key}", value, n)


def _configuration(robot: Robot, name: str, spec: dict, obstacles, task: str, seed: int) -> np.ndarray:
    from camp_warp.scenes.tasks import HOME_ARM

    if spec is None:
        raise InputError(f"[{name}] is missing")
    if not isinstance(spec, dict):
        raise InputError(f"{name} must be a table ([{name}] with q = [...] or arm = [...]), got {spec!r}")
    unknown = set(spec) - {"q", "arm", "hand", "targets"}
    if unknown:
        raise InputError(f"[{name}]: unknown keys {sorted(unknown)}")
    if "q" in spec and ("arm" in spec or "hand" in spec):
        raise InputError(f"[{name}]: give q (all joints) or arm and hand, not both")
    if "q" in spec:
        q = _numbers(f"[{name}] q", spec["q"], robot.n)
    else:
        middle = 0.5 * (robot.lower + robot.upper)
        arm_default = HOME_ARM if _is_default_order(robot, "arm") else middle[: robot.n_arm]
        hand_default = "relaxed" if _is_default_order(robot, "hand") else middle[robot.n_arm:]
        q = np.r_[_numbers(f"[{name}] arm", spec.get("arm", arm_default), robot.n_arm),
                  _posture(robot, f"[{name}]", spec, "hand", robot.n_hand, hand_default)]
    targets = spec.get("targets")
    if targets is not None and not isinstance(targets, dict):
        raise InputError(f"[{name}] targets must be a table of site = [x, y, z], got {targets!r}")
    if targets:
        q = _solve_targets(robot, name, q, targets, obstacles, task, seed)
    return q


def _solve_targets(robot: Robot, name: str, q0: np.ndarray, targets: dict, obstacles, task, seed) -> np.ndarray:
    """Site targets through batched IK from the given configuration and perturbed restarts."""
    from camp_warp.ik import PointTarget, solve_ik

    points = []
    for site, pos in targets.items():
        if site not in robot.sites:
            raise JointNameError(f"[{name}] targets: unknown site {site!r}; the robot has {sorted(robot.sites)}")
        points.append(PointTarget(site, _numbers(f"[{name}] targets.{site}", pos, 3)))
    scene = Scene(task, seed, robot, tuple(obstacles), q0, q0, q0)
    rng = np.random.default_rng([seed, 7])
    span = robot.upper - robot.lower
    init = q0 + rng.normal(0.0, 0.15, (IK_SEEDS, robot.n)) * np.minimum(span, 2 * np.pi) / (2 * np.pi)
    init[0] = q0
    res = solve_ik(robot, np.clip(init, robot.lower, robot.upper), points, scene=scene, iterations=150)
    good = (res.error <= IK_TOLERANCE) & (res.clearance > 0)
    if not good.any():
        best = int(np.argmin(res.error))
        raise InputError(f"[{name}] targets: no collision-free configuration reaches them (best error "
                         f"{res.error[best] * 1000:.1f} mm, clearance {res.clearance[best] * 1000:.1f} mm); move the "
                         f"targets or give a closer initial arm")
    k = np.flatnonzero(good)[np.argmin(np.abs(res.q[good] - q0).sum(axis=1))]
    return res.q[k]


def load_scene(path, robot: Robot | None = None) -> Scene:
    """Reads a scene file (.toml or .json); relative mesh and MJCF paths are relative to the file.

    Args:
        robot: use this robot instead of the file's [robot] (for planning many files in one batch); where the file
            records its joints, the robot must have the same joints in the same order.

    Raises:
        InputError: a missing or malformed file, a bad obstacle, unreachable targets.
        JointNameError, RobotModelError: from loading the robot, or a ``robot`` whose joints are not the file's.
    """
    path = checks.path("scene file", path)
    try:
        return _load_scene(path, robot)
    except CampError as e:   # each message names the file, whichever part of it was wrong
        if str(path) in str(e):
            raise
        raise type(e)(f"scene file {path}: {e}") from e


def _load_scene(path: Path, robot: Robot | None) -> Scene:
    data = _read(path)
    unknown = set(data) - {"name", "seed", "robot", "start", "goal", "witness", "obstacles", "info"}
    if unknown:
        raise InputError(f"scene file {path}: unknown keys {sorted(unknown)}")
    base = path.parent
    if robot is None:
        robot = _robot(data.get("robot"), base)
    else:
        recorded = _joint_order(data.get("robot"))
        if recorded is not None and recorded != tuple(robot.joint_names):
            first = next((i for i, (a, b) in enumerate(zip(recorded, robot.joint_names)) if a != b),
                         min(len(recorded), robot.n))
            raise JointNameError(f"scene file {path}: its joint values are for the joints {list(recorded)} that its "
                                 f"[robot] arm_joints and hand_joints list, in this order; the robot given has "
                                 f"{list(robot.joint_names)} (they differ first at position {first}). Load it without "
                                 f"robot= (the file's robot) or with a robot of the file's joints and order")
    task = data.get("name", path.stem)
    if not isinstance(task, str) or not task:
        raise InputError(f"scene file {path}: name must be a non-empty string (the scene's task name in results), "
                         f"got {task!r}")
    seed = checks.seed(data.get("seed", 0), f"scene file {path}: seed")
    listed = data.get("obstacles", [])
    if not isinstance(listed, list):
        raise InputError(f"scene file {path}: obstacles must be a list of tables ([[obstacles]] in TOML), got "
                         f"{type(listed).__name__}")
    given = [_obstacle(i, o, base) for i, o in enumerate(listed)]
    obstacles = tuple(part for _, parts in given for part in parts)
    # Said, never silent: which meshes became how many convex parts.
    split = {name: len(parts) for name, parts in given if parts[0].name != name}
    q_start = _configuration(robot, "start", data.get("start"), obstacles, task, seed)
    q_goal = _configuration(robot, "goal", data.get("goal"), obstacles, task, seed)
    witness = q_start.copy() if "witness" not in data else \
        _configuration(robot, "witness", data["witness"], obstacles, task, seed)
    info = data.get("info", {})
    if not isinstance(info, dict):
        raise InputError(f"scene file {path}: info must be a table of notes on the scene, got {type(info).__name__}")
    for key in ("file", "convex_parts"):
        if key in info:
            raise InputError(f"scene file {path}: info.{key} is {_SET_ON_LOADING[key]}, set on loading; give the note "
                             f"another name")
    if split:
        info = {**info, "convex_parts": split}
        logging.getLogger("camp_warp").info("scene file %s: non-convex meshes split into convex parts: %s", path,
                                            split)
    return Scene(task, seed, robot, obstacles, q_start, q_goal, witness, {**info, "file": str(path)})


_SET_ON_LOADING = {"file": "where a loaded scene was read from",
                   "convex_parts": "how many convex parts each non-convex mesh of a loaded scene became"}


def _plain(where: str, value):
    """``value`` as JSON holds it (NumPy numbers and arrays as numbers and lists, tuples as lists)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, (datetime.date, datetime.time)):   # TOML dates and times: JSON keeps their text
        return value.isoformat()
    if isinstance(value, float) and not np.isfinite(value):
        raise InputError(f"{where} is {value}, which a scene file cannot hold")
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(f"{where}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, dict):
        for k in value:
            if not isinstance(k, str):
                raise InputError(f"{where} has the key {k!r} ({type(k).__name__}): a scene file's table keys are "
                                 f"strings")
        return {k: _plain(f"{where}[{k!r}]", v) for k, v in value.items()}
    raise InputError(f"{where} holds a {type(value).__name__}, which a scene file cannot hold (numbers, strings, "
                     f"lists and tables of them)")


def save_scene(scene: Scene, path, mjcf: str | None = None) -> None:
    """Writes a scene as JSON: the robot's joint order and velocity limits, start, goal and witness as joint values,
    the obstacles (mesh obstacles are not written inline: save the mesh to a file and refer to it in a scene file)
    and ``scene.info`` (numbers, strings, lists and tables of them; anything else is refused, not dropped).

    Args:
        mjcf: for a robot other than the default, its MJCF path as opened from the current folder (default: the
            file the robot was loaded from); it is recorded relative to the scene file's folder.
    """
    path = checks.path("path", path)
    if path.suffix.lower() != ".json":
        raise InputError(f"save_scene writes .json files; got {path}")
    check_scene(scene)
    obstacles = []
    for o in scene.obstacles:
        if o.type == "mesh":
            raise InputError(f"obstacle {o.name!r} is a mesh: save it to a file and refer to it with file = ...")
        obstacles.append({"type": o.type, "name": o.name, "pos": list(map(float, o.pos)),
                          "quat": list(map(float, o.quat)), "size": list(map(float, o.size)),
                          "rgba": list(map(float, o.rgba))})
    robot = scene.robot
    spec: dict[str, Any] = {}
    if robot.source != "default":
        if mjcf is None and Path(robot.source).is_file():
            mjcf = robot.source
        if mjcf is None:
            raise InputError(f"this robot was loaded from {robot.source}, not a file: pass mjcf= (the path of an "
                             f"MJCF file of it) so that the scene file can name its model")
        if not Path(mjcf).is_file():
            raise InputError(f"mjcf={mjcf!r}: no such file (give the path as opened from the current folder)")
        spec["mjcf"] = Path(os.path.relpath(Path(mjcf).resolve(), path.parent.resolve())).as_posix()
    spec["arm_joints"] = list(robot.arm_joint_names)
    spec["hand_joints"] = list(robot.hand_joint_names)
    spec["velocity_limit"] = list(map(float, robot.velocity_limit))
    if robot.acceleration_limit is not None:
        spec["acceleration_limit"] = list(map(float, robot.acceleration_limit))
    if robot.unchecked_links:
        spec["unchecked_links"] = list(robot.unchecked_links)
    if robot.excluded_pairs:
        spec["exclude_pairs"] = [list(p) for p in robot.excluded_pairs]
    if robot.padding:
        spec["padding"] = float(robot.padding)
    # The witness is written where it is not the start, which a file without [witness] gives.
    witness = None if scene.witness is None or np.array_equal(scene.witness, scene.q_start) else scene.witness
    for label, q in (("start", scene.q_start), ("goal", scene.q_goal), ("witness", witness)):
        if q is not None and not np.all(np.isfinite(q)):
            raise InputError(f"the scene's {label} holds a non-finite value, which a scene file cannot hold")
    # "file" is where a loaded scene was read from; loading sets it again.
    info = _plain("scene.info", {k: v for k, v in scene.info.items() if k != "file"})
    data: dict[str, Any] = {"name": scene.task, "seed": int(scene.seed), "robot": spec,
                            "start": {"q": list(map(float, scene.q_start))},
                            "goal": {"q": list(map(float, scene.q_goal))}}
    if witness is not None:
        data["witness"] = {"q": list(map(float, witness))}
    data["obstacles"] = obstacles
    if info:
        data["info"] = info
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    write_atomically(path, lambda f: f.write(text))
