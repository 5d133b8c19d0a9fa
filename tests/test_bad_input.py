"""Bad robots, files and options are refused by name; nothing is checked on a model that cannot see it; a
trajectory that breaks its limits by far is invalid before it is densified."""

import ast
import dataclasses
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

import camp_warp as cw
from camp_warp import cli, validation
from camp_warp.io import check_q
from camp_warp.obstacles import check_obstacle
from camp_warp.robots.default_robot import ARM_JOINTS, hand_joint_names
from conftest import cached_scene

ROOT = Path(__file__).resolve().parents[1]
XML = (ROOT / "robots" / "ur5e_hand.xml").read_text()


def _without_collision(xml: str, after: str | None = None, geoms: str | None = None) -> str:
    """The default robot's MJCF with contype = conaffinity = 0 on the geoms from ``<body name="after"`` on, or on
    the geoms whose name starts with ``geoms``."""
    if after is not None:
        at = xml.index(f'<body name="{after}"')
        return xml[:at] + xml[at:].replace("<geom ", '<geom contype="0" conaffinity="0" ')
    return xml.replace(f'<geom name="{geoms}', f'<geom contype="0" conaffinity="0" name="{geoms}')


def _load(xml, **kw):
    return cw.load_robot(xml, arm_joints=ARM_JOINTS, hand_joints=hand_joint_names(), **kw)


def test_a_hand_or_arm_that_collides_with_nothing_is_refused():
    """The false verdict: a hand whose geoms do not collide loaded as a robot whose hand nothing checked, and a
    pose with the hand deep inside a sphere validated as collision-free."""
    with pytest.raises(cw.RobotModelError, match=r"the hand has no collision geometry: every geom of its links "
                                                 r"\['palm', 'thumb_metacarpal', .*'little_distal'\] has contype"):
        _load(_without_collision(XML, after="palm"))
    arm_only = XML
    for body in ("shoulder_pan_link", "shoulder_lift_link", "elbow_link", "wrist_1_link", "wrist_2_link",
                 "wrist_3_link"):
        arm_only = arm_only.replace(f'<geom name="{body.removesuffix("_link")}_col',
                                    f'<geom contype="0" conaffinity="0" name="{body.removesuffix("_link")}_col')
    with pytest.raises(cw.RobotModelError, match=r"the arm has no collision geometry"):
        _load(arm_only)
    # unchecked_links cannot stand for a whole hand.
    with pytest.raises(cw.RobotModelError, match="the hand has no collision geometry"):
        _load(_without_collision(XML, after="palm"), unchecked_links=["palm"])


def test_a_link_without_collision_geoms_is_refused_or_accepted_by_name():
    xml = _without_collision(XML, geoms="index_distal")
    with pytest.raises(cw.RobotModelError) as e:
        _load(xml)
    assert "links ['index_distal'] carry geoms but none that collide" in str(e.value)
    assert "unchecked_links=['index_distal']" in str(e.value)
    robot = _load(xml, unchecked_links=["index_distal"])
    assert robot.unchecked_links == ("index_distal",) and "links not checked: ['index_distal']" in repr(robot)
    assert not any(robot.model.geom(int(g)).name.startswith("index_distal") for g in robot.capsule_geom)
    for bad, message in ((["index_proximal"], "link 'index_proximal' has collision geoms, so it is checked"),
                         (["nose"], "'nose' is not a moving link of the robot"),
                         ("index_distal", "takes a list of link")):
        with pytest.raises(cw.RobotModelError, match=message):
            _load(xml, unchecked_links=bad)
    # The default robot has none, and says so in every report.
    assert cw.load_robot().unchecked_links == ()


def _probe(robot, default):
    """A configuration and a small sphere around the index fingertip: only the index distal link touches it."""
    q = cached_scene("wall_traversal", 0).q_start
    tip = cw.site_positions(default, q, ["index_tip"], device="cpu")[0]
    sphere = cw.Obstacle("sphere", tip, np.array([1.0, 0, 0, 0]), np.array([0.006, 0, 0]), "probe")
    return cw.Scene("probe", 0, robot, (sphere,), q, q, q), np.stack([q, q])


def test_every_verdict_lists_the_links_it_did_not_check(tmp_path):
    default = cw.load_robot()
    xml = _without_collision(XML, geoms="index_distal")
    robot = _load(xml, unchecked_links=["index_distal"])
    scene, traj = _probe(robot, default)
    seen = cw.validate(dataclasses.replace(scene, robot=default), traj, device="cpu")
    assert not seen.collision_free and seen.unchecked_links == ()
    blind = cw.validate(scene, traj, device="cpu")
    assert blind.collision_free and blind.unchecked_links == ("index_distal",)   # the sphere is inside that link
    # The command line says it under the verdict; a scene file names the links it accepts unchecked.
    (tmp_path / "robot.xml").write_text(xml)
    (tmp_path / "s.toml").write_text(f"""
[robot]
mjcf = "robot.xml"
arm_joints = {list(ARM_JOINTS)}
hand_joints = {list(hand_joint_names())}
unchecked_links = ["index_distal"]
[start]
q = {scene.q_start.tolist()}
[goal]
q = {scene.q_goal.tolist()}
[[obstacles]]
type = "sphere"
pos = {scene.obstacles[0].pos.tolist()}
size = [0.006]
""")
    assert cw.load_scene(tmp_path / "s.toml").robot.unchecked_links == ("index_distal",)
    cw.save_trajectory(tmp_path / "t.json", traj, robot, duration=1.0)
    out = subprocess.run([sys.executable, "-m", "camp_warp", "validate", str(tmp_path / "t.json"), "--scene",
                          str(tmp_path / "s.toml"), "--device", "cpu"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.startswith("VALID"), out.stdout + out.stderr
    assert "not checked: links ['index_distal'] have no collision geometry" in out.stdout
    # save_scene writes them back.
    loaded = cw.load_scene(tmp_path / "s.toml")
    cw.save_scene(loaded, tmp_path / "back.json", mjcf=str(tmp_path / "robot.xml"))
    assert cw.load_scene(tmp_path / "back.json").robot.unchecked_links == ("index_distal",)


def test_saved_files_are_timed_over_the_planned_duration_unless_asked(tmp_path):
    scene = cached_scene("wall_traversal", 0)
    robot = scene.robot
    q = np.linspace(scene.q_start, scene.q_goal, 30)
    result = cw.PlanResult(True, q, 1.0, {}, None, duration=7.5)
    for suffix in (".npz", ".csv", ".json"):
        planned = cw.save_trajectory(tmp_path / f"p{suffix}", result, robot, scene=scene)
        back = cw.load_trajectory(tmp_path / f"p{suffix}")
        assert back.timing == planned.timing == "planned" and back.time[-1] == 7.5
        np.testing.assert_array_equal(back.time, np.linspace(0, 7.5, 30))
    default = cw.save_trajectory(tmp_path / "a.json", q, robot)           # an array: PlanOptions' duration
    assert default.timing == "default" and default.duration == cw.PlanOptions().duration
    assert cw.load_trajectory(tmp_path / "a.json").timing == "default"
    # A PlanResult without a duration of its own was planned over PlanOptions' default: "planned".
    undated = cw.save_trajectory(tmp_path / "u.json", cw.PlanResult(True, q, 1.0, {}, None), robot)
    assert undated.timing == "planned" and undated.duration == cw.PlanOptions().duration
    given = cw.save_trajectory(tmp_path / "g.json", q, robot, duration=12.0)
    assert given.timing == "given" and given.duration == 12.0
    fastest = cw.save_trajectory(tmp_path / "f.json", q, robot, duration="fastest")
    speed = np.abs(np.diff(q, axis=0)) / np.diff(fastest.time)[:, None]
    assert fastest.timing == "fastest" and np.max(speed / robot.velocity_limit) > 1 - 1e-6
    assert fastest.duration < 3.0 < default.duration
    assert cw.load_trajectory(tmp_path / "f.json").timing == "fastest"
    for bad in ("quick", -1.0, float("nan"), True):
        with pytest.raises(cw.InputError, match="duration"):
            cw.save_trajectory(tmp_path / "x.json", q, robot, duration=bad)
    with pytest.raises(cw.InputError, match="the plan failed"):
        cw.save_trajectory(tmp_path / "x.json", cw.PlanResult(False, None, 1.0, {}, "guides: none"), robot)
    # A file that names a timing it does not know is refused.
    (tmp_path / "odd.json").write_text((tmp_path / "f.json").read_text().replace('"fastest"', '"brisk"'))
    with pytest.raises(cw.InputError, match=r"timing must be one of \('planned', 'default', 'given', 'fastest'\)"):
        cw.load_trajectory(tmp_path / "odd.json")
    # The command line writes the planned duration, and the fastest timing with --fastest.
    args = type("Args", (), {"out": str(tmp_path / "cli.csv"), "fastest": False})()
    cli._save(args, result, scene)
    assert cw.load_trajectory(tmp_path / "cli.csv").duration == 7.5
    args.fastest = True
    cli._save(args, result, scene)
    assert cw.load_trajectory(tmp_path / "cli.csv").timing == "fastest"


def test_a_step_past_its_joint_range_or_velocity_limit_is_invalid_before_densifying(monkeypatch):
    scene = cached_scene("wall_traversal", 0)
    calls = []
    real = validation.densify
    monkeypatch.setattr(validation, "densify", lambda *a, **k: calls.append(1) or real(*a, **k))
    jump = np.stack([scene.q_start, scene.q_start, scene.q_goal])
    jump[1, 0] += 1000.0
    rep = cw.validate(scene, jump, device="cpu")
    assert not rep.success and not rep.joint_limits_ok and rep.n_checked == 0 and not calls
    assert rep.collision_free is None and rep.env_collision_free is None and np.isnan(rep.min_distance)
    assert "joint 'shoulder_pan' steps 1000 between waypoints 0 and 1, more than its whole range" in \
        rep.collision_unchecked
    assert "joint 'shoulder_pan' at waypoint 1" in rep.limit_violation
    line = np.linspace(scene.q_start, scene.q_goal, 10)
    fast = cw.validate(scene, line, cw.ValidationOptions(duration=0.01), device="cpu")
    assert fast.velocity_ok is False and fast.n_checked == 0 and not calls
    assert "over its velocity limit" in fast.collision_unchecked
    # Within its limits, a trajectory is densified as before (2 mm) and checked.
    slow = cw.validate(scene, line, cw.ValidationOptions(duration=100.0), device="cpu")
    assert calls and slow.collision_unchecked is None and slow.collision_free is False
    assert slow.n_checked == len(real(scene.robot, line, 0.002)[0])
    # The planner's failure message, and the batch, take an unchecked report.
    reports = cw.validate_batch([(scene, jump), (scene, line)], device="cpu")
    assert reports[0].n_checked == 0 and reports[1].n_checked == slow.n_checked


def test_unknown_option_fields_are_named_with_the_valid_ones():
    with pytest.raises(cw.InputError, match=r"PlanOptions has no field 'n_guide' \(did you mean 'n_guides'\?\); "
                                            r"its fields are \['n_guides', "):
        cw.PlanOptions(n_guide=4)
    with pytest.raises(cw.InputError, match="PlanOptions has no field 'n_guide'"):
        dataclasses.replace(cw.PlanOptions(), n_guide=4)
    with pytest.raises(cw.InputError, match=r"ValidationOptions has no field 'max_stp' \(did you mean 'max_step'"):
        cw.ValidationOptions(max_stp=0.001)
    with pytest.raises(cw.InputError, match="BaselineOptions has no field 'colour'"):
        cw.BaselineOptions(colour=1)
    with pytest.raises(cw.InputError, match="Obstacle has no field 'radius'"):
        cw.Obstacle("sphere", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), radius=0.1)
    with pytest.raises(cw.InputError, match="ValidationOptions takes at most 7 values"):
        cw.ValidationOptions(*range(1, 9))
    assert cw.PlanOptions(n_guides=4).n_guides == 4    # known fields as before


def test_a_model_without_a_joint_of_its_velocity_numeric_names_the_joint():
    xml = re.sub(r'\s*<joint name="thumb_ip"[^>]*/>', "", XML)
    with pytest.raises(cw.RobotModelError, match=r"numeric has 22 values, .* the model has 21 joints: the model "
                                                 r"lacks the default robot's joints \['thumb_ip'\]"):
        cw.load_robot(xml, arm_joints=ARM_JOINTS)
    with pytest.raises(cw.JointNameError, match="hand_joints: joint 'thumb_ip' does not exist in the model"):
        _load(xml)


def _mesh(m, name):
    return cw.Obstacle("mesh", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), name,
                       vertices=np.array(m.vertices), faces=np.array(m.faces))


def test_meshes_are_named_for_what_is_wrong_with_them():
    a, b = trimesh.creation.box([1, 1, 1]), trimesh.creation.box([1, 1, 1])
    b.apply_translation([1, 1, 0])                    # the two boxes share one edge
    edge = trimesh.util.concatenate([a, b])
    edge.merge_vertices()
    with pytest.raises(cw.InputError, match=r"'edge' is not convex: 1 edge\(s\) belong to more than two faces"):
        check_obstacle(_mesh(edge, "edge"))
    holed = trimesh.creation.box([1, 1, 1])
    holed.faces = holed.faces[1:]
    with pytest.raises(cw.InputError, match="'holed' is not closed"):
        check_obstacle(_mesh(holed, "holed"))
    far = cw.Obstacle("sphere", np.array([1e300, 0, 0]), np.array([1.0, 0, 0, 0]), np.array([0.1, 0, 0]), "far")
    with pytest.raises(cw.InputError, match=r"obstacle 'far': pos .* beyond \+-1e\+06"):
        check_obstacle(far)
    check_obstacle(_mesh(a, "box"))


def test_messages_print_plain_numbers(robot, tmp_path):
    t = cw.Trajectory(robot.joint_names, np.array([0.0, 0.0364, 0.02]), np.zeros((3, robot.n)))
    with pytest.raises(cw.InputError) as e:
        cw.validate(cached_scene("wall_traversal", 0), t, device="cpu")
    assert "waypoint 2 has time 0.02 after 0.0364" in str(e.value) and "np.float64" not in str(e.value)


def test_paths_with_a_nul_byte_and_outputs_in_the_way_are_refused(tmp_path, capsys):
    scene = cached_scene("wall_traversal", 0)
    q = np.stack([scene.q_start, scene.q_goal])
    bad = str(tmp_path / "a\0b.json")
    for call in (lambda: cw.load_trajectory(bad), lambda: cw.save_trajectory(bad, q, scene.robot),
                 lambda: cw.load_scene(bad), lambda: cw.save_scene(scene, bad), lambda: cw.load_robot(bad[:-5] + ".xml"),
                 lambda: cw.plot_traces(scene, q, str(tmp_path / "a\0.png"))):
        with pytest.raises(cw.InputError, match="holds a NUL byte"):
            call()
    with pytest.raises(cw.InputError, match="must be a file path"):
        cw.load_trajectory(3)
    # Through the command line (a NUL byte cannot travel in a process's arguments, so in this process).
    assert cli.main(["validate", bad, "--device", "cpu"]) == 2
    assert "holds a NUL byte" in capsys.readouterr().err
    cw.save_trajectory(tmp_path / "t.json", q, scene.robot, scene=scene, duration=100.0)
    (tmp_path / "taken.png").write_text("a file")
    code = cli.main(["render", str(tmp_path / "t.json"), "--plot-only", "--out", str(tmp_path / "taken.png")])
    assert code == 2 and "is a file; render writes its pictures into a folder" in capsys.readouterr().err


def test_a_benchmark_given_bad_arguments_exits_2():
    out = subprocess.run([sys.executable, "-m", "camp_warp", "bench", "camp_tasks", "--seeds", "5", "2"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "--seeds 5 2: the second (one past the last seed) must exceed the first" in out.stderr


def _raises_camp_error(handler: ast.ExceptHandler) -> bool:
    names = {n.id for n in ast.walk(ast.Module(body=handler.body, type_ignores=[])) if isinstance(n, ast.Name)}
    return any(n.endswith("Error") and hasattr(cw, n) and issubclass(getattr(cw, n), cw.CampError) for n in names) \
        and any(isinstance(n, ast.Raise) for n in ast.walk(ast.Module(body=handler.body, type_ignores=[])))


def test_no_catch_all_handler_turns_any_exception_into_a_camp_error():
    """A CampError says what the user gave wrong; one made of any exception would say it of a bug too."""
    found = []
    paths = sorted((ROOT / "camp_warp").rglob("*.py")) + sorted((ROOT / "benchmarks").rglob("*.py"))
    assert any(p.parent.name == "tables" for p in paths)     # subpackages (benchmarks/tables) are scanned too
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler) and _broad(node.type) and _raises_camp_error(node):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, found


def _broad(kind) -> bool:
    """A bare ``except:``, ``except Exception`` (or BaseException), or a tuple that holds one of them."""
    if kind is None:
        return True
    if isinstance(kind, ast.Tuple):
        return any(_broad(k) for k in kind.elts)
    name = kind.id if isinstance(kind, ast.Name) else kind.attr if isinstance(kind, ast.Attribute) else None
    return name in ("Exception", "BaseException")


def test_the_catch_all_scan_sees_tuples():
    tree = ast.parse("try:\n    pass\nexcept (Exception, KeyError):\n    raise cw.InputError('x')\n"
                     "try:\n    pass\nexcept (KeyError, ValueError):\n    raise InputError('x')\n")
    handlers = [n for n in ast.walk(tree) if isinstance(n, ast.ExceptHandler)]
    assert [_broad(h.type) for h in handlers] == [True, False]


def _with_contact(xml: str, contact: str) -> str:
    return xml.replace("</mujoco>", f"<contact>{contact}</contact></mujoco>")


def _palm_probe(robot, default, radius=0.006, name="probe"):
    """A configuration and a small sphere at the palm's surface (its palm_center site): only the palm touches it."""
    q = cached_scene("wall_traversal", 0).q_start
    at = cw.site_positions(default, q, ["palm_center"], device="cpu")[0]
    sphere = cw.Obstacle("sphere", at, np.array([1.0, 0, 0, 0]), np.array([radius, 0, 0]), name)
    return cw.Scene("probe", 0, robot, (sphere,), q, q, q), np.stack([q, q])


def _palm_and(geoms, obstacle) -> bool:
    """Whether a collision's geom pair (in either order) is a palm geom and the obstacle's geom."""
    return obstacle in geoms and any(g.startswith(("palm_col", "obstacle_0_probe")) and g != obstacle for g in geoms)


def test_an_exclude_with_the_world_does_not_hide_obstacles_from_the_exact_check():
    """The false verdict: <exclude body1="world" body2="palm"/> filtered every obstacle (a world geom) out of the
    palm's contacts, so a sphere in the palm validated as collision-free."""
    default = cw.load_robot()
    robot = _load(_with_contact(XML, '<exclude body1="world" body2="palm"/>'))
    assert robot.model.nexclude == 1
    scene, traj = _palm_probe(robot, default)
    seen = cw.validate(dataclasses.replace(scene, robot=default), traj, device="cpu")
    assert seen.collision_free is False and _palm_and(seen.first_bad_geoms, "obstacle_0_probe")
    rep = cw.validate(scene, traj, device="cpu")
    assert rep.collision_free is False and rep.env_collision_free is False
    assert _palm_and(rep.first_bad_geoms, "obstacle_0_probe")
    assert validation.validation_model(scene, 0.01).model.nexclude == 0
    # Self pairs still follow the robot's excludes: the planner's pair list leaves the excluded body pair out.
    pair = _load(_with_contact(XML, '<exclude body1="index_distal" body2="middle_distal"/>'))
    names = [pair.body_names[b] for b in pair.capsule_body]
    assert not any({names[a], names[b]} == {"index_distal", "middle_distal"} for a, b in pair.self_pairs)
    assert any({default.body_names[default.capsule_body[a]], default.body_names[default.capsule_body[b]]}
               == {"index_distal", "middle_distal"} for a, b in default.self_pairs)


def test_a_body_welded_to_the_palm_belongs_to_the_hand():
    """A palm cover (no joint of its own) with the only collision geom of the hand: the hand has collision geometry,
    and the palm and fingers without any are refused by name (not as a hand without collision geometry, which
    happened while the cover was classed as arm)."""
    xml = _without_collision(XML, after="palm")
    site = '<site name="palm_center" pos="0.015 0 0.05"/>'
    xml = xml.replace(site, site + '<body name="palm_cover" pos="0.02 0 0.05">'
                                   '<geom name="palm_cover_col" type="sphere" size="0.02"/></body>')
    with pytest.raises(cw.RobotModelError) as e:
        _load(xml)
    message = str(e.value)
    assert "the hand has no collision geometry" not in message and "the arm" not in message
    assert message.startswith("links ['palm', 'thumb_metacarpal', ") and "carry geoms but none that collide" in message
    assert "palm_cover" not in message.split("carry geoms")[0]
    # Accepted by name, the hand is checked through its cover alone.
    bare = message[len("links "): message.index("]") + 1]
    robot = _load(xml, unchecked_links=ast.literal_eval(bare))
    assert "palm_cover" not in robot.unchecked_links and len(robot.unchecked_links) == 12
    # A cover without collision geoms either: the hand has none.
    with pytest.raises(cw.RobotModelError, match="the hand has no collision geometry: every geom of its links "
                                                 r"\['palm', .*'palm_cover'.*\]"):
        _load(xml.replace('<geom name="palm_cover_col"', '<geom contype="0" conaffinity="0" name="palm_cover_col"'))


def test_a_sweep_over_the_whole_range_within_the_joint_tolerance_is_checked():
    """The joint check allows 1e-9 either side of the range; so does the step rule: lower - 5e-10 to upper + 5e-10
    in one step (a step 1e-9 longer than the range) is densified and checked."""
    scene = cached_scene("wall_traversal", 0)
    free = dataclasses.replace(scene, obstacles=())
    robot = scene.robot
    j = robot.joint_names.index("index_mcp")
    traj = np.stack([scene.q_start, scene.q_start])
    traj[0, j], traj[1, j] = robot.lower[j] - 5e-10, robot.upper[j] + 5e-10
    rep = cw.validate(free, traj, device="cpu")
    assert rep.joint_limits_ok and rep.collision_unchecked is None and rep.n_checked > 2
    assert rep.collision_free is not None
    traj[1, j] = robot.upper[j] + 1e-6                     # past the tolerance: refused as before
    assert cw.validate(free, traj, device="cpu").n_checked == 0


def test_a_walk_far_outside_the_joint_range_in_small_steps_is_invalid_before_densifying(monkeypatch):
    """201 waypoints taking joint 0 to 1000 rad in 5 rad steps (each shorter than its range) densified to 760k
    configurations (52 s); a waypoint farther outside its range than the range is wide now refuses the check."""
    scene = cached_scene("wall_traversal", 0)
    robot = scene.robot
    calls = []
    real = validation.densify
    monkeypatch.setattr(validation, "densify", lambda *a, **k: calls.append(1) or real(*a, **k))
    walk = np.tile(scene.q_start, (201, 1))
    walk[:, 0] = np.arange(201) * 5.0
    rep = cw.validate(scene, walk, device="cpu")
    assert not calls and rep.n_checked == 0 and not rep.success and not rep.joint_limits_ok
    assert rep.collision_free is None and rep.env_collision_free is None
    span = robot.upper[0] - robot.lower[0]
    assert rep.collision_unchecked.startswith("joint 'shoulder_pan' at waypoint 4 is 20, farther outside its range")
    assert f"than the range is wide ({span:.6g})" in rep.collision_unchecked
    # Outside its range by less than the range is wide: densified (2 mm) and checked, as before.
    free = dataclasses.replace(scene, obstacles=())
    j = robot.n - 1
    near = np.tile(scene.q_start, (3, 1))
    near[:, j] = robot.upper[j] + np.array([0.0, 0.9, 0.0]) * (robot.upper[j] - robot.lower[j])
    rep = cw.validate(free, near, device="cpu")
    assert calls and rep.collision_unchecked is None and not rep.joint_limits_ok
    assert rep.n_checked == len(real(robot, near, 0.002)[0]) > 3


def test_deep_nesting_and_long_csv_fields_are_refused_by_file(tmp_path):
    for suffix, text in ((".json", "[" * 100000), (".toml", "a = " + "[" * 100000)):
        (tmp_path / f"deep{suffix}").write_text(text)
        with pytest.raises(cw.InputError, match=re.escape(f"scene file {tmp_path / f'deep{suffix}'}: nested too "
                                                          "deeply")):
            cw.load_scene(tmp_path / f"deep{suffix}")
    (tmp_path / "deep.json").write_text("[" * 100000)
    with pytest.raises(cw.InputError, match=re.escape(f"{tmp_path / 'deep.json'}: not a trajectory file: its JSON "
                                                      "is nested too deeply")):
        cw.load_trajectory(tmp_path / "deep.json")
    (tmp_path / "long.csv").write_text("time,shoulder_pan\n" + "1" * 140000 + ",0\n1,0\n")
    with pytest.raises(cw.InputError, match=re.escape(f"{tmp_path / 'long.csv'}: not readable as CSV: field larger")):
        cw.load_trajectory(tmp_path / "long.csv")


def test_arguments_of_the_wrong_type_are_named():
    for kw, error, name in ((dict(arm_joints=3), cw.JointNameError, "arm_joints"),
                            (dict(hand_joints=2.5), cw.JointNameError, "hand_joints"),
                            (dict(unchecked_links=None), cw.RobotModelError, "unchecked_links"),
                            (dict(unchecked_links=3), cw.RobotModelError, "unchecked_links"),
                            (dict(unchecked_links=[3]), cw.RobotModelError, "unchecked_links")):
        with pytest.raises(error, match=f"{name} takes a list of"):
            cw.load_robot(**kw)
    assert cw.load_robot(unchecked_links=(n for n in ())).unchecked_links == ()   # any iterable of names


def test_a_trajectory_call_without_a_robot_is_refused(tmp_path):
    scene = cached_scene("wall_traversal", 0)
    q = np.stack([scene.q_start, scene.q_goal])
    with pytest.raises(cw.InputError, match="save_trajectory: robot must be a Robot .*got NoneType None"):
        cw.save_trajectory(tmp_path / "t.json", q, None)
    cw.save_trajectory(tmp_path / "t.json", q, scene.robot)
    with pytest.raises(cw.InputError, match="load_trajectory: robot must be a Robot .*got str 'abc'"):
        cw.load_trajectory(tmp_path / "t.json", robot="abc")


def test_a_robot_geom_named_like_an_obstacle_geom_does_not_clash(tmp_path):
    """A robot geom named obstacle_0_probe (and a robot mesh named like an obstacle's) made the scene's MJCF fail
    to compile with a bare ValueError ("repeated name"): the obstacle's geom takes a suffix instead."""
    from camp_warp import render

    default = cw.load_robot()
    xml = XML.replace('<geom name="palm_col0"', '<geom name="obstacle_0_probe"')
    xml = xml.replace("</mujoco>", '<asset><mesh name="obstacle_1_box_mesh" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/>'
                                   '</asset></mujoco>')
    robot = _load(xml)
    scene, traj = _palm_probe(robot, default, radius=0.02)
    box = trimesh.creation.box([0.05, 0.05, 0.05])
    box.apply_translation([2.0, 0, 0])
    scene = dataclasses.replace(scene, obstacles=scene.obstacles + (_mesh(box, "box"),))
    names = [g.name for g in scene.spec().geoms]
    assert names.count("obstacle_0_probe") == 1 and "obstacle_0_probe_1" in names and "obstacle_1_box" in names
    assert "obstacle_1_box_mesh_1" in [m.name for m in scene.spec().meshes]
    rep = cw.validate(scene, traj, device="cpu")
    assert rep.collision_free is False and "obstacle_0_probe_1" in rep.first_bad_geoms
    model = render._render_model(scene, 64, 48)                # the rendering model compiles, obstacles and all
    assert {"obstacle_0_probe_1", "obstacle_1_box"} <= {model.geom(g).name for g in range(model.ngeom)}
    # Without a clash the names are as before.
    plain = [g.name for g in dataclasses.replace(scene, robot=default).spec().geoms]
    assert "obstacle_0_probe" in plain and "obstacle_0_probe_1" not in plain


def test_complex_values_are_refused(tmp_path):
    scene = cached_scene("wall_traversal", 0)
    q = np.stack([scene.q_start, scene.q_goal])
    with warnings.catch_warnings():
        warnings.simplefilter("error")     # no ComplexWarning: refused before any conversion
        with pytest.raises(cw.InputError, match="trajectory must hold real numbers"):
            cw.validate(scene, q.astype(complex), device="cpu")
        with pytest.raises(cw.InputError, match="q must hold real numbers"):
            check_q(scene.robot, q[0] + 0j)
        with pytest.raises(cw.InputError, match="a trajectory must hold real numbers"):
            cw.save_trajectory(tmp_path / "c.json", q.astype(complex), scene.robot)
        t = cw.save_trajectory(tmp_path / "t.json", q, scene.robot)
        with pytest.raises(cw.InputError, match="positions must hold real numbers"):
            cw.validate(scene, dataclasses.replace(t, positions=t.positions + 1j), device="cpu")
        np.savez(tmp_path / "c.npz", joint_names=np.array(t.joint_names), time=t.time, positions=t.positions + 0j)
        with pytest.raises(cw.InputError, match=re.escape(f"{tmp_path / 'c.npz'}: 'positions' must be numeric")):
            cw.load_trajectory(tmp_path / "c.npz")
    # A complex .npy given to the command line is refused (exit 2), not read as its real part.
    np.save(tmp_path / "c.npy", q.astype(complex))
    out = subprocess.run([sys.executable, "-m", "camp_warp", "validate", str(tmp_path / "c.npy"), "--task",
                          "wall_traversal", "--device", "cpu"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "must hold real numbers" in out.stderr, out.stdout + out.stderr


def test_a_trajectory_file_seed_must_be_a_64_bit_scene_seed(tmp_path):
    scene = cached_scene("wall_traversal", 0)
    q = np.stack([scene.q_start, scene.q_goal])
    cw.save_trajectory(tmp_path / "t.json", q, scene.robot, scene=scene)
    cw.save_trajectory(tmp_path / "t.csv", q, scene.robot, scene=scene)
    doc = json.loads((tmp_path / "t.json").read_text())
    for seed in (10 ** 30, 2 ** 63, -1):
        doc["seed"] = seed
        (tmp_path / "s.json").write_text(json.dumps(doc))
        with pytest.raises(cw.InputError, match=re.escape(f"{tmp_path / 's.json'}: seed must be an integer with 0 <= "
                                                          f"seed < 2**63") + f".*got {seed}"):
            cw.load_trajectory(tmp_path / "s.json")
    (tmp_path / "s.csv").write_text((tmp_path / "t.csv").read_text().replace("# seed: 0", "# seed: -5"))
    with pytest.raises(cw.InputError, match=re.escape(f"{tmp_path / 's.csv'}: seed must be") + ".*got -5"):
        cw.load_trajectory(tmp_path / "s.csv")
    doc["seed"] = 2 ** 63 - 1                                 # the largest that fits
    (tmp_path / "s.json").write_text(json.dumps(doc))
    assert cw.load_trajectory(tmp_path / "s.json").seed == 2 ** 63 - 1
    # What cannot be read back is not written either.
    with pytest.raises(cw.InputError, match=r"seed 18446744073709551616 does not fit .*0 <= seed < 2\*\*63"):
        cw.save_trajectory(tmp_path / "big.json", q, scene.robot, scene=dataclasses.replace(scene, seed=2 ** 64))


def test_a_complex_npy_trajectory_is_refused_naming_the_file(tmp_path, capsys):
    np.save(tmp_path / "c.npy", np.zeros((3, 22), complex))
    assert cli.main(["validate", str(tmp_path / "c.npy"), "--task", "wall_traversal", "--device", "cpu"]) == 2
    assert f"{tmp_path / 'c.npy'}: its array must hold real numbers" in capsys.readouterr().err
