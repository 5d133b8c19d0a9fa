"""What every planner checks before it starts: the scenes, their starts and goals, the options; and a scene's
identity (``scene_key``), from which every random stream of its plan is drawn.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from camp_warp.collision import self_distance
from camp_warp.errors import InputError
from camp_warp.io import check_q, check_scene, put_robot
from camp_warp.types import PlanOptions, Scene


class PlanInputError(InputError):
    """A scene or option that planning cannot start from."""


def scene_list(scenes) -> list[Scene]:
    """``scenes`` as a list of Scene objects, or a PlanInputError that says what was passed instead."""
    if isinstance(scenes, Scene):
        raise PlanInputError("plan_batch takes a list of scenes; for one scene call plan(scene)")
    if isinstance(scenes, (str, bytes)) or not hasattr(scenes, "__iter__"):
        raise PlanInputError(f"plan_batch takes a list of Scene objects; got {type(scenes).__name__}")
    scenes = list(scenes)
    for i, s in enumerate(scenes):
        if not isinstance(s, Scene):
            raise PlanInputError(f"scenes[{i}] is a {type(s).__name__}, not a Scene (make one with make_scene or "
                                 f"load_scene)")
    return scenes


def check_inputs(scenes: Sequence[Scene], options: PlanOptions) -> None:
    if not scenes:
        raise PlanInputError("plan_batch needs at least one scene; got an empty list")
    for s in scenes:
        try:
            check_scene(s)
        except InputError as e:
            raise PlanInputError(str(e)) from e
    robot = scenes[0].robot
    for s in scenes:
        if s.robot is not robot:
            raise PlanInputError("every scene of one batch must use the same Robot object; load the robot once and "
                                 "pass it to make_scene(..., robot=robot) or load_scene(path, robot=robot)")
    if not robot.mjcf:
        raise PlanInputError("this robot was loaded from an MjModel, which keeps no MJCF, so the exact check that "
                             "ends every plan cannot build its scenes; load the robot from its MJCF file or an MjSpec")
    for s in scenes:
        for label, q in (("start", s.q_start), ("goal", s.q_goal)):
            q = check_q(robot, q, f"{s.task} seed {s.seed} {label}")
            if q.ndim != 1:
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} has shape {q.shape}; expected one "
                                     f"configuration, shape ({robot.n},)")
            bad = np.flatnonzero((q < robot.lower) | (q > robot.upper))
            if len(bad):
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} is outside the joint limits at "
                                     f"{[robot.joint_names[i] for i in bad]}")
            env, own, env_where, own_where = closest_contacts(s, q)
            if env <= 0 or own <= 0:
                where = "; ".join(w for d, w in ((env, env_where), (own, own_where)) if d <= 0)
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} is in collision on the robot's capsule "
                                     f"model (environment {env * 1000:.1f} mm, self {own * 1000:.1f} mm; {where})"
                                     + _exact_view(s, q, label, env, own))
            if env <= options.clearance or own <= options.clearance:
                where = "; ".join(w for d, w in ((env, env_where), (own, own_where)) if d <= options.clearance)
                raise PlanInputError(f"{s.task} seed {s.seed}: the {label} keeps {min(env, own) * 1000:.2f} mm "
                                     f"(environment {env * 1000:.2f} mm, self {own * 1000:.2f} mm; {where}), not "
                                     f"more than PlanOptions.clearance ({options.clearance * 1000:.2f} mm), so no "
                                     f"trajectory from it can pass the exact check; lower the clearance or move the "
                                     f"{label}")
        need = np.abs(np.asarray(s.q_goal, float) - np.asarray(s.q_start, float)) / robot.velocity_limit
        j = int(np.argmax(need))
        if need[j] > options.duration * (1 + 1e-9):
            raise PlanInputError(f"{s.task} seed {s.seed}: within PlanOptions.duration ({options.duration:g} s) "
                                 f"joint {robot.joint_names[j]!r} cannot move from start to goal under its velocity "
                                 f"limit ({robot.velocity_limit[j]:g}); that takes at least {need[j]:.4g} s")


def _exact_view(scene: Scene, q: np.ndarray, label: str, env: float, own: float) -> str:
    """What MuJoCo says of a configuration the capsule model finds in collision, for the message: where MuJoCo finds
    it free, that the capsule cover is conservative, with both distances and what to do."""
    from camp_warp.validation import measure

    from camp_warp.types import ValidationOptions

    cap = ValidationOptions().margin                  # MuJoCo measures distances up to the margin
    exact_env, exact_own = (float(v[0]) for v in measure(scene, np.asarray(q, float)[None], device="cpu"))
    said = ", ".join(f"{what} {f'{d * 1000:.1f} mm' if d < cap else f'at least {cap * 1000:g} mm'}"
                     for what, d in (("environment", exact_env), ("self", exact_own)))
    if exact_env <= 0 or exact_own <= 0:
        return f"; MuJoCo agrees ({said})"
    fix = []
    if env <= 0:
        fix.append(f"move the {label} at least {-env * 1000:.1f} mm further from the obstacle")
    if own <= 0:
        robot = scene.robot
        a, b = robot.self_pairs[int(np.argmin(self_distance(robot, q, device="cpu")))]
        links = [robot.body_names[robot.capsule_body[c]] for c in (a, b)]
        fix.append(f"if links {links[0]!r} and {links[1]!r} cannot touch, load the robot with "
                   f"load_robot(..., exclude_pairs=[({links[0]!r}, {links[1]!r})]) (or exclude_pairs in the scene "
                   f"file's [robot], or an MJCF <exclude body1=... body2=...>), or move the {label}")
    shrink = np.ceil(-min(env, own) * 1e4 + 5) / 1e4 + scene.robot.padding   # 0.5 mm beyond the contact, in 0.1 mm
    return (f". MuJoCo finds it free ({said}): the planner's capsules cover box, cylinder and mesh geoms conservatively "
            "(Robot.geom_volume_ratio says by how much), so the planner cannot start there; " + "; ".join(fix)
            + f", or shrink the covers with load_robot(..., padding={-shrink:.4g}) (the exact check still judges "
            "the true geoms), or give the robot capsule or sphere collision geoms, which the capsule model holds "
            "exactly")


def closest_contacts(scene: Scene, q: np.ndarray) -> tuple[float, float, str, str]:
    """The smallest obstacle and self distances of ``q`` on the capsule model, and in words which capsule and
    obstacle, and which two capsules, they are between: what a message about a start or goal in collision names."""
    import warp as wp

    from camp_warp.collision import forward_kinematics_device, scene_obstacles, world_distance_device

    robot = scene.robot
    env, own, env_where, own_where = np.inf, np.inf, "", ""
    if scene.obstacles:
        ra = put_robot(robot, "cpu")
        kin = forward_kinematics_device(ra, wp.array(np.asarray(q, np.float32)[None], dtype=float, device="cpu"),
                                        robot.ncapsule)
        d, nearest, _ = world_distance_device(ra, scene_obstacles(scene, "cpu"),
                                              wp.zeros(1, dtype=int, device="cpu"), kin, robot.ncapsule, False)
        d, nearest = d.numpy()[0], nearest.numpy()[0]
        c = int(np.argmin(d))
        env = float(d[c])
        o = int(nearest[c])
        ob = scene.obstacles[o]
        env_where = (f"capsule {robot.capsule_name(c)} nearest obstacle {o} "
                     f"({ob.type}{' ' + repr(ob.name) if ob.name else ''})")
    if robot.npair:
        ds = self_distance(robot, q, device="cpu")
        k = int(np.argmin(ds))
        own = float(ds[k])
        a, b = robot.self_pairs[k]
        own_where = f"capsules {robot.capsule_name(a)} and {robot.capsule_name(b)} nearest each other"
    return env, own, env_where, own_where


def scene_key(scene: Scene) -> int:
    """A number that identifies a scene by its task and seed (not by its place in a batch)."""
    import zlib

    return zlib.crc32(scene.task.encode()) % 100_000 * 100_000 + int(scene.seed) % 100_000
