"""Bad robots, files and options are refused by name; nothing is checked on a model that cannot see it; a
trajectory that breaks its limits by far is invalid before it is densified."""

import ast
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import camp_warp as cw
from camp_warp import cli, validation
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
    assert default.timing == "planned" and default.duration == cw.PlanOptions().duration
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
    with pytest.raises(cw.InputError, match=r"timing must be one of \('planned', 'given', 'fastest'\)"):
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
    with pytest.raises(cw.InputError, match="ValidationOptions takes at most 6 values"):
        cw.ValidationOptions(*range(1, 8))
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
    for path in sorted((ROOT / "camp_warp").glob("*.py")) + sorted((ROOT / "benchmarks").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler):
                broad = node.type is None or (isinstance(node.type, ast.Name)
                                              and node.type.id in ("Exception", "BaseException"))
                if broad and _raises_camp_error(node):
                    found.append(f"{path.name}:{node.lineno}")
    assert not found, found
