"""Time parameterisation: a planned path timed so that a controller can follow it within velocity, acceleration
and, where asked, jerk limits, and its export in the shape of a ROS 2 ``trajectory_msgs/JointTrajectory``.

The timed trajectory is the clamped cubic spline through the waypoints (at rest at both ends) over time stamps
that the parameterisation chooses: each segment is first given the time its fastest joint needs at its velocity
limit, segments whose spline breaks a limit are stretched, and the whole timing is finally scaled by the one
factor that brings the worst segment to its limits (velocity falls with the scale, acceleration with its square,
jerk with its cube). The peaks are exact, not sampled: on each segment the spline's velocity is a quadratic (its
peak at an end or at the vertex), its acceleration linear (peak at an end) and its jerk constant.

A controller that interpolates the exported points with their velocities and accelerations (quintic Hermite, as
ros2_control's joint trajectory controller does) runs this very spline: the quintic with a cubic's values and
first two derivatives at both ends is that cubic. Between the waypoints the spline leaves the straight segments
that the exact check densified; ``TimedTrajectory.sample`` gives its configurations for a check of its own
(``camp-warp retime --task ...`` runs it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from camp_warp import checks
from camp_warp.errors import InputError
from camp_warp.types import Robot

_STRETCH_ROUNDS = 60        # rounds of stretching the segments that break a limit, before the final scaling
_NS = 1_000_000_000


@dataclass(frozen=True, eq=False)
class TimedTrajectory:
    """Waypoints with time stamps, velocities and accelerations: the knots of a clamped cubic spline."""

    joint_names: tuple[str, ...]
    time: np.ndarray            # (T,) [s] from 0, strictly increasing, whole nanoseconds
    positions: np.ndarray       # (T, n) [rad or m]
    velocities: np.ndarray      # (T, n) [/s]
    accelerations: np.ndarray   # (T, n) [/s^2]
    velocity_limit: np.ndarray          # (n,) the limits it was timed for
    acceleration_limit: np.ndarray      # (n,)
    jerk_limit: np.ndarray | None       # (n,) or None where not asked

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    def spline(self) -> CubicSpline:
        return CubicSpline(self.time, self.positions, bc_type="clamped")

    def sample(self, per_segment: int = 8) -> np.ndarray:
        """The spline's configurations at ``per_segment`` equal steps of every segment, both ends included:
        ((T - 1) * per_segment + 1, n)."""
        if isinstance(per_segment, bool) or not isinstance(per_segment, (int, np.integer)) or per_segment < 1:
            raise InputError(f"samples a segment must be a whole number >= 1; got {per_segment!r}")
        t = np.concatenate([np.linspace(a, b, per_segment, endpoint=False) for a, b in
                            zip(self.time[:-1], self.time[1:])] + [self.time[-1:]])
        q = self.spline()(t)
        q[:: per_segment] = self.positions     # the knots exactly
        return q

    def peaks(self) -> dict[str, np.ndarray]:
        """Per joint, the largest |velocity|, |acceleration| and |jerk| anywhere on the spline (exact)."""
        return dict(zip(("velocity", "acceleration", "jerk"), _peaks(self.spline(), np.diff(self.time))))

    def __repr__(self) -> str:
        return (f"TimedTrajectory({self.positions.shape[0]} waypoints x {len(self.joint_names)} joints, "
                f"{self.duration:.3f} s)")


def _limits(name: str, value, robot: Robot, default) -> np.ndarray | None:
    if value is None:
        value = default
    if value is None:
        return None
    try:
        out = np.broadcast_to(np.asarray(value, dtype=np.float64), (robot.n,)).copy()
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be one number or {robot.n} numbers (one per joint, in the order of "
                         f"robot.joint_names); got {value!r}") from e
    bad = ~(np.isfinite(out) & (out > 0))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name} of joint {robot.joint_names[k]!r} is {float(out[k])!r}; limits must be finite "
                         f"and > 0")
    return out


def _peaks(spline: CubicSpline, h: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per segment and joint (T - 1, n): the exact peak |velocity|, |acceleration| and |jerk| of ``spline``."""
    c3, c2, c1 = spline.c[0], spline.c[1], spline.c[2]       # q = c3 x^3 + c2 x^2 + c1 x + c0 on [0, h]
    hh = h[:, None]
    v0, v1 = np.abs(c1), np.abs(3 * c3 * hh ** 2 + 2 * c2 * hh + c1)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = -c2 / (3 * c3)
        inside = (c3 != 0) & (x > 0) & (x < hh)
        vx = np.where(inside, np.abs(c1 - c2 ** 2 / (3 * c3)), 0.0)
    velocity = np.maximum(np.maximum(v0, v1), vx)
    acceleration = np.maximum(np.abs(2 * c2), np.abs(6 * c3 * hh + 2 * c2))
    jerk = np.abs(6 * c3)
    return velocity, acceleration, jerk


def _ratio(q: np.ndarray, t: np.ndarray, vel, acc, jerk) -> np.ndarray:
    """Per segment (T - 1,): how many times too fast the spline over ``t`` is on it, as the time scale that would
    bring it within every limit (1 or less: within)."""
    v, a, j = _peaks(CubicSpline(t, q, bc_type="clamped"), np.diff(t))
    r = np.maximum(v / vel, np.sqrt(a / acc))
    if jerk is not None:
        r = np.maximum(r, np.cbrt(j / jerk))
    return r.max(axis=1)


def time_parameterize(trajectory, robot: Robot, velocity_limit=None, acceleration_limit=None,
                      jerk_limit=None) -> TimedTrajectory:
    """Times ``trajectory`` (T, n) for ``robot`` within its limits, starting and ending at rest.

    Args:
        trajectory: joint positions (T >= 2, n) in the order of ``robot.joint_names`` (e.g.
            ``PlanResult.trajectory``, or a ``PlanResult`` or a ``Trajectory`` read from a file).
        velocity_limit: one number or one per joint; default ``robot.velocity_limit``.
        acceleration_limit: one number or one per joint; default ``robot.acceleration_limit`` (the model's
            ``camp_acceleration_limit`` numeric). Required where the model has none.
        jerk_limit: one number or one per joint, or None for no jerk limit.

    Returns:
        A ``TimedTrajectory`` whose spline keeps every joint within every limit given, exactly (the exported time
        stamps are whole nanoseconds, and the limits hold on those).

    Raises:
        InputError: a malformed trajectory, a limit that is not positive and finite, or no acceleration limit.
    """
    from camp_warp.export import trajectory_positions
    from camp_warp.types import PlanResult

    if isinstance(trajectory, PlanResult):
        if trajectory.trajectory is None:
            raise InputError(f"the plan failed ({trajectory.failure}): it has no trajectory to time")
        trajectory = trajectory.trajectory
    trajectory = getattr(trajectory, "positions", trajectory)
    q = trajectory_positions(robot, trajectory)
    vel = _limits("velocity_limit", velocity_limit, robot, robot.velocity_limit)
    acc = _limits("acceleration_limit", acceleration_limit, robot, robot.acceleration_limit)
    if acc is None:
        raise InputError("no acceleration limits: the model has no camp_acceleration_limit numeric (one value per "
                         "joint), so give acceleration_limit= (one number, or one per joint), or "
                         "--acceleration-limit on the command line")
    jerk = _limits("jerk_limit", jerk_limit, robot, None)
    step = np.abs(np.diff(q, axis=0))
    dt = np.maximum((step / vel).max(axis=1), 1e-3)     # each segment at its fastest joint's velocity limit
    t = np.concatenate([[0.0], np.cumsum(dt)])
    for _ in range(_STRETCH_ROUNDS):
        r = _ratio(q, t, vel, acc, jerk)
        if r.max() <= 1.0:
            break
        dt = dt * np.maximum(r, 1.0)
        t = np.concatenate([[0.0], np.cumsum(dt)])
    # One factor for the whole timing brings the worst segment to its limits; the stamps are then rounded up to
    # whole nanoseconds (an exported time_from_start holds no finer), and scaled again until the limits hold on the
    # rounded stamps (a stamp moved by under a nanosecond changes the peaks by a few parts in 10^7 at most).
    scale = max(float(_ratio(q, t, vel, acc, jerk).max()), 0.0)
    t = t * scale if scale > 0 else t
    for _ in range(20):
        ns = np.ceil(t * _NS).astype(np.int64)
        ns[1:] = np.maximum(ns[1:], ns[:-1] + 1)       # strictly increasing
        stamps = ns / _NS
        worst = float(_ratio(q, stamps, vel, acc, jerk).max())
        if worst <= 1.0:
            break
        t = stamps * worst * (1.0 + 1e-9)
    else:   # pragma: no cover - the rounding moves the peaks by parts in 10^7, each round scales past that
        raise RuntimeError("time_parameterize: the rounded time stamps did not settle within the limits")
    spline = CubicSpline(stamps, q, bc_type="clamped")
    velocities = spline(stamps, 1)
    velocities[[0, -1]] = 0.0     # the clamped ends, exactly (the evaluation leaves rounding of 1e-16 there)
    return TimedTrajectory(tuple(robot.joint_names), stamps, q, velocities, spline(stamps, 2), vel, acc, jerk)


# --- ROS 2 trajectory_msgs/JointTrajectory, as YAML or JSON, without ROS ---------------------------------------------


def joint_trajectory_message(timed: TimedTrajectory) -> dict:
    """The fields of a ``trajectory_msgs/JointTrajectory`` message (header, joint_names, points with positions,
    velocities, accelerations, effort and time_from_start as sec and nanosec)."""
    ns = np.rint(timed.time * _NS).astype(np.int64)
    points = [{"positions": [float(x) for x in timed.positions[i]],
               "velocities": [float(x) for x in timed.velocities[i]],
               "accelerations": [float(x) for x in timed.accelerations[i]],
               "effort": [],
               "time_from_start": {"sec": int(ns[i] // _NS), "nanosec": int(ns[i] % _NS)}}
              for i in range(len(ns))]
    return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
            "joint_names": list(timed.joint_names), "points": points}


def _yaml(msg: dict) -> str:
    """The message as YAML (block mappings, flow lists of shortest exact floats), as ``ros2 topic echo`` shows
    one and ``ros2 topic pub`` takes one."""
    floats = lambda xs: "[" + ", ".join(repr(float(x)) for x in xs) + "]"   # noqa: E731
    lines = ["header:", "  stamp:", "    sec: 0", "    nanosec: 0", "  frame_id: ''",
             "joint_names: [" + ", ".join(json.dumps(n) for n in msg["joint_names"]) + "]", "points:"]
    for p in msg["points"]:
        lines += [f"- positions: {floats(p['positions'])}", f"  velocities: {floats(p['velocities'])}",
                  f"  accelerations: {floats(p['accelerations'])}", "  effort: []", "  time_from_start:",
                  f"    sec: {p['time_from_start']['sec']}", f"    nanosec: {p['time_from_start']['nanosec']}"]
    return "\n".join(lines) + "\n"


def save_joint_trajectory(path, timed: TimedTrajectory) -> dict:
    """Writes ``timed`` as a ROS 2 ``trajectory_msgs/JointTrajectory`` to ``path`` (``.yaml``/``.yml`` or
    ``.json``); returns the message's fields."""
    from camp_warp.export import write_atomically

    path = checks.path("path", path)
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".json"):
        raise InputError(f"{path}: a JointTrajectory is written as .yaml, .yml or .json; got {suffix or 'no suffix'!r}")
    msg = joint_trajectory_message(timed)
    text = json.dumps(msg, indent=1) + "\n" if suffix == ".json" else _yaml(msg)
    write_atomically(path, lambda f: f.write(text))
    return msg


def load_joint_trajectory(path) -> dict:
    """The fields of a JointTrajectory file written by ``save_joint_trajectory`` (JSON, or YAML read with PyYAML)."""
    path = Path(checks.path("path", path))
    text = path.read_text()
    if path.suffix.lower() == ".json":
        return json.loads(text)
    import yaml

    return yaml.safe_load(text)


def message_times(msg: dict) -> np.ndarray:
    """time_from_start of each point [s] (the stamps of the TimedTrajectory it was written from, exactly)."""
    ns = np.array([p["time_from_start"]["sec"] * _NS + p["time_from_start"]["nanosec"] for p in msg["points"]],
                  np.int64)
    return ns / _NS
