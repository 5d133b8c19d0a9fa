"""What planning refuses before it starts (camp_warp/inputs.py, PlanOptions in camp_warp/types.py)."""

import dataclasses

import numpy as np
import pytest
from conftest import SMALL, cached_scene

import camp_warp as cw
from camp_warp.collision import site_positions
from camp_warp.types import Obstacle


def test_bad_plan_inputs(robot, monkeypatch):
    sc = cached_scene("wall_traversal", 0)
    crossed = sc.q_start.copy()
    crossed[10], crossed[13] = 0.35, -0.26   # index and middle finger abducted into each other
    with pytest.raises(cw.CampError, match=r"start is in collision .*self -\d.*capsules index_proximal_col\[\d+\] "
                       r"and middle_proximal_col\[\d+\] nearest each other\); MuJoCo agrees \(.*self -\d.*\)$"):
        cw.plan(dataclasses.replace(sc, q_start=crossed), SMALL, device="cpu")
    # A start in an obstacle names the capsule and the obstacle: a small ball around the thumb's tip.
    tip = site_positions(robot, sc.q_start, ["thumb_tip"], device="cpu")[0]
    ball = Obstacle("sphere", tip, np.array([1.0, 0, 0, 0]), np.array([0.004, 0, 0]), "probe")
    with pytest.raises(cw.CampError, match=r"start is in collision .*environment -\d.*capsule thumb\w*\[\d+\] nearest "
                       r"obstacle 4 \(sphere 'probe'\)\); MuJoCo agrees \(environment -\d.*\)$"):
        cw.plan(dataclasses.replace(sc, obstacles=sc.obstacles + (ball,)), SMALL, device="cpu")
    outside = sc.q_goal.copy()
    outside[12] = robot.upper[12] + 0.2
    with pytest.raises(cw.CampError, match="goal is outside the joint limits.*index_pip"):
        cw.plan(dataclasses.replace(sc, q_goal=outside), SMALL, device="cpu")
    with pytest.raises(cw.CampError, match="at least one scene"):
        cw.plan_batch([], SMALL)
    with pytest.raises(cw.CampError, match="time_limit"):
        cw.plan(sc, dataclasses.replace(SMALL, time_limit=0.0), device="cpu")
    with pytest.raises(cw.CampError, match="guide_margin"):
        cw.plan(sc, dataclasses.replace(SMALL, guide_margin=float("nan")), device="cpu")
    other = cw.make_scene("wall_traversal", 1, robot=cw.load_robot())
    with pytest.raises(cw.CampError, match="same Robot"):
        cw.plan_batch([sc, other], SMALL, device="cpu")
    with pytest.raises(cw.CampError, match="unknown method"):
        cw.plan(sc, SMALL, method="magic", device="cpu")
    with pytest.raises(cw.CampError, match=r"start has shape \(1, 22\); expected one configuration"):
        cw.plan(dataclasses.replace(sc, q_start=sc.q_start[None]), SMALL, device="cpu")
    # Arguments of the wrong kind are named before anything is planned.
    with pytest.raises(cw.InputError, match=r"plan_batch takes a list of scenes; for one scene call plan\(scene\)"):
        cw.plan_batch(sc, SMALL, device="cpu")
    with pytest.raises(cw.InputError, match=r"scenes\[1\] is a NoneType, not a Scene"):
        cw.plan_batch([sc, None], SMALL, device="cpu")
    with pytest.raises(cw.InputError, match="a list of Scene objects; got int"):
        cw.plan_batch(3, SMALL, device="cpu")
    with pytest.raises(cw.InputError, match="plan takes one Scene; got list .*plan_batch"):
        cw.plan([sc], SMALL, device="cpu")
    # A start that keeps no more than the required clearance, or a duration too short for the velocity limits,
    # cannot lead to a plan that passes the exact check: both are refused before planning.
    own = cw.self_distance(robot, sc.q_start, device="cpu").min()
    assert 0 < own < 0.005
    with pytest.raises(cw.InputError, match=r"start keeps .* not more than PlanOptions.clearance"):
        cw.plan(sc, dataclasses.replace(SMALL, clearance=float(own) + 1e-4), device="cpu")
    need = np.max(np.abs(sc.q_goal - sc.q_start) / robot.velocity_limit)
    with pytest.raises(cw.InputError, match=r"PlanOptions.duration .* takes at least"):
        cw.plan(sc, dataclasses.replace(SMALL, duration=float(need) * 0.99), device="cpu")
    # A scene's own fields are checked before anything is planned (they used to fail deep inside a stage, or
    # only at the exact check that ends the plan).
    for change, message in ((dict(task=None), "task must be a non-empty string; got None"),
                            (dict(seed=None), r"seed must be an integer >= 0, got None"),
                            (dict(obstacles=(None,) + sc.obstacles),
                             r"obstacles must be a tuple \(or list\) of Obstacle; got tuple of \['NoneType', 'Obstacle'\]"),
                            (dict(obstacles=sc.obstacles[1:] + (dataclasses.replace(sc.obstacles[0], rgba=(1, 0, 0)),)),
                             r"rgba must be four numbers in \[0, 1\], got \(1, 0, 0\)")):
        with monkeypatch.context() as m:
            m.setattr("camp_warp.camp.pipeline.plan_guides", lambda *a: pytest.fail("planning began"))
            with pytest.raises(cw.InputError, match=message):
                cw.plan(dataclasses.replace(sc, **change), SMALL, device="cpu")
    with pytest.raises(cw.InputError, match="loaded from an MjModel"):
        mj_robot = cw.load_robot(robot.model, arm_joints=robot.joint_names[:6], hand_joints=robot.joint_names[6:])
        cw.plan(cw.make_scene("wall_traversal", 0, robot=mj_robot), SMALL, device="cpu")


@pytest.mark.parametrize("change, message", [
    ({"n_guides": 0}, r"PlanOptions.n_guides must be an integer >= 1, got 0"),
    ({"n_guides": 2.5}, r"n_guides must be an integer >= 1, got 2.5"),
    ({"n_guides": "2"}, r"n_guides must be an integer"),
    ({"n_guides": True}, r"n_guides must be an integer"),
    ({"max_candidates": 0}, r"max_candidates must be an integer >= 1"),
    ({"n_layers": 1}, r"n_layers must be an integer >= 2, got 1"),
    ({"n_waypoints": 1}, r"n_waypoints must be an integer >= 2"),
    ({"arm_basis": -3}, r"arm_basis"),
    ({"coarse_iterations": -5}, r"coarse_iterations must be an integer >= 0"),
    ({"guide_processes": 0}, r"guide_processes must be an integer >= 1 or None"),
    ({"learning_rate": float("nan")}, r"learning_rate must be a finite number > 0, got nan"),
    ({"duration": -1.0}, r"duration must be a finite number > 0"),
    ({"time_limit": 0.0}, r"time_limit must be a number > 0"),
    ({"collision_margin": -1.0}, r"collision_margin must be a finite number >= 0"),
    ({"collision_weight": float("inf")}, r"collision_weight must be a finite number"),
    ({"seed": -1}, r"seed must be an integer >= 0"),
    ({"seed": 1.5}, r"seed must be an integer"),
    ({"arm_relaxation": "no"}, r"arm_relaxation must be True or False"),
    ({"representation": "spline"}, r"representation must be one of \('vmp', 'joint'\)"),
    ({"optimization": "fine"}, r"optimization must be one of"),
    ({"clearance": 0.05}, r"clearance must be below the exact check's margin"),
    ({"fine_candidates": 9}, r"fine_candidates \(9\) .*max_candidates \(8\) .*cannot exceed it"),
])
def test_plan_options_reject_values_they_cannot_plan_with(change, message):
    with pytest.raises(cw.InputError, match=message):
        cw.PlanOptions(**change)
    with pytest.raises(cw.InputError, match=message):       # replace() checks too (the CLI's --set uses it)
        dataclasses.replace(SMALL, **change)


@pytest.mark.parametrize("change, message", [
    ({"n_waypoints": 20}, r"arm_basis \(30\) is more basis functions than the 18 interior waypoints"),
    ({"n_waypoints": 20, "arm_basis": 10}, r"hand_basis \(20\) is more basis functions than the 18 interior"),
])
def test_camp_refuses_a_basis_wider_than_the_interior_waypoints(change, message):
    # PlanOptions takes them (the baselines fit no basis); CAMP refuses them before planning anything.
    options = dataclasses.replace(SMALL, **change)
    with pytest.raises(cw.InputError, match=message):
        cw.plan_batch([cached_scene("wall_traversal", 0)], options, device="cpu")
    with pytest.raises(cw.InputError, match=message):
        cw.plan_batch([cached_scene("wall_traversal", 0)], options, devices=["cpu", "cpu"])


def test_few_waypoints_are_fine_where_no_basis_is_fitted_to_them():
    # The joint-space representation has one weight per interior waypoint; a basis as wide as they are fits.
    from camp_warp.types import check_basis

    for options in (cw.PlanOptions(n_waypoints=20, representation="joint"),
                    cw.PlanOptions(n_waypoints=22, arm_basis=20, hand_basis=20)):
        assert check_basis(options) is None


@pytest.mark.parametrize("call, message", [
    (lambda s: cw.plan_batch([s], {"n_guides": 2}, device="cpu"), "options must be a PlanOptions"),
    (lambda s: cw.plan(s, "fast", device="cpu"), "options must be a PlanOptions"),
    (lambda s: cw.plan(s, SMALL, method="chomp", baseline={}, device="cpu"), "baseline must be a BaselineOptions"),
    (lambda s: cw.plan(s, SMALL, baseline=SMALL, device="cpu"), "baseline must be a BaselineOptions"),
    (lambda s: cw.warm_up("cpu", cw.ValidationOptions()), "options must be a PlanOptions"),
])
def test_settings_of_the_wrong_type_are_named_not_read_as_defaults(call, message):
    # An empty dict used to stand for the defaults (``options or PlanOptions()``), a string failed on an attribute.
    with pytest.raises(cw.InputError, match=message):
        call(cached_scene("wall_traversal", 0))


def test_results_and_obstacles_compare_and_hash_without_errors():
    """They hold arrays, so == is identity (a field-wise == would raise NumPy's ambiguous truth value): a result
    can be looked up in a list, an obstacle used in a set."""
    import copy
    import pickle

    r = cw.PlanResult(True, np.zeros((100, 22)), 1.0, {}, None)
    assert r == r and (r == pickle.loads(pickle.dumps(r))) is False and r in [copy.deepcopy(r), r]
    o = cw.Obstacle("box", np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3))
    assert len({o, copy.deepcopy(o), o}) == 2 and (o == copy.deepcopy(o)) is False


def test_plan_options_accept_numpy_scalars_and_store_builtins():
    o = cw.PlanOptions(n_guides=np.int64(4), learning_rate=np.float32(0.02), arm_relaxation=np.bool_(False),
                       time_limit=float("inf"), duration=5)
    assert (o.n_guides, o.arm_relaxation, o.time_limit, o.duration) == (4, False, float("inf"), 5.0)
    assert type(o.n_guides) is int and type(o.learning_rate) is float and type(o.arm_relaxation) is bool
    assert abs(o.learning_rate - 0.02) < 1e-8 and type(o.duration) is float


def test_a_start_only_the_conservative_capsule_cover_collides_says_mujoco_finds_it_free():
    """A box plate's capsule cover reaches 12.8 mm past its end face; a small ball 6 mm from the face is inside the
    cover but free for MuJoCo: the refusal names both measurements, the cover, and what to do."""
    from conftest import constructed_scene

    xml = """<mujoco><worldbody><body name="a"><joint name="j1" axis="0 0 1" range="-3 3"/>
    <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
    <body name="b" pos="0.25 0 0"><joint name="j2" axis="0 1 0" range="-1 1"/>
    <geom name="plate" type="box" size="0.05 0.04 0.008"/></body></body></worldbody></mujoco>"""
    r = cw.load_robot(xml, arm_joints=["j1"], hand_joints=["j2"], velocity_limit=1.0)
    ball = Obstacle("sphere", np.array([0.308, 0.01, 0.0]), np.array([1.0, 0, 0, 0]), np.array([0.002, 0, 0]), "bead")
    sc = constructed_scene(r, [ball], np.zeros(2), np.array([1.0, 0.0]))
    with pytest.raises(cw.CampError, match=r"start is in collision on the robot's capsule model \(environment -6\.8 mm"
                       r".*MuJoCo finds it free \(environment 6\.0 mm.*conservatively.*move the start at least 6\.8 mm"
                       r".*load_robot\(\.\.\., padding=-0\.007\d\)") as refused:
        cw.plan(sc, dataclasses.replace(SMALL, n_guides=1), device="cpu")
    # Loaded with the padding the message names, every capsule is that much thinner, and the start is accepted.
    import re

    from camp_warp.inputs import check_inputs

    padding = float(re.search(r"padding=(-[0-9.]+)", str(refused.value)).group(1))
    thin = cw.load_robot(xml, arm_joints=["j1"], hand_joints=["j2"], velocity_limit=1.0, padding=padding)
    np.testing.assert_allclose(thin.capsule_radius, r.capsule_radius + padding)
    assert thin.padding == padding
    check_inputs([constructed_scene(thin, [ball], np.zeros(2), np.array([-0.05, 0.0]))], SMALL)   # (degrees: ±3)
    with pytest.raises(cw.RobotModelError, match=r"padding=-0.03 m leaves capsule .* without a radius"):
        cw.load_robot(xml, arm_joints=["j1"], hand_joints=["j2"], velocity_limit=1.0, padding=-0.03)


def test_a_self_pair_only_the_capsule_covers_put_in_contact_names_exclude_pairs(tmp_path):
    """Two box plates on links a and c (not adjacent) 6 mm apart end to end: MuJoCo finds them free, their capsule
    covers overlap. The refusal names load_robot(exclude_pairs=...) with the two links; loaded so, the start is
    accepted, the pair is listed, and neither the planner's nor the exact check's pairs hold it; a scene file keeps
    it."""
    from conftest import constructed_scene

    from camp_warp.inputs import check_inputs

    xml = """<mujoco><compiler angle="radian"/><worldbody><body name="a"><joint name="j1" axis="0 0 1" range="-3 3"/>
    <geom name="pa" type="box" pos="0.1 0 0" size="0.05 0.04 0.008"/>
    <body name="b" pos="0 0 0.2"><joint name="j2" axis="0 1 0" range="-1 1"/>
    <geom type="capsule" fromto="0 0 0 0 0 0.05" size="0.01"/>
    <body name="c" pos="0.206 0 -0.2"><joint name="j3" axis="0 1 0" range="-1 1"/>
    <geom name="pc" type="box" size="0.05 0.04 0.008"/></body></body></body></worldbody></mujoco>"""
    (tmp_path / "plates.xml").write_text(xml)
    joints = dict(arm_joints=["j1"], hand_joints=["j2", "j3"], velocity_limit=1.0)
    r = cw.load_robot(str(tmp_path / "plates.xml"), **joints)
    q0 = np.zeros(3)
    sc = constructed_scene(r, [], q0, np.array([0.5, 0.0, 0.0]))
    with pytest.raises(cw.CampError, match=r"start is in collision on the robot's capsule model .*MuJoCo finds it "
                       r"free .*exclude_pairs=\[\('a', 'c'\)\]"):
        check_inputs([sc], SMALL)
    with pytest.raises(cw.RobotModelError, match=r"no link \(body\) 'cc'; did you mean 'c'"):
        cw.load_robot(str(tmp_path / "plates.xml"), exclude_pairs=[("a", "cc")], **joints)
    ok = cw.load_robot(str(tmp_path / "plates.xml"), exclude_pairs=[("c", "a")], **joints)
    assert ok.excluded_pairs == (("a", "c"),)
    links = {frozenset((ok.body_names[ok.capsule_body[i]], ok.body_names[ok.capsule_body[j]]))
             for i, j in ok.self_pairs}
    assert frozenset(("a", "c")) not in links and len(ok.self_pairs) < len(r.self_pairs)
    check_inputs([constructed_scene(ok, [], q0, np.array([0.5, 0.0, 0.0]))], SMALL)
    path = tmp_path / "scene.json"
    cw.save_scene(constructed_scene(ok, [], q0, np.array([0.5, 0.0, 0.0])), path, mjcf=str(tmp_path / "plates.xml"))
    assert cw.load_scene(path).robot.excluded_pairs == (("a", "c"),)
    padded = cw.load_robot(str(tmp_path / "plates.xml"), exclude_pairs=[("c", "a")], padding=-0.001, **joints)
    cw.save_scene(constructed_scene(padded, [], q0, np.array([0.5, 0.0, 0.0])), path, mjcf=str(tmp_path / "plates.xml"))
    assert cw.load_scene(path).robot.padding == -0.001
