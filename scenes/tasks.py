"""The six task generators.

Each task samples its obstacles from ranges (per seed), keeps a fixed start (the home arm pose with a relaxed hand)
and a goal rule (fingertip or palm targets with a task hand posture), solves the goal and a witness at the task's
key place by batched IK on the FK kernels, and screens the draw: start, goal and witness must be collision-free
with a margin, the witness must sit within 10 mm of an obstacle, and for the four constrained tasks the straight
joint-space line from start to goal and the witness with the start hand must both collide. A draw that fails is
replaced by the next draw of the same seeded generator, so a seed always gives the same scene.

World frame: the robot base at the origin, z up, the workspace in front of it (+x). The hand frame (body
``palm``): z along the fingers, x the palm normal, y towards the thumb.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np

from camp_warp import checks
from camp_warp.collision import self_distance, world_distance
from camp_warp.errors import TaskError
from camp_warp.ik import AxisTarget, PointTarget, solve_ik
from camp_warp.types import Obstacle, Robot, Scene

TASKS = (
    "wall_traversal",
    "multi_sphere_avoidance",
    "narrow_passage_traversal",
    "ball_in_box_pregrasp",
    "display_button_press",
    "cabinet_cylinder_pregrasp",
)
CONSTRAINED_TASKS = TASKS[2:]

HOME_ARM = np.array([1.089, -2.769, 2.181, 0.588, -0.481, -1.571])
MAX_DRAWS = 40
START_GOAL_MARGIN = 0.003     # start and goal keep at least 3 mm from every obstacle
WITNESS_MAX_CLEARANCE = 0.010
LINE_CHECKS = 200
BEZEL_CLEARANCE = (0.003, 0.005)   # [m] play of the pointing finger in the display's bezel, each side
BALL_BOX_CLEARANCE = (0.005, 0.009)  # [m] play of the compact hand in the ball box's rim hole, each side
NARROW_CLEARANCE = (0.008, 0.0095)   # [m] play of the flat hand in the narrow passage's slot, each side
BALL_BOX_COLLAR = (0.07, 0.08)       # [m] depth of the collar that lines the rim hole below the rim

# Hand postures, in the order of the default robot's hand joints:
# thumb (opposition, abduction, mcp, ip), then index, middle, ring, little (abduction, mcp, pip).
POSTURES = {
    "relaxed": [0.9, 0.4, 0.3, 0.3, -0.2, 0.5, 0.6, 0.0, 0.5, 0.6, 0.1, 0.5, 0.6, 0.2, 0.5, 0.6],
    "flat": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    "flat_hooked": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 1.2, 0.0, 0.0, 1.2, 0.0, 0.0, 1.2],
    "compact": [1.15, 0.15, 0.3, 0.4, 0.0, 0.25, 0.35, 0.0, 0.25, 0.35, 0.0, 0.25, 0.35, 0.0, 0.25, 0.35],
    "open": [0.9, 0.85, 0.15, 0.15, -0.3, 0.35, 0.25, 0.0, 0.35, 0.25, 0.15, 0.35, 0.25, 0.3, 0.35, 0.25],
    "point": [1.2, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0, 0.0, 1.55, 1.85, 0.0, 1.55, 1.85, 0.0, 1.55, 1.85],
}

_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _box(name, center, half, quat=_IDENTITY) -> Obstacle:
    return Obstacle("box", np.asarray(center, float), np.asarray(quat, float), np.asarray(half, float), name)


def _frame(name, center, axis: int, hole: tuple[float, float], outer: tuple[float, float], thickness: float):
    """Four boxes forming a plate of size ``outer`` with a centred rectangular ``hole``, normal to world ``axis``.

    ``hole`` and ``outer`` are full sizes along the two other world axes, in increasing axis order.
    """
    u, v = [i for i in range(3) if i != axis]
    c = np.asarray(center, float)
    hu, hv = hole[0] / 2, hole[1] / 2
    ou, ov = outer[0] / 2, outer[1] / 2
    out = []
    for side, (cu, cv, su, sv) in {
        "low": (0.0, -(hv + ov) / 2, ou, (ov - hv) / 2),
        "high": (0.0, (hv + ov) / 2, ou, (ov - hv) / 2),
        "left": (-(hu + ou) / 2, 0.0, (ou - hu) / 2, hv),
        "right": ((hu + ou) / 2, 0.0, (ou - hu) / 2, hv),
    }.items():
        pos, half = c.copy(), np.zeros(3)
        pos[u] += cu
        pos[v] += cv
        half[axis], half[u], half[v] = thickness / 2, su, sv
        out.append(_box(f"{name}_{side}", pos, half))
    return out


@dataclass
class _Draw:
    """One sampled instance of a task: obstacles, goal and witness rules."""

    obstacles: list[Obstacle]
    goal_points: list[PointTarget]
    goal_axes: list[AxisTarget]
    goal_hand: str
    witness_points: list[PointTarget]
    witness_axes: list[AxisTarget]
    witness_hand: str
    info: dict = field(default_factory=dict)
    # Where the key place is not sized from the hand, the witness is slid along this direction until it sits
    # ``witness_gap`` from the nearest obstacle.
    witness_approach: np.ndarray | None = None
    witness_gap: float = 0.006


def _orient(fingers, palm_normal) -> list[AxisTarget]:
    return [AxisTarget("palm", np.array([0.0, 0.0, 1.0]), np.asarray(fingers, float)),
            AxisTarget("palm", np.array([1.0, 0.0, 0.0]), np.asarray(palm_normal, float))]


def _hand_extent(robot: Robot, posture: str, skip: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo, hi) (3,) of the hand's capsules (radius included) in the palm frame for a posture, leaving out
    the bodies whose names start with ``skip``."""
    key = f"extent:{posture}:{skip}"
    if key not in robot._cache:
        q = np.zeros(robot.n)
        q[robot.n_arm:] = POSTURES[posture]
        from camp_warp.collision import kinematics_numpy

        # On the CPU, as all of scene generation, whatever the default device: a GPU's float32 FK differs in the
        # last bits, which would move the holes sized from these bounds and change the scene of a seed.
        kin = kinematics_numpy(robot, q[None], device="cpu")
        palm = robot.body_names.index("palm")
        rot, org = kin["xmat"][0, palm], kin["xpos"][0, palm]
        hand = [c for c in range(robot.ncapsule) if (robot.body_dofs[robot.capsule_body[c], robot.n_arm:].any()
                or robot.capsule_body[c] == palm)
                and not (skip and robot.body_names[robot.capsule_body[c]].startswith(skip))]
        pts = []
        for c in hand:
            b = robot.capsule_body[c]
            for p in (robot.capsule_p0[c], robot.capsule_p1[c]):
                w = kin["xpos"][0, b] + kin["xmat"][0, b] @ p
                local = rot.T @ (w - org)
                r = robot.capsule_radius[c]
                pts += [local - r, local + r]
        pts = np.array(pts)
        robot._cache[key] = (pts.min(0), pts.max(0))
    return robot._cache[key]


# --- the six tasks --------------------------------------------------------------------------------------------


def _hand_rotation(fingers, palm_normal) -> np.ndarray:
    """World rotation of the palm frame (columns: palm normal, thumb side, fingers)."""
    z = np.asarray(fingers, float)
    x = np.asarray(palm_normal, float)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _palm_at(robot, origin, rot) -> PointTarget:
    """A target putting the palm frame's origin (the flange) at ``origin``: through the ``palm_center`` site."""
    return PointTarget("palm_center", np.asarray(origin, float) + rot @ robot.sites["palm_center"][1])


def _wall_traversal(rng, robot) -> _Draw:
    lo, hi = _hand_extent(robot, "relaxed")
    xw = rng.uniform(0.50, 0.56)
    yc, zc = rng.uniform(-0.12, 0.12), rng.uniform(0.28, 0.40)
    w, h = rng.uniform(0.24, 0.30), rng.uniform(0.24, 0.30)
    wall = _frame("wall", (xw, yc, zc), 0, (w, h), (1.2, 2 * zc), 0.02)
    rot = _hand_rotation((1, 0, 0), (0, 0, -1))   # hand x -> world -z, hand y -> world y
    axes = _orient((1, 0, 0), (0, 0, -1))
    goal = np.array([xw + rng.uniform(0.08, 0.12), yc + rng.uniform(-0.03, 0.03), zc + rng.uniform(-0.03, 0.03)])
    # Key place: the hand in the opening; it starts well above the opening's lower edge and is slid down until it
    # passes a few millimetres over it.
    clear = rng.uniform(0.004, 0.008)
    origin = np.array([xw - 0.03, yc - 0.5 * (lo[1] + hi[1]), zc - h / 2 + clear + 0.05])
    return _Draw(wall, [PointTarget("palm_center", goal)], axes, "relaxed",
                 [_palm_at(robot, origin, rot)], axes, "relaxed", {"opening": (w, h)},
                 witness_approach=np.array([0.0, 0.0, -1.0]), witness_gap=clear)


def _multi_sphere(rng, robot) -> _Draw:
    lo, hi = _hand_extent(robot, "relaxed")
    goal = np.array([rng.uniform(0.58, 0.68), rng.uniform(-0.25, 0.25), rng.uniform(0.22, 0.40)])
    start_palm = np.array([0.30, 0.0, 0.42])
    spheres = []
    n = rng.integers(4, 7)
    tries = 0
    while len(spheres) < n and tries < 500:
        tries += 1
        r = rng.uniform(0.04, 0.065)
        s = rng.uniform(0.1, 0.9)
        c = start_palm + s * (goal - start_palm) + rng.normal(0, 0.09, 3)
        if c[0] < 0.42 or np.linalg.norm(c - goal) < r + 0.16 or c[2] - r < 0.02:
            continue
        if any(np.linalg.norm(c - o.pos) < r + o.size[0] + 0.09 for o in spheres):
            continue
        spheres.append(Obstacle("sphere", c, _IDENTITY.copy(), np.array([r, 0, 0]), f"sphere{len(spheres)}"))
    rot = _hand_rotation((1, 0, 0), (0, 0, -1))
    axes = _orient((1, 0, 0), (0, 0, -1))
    # Key place: the hand passing beside the sphere nearest the middle of the reach, a few millimetres from it.
    mid = 0.5 * (start_palm + goal)
    near = min(spheres, key=lambda o: np.linalg.norm(o.pos - mid))
    clear = rng.uniform(0.004, 0.008)
    r = near.size[0]
    if near.pos[1] >= mid[1]:   # sphere on the thumb side (+y)
        oy = near.pos[1] - r - clear - hi[1]
    else:
        oy = near.pos[1] + r + clear - lo[1]
    origin = np.array([near.pos[0] - 0.12, oy, near.pos[2] + 0.5 * (lo[0] + hi[0])])
    towards = np.array([0.0, 1.0 if near.pos[1] >= mid[1] else -1.0, 0.0])
    return _Draw(spheres, [PointTarget("palm_center", goal)], axes, "relaxed",
                 [_palm_at(robot, origin, rot)], axes, "relaxed",
                 witness_approach=towards, witness_gap=clear)


def _narrow_passage(rng, robot) -> _Draw:
    lo, hi = _hand_extent(robot, "flat")
    mid = 0.5 * (lo + hi)
    clear = rng.uniform(*NARROW_CLEARANCE)
    gap = (hi[0] - lo[0]) + 2 * clear                 # slot height: the flat hand's thickness plus clearance
    width = (hi[1] - lo[1]) + rng.uniform(0.02, 0.04)  # slot width: the flat hand's span plus some room
    thick = rng.uniform(0.02, 0.03)
    x_near = rng.uniform(0.50, 0.56)
    yc, zc = rng.uniform(-0.08, 0.08), rng.uniform(0.26, 0.36)
    wall = _frame("slot_wall", (x_near + thick / 2, yc, zc), 0, (width, gap), (1.2, 2 * zc), thick)
    rot = _hand_rotation((1, 0, 0), (0, 0, -1))
    axes = _orient((1, 0, 0), (0, 0, -1))
    centre = np.array([0.0, yc, zc]) - rot @ np.array([mid[0], mid[1], 0.0])
    # Goal: palm in the slot, fingers through it and hooked behind the wall; witness: the flat hand in the slot.
    goal = centre + np.array([x_near - 0.008, 0, 0])
    witness = centre + np.array([x_near - 0.006, 0, 0])
    return _Draw(wall, [_palm_at(robot, goal, rot)], axes, "flat_hooked",
                 [_palm_at(robot, witness, rot)], axes, "flat", {"slot": (width, gap), "clearance": clear})


def _ball_in_box(rng, robot) -> _Draw:
    lo, hi = _hand_extent(robot, "compact")
    mid = 0.5 * (lo + hi)
    rot = _hand_rotation((0, 0, -1), (1, 0, 0))
    clear = rng.uniform(*BALL_BOX_CLEARANCE)
    hole = (hi[0] - lo[0] + 2 * clear, hi[1] - lo[1] + 2 * clear)   # hand x along world x, hand y along -y
    inner = rng.uniform(0.22, 0.26)
    height = rng.uniform(0.22, 0.25)
    t = 0.01
    cx, cy, z0 = rng.uniform(0.50, 0.58), rng.uniform(-0.12, 0.12), rng.uniform(0.02, 0.08)
    r_ball = rng.uniform(0.03, 0.036)
    half_out = inner / 2 + t
    obs = [
        _box("box_bottom", (cx, cy, z0 - t / 2), (half_out, half_out, t / 2)),
        _box("box_wall_back", (cx + inner / 2 + t / 2, cy, z0 + height / 2), (t / 2, half_out, height / 2)),
        _box("box_wall_front", (cx - inner / 2 - t / 2, cy, z0 + height / 2), (t / 2, half_out, height / 2)),
        _box("box_wall_left", (cx, cy + inner / 2 + t / 2, z0 + height / 2), (inner / 2, t / 2, height / 2)),
        _box("box_wall_right", (cx, cy - inner / 2 - t / 2, z0 + height / 2), (inner / 2, t / 2, height / 2)),
    ]
    rim_z = z0 + height + t / 2
    # The lid is the rim: a plate over the box with a hole that only the compact hand passes.
    hole_c = np.array([cx, cy, rim_z])
    obs += _frame("box_rim", hole_c, 2, hole, (inner + 2 * t, inner + 2 * t), t)
    # Under the rim a collar lines the hole: the hand passes a tube, not a plate, so its fingers must keep the
    # compact envelope over the collar's whole depth at once.
    depth, wall = rng.uniform(*BALL_BOX_COLLAR), 0.006
    zc = rim_z - t / 2 - depth / 2
    hx, hy = hole[0] / 2, hole[1] / 2
    obs += [
        _box("box_collar_front", (cx - hx - wall / 2, cy, zc), (wall / 2, hy + wall, depth / 2)),
        _box("box_collar_back", (cx + hx + wall / 2, cy, zc), (wall / 2, hy + wall, depth / 2)),
        _box("box_collar_right", (cx, cy - hy - wall / 2, zc), (hx, wall / 2, depth / 2)),
        _box("box_collar_left", (cx, cy + hy + wall / 2, zc), (hx, wall / 2, depth / 2)),
    ]
    axes = _orient((0, 0, -1), (1, 0, 0))
    # Witness: the compact hand in the rim hole, fingertips below the rim.
    witness = hole_c - rot @ np.array([mid[0], mid[1], 0.0]) + np.array([0, 0, t / 2 + 0.012])
    # Goal: the open hand around the ball (on a stand), in front of the fingers, the wrist just above the rim.
    ball_local = np.array([0.06 + r_ball, 0.005, 0.208 - r_ball])
    goal = witness.copy()
    goal[2] = rim_z + t / 2 + 0.004
    ball = goal + rot @ ball_local
    obs.append(Obstacle("sphere", ball, _IDENTITY.copy(), np.array([r_ball, 0, 0]), "ball"))
    stand_h = ball[2] - r_ball - z0
    obs.append(Obstacle("cylinder", np.array([ball[0], ball[1], z0 + stand_h / 2]), _IDENTITY.copy(),
                        np.array([0.012, stand_h / 2, 0]), "ball_stand"))
    return _Draw(obs, [_palm_at(robot, goal, rot)], axes, "open",
                 [_palm_at(robot, witness, rot)], axes, "compact",
                 {"hole": hole, "collar_depth": depth, "ball_radius": r_ball})


def _button_press(rng, robot) -> _Draw:
    xp = rng.uniform(0.58, 0.66)
    yb, zb = rng.uniform(-0.12, 0.12), rng.uniform(0.25, 0.40)
    # The bezel is as deep as the pointing finger reaches past the curled ones, less a few millimetres: with the
    # finger on the button the other fingers hover just in front of the bezel.
    _, hi_rest = _hand_extent(robot, "point", skip="index")
    _, hi_all = _hand_extent(robot, "point")
    stand_off = 0.011
    depth = hi_all[2] - hi_rest[2] + stand_off - rng.uniform(0.004, 0.008)
    clear = rng.uniform(*BEZEL_CLEARANCE)
    hole = 2 * 0.0095 + 2 * clear
    r_btn = rng.uniform(0.007, 0.009)
    panel_t = 0.02
    obs = [_box("display", (xp + panel_t / 2, yb, zb), (panel_t / 2, 0.25, 0.2))]
    obs.append(Obstacle("cylinder", np.array([xp - 0.004, yb, zb]), np.array([np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]),
                        np.array([r_btn, 0.004, 0]), "button"))
    obs += _frame("bezel", (xp - depth / 2, yb, zb), 0, (hole, hole), (0.12, 0.12), depth)
    axes = _orient((1, 0, 0), (0, 0, -1))
    tip_goal = np.array([xp - stand_off, yb, zb])   # the tip site is on the finger's surface, 3 mm from the button
    tip_witness = tip_goal - np.array([0.004, 0.0, 0.0])
    return _Draw(obs, [PointTarget("index_tip", tip_goal)], axes, "point",
                 [PointTarget("index_tip", tip_witness)], axes, "point", {"bezel_hole": hole, "depth": depth})


def _cabinet(rng, robot) -> _Draw:
    lo, hi = _hand_extent(robot, "compact")
    mid = 0.5 * (lo + hi)
    rot = _hand_rotation((1, 0, 0), (0, 1, 0))        # hand x -> world y, hand y -> world z
    clear = rng.uniform(0.005, 0.009)
    win = (hi[0] - lo[0] + 2 * clear, hi[1] - lo[1] + 2 * clear)   # (world y, world z)
    x_front = rng.uniform(0.48, 0.54)
    yc, z0 = rng.uniform(-0.10, 0.10), rng.uniform(0.12, 0.20)
    inner_h, inner_w, depth = 0.32, 0.44, 0.30
    t = 0.015
    zc = z0 + inner_h / 2
    obs = [
        _box("cabinet_bottom", (x_front + depth / 2, yc, z0 - t / 2), (depth / 2 + t, inner_w / 2 + t, t / 2)),
        _box("cabinet_top", (x_front + depth / 2, yc, z0 + inner_h + t / 2), (depth / 2 + t, inner_w / 2 + t, t / 2)),
        _box("cabinet_back", (x_front + depth + t / 2, yc, zc), (t / 2, inner_w / 2 + t, inner_h / 2)),
        _box("cabinet_left", (x_front + depth / 2, yc + inner_w / 2 + t / 2, zc), (depth / 2, t / 2, inner_h / 2)),
        _box("cabinet_right", (x_front + depth / 2, yc - inner_w / 2 - t / 2, zc), (depth / 2, t / 2, inner_h / 2)),
    ]
    # The front barrier: a plate over the whole front with a window that only the compact hand passes.
    win_c = np.array([x_front + t / 2, yc + rng.uniform(-0.05, 0.0), zc + rng.uniform(-0.04, 0.04)])
    obs += _frame("barrier", win_c, 0, win, (inner_w + 0.2, inner_h + 0.2), t)
    axes = _orient((1, 0, 0), (0, 1, 0))
    witness = win_c - rot @ np.array([mid[0], mid[1], 0.0])
    witness[0] = x_front - 0.006
    # Goal: the open hand around an upright cylinder behind the barrier, palm in the window.
    r_cyl = rng.uniform(0.03, 0.036)
    cyl_local = np.array([0.06 + r_cyl, 0.0, 0.155])
    goal = witness + np.array([-0.002, 0.0, 0.0])
    cyl = goal + rot @ cyl_local
    cyl[2] = z0 + 0.1
    obs.append(Obstacle("cylinder", cyl, _IDENTITY.copy(), np.array([r_cyl, 0.1, 0]), "cylinder"))
    return _Draw(obs, [_palm_at(robot, goal, rot)], axes, "open",
                 [_palm_at(robot, witness, rot)], axes, "compact", {"window": win, "cylinder_radius": r_cyl})


_BUILDERS: dict[str, Callable] = {
    "wall_traversal": _wall_traversal,
    "multi_sphere_avoidance": _multi_sphere,
    "narrow_passage_traversal": _narrow_passage,
    "ball_in_box_pregrasp": _ball_in_box,
    "display_button_press": _button_press,
    "cabinet_cylinder_pregrasp": _cabinet,
}


# --- solving and screening -------------------------------------------------------------------------------------


def start_configuration(robot: Robot) -> np.ndarray:
    q = np.zeros(robot.n)
    q[: robot.n_arm] = HOME_ARM
    q[robot.n_arm:] = POSTURES["relaxed"]
    return q


def _solve(robot, scene, points, axes, hand, rng, margin) -> tuple[np.ndarray, float] | None:
    """Best IK solution over a batch of seeds near home, or None when none meets the targets."""
    nseed = 24
    q0 = np.tile(start_configuration(robot), (nseed, 1))
    q0[:, robot.n_arm:] = POSTURES[hand]
    q0[1:, : robot.n_arm] += rng.normal(0.0, 0.35, (nseed - 1, robot.n_arm))
    active = np.arange(robot.n) < robot.n_arm
    res = solve_ik(robot, q0, points, axes, scene=scene, active=active, iterations=100, margin=margin + 0.002)
    ok = (res.error < 0.004) & (res.axis_error < 0.01) & (res.clearance >= 0.0)
    if not ok.any():
        return None
    # Prefer the solution closest to home (a natural arm pose), among those that meet the targets.
    cost = np.linalg.norm(res.q[:, : robot.n_arm] - HOME_ARM, axis=1) + np.where(ok, 0.0, np.inf)
    i = int(np.argmin(cost))
    return res.q[i], float(res.clearance[i])


def _clearance(scene, q) -> tuple[np.ndarray, np.ndarray]:
    """Smallest environment distance and smallest self-pair distance (B,) for configurations q (B, n)."""
    q = np.atleast_2d(q)
    env = world_distance(scene, q, device="cpu").min(axis=-1)
    own = self_distance(scene.robot, q, device="cpu").min(axis=-1)
    return env, own


def _free(scene, q, margin: float = 0.0) -> np.ndarray:
    env, own = _clearance(scene, q)
    return (env > margin) & (own > 0.0)


def _line_collides(scene, qa, qb) -> bool:
    s = np.linspace(0.0, 1.0, LINE_CHECKS)[:, None]
    return bool(not np.all(_free(scene, (1 - s) * qa + s * qb)))


def make_scene(task: str, seed: int = 0, robot: Robot | None = None) -> Scene:
    """Samples one scene of a task.

    Args:
        task: one of ``TASKS``.
        seed: the same seed gives the same scene.
        robot: the robot (default: ``load_robot()``); the task postures need the default hand's joints.

    Raises:
        TaskError: an unknown task, or a robot the tasks cannot be posed for.
    """
    if not isinstance(task, str) or task not in _BUILDERS:
        raise TaskError(f"unknown task {task!r}; the tasks are {TASKS}")
    seed = checks.seed(seed)
    if robot is None:
        robot = _default_robot()
    elif not isinstance(robot, Robot):
        raise TaskError(f"robot must be a Robot (from load_robot()) or None for the default; got "
                        f"{type(robot).__name__} {robot!r}")
    from camp_warp.robots.default_robot import ARM_JOINTS, hand_joint_names

    if robot.joint_names != ARM_JOINTS + hand_joint_names():
        raise TaskError("the task generators pose the default robot's hand; pass a robot with its 22 joints "
                        f"{ARM_JOINTS + hand_joint_names()}")
    rng = np.random.default_rng([seed, TASKS.index(task)])
    q_start = start_configuration(robot)
    rejected: dict[str, int] = {}
    for draw_index in range(MAX_DRAWS):
        draw = _BUILDERS[task](rng, robot)
        scene = Scene(task, seed, robot, tuple(draw.obstacles), q_start, q_start, q_start, dict(draw.info))
        reason = _screen(scene, draw, rng, q_start)
        if isinstance(reason, str):
            rejected[reason] = rejected.get(reason, 0) + 1
            continue
        q_goal, witness = reason
        info = dict(draw.info, draws=draw_index + 1, rejected=rejected)
        return Scene(task, int(seed), robot, tuple(draw.obstacles), q_start, q_goal, witness, info)
    raise TaskError(f"{task} seed {seed}: no usable draw in {MAX_DRAWS} tries (rejected: {rejected})")


def _screen(scene: Scene, draw: _Draw, rng, q_start):
    robot = scene.robot
    if not _free(scene, q_start, START_GOAL_MARGIN)[0]:
        return "start in collision"
    goal = _solve(robot, scene, draw.goal_points, draw.goal_axes, draw.goal_hand, rng, START_GOAL_MARGIN)
    if goal is None:
        return "goal IK failed"
    q_goal, _ = goal
    q_goal = q_goal.copy()
    q_goal[robot.n_arm:] = POSTURES[draw.goal_hand]
    if not _free(scene, q_goal, START_GOAL_MARGIN)[0]:
        return "goal too close"
    points = list(draw.witness_points)
    for _round in range(4):
        wit = _solve(robot, scene, points, draw.witness_axes, draw.witness_hand, rng, 0.001)
        if wit is None:
            return "witness IK failed"
        witness, _ = wit
        env = _clearance(scene, witness)[0][0]
        if draw.witness_approach is None or env <= WITNESS_MAX_CLEARANCE:
            break
        shift = (env - draw.witness_gap) * draw.witness_approach
        points = [PointTarget(p.site, p.position + shift, p.weight) for p in points]
    if not _free(scene, witness)[0]:
        return "witness in collision"
    if env > WITNESS_MAX_CLEARANCE:
        return "witness clearance over 10 mm"
    if scene.task in CONSTRAINED_TASKS:
        if not _line_collides(scene, q_start, q_goal):
            return "straight line free"
        swapped = witness.copy()
        swapped[robot.n_arm:] = q_start[robot.n_arm:]
        if _free(scene, swapped)[0]:
            return "witness free with the start hand"
    return q_goal, witness


def make_scenes(tasks: str | Sequence[str], seeds: Iterable[int], robot: Robot | None = None,
                processes: int | None = None) -> list[Scene]:
    """``make_scene(task, seed, robot)`` of many scenes, drawn in the worker processes: the same scenes as one at a
    time (each scene's draws are its own), generated up to ``processes`` (default: the CPU count) at once.

    Args:
        tasks: one task for every seed, or one task per seed.
        seeds: the scenes' seeds.
        robot: the robot (default: ``load_robot()``), as for ``make_scene``.
        processes: worker processes (1: in this process).

    Raises:
        TaskError: an unknown task, tasks and seeds of different lengths, or a scene ``make_scene`` refuses.
    """
    from camp_warp import workers

    seeds = [checks.seed(s) for s in seeds]
    tasks = [tasks] * len(seeds) if isinstance(tasks, str) else list(tasks)
    if len(tasks) != len(seeds):
        raise TaskError(f"make_scenes: {len(tasks)} tasks for {len(seeds)} seeds; give one task, or one per seed")
    for task in tasks:
        if not isinstance(task, str) or task not in _BUILDERS:
            raise TaskError(f"unknown task {task!r}; the tasks are {TASKS}")
    if robot is not None and not isinstance(robot, Robot):
        raise TaskError(f"robot must be a Robot (from load_robot()) or None for the default; got "
                        f"{type(robot).__name__} {robot!r}")
    if processes is not None and (isinstance(processes, bool) or not isinstance(processes, int) or processes < 1):
        raise TaskError(f"make_scenes: processes must be a positive integer or None; got {processes!r}")
    mine = robot if robot is not None else _default_robot()
    nproc = workers.worker_count(len(seeds), processes)
    if nproc <= 1:
        return [make_scene(t, s, mine) for t, s in zip(tasks, seeds)]
    # The workers draw with the default robot (loaded once each) or the given one, and send back everything but
    # the robot, which every scene then shares with the caller.
    drawn = workers.run(nproc, _drawn, [(t, s, robot) for t, s in zip(tasks, seeds)])
    return [Scene(t, s, mine, *fields) for t, s, fields in zip(tasks, seeds, drawn)]


def _drawn(job) -> tuple:
    task, seed, robot = job
    sc = make_scene(task, seed, robot)
    return sc.obstacles, sc.q_start, sc.q_goal, sc.witness, sc.info


_DEFAULT_ROBOT: list[Robot] = []


def _default_robot() -> Robot:
    if not _DEFAULT_ROBOT:
        from camp_warp.robot import load_robot

        _DEFAULT_ROBOT.append(load_robot())
    return _DEFAULT_ROBOT[0]
