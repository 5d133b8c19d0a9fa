"""Scenes described in a small TOML or JSON file: the robot, obstacle primitives or meshes, start and goal.

Example (TOML; JSON takes the same keys)::

    name = "shelf"                 # the scene's task name in results
    seed = 0

    [robot]                        # optional: the default robot when absent
    mjcf = "ur5e_allegro.xml"      # relative to this file
    arm_joints = ["shoulder_pan_joint", ...]
    hand_joints = ["ffj0", ...]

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

    [[obstacles]]
    type = "mesh"
    file = "bracket.stl"           # read by trimesh; must be convex (split non-convex parts)
    pos = [0.5, 0.2, 0.1]
    scale = 0.001                  # optional (mm -> m)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from camp_warp import checks
from camp_warp.errors import InputError, JointNameError
from camp_warp.io import check_obstacle
from camp_warp.types import OBSTACLE_TYPES, Obstacle, Robot, Scene

IK_SEEDS = 32              # IK restarts per target set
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
    if not isinstance(data, dict):         # TOML is always a table; JSON may hold a list or a number
        raise InputError(f"scene file {path}: the file must hold one JSON object (name, seed, robot, start, goal, "
                         f"obstacles); got a {type(data).__name__}")
    return data


def _numbers(where: str, value, n: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError) as e:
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
    unknown = set(spec) - {"mjcf", "arm_joints", "hand_joints", "velocity_limit"}
    if unknown:
        raise InputError(f"[robot]: unknown keys {sorted(unknown)}")
    if "mjcf" not in spec:
        raise InputError("[robot] needs mjcf = \"path/to/model.xml\" (leave [robot] out for the default robot)")
    return load_robot(str(base / spec["mjcf"]), spec.get("arm_joints"), spec.get("hand_joints"),
                      spec.get("velocity_limit"))


# What a primitive's size lists in a file: these numbers alone, or three as save_scene writes them (the entries a
# type does not use are then ignored, as Obstacle ignores them; a plane's size may be MuJoCo's drawing size).
SIZES = {"box": (3, "hx, hy, hz half-extents"), "sphere": (1, "the radius"), "capsule": (2, "radius, half-length"),
         "cylinder": (2, "radius, half-height"), "plane": (0, "nothing")}


def _obstacle(i: int, spec: dict, base: Path) -> Obstacle:
    if not isinstance(spec, dict):
        raise InputError(f"obstacle {i} must be a table ([[obstacles]] with type = ...), got {spec!r}")
    where = f"obstacle {i} ({spec.get('name', spec.get('type', '?'))})"
    kind = spec.get("type")
    allowed = {"type", "name", "pos", "quat"} | ({"file", "scale"} if kind == "mesh" else {"size"})
    unknown = set(spec) - allowed
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)}; a {kind} takes {sorted(allowed)}")
    name = str(spec.get("name", f"{kind}_{i}"))
    pos = _numbers(f"{where} pos", spec.get("pos", [0, 0, 0]), 3)
    quat = _numbers(f"{where} quat", spec.get("quat", [1, 0, 0, 0]), 4)
    if kind == "mesh":
        import trimesh

        if "file" not in spec:
            raise InputError(f"{where}: a mesh needs file = \"part.stl\"")
        file = base / spec["file"]
        if not file.is_file():
            raise InputError(f"{where}: mesh file {file} does not exist")
        try:
            mesh = trimesh.load(file, force="mesh")
        except Exception as e:   # trimesh raises many types for unreadable files
            raise InputError(f"{where}: trimesh could not read {file}: {e}") from e
        scale = checks.real(f"{where} scale", spec.get("scale", 1.0), strict=True)
        v = np.asarray(mesh.vertices, float) * scale
        o = Obstacle("mesh", pos, quat, np.zeros(3), name, vertices=v, faces=np.asarray(mesh.faces, int))
    elif kind in SIZES:
        n, what = SIZES[kind]
        given = _numbers(f"{where} size", spec.get("size", [] if kind == "plane" else None))
        if len(given) not in (n, 3):
            raise InputError(f"{where}: a {kind}'s size gives {what} ({n} numbers), got {spec['size']!r}")
        size = np.zeros(3)
        size[: len(given)] = given
        o = Obstacle(str(kind), pos, quat, size, name)
    else:
        raise InputError(f"{where}: type {kind!r} is not supported; supported: {OBSTACLE_TYPES}")
    check_obstacle(o)
    return o


def _posture(robot: Robot, where: str, spec: dict, key: str, n: int, default) -> np.ndarray:
    value = spec.get(key, default)
    if isinstance(value, str):
        from camp_warp.scenes.tasks import POSTURES

        if robot.source != "default":
            raise InputError(f"{where}: posture names ({value!r}) are the default robot's; give {n} numbers")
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
    if "q" in spec:
        q = _numbers(f"[{name}] q", spec["q"], robot.n)
    else:
        arm_default = HOME_ARM if robot.source == "default" else 0.5 * (robot.lower + robot.upper)[: robot.n_arm]
        hand_default = "relaxed" if robot.source == "default" else 0.5 * (robot.lower + robot.upper)[robot.n_arm:]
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
        robot: use this robot instead of the file's [robot] (for planning many files in one batch).

    Raises:
        InputError: a missing or malformed file, a bad obstacle, unreachable targets.
        JointNameError, RobotModelError: from loading the robot.
    """
    path = Path(path)
    data = _read(path)
    unknown = set(data) - {"name", "seed", "robot", "start", "goal", "obstacles"}
    if unknown:
        raise InputError(f"scene file {path}: unknown keys {sorted(unknown)}")
    base = path.parent
    robot = robot or _robot(data.get("robot"), base)
    task = str(data.get("name", path.stem))
    seed = checks.seed(data.get("seed", 0), f"scene file {path}: seed")
    listed = data.get("obstacles", [])
    if not isinstance(listed, list):
        raise InputError(f"scene file {path}: obstacles must be a list of tables ([[obstacles]] in TOML), got "
                         f"{type(listed).__name__}")
    obstacles = tuple(_obstacle(i, o, base) for i, o in enumerate(listed))
    q_start = _configuration(robot, "start", data.get("start"), obstacles, task, seed)
    q_goal = _configuration(robot, "goal", data.get("goal"), obstacles, task, seed)
    return Scene(task, seed, robot, obstacles, q_start, q_goal, q_start.copy(), {"file": str(path)})


def save_scene(scene: Scene, path, mjcf: str | None = None) -> None:
    """Writes a scene as JSON (start and goal as joint values; mesh obstacles inline is not supported).

    Args:
        mjcf: the robot's MJCF path to record, for robots other than the default.
    """
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise InputError(f"save_scene writes .json files; got {path}")
    obstacles = []
    for o in scene.obstacles:
        if o.type == "mesh":
            raise InputError(f"obstacle {o.name!r} is a mesh: save it to a file and refer to it with file = ...")
        obstacles.append({"type": o.type, "name": o.name, "pos": list(map(float, o.pos)),
                          "quat": list(map(float, o.quat)), "size": list(map(float, o.size))})
    data: dict[str, Any] = {"name": scene.task, "seed": int(scene.seed)}
    if scene.robot.source != "default":
        if mjcf is None:
            raise InputError("a scene of a robot other than the default needs mjcf= (the model's path)")
        data["robot"] = {"mjcf": mjcf, "arm_joints": list(scene.robot.joint_names[: scene.robot.n_arm]),
                         "hand_joints": list(scene.robot.joint_names[scene.robot.n_arm:])}
    data["start"] = {"q": list(map(float, scene.q_start))}
    data["goal"] = {"q": list(map(float, scene.q_goal))}
    data["obstacles"] = obstacles
    path.write_text(json.dumps(data, indent=2))
