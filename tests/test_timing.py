"""Time parameterisation and the ROS 2 JointTrajectory export (camp_warp/timing.py)."""

import json

import numpy as np
import pytest
import yaml
from conftest import SMALL, cached_scene, random_q
from scipy.interpolate import CubicSpline

import camp_warp as cw
from camp_warp.timing import (load_joint_trajectory, message_times, save_joint_trajectory, time_parameterize)


def _paths(robot, seed):
    """A smooth path (a random cubic through the joint box, 120 waypoints) and a random walk with uneven steps
    (40 waypoints, two of them repeated)."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0, 1, 120)[:, None]
    a, b, c = (random_q(robot, 1, seed + k)[0] for k in range(3))
    smooth = np.clip((1 - u) ** 2 * a + 2 * u * (1 - u) * b + u ** 2 * c, robot.lower, robot.upper)
    walk = np.cumsum(rng.normal(0, 0.05, (40, robot.n)) * rng.uniform(0.1, 3, (40, 1)), axis=0)
    walk = np.clip(walk + random_q(robot, 1, seed + 9)[0], robot.lower, robot.upper)
    walk[10] = walk[9]
    walk[25] = walk[24]
    return smooth, walk


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_timed_spline_keeps_every_limit_and_reaches_one(robot, seed):
    rng = np.random.default_rng(100 + seed)
    vel = rng.uniform(0.5, 3.0, robot.n)
    acc = rng.uniform(1.0, 10.0, robot.n)
    jerk = rng.uniform(20.0, 200.0, robot.n) if seed == 2 else None
    for q in _paths(robot, 10 * seed):
        timed = time_parameterize(q, robot, vel, acc, jerk)
        t = timed.time
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)
        np.testing.assert_array_equal(np.rint(t * 1e9) / 1e9, t)              # whole nanoseconds
        np.testing.assert_array_equal(timed.positions, q)                      # through every waypoint
        np.testing.assert_array_equal(timed.velocities[[0, -1]], 0.0)          # at rest at both ends
        # The independent reference: the spline sampled 400 times a segment (scipy's own evaluation).
        s = CubicSpline(t, q, bc_type="clamped")
        dense = np.concatenate([np.linspace(a, b, 400) for a, b in zip(t[:-1], t[1:])])
        v, a = np.abs(s(dense, 1)).max(axis=0), np.abs(s(dense, 2)).max(axis=0)
        assert np.all(v <= vel * (1 + 1e-9)) and np.all(a <= acc * (1 + 1e-9))
        ratio = max((v / vel).max(), np.sqrt((a / acc).max()))
        if jerk is not None:
            j = np.abs(s(dense[:-1] + 1e-12, 3)).max(axis=0)
            assert np.all(j <= jerk * (1 + 1e-9))
            ratio = max(ratio, np.cbrt((j / jerk).max()))
        assert ratio >= 0.999            # no slower than it must be: some limit is reached
        # The exact peaks equal the sampled ones (to the sampling's resolution) and bound them.
        peaks = timed.peaks()
        assert np.all(v <= peaks["velocity"].max(axis=0) * (1 + 1e-12))
        np.testing.assert_allclose(v, peaks["velocity"].max(axis=0), rtol=1e-4)
        np.testing.assert_allclose(a, peaks["acceleration"].max(axis=0), rtol=1e-9, atol=1e-12)
        # The knots' velocities and accelerations are the spline's: central differences of the positions agree.
        k = np.arange(1, len(t) - 1)
        h = 1e-6
        np.testing.assert_allclose(timed.velocities[k], (s(t[k] + h) - s(t[k] - h)) / (2 * h), atol=1e-5)
        np.testing.assert_allclose(timed.accelerations[k], (s(t[k] + h) - 2 * s(t[k]) + s(t[k] - h)) / h ** 2,
                                   atol=2e-2 * acc.max())


def test_limits_come_from_the_robot_or_are_asked_for(robot, tmp_path):
    q = _paths(robot, 3)[0]
    with pytest.raises(cw.InputError, match="no acceleration limits.*acceleration_limit="):
        time_parameterize(q, robot)
    with pytest.raises(cw.InputError, match="acceleration_limit of joint .* is -1.0"):
        time_parameterize(q, robot, acceleration_limit=-1.0)
    with pytest.raises(cw.InputError, match="velocity_limit must be one number or 22 numbers"):
        time_parameterize(q, robot, velocity_limit=[1.0, 2.0], acceleration_limit=5.0)
    bad = q.copy()
    bad[3, 4] = np.nan
    with pytest.raises(cw.InputError, match="non-finite"):
        time_parameterize(bad, robot, acceleration_limit=5.0)
    # The model's camp_acceleration_limit numeric (one value per joint), as camp_velocity_limit.
    def with_numeric(values):
        return robot.mjcf.replace("<worldbody>", f'<custom><numeric name="camp_acceleration_limit" '
                                  f'size="{len(values)}" data="{" ".join(map(str, values))}"/></custom><worldbody>', 1)

    n = robot.model.njnt
    xml = with_numeric([2.0 + 0.1 * k for k in range(n)])
    with_acc = cw.load_robot(xml, list(robot.joint_names[:robot.n_arm]), list(robot.joint_names[robot.n_arm:]),
                             velocity_limit=robot.velocity_limit)
    np.testing.assert_allclose(with_acc.acceleration_limit, 2.0 + 0.1 * robot.joint_ids)
    assert time_parameterize(q, with_acc).acceleration_limit.tolist() == with_acc.acceleration_limit.tolist()
    short = with_numeric([2.0] * (n - 1))
    with pytest.raises(cw.RobotModelError, match="camp_acceleration_limit numeric has 21 values"):
        cw.load_robot(short, list(robot.joint_names[:robot.n_arm]), list(robot.joint_names[robot.n_arm:]),
                      velocity_limit=robot.velocity_limit)
    assert cw.load_robot(acceleration_limit=4.0).acceleration_limit.tolist() == [4.0] * robot.n


def _quintic(p0, v0, a0, p1, v1, a1, h, x):
    """The quintic Hermite segment a trajectory controller runs between two points, at x in [0, h]."""
    m = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                  [1, h, h ** 2, h ** 3, h ** 4, h ** 5], [0, 1, 2 * h, 3 * h ** 2, 4 * h ** 3, 5 * h ** 4],
                  [0, 0, 2, 6 * h, 12 * h ** 2, 20 * h ** 3]], float)
    c = np.linalg.solve(m, np.stack([p0, v0, a0, p1, v1, a1]))
    return sum(c[k] * x ** k for k in range(6))


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_the_joint_trajectory_export_is_what_a_controller_runs(robot, tmp_path, suffix):
    q = _paths(robot, 4)[1]
    timed = time_parameterize(q, robot, acceleration_limit=6.0)
    path = tmp_path / f"traj{suffix}"
    save_joint_trajectory(path, timed)
    msg = yaml.safe_load(path.read_text()) if suffix == ".yaml" else json.loads(path.read_text())
    assert msg == load_joint_trajectory(path)
    assert set(msg) == {"header", "joint_names", "points"} and msg["joint_names"] == list(robot.joint_names)
    assert set(msg["points"][0]) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
    assert all(0 <= p["time_from_start"]["nanosec"] < 10 ** 9 for p in msg["points"])
    np.testing.assert_array_equal(message_times(msg), timed.time)
    pos = np.array([p["positions"] for p in msg["points"]])
    vel = np.array([p["velocities"] for p in msg["points"]])
    acc = np.array([p["accelerations"] for p in msg["points"]])
    np.testing.assert_array_equal(pos, q)
    np.testing.assert_array_equal(vel, timed.velocities)
    np.testing.assert_array_equal(acc, timed.accelerations)
    # A controller's quintic through consecutive points, with their velocities and accelerations, is the spline.
    s = timed.spline()
    t = timed.time
    for i in range(0, len(t) - 1, 7):
        h = t[i + 1] - t[i]
        x = np.linspace(0, h, 5)[:, None]
        np.testing.assert_allclose(_quintic(pos[i], vel[i], acc[i], pos[i + 1], vel[i + 1], acc[i + 1], h, x),
                                   s(t[i] + x[:, 0]), atol=1e-9)
    with pytest.raises(cw.InputError, match=r"\.yaml, \.yml or \.json"):
        save_joint_trajectory(tmp_path / "t.txt", timed)


@pytest.fixture(scope="module")
def planned():
    scene = cached_scene("wall_traversal", 10)
    result = cw.plan(scene, SMALL, device="cpu")
    assert result.success
    return scene, result


def test_a_timed_plan_passes_the_exact_check_between_its_waypoints(robot, planned):
    """The spline leaves the straight segments between the waypoints; sampled 8 times a segment it is still
    collision-free and within the joint limits (checked by MuJoCo)."""
    scene, result = planned
    timed = time_parameterize(result, robot, acceleration_limit=8.0)
    dense = timed.sample(8)
    assert dense.shape == ((len(timed.time) - 1) * 8 + 1, robot.n)
    np.testing.assert_array_equal(dense[::8], result.trajectory)
    report = cw.validate(scene, dense, device="cpu")
    assert report.collision_free and report.joint_limits_ok, report
    with pytest.raises(cw.InputError, match="whole number >= 1"):
        timed.sample(0)


def test_retime_writes_the_checked_joint_trajectory(planned, tmp_path, capsys):
    from camp_warp.cli import main

    scene, result = planned
    traj = tmp_path / "plan.npz"
    cw.save_trajectory(traj, result, scene.robot, scene=scene)
    out = tmp_path / "plan.yaml"
    assert main(["retime", str(traj), "--out", str(out), "--acceleration-limit", "8", "--device", "cpu",
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "VALID: the timed spline at 8 samples a segment" in text and f"wrote {out}" in text
    msg = load_joint_trajectory(out)
    np.testing.assert_array_equal(np.array([p["positions"] for p in msg["points"]]), result.trajectory)
    # Without an acceleration limit (the default robot's model gives none): a one-line error, exit code 2.
    assert main(["retime", str(traj), "--out", str(tmp_path / "x.yaml"), "--device", "cpu", "--quiet"]) == 2
    assert "no acceleration limits" in capsys.readouterr().err and not (tmp_path / "x.yaml").exists()
