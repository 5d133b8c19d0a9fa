import dataclasses
import json

import numpy as np
import pytest
from conftest import cached_scene, random_q

import camp_warp as cw
from camp_warp.export import Trajectory, load_trajectory, save_trajectory, scene_hash

FORMATS = [".npz", ".csv", ".json"]


@pytest.fixture(scope="module")
def scene():
    return cached_scene("wall_traversal", 0)


def awkward_trajectory(robot, seed):
    """Random waypoints within the limits, with values whose decimal forms are long or signed zero."""
    q = random_q(robot, 23, seed)
    q[3, :4] = [1 / 3, -0.0, 1e-17, np.nextafter(1.0, 2.0)]
    return q


def shortest_duration(robot, q):
    step = np.abs(np.diff(q, axis=0)).max(axis=0)
    return float(np.max(step / robot.velocity_limit)) * (len(q) - 1)


def timed(tmp_path, robot, q, **kw):
    return save_trajectory(tmp_path / "t.npz", q, robot, **{"duration": "fastest", **kw})


def bits(a):
    return np.ascontiguousarray(a, np.float64).view(np.int64)


@pytest.mark.parametrize("suffix", FORMATS)
def test_round_trip_is_exact(tmp_path, robot, scene, suffix):
    q = awkward_trajectory(robot, 1)
    written = save_trajectory(tmp_path / f"traj{suffix}", q, robot, scene=scene, duration="fastest")
    loaded = load_trajectory(tmp_path / f"traj{suffix}")
    assert isinstance(loaded, Trajectory)
    assert loaded.joint_names == robot.joint_names
    assert loaded.positions.dtype == np.float64 and loaded.time.dtype == np.float64
    np.testing.assert_array_equal(bits(loaded.positions), bits(q))
    np.testing.assert_array_equal(bits(loaded.time), bits(written.time))
    assert (loaded.task, loaded.seed, loaded.scene_hash) == ("wall_traversal", 0, scene_hash(scene))
    assert load_trajectory(tmp_path / f"traj{suffix}", robot=robot).scene_hash == scene_hash(scene)


@pytest.mark.parametrize("suffix", FORMATS)
def test_without_scene_no_task_or_seed(tmp_path, robot, suffix):
    save_trajectory(tmp_path / f"traj{suffix}", random_q(robot, 5, 2), robot, duration=30.0)
    loaded = load_trajectory(tmp_path / f"traj{suffix}")
    assert loaded.task is None and loaded.seed is None and loaded.scene_hash is None
    assert loaded.time[-1] == 30.0


def test_csv_and_json_layout(tmp_path, robot, scene):
    q = random_q(robot, 4, 3)
    save_trajectory(tmp_path / "t.csv", q, robot, scene=scene, duration="fastest")
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines[:4] == ["# task: wall_traversal", "# seed: 0", f"# scene_hash: {scene_hash(scene)}",
                         "# timing: fastest"]
    assert lines[4] == ",".join(("time",) + robot.joint_names)
    assert len(lines) == 5 + len(q)
    lines = lines[:3] + lines[4:]
    (tmp_path / "bad.csv").write_text("\n".join(["# scene_hash: 12ab"] + lines[3:]))
    with pytest.raises(cw.InputError, match="scene_hash must be 64 hex digits"):
        load_trajectory(tmp_path / "bad.csv")
    (tmp_path / "upper.csv").write_text("\n".join([f"# scene_hash: {scene_hash(scene).upper()} "] + lines[3:]))
    assert load_trajectory(tmp_path / "upper.csv").scene_hash == scene_hash(scene)   # as typed by hand
    save_trajectory(tmp_path / "t.json", q, robot, duration="fastest")
    doc = json.loads((tmp_path / "t.json").read_text())
    assert set(doc) == {"joint_names", "time", "positions", "timing"}
    assert np.array(doc["positions"]).shape == q.shape


def test_scene_hash_tells_what_the_check_depends_on(tmp_path, scene):
    """The hash changes with an obstacle, the start, the goal or a velocity limit, and not with how a number is
    written (-0 for 0) or with a scene file's round trip."""
    base = scene_hash(scene)
    o = scene.obstacles[0]
    moved = dataclasses.replace(o, pos=np.asarray(o.pos) + [0, 0, 1e-6])
    fast = cw.load_robot(velocity_limit=np.r_[scene.robot.velocity_limit[:-1], 9.0])
    for other in (dataclasses.replace(scene, obstacles=(moved,) + scene.obstacles[1:]),
                  dataclasses.replace(scene, q_start=scene.q_start + 1e-6),
                  dataclasses.replace(scene, q_goal=scene.q_goal + 1e-6),
                  dataclasses.replace(scene, robot=fast)):
        assert scene_hash(other) != base
    plus, minus = (dataclasses.replace(scene, obstacles=(dataclasses.replace(o, pos=np.array([0.5, z, 0.2])),)
                                       + scene.obstacles[1:]) for z in (0.0, -0.0))
    assert scene_hash(plus) == scene_hash(minus) != base
    cw.save_scene(scene, tmp_path / "s.json")
    assert scene_hash(cw.load_scene(tmp_path / "s.json", robot=scene.robot)) == base
    assert scene_hash(cw.load_scene(tmp_path / "s.json")) == base   # the file's own robot: the same limits


def test_shortest_timing_respects_velocity_limits(tmp_path, robot):
    for seed in (4, 5):
        q = random_q(robot, 31, seed)
        q[:, robot.n_arm:] *= 3.0   # let hand joints (a different limit) bind in some steps
        t = timed(tmp_path, robot, q)
        dt = np.diff(t.time)
        assert t.time[0] == 0.0 and np.allclose(dt, dt[0], rtol=1e-12)
        speed = np.abs(np.diff(q, axis=0)) / dt[:, None]
        assert np.all(speed <= robot.velocity_limit)
        assert np.max(speed / robot.velocity_limit) > 1 - 1e-6   # the shortest: some joint runs at its limit
        np.testing.assert_allclose(t.duration, shortest_duration(robot, q), rtol=1e-8)


def test_given_duration_is_uniform(tmp_path, robot):
    q = random_q(robot, 11, 6)
    t = timed(tmp_path, robot, q, duration=2.5 * shortest_duration(robot, q))
    np.testing.assert_allclose(t.time, np.linspace(0, t.time[-1], 11))
    assert t.time[-1] == 2.5 * shortest_duration(robot, q)


def test_duration_too_short_names_joint_and_excess(tmp_path, robot):
    q = random_q(robot, 11, 7)
    step = np.abs(np.diff(q, axis=0)).max(axis=0)
    worst = robot.joint_names[int(np.argmax(step / robot.velocity_limit))]
    with pytest.raises(cw.InputError, match="too short") as e:
        timed(tmp_path, robot, q, duration=0.5 * shortest_duration(robot, q))
    assert repr(worst) in str(e.value) and "over its limit" in str(e.value) and "2 times" in str(e.value)
    # The duration the message proposes is accepted.
    proposed = float(str(e.value).rsplit("is ", 1)[1].split(" s")[0])
    timed(tmp_path, robot, q, duration=proposed)


def test_motionless_trajectory_needs_duration(tmp_path, robot):
    q = np.repeat(random_q(robot, 1, 8), 4, axis=0)
    with pytest.raises(cw.InputError, match="does not move"):
        timed(tmp_path, robot, q)
    assert timed(tmp_path, robot, q, duration=1.0).duration == 1.0


@pytest.mark.parametrize("bad, match", [
    (np.zeros((5, 3)), "shape"),
    (np.zeros((1, 22)), "shape"),
    (np.full((3, 22), np.nan), "non-finite"),
])
def test_save_rejects_bad_trajectory(tmp_path, robot, bad, match):
    with pytest.raises(cw.InputError, match=match):
        save_trajectory(tmp_path / "t.npz", bad, robot)


def test_save_rejects_bad_duration(tmp_path, robot):
    with pytest.raises(cw.InputError, match="duration"):
        save_trajectory(tmp_path / "t.npz", random_q(robot, 3, 9), robot, duration=-1.0)


def test_unknown_suffix(tmp_path, robot):
    with pytest.raises(cw.InputError, match=r"t\.txt.*\.npz, \.csv, \.json"):
        save_trajectory(tmp_path / "t.txt", random_q(robot, 3, 10), robot)
    (tmp_path / "t.yaml").write_text("x")
    with pytest.raises(cw.InputError, match=r"t\.yaml"):
        load_trajectory(tmp_path / "t.yaml")


_BAD_TEXT = {
    "no_time_column.csv": ("a,b\n1,2\n", "header"),
    "empty.csv": ("", "no header"),
    "header_only.csv": ("time,a\n", "no waypoint rows"),
    "ragged.csv": ("time,a,b\n0,1,2\n1,3\n", "line 3 has 2 columns"),
    "nan.csv": ("time,a\n0,1\n1,nan\n", "non-finite"),
    "word.csv": ("time,a\n0,one\n", "'a'.*not a number"),
    "backwards.csv": ("time,a\n1,0\n0,0\n", "time must increase"),
    "duplicate.csv": ("time,a,a\n0,1,2\n", "repeat"),
    "missing_key.json": ('{"joint_names": ["a"], "time": [0]}', "missing keys.*positions"),
    "ragged.json": ('{"joint_names": ["a", "b"], "time": [0, 1], "positions": [[1, 2], [3]]}', "row 1 has 1"),
    "nan.json": ('{"joint_names": ["a"], "time": [0, 1], "positions": [[0], [NaN]]}',
                 "positions hold a non-finite value at waypoint 1, joint 'a'"),
    "list.json": ("[1, 2]", "top level must be an object"),
    "broken.json": ('{"joint_names": [', "not valid JSON"),
    "rows_vs_time.json": ('{"joint_names": ["a"], "time": [0, 1], "positions": [[1]]}', "shape"),
    "not_a_zip.npz": ("hello", "not a readable .npz file of plain arrays: it is neither a zip archive"),
    "one_waypoint.json": ('{"joint_names": ["a"], "time": [0], "positions": [[1]]}', "at least two waypoints"),
    "huge_integer.json": ('{"joint_names": ["a"], "time": [0, 1' + "0" * 400 + '], "positions": [[1], [2]]}',
                          "too large for a float"),
}


@pytest.mark.parametrize("name", sorted(_BAD_TEXT))
def test_bad_text_files(tmp_path, name):
    text, match = _BAD_TEXT[name]
    (tmp_path / name).write_text(text)
    with pytest.raises(cw.InputError, match=match) as e:
        load_trajectory(tmp_path / name)
    assert name in str(e.value)


@pytest.mark.parametrize("arrays, match", [
    ({"joint_names": np.array(["a"]), "time": np.zeros(1)}, "missing arrays.*positions"),
    ({"joint_names": np.array(["a"]), "time": np.zeros(2), "positions": np.array([[0.0], [np.inf]])}, "non-finite"),
    ({"joint_names": np.array([1]), "time": np.zeros(1), "positions": np.zeros((1, 1))}, "string array"),
])
def test_bad_npz_files(tmp_path, arrays, match):
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(cw.InputError, match=match) as e:
        load_trajectory(tmp_path / "bad.npz")
    assert "bad.npz" in str(e.value)


def test_a_csv_with_a_byte_order_mark_loads(tmp_path, robot):
    q = random_q(robot, 3, 5)
    save_trajectory(tmp_path / "t.csv", q, robot, duration="fastest")
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "t.csv").read_bytes())
    np.testing.assert_array_equal(load_trajectory(tmp_path / "bom.csv").positions, q)


def test_an_npy_array_under_an_npz_name_is_refused(tmp_path):
    with open(tmp_path / "a.npz", "wb") as f:
        np.save(f, np.zeros((3, 22)))
    with pytest.raises(cw.InputError, match=r"a\.npz: not a readable \.npz .*single ndarray, not an archive"):
        load_trajectory(tmp_path / "a.npz")


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_failed_write_leaves_the_old_file_whole(tmp_path, robot, scene, suffix, monkeypatch):
    """Writes go to a new file renamed over the old one: a writer that fails half way (a full disk) leaves the old
    file as it was and no temporary file behind; an OSError is an InputError naming the path."""
    from camp_warp import export

    q = random_q(robot, 6, 3)
    path = tmp_path / f"t{suffix}"
    save_trajectory(path, q, robot, scene=scene, duration="fastest")
    before = path.read_bytes()
    writer = export._WRITERS[suffix]

    def half_then_fail(f, t):
        writer(f, t)
        raise OSError(28, "No space left on device")

    monkeypatch.setitem(export._WRITERS, suffix, half_then_fail)
    with pytest.raises(cw.InputError, match=f"t\\{suffix}: could not write the file: No space left on device"):
        save_trajectory(path, q[::-1], robot, scene=scene, duration="fastest")
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    (tmp_path / f"d{suffix}").mkdir()
    monkeypatch.setitem(export._WRITERS, suffix, writer)
    with pytest.raises(cw.InputError, match="could not write the file: Is a directory"):
        save_trajectory(tmp_path / f"d{suffix}", q, robot, duration="fastest")
    save_trajectory(tmp_path / "new" / "deeper" / f"t{suffix}", q, robot, duration="fastest")   # folders are made
    np.testing.assert_array_equal(load_trajectory(tmp_path / "new" / "deeper" / f"t{suffix}").positions, q)


def test_task_names_round_trip_or_are_refused(tmp_path, robot, scene):
    q = random_q(robot, 4, 4)
    for suffix in FORMATS:
        save_trajectory(tmp_path / f"p{suffix}", q, robot, scene=dataclasses.replace(scene, task="  two  words "),
                        duration="fastest")
        assert load_trajectory(tmp_path / f"p{suffix}").task == "  two  words "
    with pytest.raises(cw.InputError, match="line break.*write .json or .npz"):
        save_trajectory(tmp_path / "n.csv", q, robot, scene=dataclasses.replace(scene, task="a\nb"),
                        duration="fastest")
    save_trajectory(tmp_path / "n.json", q, robot, scene=dataclasses.replace(scene, task="a\nb"), duration="fastest")
    assert load_trajectory(tmp_path / "n.json").task == "a\nb"


def test_missing_file(tmp_path):
    with pytest.raises(cw.InputError, match="no such"):
        load_trajectory(tmp_path / "absent.csv")


def write_shuffled_json(path, robot, q, order, names=None):
    names = list(names if names is not None else np.array(robot.joint_names)[order])
    doc = {"joint_names": names, "time": list(range(len(q))), "positions": q[:, order].tolist()}
    path.write_text(json.dumps(doc))


def test_reorders_columns_into_robot_order(tmp_path, robot):
    q = random_q(robot, 6, 11)
    order = np.random.default_rng(0).permutation(robot.n)
    write_shuffled_json(tmp_path / "t.json", robot, q, order)
    raw = load_trajectory(tmp_path / "t.json")
    assert raw.joint_names == tuple(np.array(robot.joint_names)[order])
    t = load_trajectory(tmp_path / "t.json", robot=robot)
    assert t.joint_names == robot.joint_names
    np.testing.assert_array_equal(t.positions, q)


def test_reorder_rejects_unknown_and_missing_names(tmp_path, robot):
    q = random_q(robot, 3, 12)
    names = list(robot.joint_names)
    names[2] = "no_such_joint"
    write_shuffled_json(tmp_path / "unknown.json", robot, q, np.arange(robot.n), names=names)
    with pytest.raises(cw.JointNameError, match="no_such_joint") as e:
        load_trajectory(tmp_path / "unknown.json", robot=robot)
    assert repr(robot.joint_names[2]) in str(e.value)   # also reported missing
    write_shuffled_json(tmp_path / "missing.json", robot, q[:, :-1], np.arange(robot.n - 1),
                        names=robot.joint_names[:-1])
    with pytest.raises(cw.JointNameError, match=f"lacks.*{robot.joint_names[-1]}"):
        load_trajectory(tmp_path / "missing.json", robot=robot)
