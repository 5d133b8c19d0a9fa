"""Scenes from TOML and JSON files: obstacles, joint values, fingertip targets, and the errors on bad files."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

import camp_warp as cw
from conftest import cached_scene
from camp_warp.obstacles import check_obstacle
from camp_warp.scene_file import load_scene, save_scene


def test_json_round_trip_of_a_task_scene(tmp_path):
    scene = cached_scene("multi_sphere_avoidance", 3)
    save_scene(scene, tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json", robot=scene.robot)
    np.testing.assert_array_equal(back.q_start, scene.q_start)
    np.testing.assert_array_equal(back.q_goal, scene.q_goal)
    assert [o.type for o in back.obstacles] == [o.type for o in scene.obstacles]
    for a, b in zip(back.obstacles, scene.obstacles):
        np.testing.assert_array_equal(a.pos, b.pos)
        np.testing.assert_array_equal(a.size, b.size)
    # Same obstacles, same distances.
    np.testing.assert_allclose(cw.world_distance(back, scene.q_goal, device="cpu"),
                               cw.world_distance(scene, scene.q_goal, device="cpu"))
    # The witness and the generator's notes come back too (tuples as lists), with the file it was read from.
    np.testing.assert_array_equal(back.witness, scene.witness)
    assert not np.array_equal(scene.witness, scene.q_start)
    assert back.info == {**{k: list(v) if isinstance(v, tuple) else v for k, v in scene.info.items()},
                         "file": str(tmp_path / "s.json")}
    # Saved again, the loaded scene writes the same file: "file" is not a note of the scene.
    save_scene(back, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == (tmp_path / "s.json").read_text()


def test_notes_a_scene_file_cannot_hold_are_refused_not_dropped(tmp_path):
    scene = cached_scene("multi_sphere_avoidance", 3)
    for info, message in (({"probe": object()}, r"scene.info\['probe'\] holds a object"),
                          ({"depth": (0.1, float("nan"))}, r"scene.info\['depth'\]\[1\] is nan"),
                          ({"tags": {3: "x"}}, r"scene.info\['tags'\] has the key 3 \(int\): a scene file's table "
                                                r"keys are strings")):
        with pytest.raises(cw.InputError, match=message):
            save_scene(dataclasses.replace(scene, info=info), tmp_path / "s.json")
        assert not (tmp_path / "s.json").exists()
    # A seed or task that load_scene would refuse is refused on saving, and so is an obstacle a plan would refuse.
    for change, message in ((dict(seed=-1), "seed must be an integer >= 0, got -1"),
                            (dict(task=""), "task must be a non-empty string"),
                            (dict(obstacles=(dataclasses.replace(scene.obstacles[0], rgba=(1, 0, 0)),)), "rgba")):
        with pytest.raises(cw.InputError, match=message):
            save_scene(dataclasses.replace(scene, **change), tmp_path / "s.json")
        with pytest.raises(cw.InputError, match=message):
            cw.save_trajectory(tmp_path / "t.json", np.stack([scene.q_start] * 2), scene.robot,
                               scene=dataclasses.replace(scene, **change))
        assert not (tmp_path / "s.json").exists() and not (tmp_path / "t.json").exists()
    (tmp_path / "bad.json").write_text(json.dumps({"start": {"q": scene.q_start.tolist()},
                                                   "goal": {"q": scene.q_goal.tolist()}, "info": [1]}))
    with pytest.raises(cw.InputError, match="info must be a table of notes on the scene, got list"):
        load_scene(tmp_path / "bad.json")
    (tmp_path / "file.json").write_text(json.dumps({"start": {"q": scene.q_start.tolist()},
                                                    "goal": {"q": scene.q_goal.tolist()}, "info": {"file": "x"}}))
    with pytest.raises(cw.InputError, match="info.file is where a loaded scene was read from"):
        load_scene(tmp_path / "file.json")
    (tmp_path / "parts.json").write_text(json.dumps({"start": {"q": scene.q_start.tolist()},
                                                     "goal": {"q": scene.q_goal.tolist()},
                                                     "info": {"convex_parts": {"x": 2}}}))
    with pytest.raises(cw.InputError, match="info.convex_parts is how many convex parts"):
        load_scene(tmp_path / "parts.json")


def test_toml_notes_and_a_scene_without_its_own_witness_save_back(tmp_path):
    scene = cached_scene("multi_sphere_avoidance", 3)
    (tmp_path / "s.toml").write_text(f"""
[start]
q = {scene.q_start.tolist()}
[goal]
q = {scene.q_goal.tolist()}
[info]
surveyed = 2026-03-01
by = {{ team = "cell 3", shift = 2 }}
""")
    loaded = load_scene(tmp_path / "s.toml")
    np.testing.assert_array_equal(loaded.witness, loaded.q_start)       # no [witness]: the start
    save_scene(loaded, tmp_path / "s.json")
    written = json.loads((tmp_path / "s.json").read_text())
    assert "witness" not in written                                      # nothing an older reader would refuse
    assert written["info"] == {"surveyed": "2026-03-01", "by": {"team": "cell 3", "shift": 2}}
    back = load_scene(tmp_path / "s.json")
    np.testing.assert_array_equal(back.witness, back.q_start)
    save_scene(dataclasses.replace(scene, witness=None), tmp_path / "none.json")
    assert "witness" not in json.loads((tmp_path / "none.json").read_text())


def test_fingertip_targets_and_a_mesh(tmp_path):
    robot = cw.load_robot()
    from camp_warp.scenes.tasks import HOME_ARM, POSTURES

    q_ref = np.r_[HOME_ARM + 0.2, POSTURES["open"]]
    tip = cw.site_positions(robot, q_ref, ["index_tip"], device="cpu")[0]
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "block.stl")
    (tmp_path / "s.toml").write_text(f"""
name = "reach"
[start]
hand = "relaxed"
[goal]
arm = {list(map(float, HOME_ARM + 0.15))}
hand = "open"
targets = {{ index_tip = {list(map(float, tip))} }}
[[obstacles]]
type = "mesh"
file = "block.stl"
pos = [0.0, -0.6, 0.05]
""")
    s = load_scene(tmp_path / "s.toml")
    got = cw.site_positions(s.robot, s.q_goal, ["index_tip"], device="cpu")[0]
    assert np.linalg.norm(got - tip) < 0.005
    assert s.obstacles[0].type == "mesh" and len(s.obstacles[0].vertices) == 8
    assert cw.world_distance(s, s.q_goal, device="cpu").min() > 0


@pytest.mark.parametrize("body, message", [
    ('[start]\nq = [1, 2]\n[goal]\nhand = "open"\n', "22 finite numbers"),
    ('[start]\n[goal]\nhand = "floppy"\n', "unknown posture"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nsize = [0.1, -1, 0.1]\n', "positive sizes"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "blob"\nsize = [1]\n', "supported"),
    ('[start]\n[goal]\ncolour = 3\n', "unknown keys"),
    ('[start]\n', "[goal] is missing"),
    ('[start]\n[goal]\ntargets = { nose = [0, 0, 0] }\n', "unknown site"),
    ('[start]\n[goal]\ntargets = { index_tip = [5, 5, 5] }\n', "no collision-free configuration"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "mesh"\nfile = "none.stl"\n', "does not exist"),
    ('[start\n', "s.toml"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nposit = [0.6, 0, 0.2]\nsize = [0.1, 0.1, 0.1]\n',
     "unknown keys ['posit']"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nsize = [0.1, 0.1, 0.1, 9, 9]\n', "a box's size gives"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "sphere"\nsize = [0.1, 0.2, 0.3, 0.4]\n', "a sphere's size gives the radius"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nsize = [0.1, 0.1, 0.1]\nfile = "a.stl"\n', "unknown keys"),
    ('seed = "abc"\n[start]\n[goal]\n', "seed must be an integer >= 0, got 'abc'"),
    ('seed = -1\n[start]\n[goal]\n', "seed must be an integer >= 0"),
    ('name = ""\n[start]\n[goal]\n', "name must be a non-empty string"),
    ('name = 3\n[start]\n[goal]\n', "name must be a non-empty string .*got 3"),
    ('[start]\n[goal]\n[obstacles]\ntype = "box"\n', "obstacles must be a list of tables"),
    ('[start]\n[goal]\ntargets = [[0.5, 0, 0.3]]\n', "targets must be a table"),
    ('robot = "x.xml"\n[start]\n[goal]\n', "robot must be a table"),
    ('start = 3\n[goal]\n', "start must be a table"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "mesh"\nfile = "block.stl"\nscale = 0\n', "scale must be a finite"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "mesh"\nfile = "block.stl"\nscale = "big"\n', "scale must be"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = ["box"]\nsize = [1, 1, 1]\n', "type must be one of"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "mesh"\nfile = 3\n', "a mesh needs file = \"part.stl\", got 3"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nsize = [1, 1, 1]\nrgba = [1, 0, 0, 2]\n', "rgba takes four"),
    ('[robot]\nmjcf = 3\n[start]\n[goal]\n', "mjcf must be a path, got 3"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\npos = ["0.6", 0, 1]\nsize = [1, 1, 1]\n',
     "pos: expected 3 numbers"),
    ('[start]\n[goal]\n[[obstacles]]\ntype = "box"\nsize = [true, true, true]\n', "size: expected a list of numbers"),
    ('[start]\nq = [0.0]\narm = [0, 0, 0, 0, 0, 0]\n[goal]\n', "or arm and hand, not both"),
    ('[robot]\narm_joints = "elbow"\n[start]\n[goal]\n', "arm_joints must be a list of joint names"),
    ('[robot]\nvelocity_limit = "fast"\n[start]\n[goal]\n', "velocity_limit: expected"),
])
def test_bad_files_say_what_is_wrong(tmp_path, body, message):
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "block.stl")
    (tmp_path / "s.toml").write_text(body)
    with pytest.raises(cw.CampError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_scene(tmp_path / "s.toml")


def test_files_that_are_not_a_scene_text_say_so(tmp_path):
    (tmp_path / "b.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00")
    with pytest.raises(cw.InputError, match="b.toml: not UTF-8 text"):
        load_scene(tmp_path / "b.toml")
    for body, kind in (("[1, 2, 3]", "list"), ('"hello"', "str"), ("3", "int")):
        (tmp_path / "s.json").write_text(body)
        with pytest.raises(cw.InputError, match=f"must hold one JSON object .* got a {kind}$"):
            load_scene(tmp_path / "s.json")


def test_a_non_convex_mesh_loads_as_convex_parts_that_hold_it(tmp_path, monkeypatch):
    """A ring (not convex) in a scene file becomes CoACD's convex parts, named ring[k] and recorded in the scene's
    info: every part convex, together holding every point of the solid (sampled, to 10 um), the ring's hole free;
    the same parts from the cache and from CoACD again, and a convex mesh stays itself."""
    ring = trimesh.creation.annulus(r_min=0.03, r_max=0.06, height=0.04, sections=32)
    ring.export(tmp_path / "ring.stl")
    (tmp_path / "s.toml").write_text('[start]\n[goal]\n[[obstacles]]\ntype = "mesh"\nname = "ring"\n'
                                     'file = "ring.stl"\npos = [0.0, -0.6, 0.3]\n')
    with pytest.raises(cw.InputError, match="'ring' is not convex"):
        check_obstacle(cw.Obstacle("mesh", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), "ring",
                                   vertices=np.array(ring.vertices), faces=np.array(ring.faces)))
    monkeypatch.setenv("CAMP_WARP_COVER_CACHE", str(tmp_path / "cache"))
    s = load_scene(tmp_path / "s.toml")
    parts = s.obstacles
    assert len(parts) >= 4 and [o.name for o in parts] == [f"ring[{k}]" for k in range(len(parts))]
    assert s.info["convex_parts"] == {"ring": len(parts)}
    planes = [check_obstacle(o) for o in parts]                  # each convex: its face planes
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.06, 0.06, (20000, 3)) * [1, 1, 0.33]
    r = np.linalg.norm(pts[:, :2], axis=1)
    # Inside the 32-gon ring for sure: off the hole's polygon (inside the circle of r_min) and inside the outer one.
    solid = pts[(r > 0.03) & (r < 0.06 * np.cos(np.pi / 32))]
    assert len(solid) > 2000
    outside = np.full(len(solid), np.inf)      # how far each point lies outside the nearest part [m]
    for p in planes:
        outside = np.minimum(outside, np.max(solid @ p[:, :3].T - p[:, 3], axis=1))
    assert outside.max() < 1e-5                  # CoACD's cuts, to float rounding (2 um measured)
    hole = np.array([[0.0, 0.0, 0.0], [0.015, 0.0, 0.0], [0.0, -0.015, 0.01]])
    assert not any(np.all(hole @ p[:, :3].T <= p[:, 3], axis=1).any() for p in planes)
    # The split is kept in the cover cache, and CoACD gives the same parts again without it.
    assert len(list((tmp_path / "cache").glob("convex-*.npz"))) == 1
    cached = load_scene(tmp_path / "s.toml").obstacles
    monkeypatch.setenv("CAMP_WARP_COVER_CACHE", "0")
    fresh = load_scene(tmp_path / "s.toml").obstacles
    for o, o2, o3 in zip(parts, cached, fresh, strict=True):
        for a in ("vertices", "faces"):
            np.testing.assert_array_equal(getattr(o, a), getattr(o2, a))
            np.testing.assert_array_equal(getattr(o, a), getattr(o3, a))
    # The parts are where the ring is: the planner and MuJoCo measure the same distances to them.
    q = s.q_start
    assert cw.world_distance(s, q, device="cpu").min() > 0
    block = cw.Obstacle("mesh", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), "block",
                        vertices=np.array(trimesh.creation.box(extents=(0.1, 0.1, 0.1)).vertices),
                        faces=np.array(trimesh.creation.box(extents=(0.1, 0.1, 0.1)).faces))
    assert cw.convex_parts(block) == (block,)


def test_sizes_as_save_scene_writes_them_load_back(tmp_path):
    """Three size numbers load for every primitive (unused entries ignored, as Obstacle ignores them), and an empty
    [robot] table means the default robot."""
    base = cached_scene("wall_traversal", 0)
    far = [("plane", [0, 0, -3.0], [1.0, 1.0, 0.1]), ("sphere", [0, 3.0, 0], [0.1, 0.1, 0.1]),
           ("capsule", [0, -3.0, 0], [0.05, 0.2, 0.7]), ("cylinder", [3.0, 0, 0], [0.05, 0.2, 0.7])]
    obstacles = tuple(cw.Obstacle(t, np.array(p), np.array([1.0, 0, 0, 0]), np.array(z), t) for t, p, z in far)
    save_scene(dataclasses.replace(base, obstacles=obstacles), tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json")
    assert [o.type for o in back.obstacles] == [t for t, _, _ in far]
    for o, (_, p, z) in zip(back.obstacles, far):
        np.testing.assert_array_equal(o.size, z)
        np.testing.assert_array_equal(o.pos, p)
    (tmp_path / "r.toml").write_text("[robot]\n[start]\n[goal]\n")
    assert load_scene(tmp_path / "r.toml").robot.n == 22


def test_a_reordered_robot_round_trips_with_its_joints_limits_and_colours(tmp_path):
    """save_scene records the joint order and velocity limits, so a scene of the default model with its arm
    joints reversed and its own limits loads back as it was; a robot= of another joint order is refused, and the
    default robot's named postures (in its own order) are refused for it."""
    from camp_warp.robots.default_robot import ARM_JOINTS

    robot = cw.load_robot(None, arm_joints=list(ARM_JOINTS)[::-1], velocity_limit=np.linspace(1, 2, 22))
    q = np.r_[np.linspace(0.1, 0.6, 6), np.zeros(16)]
    ball = cw.Obstacle("sphere", np.array([0.0, -2.0, 0.5]), np.array([1.0, 0, 0, 0]), np.array([0.1, 0, 0]),
                       "ball", (0.1, 0.2, 0.3, 0.4))
    save_scene(cw.Scene("t", 1, robot, (ball,), q, q[::-1].copy(), q), tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json")
    assert back.robot.joint_names == robot.joint_names
    np.testing.assert_array_equal(back.robot.velocity_limit, robot.velocity_limit)
    np.testing.assert_array_equal(back.q_start, q)
    np.testing.assert_array_equal(back.q_goal, q[::-1])
    assert back.obstacles[0].rgba == (0.1, 0.2, 0.3, 0.4)
    with pytest.raises(cw.JointNameError, match=r"joints \['wrist_3', .*in this order; the robot given has "
                                                r"\['shoulder_pan'"):
        load_scene(tmp_path / "s.json", robot=cw.load_robot())
    (tmp_path / "p.toml").write_text(f'[robot]\narm_joints = {list(ARM_JOINTS)}\nhand_joints = '
                                     f'{list(robot.hand_joint_names)[::-1]}\n[start]\n[goal]\nhand = "open"\n')
    with pytest.raises(cw.InputError, match="posture names .* default order"):
        load_scene(tmp_path / "p.toml")


def test_an_mjcf_robot_is_found_from_the_scene_file(tmp_path, monkeypatch):
    """The MJCF path given to save_scene (as opened from the current folder, or the file the robot came from) is
    recorded relative to the scene file, so the scene loads from any folder."""
    from camp_warp.robot import default_robot_path

    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "arm.xml").write_text(open(default_robot_path()).read())
    monkeypatch.chdir(tmp_path)
    base = cached_scene("wall_traversal", 0)
    robot = cw.load_robot("models/arm.xml", arm_joints=base.robot.arm_joint_names,
                          hand_joints=base.robot.hand_joint_names)
    scene = dataclasses.replace(base, robot=robot)
    save_scene(scene, tmp_path / "scenes" / "a.json", mjcf="models/arm.xml")
    save_scene(scene, tmp_path / "scenes" / "b.json")
    monkeypatch.chdir(tmp_path / "scenes")
    for name in ("a.json", "b.json"):
        back = load_scene(name)
        assert back.robot.source.endswith("arm.xml") and back.robot.joint_names == robot.joint_names
        np.testing.assert_array_equal(back.q_goal, scene.q_goal)
    with pytest.raises(cw.InputError, match="no such file"):
        save_scene(scene, tmp_path / "c.json", mjcf="models/none.xml")
