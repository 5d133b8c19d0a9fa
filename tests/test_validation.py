import dataclasses
import time

import mujoco
import numpy as np
import pytest
from conftest import cached_scene, devices

import camp_warp as cw
from camp_warp.robot import qpos_from_q
from camp_warp.types import Obstacle, Scene
from camp_warp.validation import densify, lever_bounds, measure

MARGIN = cw.ValidationOptions().margin


def _reference(scene, q):
    """mj_geomDistance over every robot x obstacle geom pair (blind to contype/conaffinity), capped at the margin."""
    model = mujoco.MjModel.from_xml_string(scene.to_mjcf())
    data = mujoco.MjData(model)
    names = [model.geom(g).name for g in range(model.ngeom)]
    obstacles = [g for g, n in enumerate(names) if n.startswith("obstacle_")]
    robot_geoms = [names.index(scene.robot.model.geom(int(g)).name) for g in sorted(set(scene.robot.capsule_geom))]
    out = np.empty(len(q))
    for i, qp in enumerate(qpos_from_q(scene.robot, q)):
        data.qpos[:] = qp
        mujoco.mj_kinematics(model, data)
        out[i] = min(mujoco.mj_geomDistance(model, data, g, o, MARGIN, None) for g in robot_geoms for o in obstacles)
    return np.minimum(out, MARGIN)


@pytest.mark.parametrize("task", cw.TASKS)
def test_agrees_with_mj_geom_distance(task):
    sc = cached_scene(task, 5)
    rng = np.random.default_rng(11)
    # Random trajectories through the scene: start -> near the witness -> goal, with noise.
    knots = np.stack([sc.q_start, sc.witness + rng.normal(0, 0.05, 22), sc.q_goal])
    s = np.linspace(0, 2, 60)
    q = np.array([np.interp(s, [0, 1, 2], knots[:, j]) for j in range(22)]).T
    q = np.clip(q + rng.normal(0, 0.02, q.shape), sc.robot.lower, sc.robot.upper)
    env, _ = measure(sc, q, device="cpu")
    ref = _reference(sc, q)
    assert np.array_equal(env <= 0, ref <= 0)
    np.testing.assert_allclose(env, ref, atol=1e-4)
    assert (ref < MARGIN).any()


@pytest.mark.parametrize("task", cw.TASKS)
def test_robot_inside_each_obstacle_fails(task):
    from camp_warp.ik import PointTarget, solve_ik

    sc = cached_scene(task, 0)
    r = sc.robot
    for k, o in enumerate(sc.obstacles):
        single = Scene("one", 0, r, (o,), sc.q_start, sc.q_goal, sc.witness)
        q0 = np.tile(sc.q_start, (16, 1))
        q0[1:, :6] += np.random.default_rng(k).normal(0, 0.4, (15, 6))
        # Put a point of the hand at the obstacle's centre (no collision penalty): the hand is then inside it.
        res = solve_ik(r, q0, [PointTarget("palm_center", o.pos)], scene=None, iterations=60)
        inside = cw.world_distance(single, res.q, device="cpu").min(axis=1)
        q = res.q[np.argmin(inside)]
        assert inside.min() < 0, (task, o.name)
        rep = cw.validate(sc, np.stack([q, q]), device="cpu")
        assert rep.env_collision_free is False and rep.collision_free is False, (task, o.name)
        assert rep.first_bad_index == 0 and any(n.startswith("obstacle_") for n in rep.first_bad_geoms)


def _free_scene(robot, obstacles, qa, qb):
    return Scene("test", 0, robot, tuple(obstacles), qa, qb, qa)


def test_passing_through_an_obstacle_is_rejected_at_the_right_index(robot):
    qa = cached_scene("wall_traversal", 0).q_start
    qb = qa.copy()
    qb[0] += 1.2   # swing the arm about the base
    traj = np.linspace(qa, qb, 30)
    palm = cw.site_positions(robot, traj[15], ["palm_center"], device="cpu")[0]
    box = Obstacle("box", palm, np.array([1.0, 0, 0, 0]), np.array([0.03, 0.03, 0.03]), "block")
    sc = _free_scene(robot, [box], qa, qb)
    rep = cw.validate(sc, traj, device="cpu")
    assert rep.collision_free is False and rep.reaches_goal
    configs, seg = densify(robot, traj, 0.002)
    ref = _reference(sc, configs)
    first = int(np.argmax(ref <= 0))
    assert ref[first] <= 0 and rep.first_bad_index == first
    assert rep.first_bad_waypoint == seg[first] < 15
    assert rep.first_bad_geoms[1] == "obstacle_0_block"


def test_a_touch_between_waypoints_is_caught(robot):
    qa = cached_scene("wall_traversal", 0).q_start
    qb = qa.copy()
    qb[0] += 0.6
    mid = 0.5 * (qa + qb)
    palm = cw.site_positions(robot, mid, ["palm_center"], device="cpu")[0]
    ball = Obstacle("sphere", palm, np.array([1.0, 0, 0, 0]), np.array([0.012, 0, 0]), "pebble")
    sc = _free_scene(robot, [ball], qa, qb)
    traj = np.stack([qa, qb])
    assert (cw.world_distance(sc, traj, device="cpu").min(axis=1) > 0.02).all()   # both waypoints are free
    rep = cw.validate(sc, traj, device="cpu")
    assert rep.env_collision_free is False
    assert 0 < rep.first_bad_index < rep.n_checked - 1 and rep.first_bad_waypoint == 0


def test_densification_bounds_point_motion(robot):
    rng = np.random.default_rng(3)
    traj = rng.uniform(-1, 1, (4, 22)) * 0.3 + cached_scene("wall_traversal", 0).q_start
    configs, _ = densify(robot, traj, 0.002)
    fk = cw.forward_kinematics(robot, configs, device="cpu")
    pts = np.concatenate([fk["capsule_p0"], fk["capsule_p1"]], axis=1)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=-1).max()
    # Bounded; the bound is conservative (worst-case alignment of every joint), but not absurdly so.
    assert step <= 0.002 and step > 0.0002
    assert np.all(lever_bounds(robot) > 0)


def test_densification_bounds_point_motion_around_offset_joint_anchors():
    # A child hinge 0.3 m from its body's origin swings that origin (and the body's points) on a 0.3 m circle: the
    # parent joint's lever includes it, so the checked configurations are still at most 2 mm apart everywhere.
    xml = """<mujoco><worldbody>
      <body name="l1"><joint name="j1" axis="0 0 1" range="-3 3"/>
        <geom name="g1" type="capsule" fromto="0 0 0 0.05 0 0" size="0.01"/>
        <body name="l2" pos="0.05 0 0"><joint name="j2" axis="0 0 1" pos="0.3 0 0" range="-3.2 3.2"/>
          <geom name="g2" type="sphere" size="0.003"/>
          <body name="l3" pos="0 0.1 0"><joint name="j3" type="slide" axis="1 0 0" range="-0.2 0.1"/>
            <geom name="g3" type="sphere" size="0.003"/></body>
        </body></body></worldbody></mujoco>"""
    r = cw.load_robot(xml, arm_joints=["j1"], hand_joints=["j2", "j3"])
    rng = np.random.default_rng(5)
    swing = np.array([[0.0, np.pi, 0.1], [1.0, np.pi, 0.1]])     # j1 alone, the child swung out to 0.65 m
    traj = np.vstack([swing, rng.uniform(r.lower, r.upper, (6, 3))])
    configs, _ = densify(r, traj, 0.002)
    m, d = r.model, mujoco.MjData(r.model)
    points = []
    for q in configs:
        d.qpos[r.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        points.append(d.geom_xpos.copy())
    assert np.linalg.norm(np.diff(points, axis=0), axis=-1).max() <= 0.002


def test_the_robot_files_simulation_settings_do_not_blind_the_check():
    # A robot file may disable contacts or constraints, override the margins, let bodies sleep or keep a small
    # arena: the exact check collides every pair all the same, and finds what it finds for the default robot.
    base = cw.load_robot()
    spec = mujoco.MjSpec.from_string(base.mjcf)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_OVERRIDE | mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.option.o_margin = 0.0
    spec.memory = 24 * 1024
    robot = cw.load_robot(spec.to_xml(), arm_joints=list(base.arm_joint_names),
                          hand_joints=list(base.hand_joint_names))
    reports = []
    for r in (base, robot):
        sc = cw.make_scene("wall_traversal", seed=0, robot=r)
        line = cw.validate(sc, np.stack([sc.q_start, sc.q_goal]), device="cpu")     # through the wall
        near = cw.validate(sc, np.stack([sc.q_start] * 2), cw.ValidationOptions(clearance=0.002), device="cpu")
        reports.append((line.collision_free, line.min_distance, near.collision_free, near.min_self_distance))
    assert reports[0][0] is False and reports[0][2] is False
    assert reports[1] == pytest.approx(reports[0])


def test_free_trajectory_is_accepted_and_limits_are_checked(robot):
    sc = cached_scene("narrow_passage_traversal", 1)
    far = Obstacle("sphere", np.array([-0.8, -0.8, 0.3]), np.array([1.0, 0, 0, 0]), np.array([0.05, 0, 0]), "far")
    free = _free_scene(robot, [far], sc.q_start, sc.q_goal)
    traj = np.linspace(sc.q_start, sc.q_goal, 40)
    rep = cw.validate(free, traj, cw.ValidationOptions(duration=10.0), device="cpu")
    assert rep.success and rep.collision_free and rep.within_limits and rep.velocity_ok and rep.reaches_goal
    assert rep.min_env_distance == MARGIN and rep.min_self_distance > 0
    short = cw.validate(free, traj, cw.ValidationOptions(duration=0.05), device="cpu")
    assert short.velocity_ok is False and not short.within_limits and not short.success
    off = cw.validate(free, traj[:-5], device="cpu")
    assert not off.reaches_goal and not off.success
    beyond = traj.copy()
    beyond[10, 10] = robot.upper[10] + 0.1
    rep = cw.validate(free, beyond, device="cpu")
    assert not rep.joint_limits_ok and not rep.within_limits
    # The same scene with its real obstacles: the straight line collides (the task is constrained).
    assert cw.validate(sc, traj, device="cpu").collision_free is False


def test_required_clearance(robot):
    sc = cached_scene("display_button_press", 2)
    traj = np.stack([sc.witness, sc.witness])
    rep = cw.validate(dataclasses.replace(sc, q_start=sc.witness, q_goal=sc.witness), traj, device="cpu")
    assert rep.collision_free and 0 < rep.min_env_distance <= 0.010
    strict = cw.validate(sc, traj, cw.ValidationOptions(clearance=0.011), device="cpu")
    assert strict.collision_free is False


def test_self_collision_uses_the_pair_list(robot):
    sc = cached_scene("wall_traversal", 0)
    q = sc.q_start.copy()
    q[10], q[13] = 0.35, -0.26   # index and middle finger abducted into each other
    d = cw.self_distance(robot, q, device="cpu")
    assert d.min() < 0
    rep = cw.validate(dataclasses.replace(sc, q_start=q, q_goal=q), np.stack([q, q]), device="cpu")
    assert rep.self_collision_free is False and rep.env_collision_free
    _, own = measure(sc, q[None], device="cpu")
    assert abs(own[0] - d.min()) < 1e-4


def test_a_loaded_trajectory_is_checked_in_the_robots_joint_order(robot, tmp_path):
    """``validate`` takes what ``load_trajectory`` returns; its columns are matched to the joints by name."""
    sc = cached_scene("wall_traversal", 0)
    rng = np.random.default_rng(4)
    noise = rng.normal(0, 0.02, (12, robot.n))
    noise[[0, -1]] = 0.0                                    # the ends stay the scene's start and goal
    q = np.linspace(sc.q_start, sc.q_goal, 12) + noise
    order = rng.permutation(robot.n)
    shuffled = cw.Trajectory(tuple(np.array(robot.joint_names)[order]), np.linspace(0, 5, 12), q[:, order])
    a, b = cw.validate(sc, q, device="cpu"), cw.validate(sc, shuffled, device="cpu")
    assert (a.min_env_distance, a.min_self_distance, a.n_checked, a.success) == \
        (b.min_env_distance, b.min_self_distance, b.n_checked, b.success)
    assert not cw.validate(sc, q[:, order], device="cpu").reaches_goal    # the same array, unnamed, is wrong
    with pytest.raises(cw.JointNameError, match="robot joints the file lacks"):
        cw.validate(sc, cw.Trajectory(robot.joint_names[:-1], np.linspace(0, 5, 12), q[:, :-1]), device="cpu")
    # One built in memory gets the checks a loaded one had: time stamps that go back would make every velocity
    # negative and pass; one stamp too many, or a column too many, would be broadcast or dropped.
    for stamps, positions, message in ((np.linspace(5, 0, 12), q, "time must increase"),
                                     (np.linspace(0, 5, 13), q, r"positions have shape \(12, 22\)"),
                                     (np.linspace(0, 5, 12), np.hstack([q, q[:, :1]]), r"expected \(12, 22\)")):
        with pytest.raises(cw.InputError, match=message):
            cw.validate(sc, cw.Trajectory(robot.joint_names, stamps, positions), device="cpu")


def test_bad_input(robot):
    sc = cached_scene("wall_traversal", 0)
    with pytest.raises(cw.InputError, match="22 joints"):
        cw.validate(sc, np.zeros((10, 16)), device="cpu")
    with pytest.raises(cw.InputError, match="T >= 2"):
        cw.validate(sc, np.zeros(22), device="cpu")
    bad = np.linspace(sc.q_start, sc.q_goal, 5)
    bad[2, 3] = np.nan
    with pytest.raises(cw.InputError, match="non-finite"):
        cw.validate(sc, bad, device="cpu")
    with pytest.raises(cw.InputError, match="margin"):
        cw.validate(sc, np.stack([sc.q_start] * 2), cw.ValidationOptions(clearance=0.05), device="cpu")
    for wrong in ({}, {"clearance": 0.01}, cw.PlanOptions()):   # {} used to stand for the defaults
        with pytest.raises(cw.InputError, match="options must be a ValidationOptions"):
            cw.validate(sc, np.stack([sc.q_start] * 2), wrong, device="cpu")
    # A trajectory that would densify past the limit is refused before its configurations are built.
    with pytest.raises(cw.InputError, match=r"densifies to \d+ configurations \(limit 50\)"):
        cw.validate(sc, np.stack([sc.q_start, sc.q_goal]), cw.ValidationOptions(max_configurations=50), device="cpu")
    with pytest.raises(cw.InputError, match="validate takes a Scene and a trajectory; got a str"):
        cw.validate("wall_traversal", np.stack([sc.q_start] * 2), device="cpu")
    with pytest.raises(cw.InputError, match=r"items\[0\] is not a \(Scene, trajectory\) pair"):
        cw.validate_batch([sc], device="cpu")
    with pytest.raises(cw.InputError, match="list of \\(scene, trajectory\\) pairs; got Scene"):
        cw.validate_batch(sc, device="cpu")


@pytest.mark.parametrize("change, message", [
    ({"max_step": 0.0}, r"max_step must be a finite number > 0"),     # would check the waypoints alone
    ({"max_step": -1.0}, r"max_step"),
    ({"max_step": float("nan")}, r"max_step"),
    ({"clearance": -0.5}, r"clearance must be a finite number >= 0"),  # would pass penetrating paths
    ({"duration": -1.0}, r"duration must be a finite number > 0 or None"),
    ({"duration": 0.0}, r"duration"),
    ({"goal_tolerance": float("nan")}, r"goal_tolerance"),
    ({"margin": 0.0}, r"margin must be a finite number > 0"),
    ({"max_configurations": 0}, r"max_configurations must be an integer >= 1"),
])
def test_validation_options_reject_values_that_would_pass_collisions(change, message):
    with pytest.raises(cw.InputError, match=message):
        cw.ValidationOptions(**change)


def test_a_colliding_line_stays_invalid_under_the_accepted_options():
    """The straight start-goal line of the wall scene goes through the wall; every accepted option still says so."""
    sc = cached_scene("wall_traversal", 0)
    line = np.linspace(sc.q_start, sc.q_goal, 2)
    for opts in (cw.ValidationOptions(), cw.ValidationOptions(max_step=0.05), cw.ValidationOptions(duration=100.0)):
        rep = cw.validate(sc, line, opts, device="cpu")
        assert rep.collision_free is False and not rep.success and rep.min_env_distance < 0


def test_mujoco_warp_path_matches_mujoco_on_warp_cpu():
    """The MuJoCo-Warp path (contact pool, broadphase pool, overflow regrowth) on Warp's CPU device against
    plain MuJoCo, on paths that pass through obstacles: many broadphase pairs per configuration."""
    from camp_warp.validation import _per_configuration, validation_model

    margin = cw.ValidationOptions().margin
    for task, seed in (("multi_sphere_avoidance", 1), ("wall_traversal", 0)):
        sc = cached_scene(task, seed)
        rng = np.random.default_rng(seed)
        q = np.linspace(sc.q_start, sc.q_goal, 24) + rng.normal(0.0, 0.02, (24, sc.robot.n))
        vm = validation_model(sc, margin)
        qpos = qpos_from_q(sc.robot, np.clip(q, sc.robot.lower, sc.robot.upper))
        ref = _per_configuration(vm, qpos, "cpu", margin, backend="mujoco")
        got = _per_configuration(vm, qpos, "cpu", margin, backend="mujoco_warp")
        assert np.isfinite(ref[0]).sum() >= 4 and (ref[0] < 0).any()   # near misses and penetrations both occur
        # The device model is made once and kept with the validation model (freed with its scene).
        assert list(vm.device_models) == ["cpu"]
        made = vm.device_models["cpu"]
        _per_configuration(vm, qpos[:2], "cpu", margin, backend="mujoco_warp")
        assert vm.device_models["cpu"] is made
        for a, b in zip(ref[:2], got[:2]):
            np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
            np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=1e-4)


@pytest.mark.skipif("cuda:0" not in devices(), reason="needs a CUDA device")
def test_mujoco_warp_matches_mujoco():
    items = []
    for k, task in enumerate(cw.TASKS):
        sc = cached_scene(task, k)
        items.append((sc, np.linspace(sc.q_start, sc.q_goal, 30)))
        items.append((sc, np.linspace(sc.q_start, sc.witness, 20)))
    on_warp = cw.ValidationOptions(backend="mujoco_warp")
    cpu = cw.validate_batch(items, device="cpu")
    gpu = cw.validate_batch(items, on_warp, device="cuda:0")
    for a, b in zip(cpu, gpu):
        assert b.backend == "mujoco_warp"
        assert (a.collision_free, a.env_collision_free, a.self_collision_free) == \
            (b.collision_free, b.env_collision_free, b.self_collision_free)
        assert abs(a.min_env_distance - b.min_env_distance) < 1e-4
        assert abs(a.min_self_distance - b.min_self_distance) < 1e-4
        assert a.first_bad_index == b.first_bad_index and a.n_checked == b.n_checked
    for sc, traj in items[:4]:
        configs, _ = densify(sc.robot, traj, 0.002)
        e1, s1 = measure(sc, configs, device="cpu")
        e2, s2 = measure(sc, configs, on_warp, device="cuda:0")
        np.testing.assert_allclose(e1, e2, atol=1e-4)
        np.testing.assert_allclose(s1, s2, atol=1e-4)


def _mesh_scenes(robot):
    import trimesh

    base = cached_scene("wall_traversal", 0)
    box = trimesh.creation.box([0.2, 0.1, 0.16])
    quat = np.array([0.9239, 0.0, 0.3827, 0.0])
    pos = np.array([0.45, 0.05, 0.4])
    mesh = Obstacle("mesh", pos, quat, np.zeros(3), "mbox", vertices=box.vertices, faces=box.faces)
    prim = Obstacle("box", pos, quat, np.array([0.1, 0.05, 0.08]), "pbox")
    q = base.q_start
    return base, Scene("m", 0, robot, (mesh,), q, q, q), Scene("p", 0, robot, (prim,), q, q, q)


def test_convex_mesh_obstacles(robot):
    base, mesh, prim = _mesh_scenes(robot)
    q = base.q_start + np.random.default_rng(0).normal(0, 0.4, (120, 22))
    # Planning distance: the face-plane SDF is exact inside and never above the true distance.
    dm = cw.world_distance(mesh, q, device="cpu")
    dp = cw.world_distance(prim, q, device="cpu")
    assert np.all(dm <= dp + 1e-6)
    axis_inside = dp + robot.capsule_radius < 0
    assert axis_inside.sum() > 10
    np.testing.assert_allclose(dm[axis_inside], dp[axis_inside], atol=1e-5)
    # Validation: MuJoCo's mesh collision agrees with mj_geomDistance and with the box's verdicts.
    env, _ = measure(mesh, q, device="cpu")
    np.testing.assert_allclose(env, _reference(mesh, q), atol=1e-4)
    env_box, _ = measure(prim, q, device="cpu")
    assert np.array_equal(env <= 0, env_box <= 0)
    apart = env_box > 0
    np.testing.assert_allclose(env[apart], env_box[apart], atol=1e-5)


def test_non_convex_mesh_is_rejected(robot):
    import trimesh

    base = cached_scene("wall_traversal", 0)
    torus = trimesh.creation.torus(0.1, 0.03)
    o = Obstacle("mesh", np.array([0.5, 0, 0.3]), np.array([1.0, 0, 0, 0]), np.zeros(3), "ring",
                 vertices=torus.vertices, faces=torus.faces)
    sc = Scene("t", 0, robot, (o,), base.q_start, base.q_start, base.q_start)
    with pytest.raises(cw.InputError, match="not convex.*convex parts"):
        cw.world_distance(sc, base.q_start, device="cpu")
    with pytest.raises(cw.InputError, match="not convex"):
        cw.validate(sc, np.stack([base.q_start] * 2), device="cpu")


def test_malformed_meshes_are_named_before_trimesh_or_mujoco_reads_them():
    import trimesh

    from camp_warp.obstacles import check_obstacle

    box = trimesh.creation.box((0.1, 0.2, 0.3))
    v, f = box.vertices, box.faces

    def mesh(vertices, faces):
        return Obstacle("mesh", np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), "m", vertices=vertices,
                        faces=faces)

    check_obstacle(mesh(v, f))   # the box itself is fine, with its faces as whole-number floats or lists too
    check_obstacle(mesh(v, f.astype(float)))
    check_obstacle(mesh(v.tolist(), f.astype(np.uint32).tolist()))
    for vertices, faces, message in (
            (v, f + 10, r"faces index vertices 10\.\.17, but there are 8 vertices"),
            (v, f[:, :2], r"needs faces \(F >= 4, 3\) of vertex indices .*shape \(12, 2\)"),
            (v, f + 0.5, r"of vertex indices \(whole numbers\); got shape \(12, 3\), dtype float64"),
            (v * [1, 1, 0], f, "is flat"),                             # a plate: no volume to collide with
            (v, f[:, ::-1], "faces are wound inward.*mesh.invert"),     # convex, but every normal points in
            (v, np.r_[f[:1, ::-1], f[1:]], "not wound consistently"),  # one face turned
            (v, f[1:], "is not closed")):                               # one face missing
        with pytest.raises(cw.InputError, match=message):
            check_obstacle(mesh(vertices, faces))
    with pytest.raises(cw.InputError, match=r"rgba must be four numbers in \[0, 1\]"):
        check_obstacle(dataclasses.replace(mesh(v, f), rgba=(0.5, 0.5, 2.0, 1.0)))


def test_refinement_picks_exactly_the_pairs_without_a_closed_form_collider():
    """Contacts of geom-type pairs that MuJoCo collides in closed form (or with a plane) keep their distance; every
    other pair goes to mj_geomDistance. The table lookup agrees with the pair list in both orders."""
    from camp_warp.validation import _ANALYTIC_PAIRS, _needs_refinement

    g = mujoco.mjtGeom
    types = [g.mjGEOM_PLANE, g.mjGEOM_SPHERE, g.mjGEOM_CAPSULE, g.mjGEOM_CYLINDER, g.mjGEOM_BOX, g.mjGEOM_MESH]
    spec = mujoco.MjSpec()
    for k, t in enumerate(types):
        geom = spec.worldbody.add_body(pos=[k, 0, 0]).add_geom(type=t, size=[0.1, 0.1, 0.1])
        if t == g.mjGEOM_MESH:
            spec.add_mesh(name="m", uservert=[0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1])
            geom.meshname = "m"
    model = spec.compile()
    pairs = np.array([(a, b) for a in range(len(types)) for b in range(len(types))])
    closed = {frozenset((int(a), int(b))) for a, b in _ANALYTIC_PAIRS}
    want = [not (types[a] == g.mjGEOM_PLANE or types[b] == g.mjGEOM_PLANE
                 or frozenset((int(types[a]), int(types[b]))) in closed) for a, b in pairs]
    assert model.geom_type.tolist() == [int(t) for t in types]
    np.testing.assert_array_equal(_needs_refinement(model, pairs), want)
    # Ordered pairs: cylinder with cylinder, capsule and box, box with box, mesh with all but the plane.
    assert sum(want) == 15


def test_a_deadline_cuts_the_check_short_and_never_gives_a_verdict():
    """Past its deadline the check raises CutShort instead of reports (plain MuJoCo, and MuJoCo-Warp on Warp's CPU
    device); with one far ahead it gives the reports it gives without one."""
    import time

    from camp_warp.validation import CutShort, _per_configuration, validation_model

    sc = cached_scene("wall_traversal", 0)
    traj = np.linspace(sc.q_start, sc.q_goal, 6)
    with pytest.raises(CutShort, match=r"stopped at its deadline after 0 of \d+ configurations"):
        cw.validate_batch([(sc, traj)], device="cpu", deadline=time.perf_counter() - 1.0)
    far = cw.validate_batch([(sc, traj)], device="cpu", deadline=time.perf_counter() + 3600)[0]
    assert far == cw.validate(sc, traj, device="cpu")
    vm = validation_model(sc, 0.02)
    qpos = np.tile(sc.robot.model.qpos0, (3, 1))
    with pytest.raises(CutShort):
        _per_configuration(vm, qpos, "cpu", 0.02, backend="mujoco_warp", deadline=time.perf_counter() - 1.0)


def test_the_exact_check_over_worker_processes_equals_the_one_in_this_process():
    """Plain MuJoCo over a running worker pool (chunks of configurations) against the same check in this process:
    equal reports, field by field, for trajectories of several scenes, colliding and free; and the pool's check
    raises CutShort past its deadline like the one here."""
    from camp_warp import workers
    from camp_warp.validation import CHUNK_MIN, CutShort

    items = []
    for k, task in enumerate(("wall_traversal", "multi_sphere_avoidance", "ball_in_box_pregrasp")):
        sc = cached_scene(task, k)
        items.append((sc, np.linspace(sc.q_start, sc.q_goal, 40)))
        items.append((sc, np.vstack([np.linspace(sc.q_start, sc.witness, 20), np.linspace(sc.witness, sc.q_goal, 20)])))
    workers.shutdown()
    here = cw.validate_batch(items, device="cpu")
    assert sum(r.n_checked for r in here) > 4 * CHUNK_MIN        # several chunks
    assert {r.collision_free for r in here} == {True, False}
    workers.start(2)
    try:
        pooled = cw.validate_batch(items, device="cpu")
        with pytest.raises(CutShort):
            cw.validate_batch(items, device="cpu", deadline=time.perf_counter() - 1.0)
    finally:
        workers.shutdown()
    assert [dataclasses.asdict(r) for r in pooled] == [dataclasses.asdict(r) for r in here]
