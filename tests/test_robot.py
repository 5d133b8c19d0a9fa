import mujoco
import numpy as np
import pytest
from conftest import random_q

import camp_warp as cw
from camp_warp.capsules import CapsuleShape, point_in_capsules
from camp_warp.geometry import quat_to_mat
from camp_warp.robot import qpos_from_q


def test_default_robot_shape(robot):
    assert robot.n_arm == 6 and robot.n_hand == 16 and robot.n == 22
    assert robot.joint_names[:6] == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    assert len(set(robot.joint_names)) == 22
    assert np.allclose(robot.lower[:6], -2 * np.pi) and np.allclose(robot.upper[:6], 2 * np.pi)
    assert np.all(robot.lower[6:] < robot.upper[6:])
    assert np.allclose(robot.velocity_limit[:6], np.pi, atol=1e-4)
    assert set(robot.fingertip_sites) == {f"{f}_tip" for f in ("thumb", "index", "middle", "ring", "little")}
    assert robot.palm_site == "palm_center"


def test_default_robot_is_capsules_only_and_exact(robot):
    m = robot.model
    robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    assert {int(m.geom_type[g]) for g in robot_geoms} <= {int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
    # One capsule per geom, with the geom's own radius: the capsule model is the MJCF's collision model.
    assert sorted(robot.capsule_geom.tolist()) == robot_geoms
    assert np.allclose(robot.capsule_radius, m.geom_size[robot.capsule_geom, 0])


def test_site_positions_match_mujoco(robot):
    from conftest import random_q

    from camp_warp.robot import qpos_from_q

    m, d = robot.model, mujoco.MjData(robot.model)
    names = [n for n in robot.sites if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) >= 0]
    assert len(names) >= 6
    q = random_q(robot, 32, seed=1)
    ours = cw.site_positions(robot, q, names, device="cpu")
    for i, qpos in enumerate(qpos_from_q(robot, q)):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        ref = [d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)] for n in names]
        np.testing.assert_allclose(ours[i], ref, atol=1e-5)


def test_default_robot_dimensions(robot):
    q = np.zeros(robot.n)
    fk = cw.forward_kinematics(robot, q, device="cpu")
    # UR5e DH: with all joints at zero the flange sits at (a2 + a3, -(d4 + d6), d1 - d5).
    flange_body, flange_pos = robot.sites["flange"]
    flange = fk["xpos"][flange_body] + quat_to_mat(fk["xquat"][flange_body]) @ flange_pos
    assert np.allclose(flange, [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997], atol=1e-5)
    tips = cw.site_positions(robot, q, robot.fingertip_sites + ("palm_center",), device="cpu")
    palm = tips[-1]
    middle = tips[robot.fingertip_sites.index("middle_tip")]
    assert 0.14 < np.linalg.norm(middle - palm) < 0.17   # palm centre to middle fingertip, adult hand
    m = robot.model
    palm_caps = [c for c in range(robot.ncapsule) if robot.body_names[robot.capsule_body[c]] == "palm"]
    ys = [robot.capsule_p0[c][1] for c in palm_caps]
    width = max(ys) - min(ys) + 2 * robot.capsule_radius[palm_caps].max()
    assert 0.085 <= width <= 0.10
    assert np.all((robot.capsule_radius[[c for c in range(robot.ncapsule)
                                         if "proximal" in robot.body_names[robot.capsule_body[c]]
                                         or "distal" in robot.body_names[robot.capsule_body[c]]]] >= 0.008))
    assert m.nbody > 0


def test_mjcf_is_what_the_builder_writes(tmp_path):
    from camp_warp.robots import default_robot

    out = tmp_path / "robot.xml"
    default_robot.write_xml(out)
    assert out.read_text() == default_robot.XML_PATH.read_text()


def test_self_pairs_rules(robot):
    names = [robot.body_names[b] for b in robot.capsule_body]
    pairs = {(names[a], names[b]) for a, b in robot.self_pairs} | {(names[b], names[a]) for a, b in robot.self_pairs}
    assert ("index_proximal", "middle_proximal") in pairs          # adjacent fingers stay in
    assert ("thumb_distal", "index_distal") in pairs
    assert ("index_proximal", "index_distal") not in pairs         # joined directly
    assert ("palm", "index_proximal") not in pairs
    assert ("wrist_3_link", "index_proximal") not in pairs         # joined through the welded palm
    assert ("shoulder_lift_link", "wrist_3_link") in pairs
    assert all(robot.capsule_body[a] != robot.capsule_body[b] for a, b in robot.self_pairs)


def test_self_pairs_measured_chunk_by_chunk_are_those_of_all_samples_at_once(robot, monkeypatch):
    """The self-pair search drops a pair from the later chunks of samples once it is apart in one; what it keeps is
    what measuring every pair in every sample at once keeps."""
    import camp_warp.robot as robot_module

    def pairs(padding):
        return robot_module._self_pairs(robot.model, robot.capsule_body, robot.capsule_p0, robot.capsule_p1,
                                        robot.capsule_radius + padding, robot.qpos_adr, robot.lower, robot.upper,
                                        np.random.default_rng(7))

    chunked, thin = pairs(0.02), pairs(0.0)
    monkeypatch.setattr(robot_module, "_PAIR_CHUNK", robot_module.SELF_PAIR_SAMPLES)
    np.testing.assert_array_equal(chunked, pairs(0.02), strict=True)
    np.testing.assert_array_equal(thin, pairs(0.0), strict=True)
    assert 0 < len(chunked) < len(thin)        # 2 cm fatter, some pairs touch in every sample


def test_menagerie_robot_loads(menagerie_robot):
    r = menagerie_robot
    assert r.n == 22 and r.n_arm == 6 and r.n_hand == 16
    assert len(r.fingertip_sites) == 4
    # The Allegro palm box (4 cm thick) becomes thin capsules, not one fat one.
    palm = [c for c in range(r.ncapsule) if r.body_names[r.capsule_body[c]] == "hand/palm"]
    assert len(palm) >= 2 and r.capsule_radius[palm].max() < 0.035
    # allegro_right.xml excludes the palm against every finger base and the thumb's proximal link.
    pairs = {frozenset((r.body_names[r.capsule_body[a]], r.body_names[r.capsule_body[b]])) for a, b in r.self_pairs}
    for other in ("ff_base", "mf_base", "rf_base", "th_base", "th_proximal"):
        assert frozenset(("hand/palm", f"hand/{other}")) not in pairs
    assert frozenset(("hand/palm", "hand/th_medial")) in pairs


def _chain_mjcf(exclude: bool) -> str:
    """Four capsule links on hinges; the first and the third may be excluded from each other."""
    link = '<geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>'
    return f"""<mujoco><worldbody><body name="l0">{link}<joint name="j0"/>
      <body name="l1" pos="0.1 0 0"><joint name="j1"/>{link}
        <body name="l2" pos="0.1 0 0"><joint name="j2"/>{link}
          <body name="l3" pos="0.1 0 0"><joint name="j3"/>{link}</body></body></body></body></worldbody>
      {'<contact><exclude body1="l0" body2="l2"/></contact>' if exclude else ''}</mujoco>"""


@pytest.mark.parametrize("exclude", [False, True])
def test_mjcf_exclude_pairs_are_honoured(tmp_path, exclude):
    (tmp_path / "chain.xml").write_text(_chain_mjcf(exclude))
    r = cw.load_robot(str(tmp_path / "chain.xml"), arm_joints=["j0", "j1"], hand_joints=["j2", "j3"])
    pairs = {frozenset((r.body_names[r.capsule_body[a]], r.body_names[r.capsule_body[b]])) for a, b in r.self_pairs}
    assert (frozenset(("l0", "l2")) in pairs) != exclude
    assert frozenset(("l0", "l3")) in pairs and frozenset(("l1", "l3")) in pairs


def _geom_points(model, g, n, rng):
    """Points inside geom g, in the geom frame."""
    t = int(model.geom_type[g])
    size = model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        pts = rng.uniform(-1, 1, (n, 3)) * size
        corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * size
        return np.vstack([pts, corners])
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        r = size[0] * np.sqrt(rng.uniform(0, 1, n))
        a = rng.uniform(0, 2 * np.pi, n)
        rim = np.c_[size[0] * np.cos(a), size[0] * np.sin(a), rng.choice([-1, 1], n) * size[1]]
        return np.vstack([np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(-1, 1, n) * size[1]], rim])
    raise AssertionError(t)


def test_menagerie_capsule_cover_is_conservative_and_tight(menagerie_robot):
    r = menagerie_robot
    m = r.model
    rng = np.random.default_rng(0)
    covered = sorted(set(r.capsule_geom.tolist()))
    ratios = []
    for g in covered:
        t = int(m.geom_type[g])
        if t not in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER):
            continue
        idx = np.flatnonzero(r.capsule_geom == g)
        rot = quat_to_mat(m.geom_quat[g])
        # Back to the geom frame: p_geom = R^T (p_body - pos).
        caps = [CapsuleShape(rot.T @ (r.capsule_p0[i] - m.geom_pos[g]), rot.T @ (r.capsule_p1[i] - m.geom_pos[g]),
                             r.capsule_radius[i]) for i in idx]
        pts = _geom_points(m, g, 4000, rng)
        assert point_in_capsules(pts, caps).all(), m.geom(g).name
        name = m.geom(g).name or f"geom{g}"
        ratios.append((name, mujoco.mjtGeom(t).name, len(idx), r.geom_volume_ratio[name]))
    print("\ncovered geom volume ratios (capsule union / geom):")
    for name, t, n, ratio in ratios:
        print(f"  {name:12s} {t:14s} {n} capsules  ratio {ratio:.2f}")
    assert ratios and max(x[3] for x in ratios) < 2.5


def test_mesh_geom_is_covered(tmp_path):
    import trimesh

    mesh = trimesh.creation.icosphere(2, 0.04)
    mesh.apply_scale([1.0, 0.6, 0.25])
    mesh.export(tmp_path / "blob.stl")
    xml = f"""<mujoco><compiler meshdir="{tmp_path}"/><asset><mesh name="blob" file="blob.stl"/></asset>
    <worldbody><body name="a"><joint name="j1" axis="0 0 1"/><geom type="capsule" size="0.02 0.05"/>
    <body name="b" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/><geom type="mesh" mesh="blob"/></body>
    </body></worldbody></mujoco>"""
    path = tmp_path / "m.xml"
    path.write_text(xml)
    r = cw.load_robot(path, arm_joints=["j1"], hand_joints=["j2"])
    g = r.model.ngeom - 1
    idx = np.flatnonzero(r.capsule_geom == g)
    assert len(idx) >= 2   # a flat blob gets several capsules
    m = r.model
    rot = quat_to_mat(m.geom_quat[g])
    verts = m.mesh_vert[m.mesh_vertadr[0]: m.mesh_vertadr[0] + m.mesh_vertnum[0]]
    w = np.random.default_rng(1).dirichlet(np.ones(len(verts)) * 0.05, 3000)
    pts = np.vstack([verts, w @ verts])   # points of the convex hull
    caps = [CapsuleShape(rot.T @ (r.capsule_p0[i] - m.geom_pos[g]), rot.T @ (r.capsule_p1[i] - m.geom_pos[g]),
                         r.capsule_radius[i]) for i in idx]
    assert point_in_capsules(pts, caps).all()
    print(f"\nmesh blob: {len(idx)} capsules, volume ratio {r.geom_volume_ratio['geom1']:.2f}")
    assert r.geom_volume_ratio["geom1"] < 2.5


def test_relative_mesh_paths_work_from_any_folder(tmp_path, monkeypatch):
    import trimesh

    (tmp_path / "model" / "assets").mkdir(parents=True)
    trimesh.creation.icosphere(1, 0.03).export(tmp_path / "model" / "assets" / "ball.stl")
    path = tmp_path / "model" / "robot.xml"
    path.write_text("""<mujoco><compiler meshdir="assets"/><asset><mesh name="ball" file="ball.stl"/></asset>
    <worldbody><body name="a"><joint name="j1" axis="0 0 1"/><geom type="capsule" size="0.02 0.05"/>
    <body name="b" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/><geom name="ball" type="mesh" mesh="ball"/></body>
    </body></worldbody></mujoco>""")
    monkeypatch.chdir(tmp_path / "model")
    r = cw.load_robot("robot.xml", arm_joints=["j1"], hand_joints=["j2"])
    monkeypatch.chdir(tmp_path)                    # the model's folder is no longer the working directory
    q0, q1 = np.zeros(2), np.array([0.5, 0.3])
    # An obstacle 1 cm into the mesh ball (radius 3 cm) at q0, far from the capsule: the exact check meets the mesh.
    obstacle = cw.Obstacle("sphere", np.array([0.2, 0.0, 0.04]), np.array([1.0, 0, 0, 0]), np.array([0.02, 0, 0]))
    scene = cw.Scene("custom", 0, r, (obstacle,), q0, q1, q0)
    report = cw.validate(scene, np.stack([q0, q0]), device="cpu")
    assert not report.collision_free and "ball" in report.first_bad_geoms
    assert report.min_distance == pytest.approx(-0.01, abs=2e-3)


def test_collision_geoms_outside_the_robot_are_refused(tmp_path):
    robot = """<body name="a"><joint name="j1" axis="0 0 1"/><geom type="capsule" size="0.02 0.05"/>
      <body name="b" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/><geom type="capsule" size="0.02 0.05"/></body>
      </body>"""
    floor = '<geom name="floor" type="plane" size="1 1 0.1" pos="0 0 -0.5"/>'
    with pytest.raises(cw.RobotModelError, match=r"collision geoms \['floor'\] lie outside the robot's body tree"):
        cw.load_robot(f"<mujoco><worldbody>{floor}{robot}</worldbody></mujoco>", arm_joints=["j1"],
                      hand_joints=["j2"])
    table = '<body name="table" pos="1 0 0"><geom name="top" type="box" size="0.2 0.2 0.02"/></body>'
    with pytest.raises(cw.RobotModelError, match=r"\['top'\] lie outside"):
        cw.load_robot(f"<mujoco><worldbody>{table}{robot}</worldbody></mujoco>", arm_joints=["j1"],
                      hand_joints=["j2"])
    visual = floor.replace("/>", ' contype="0" conaffinity="0"/>')
    r = cw.load_robot(f"<mujoco><worldbody>{visual}{robot}</worldbody></mujoco>", arm_joints=["j1"],
                      hand_joints=["j2"])
    assert r.n == 2


def test_bad_inputs(tmp_path):
    with pytest.raises(cw.RobotModelError, match="not found"):
        cw.load_robot(tmp_path / "missing.xml", arm_joints=["a"])
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='capsule'/></worldbody></mujoco>")
    with pytest.raises(cw.RobotModelError, match="MuJoCo rejected"):
        cw.load_robot(bad, arm_joints=["a"])
    from camp_warp.robot import default_robot_path

    path = default_robot_path()
    with pytest.raises(cw.JointNameError, match="does not exist.*shoulder_pan"):
        cw.load_robot(path, arm_joints=["shoulder_pan", "nope"], hand_joints=["index_mcp"])
    with pytest.raises(cw.JointNameError, match="both"):
        cw.load_robot(path, arm_joints=["shoulder_pan", "elbow"], hand_joints=["elbow"])
    with pytest.raises(cw.JointNameError, match="arm_joints"):
        cw.load_robot(path)
    with pytest.raises(cw.JointNameError, match=r"hand_joints takes a list of joint names; got the string 'elbow'"):
        cw.load_robot(path, arm_joints=["shoulder_pan"], hand_joints="elbow")
    ball = tmp_path / "ball.xml"
    ball.write_text("<mujoco><worldbody><body><joint name='b' type='ball'/><geom size='0.1'/>"
                    "<body pos='0 0 0.3'><joint name='h'/><geom size='0.1'/></body></body></worldbody></mujoco>")
    with pytest.raises(cw.JointNameError, match="hinge or slide"):
        cw.load_robot(ball, arm_joints=["b"], hand_joints=["h"])
    ball.write_text("<mujoco><worldbody><body><joint name='b' type='ball'/><geom size='0.1'/>"
                    "<body pos='0 0 0.3'><joint name='h1'/><geom size='0.1'/><body pos='0 0 0.3'><joint name='h2'/>"
                    "<geom size='0.1'/></body></body></body></worldbody></mujoco>")
    with pytest.raises(cw.RobotModelError, match="hinge and slide"):
        cw.load_robot(ball, arm_joints=["h1"], hand_joints=["h2"])
    assert issubclass(cw.JointNameError, cw.CampError) and issubclass(cw.RobotModelError, cw.CampError)
    with pytest.raises(cw.RobotModelError, match="velocity_limit must be one number or 22 numbers"):
        cw.load_robot(velocity_limit=[1, 2, 3])
    with pytest.raises(cw.RobotModelError, match="velocity_limit"):
        cw.load_robot(velocity_limit="fast")
    with pytest.raises(cw.InputError, match="seed must be an integer >= 0"):
        cw.load_robot(seed=-1)
    with pytest.raises(cw.RobotModelError, match="MuJoCo rejected the MJCF string"):
        cw.load_robot("<mujoco><worldbody><body></worldbody></mujoco>", arm_joints=["a"])
    # Joint groups are in q order: a set has none that holds between runs (string hashing is salted per process).
    with pytest.raises(cw.JointNameError, match="arm_joints takes the joint names in q order .*got a set"):
        cw.load_robot(path, arm_joints={"shoulder_pan", "elbow"}, hand_joints=["index_mcp"])
    # A velocity-limit numeric of the wrong length is refused, not replaced by the default limit.
    chain = """<body><joint name="j1" axis="0 0 1"/><geom type="capsule" size="0.02 0.05"/>
      <body pos="0.2 0 0"><joint name="j2" axis="0 1 0"/><geom type="capsule" size="0.02 0.05"/></body></body>"""
    for data, ok in (("1.5 2.5", True), ("1.5", False), ("1 2 3", False)):
        mjcf = (f'<mujoco><custom><numeric name="camp_velocity_limit" data="{data}"/></custom>'
                f"<worldbody>{chain}</worldbody></mujoco>")
        if ok:
            r = cw.load_robot(mjcf, arm_joints=["j1"], hand_joints=["j2"])
            np.testing.assert_array_equal(r.velocity_limit, [1.5, 2.5])
        else:
            with pytest.raises(cw.RobotModelError, match=rf"camp_velocity_limit numeric has {len(data.split())} "
                                                         r"values, one per joint .* the model has 2 joints"):
                cw.load_robot(mjcf, arm_joints=["j1"], hand_joints=["j2"])


def test_site_names_are_a_list(robot):
    with pytest.raises(cw.InputError, match=r"names takes a list of site names; got the string 'index_tip'"):
        cw.site_positions(robot, np.zeros(robot.n), names="index_tip", device="cpu")
    tip = cw.site_positions(robot, np.zeros(robot.n), names=["index_tip"], device="cpu")
    assert tip.shape == (1, 3)


def test_mjcf_text_loads_as_its_file_does(robot):
    from camp_warp.robot import default_robot_path

    path = default_robot_path()
    names = list(robot.joint_names)
    text = cw.load_robot(path.read_text(), arm_joints=names[:6], hand_joints=names[6:])
    assert text.joint_names == robot.joint_names and text.source == "MJCF string"
    np.testing.assert_array_equal(text.lower, robot.lower)
    np.testing.assert_array_equal(text.self_pairs, robot.self_pairs)
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (5, robot.n))
    np.testing.assert_allclose(cw.site_positions(text, q, ["index_tip"], device="cpu"),
                               cw.site_positions(robot, q, ["index_tip"], device="cpu"), atol=1e-9)


def test_qpos_mapping(menagerie_robot):
    q = random_q(menagerie_robot, 3, 0)
    qp = qpos_from_q(menagerie_robot, q)
    model = menagerie_robot.model
    assert qp.shape == (3, model.nq)
    for i, name in enumerate(menagerie_robot.joint_names):   # each value at its joint's address in MuJoCo's qpos
        np.testing.assert_array_equal(qp[:, model.jnt_qposadr[model.joint(name).id]], q[:, i])


def test_limits_the_model_lacks_are_said_not_assumed_silently():
    """An unlimited hinge and slide and no velocity limits: load_robot warns, naming each joint and the value it
    assumed, and Robot.assumed_limits lists them; given limits say nothing."""
    import warnings

    xml = """<mujoco><worldbody><body name="a"><joint name="free_hinge" axis="0 0 1"/>
    <geom type="capsule" size="0.02 0.05"/>
    <body name="b" pos="0.2 0 0"><joint name="rail" type="slide" axis="1 0 0"/><geom type="sphere" size="0.03"/>
    <body name="c" pos="0.1 0 0"><joint name="finger" axis="0 1 0" range="-1 1"/><geom type="sphere" size="0.02"/>
    </body></body></body></worldbody></mujoco>"""
    with pytest.warns(cw.AssumedLimitWarning, match=r"'free_hinge': range -2pi..2pi rad.*'rail': range -2pi..2pi m"
                                                    r".*velocity limit 3.142 rad/s"):
        r = cw.load_robot(xml, arm_joints=["free_hinge", "rail"], hand_joints=["finger"])
    assert len(r.assumed_limits) == 3 and "finger" not in " ".join(r.assumed_limits)
    with warnings.catch_warnings():
        warnings.simplefilter("error", cw.AssumedLimitWarning)
        given = cw.load_robot(xml.replace('axis="0 0 1"/>', 'axis="0 0 1" range="-3 3"/>').replace(
            'axis="1 0 0"/>', 'axis="1 0 0" range="-0.2 0.2"/>'), arm_joints=["free_hinge", "rail"],
            hand_joints=["finger"], velocity_limit=2.0)
        assert given.assumed_limits == ()
        assert cw.load_robot().assumed_limits == ()


def test_covers_and_self_pairs_come_from_the_cover_cache_the_second_time(tmp_path, monkeypatch):
    """A robot with mesh and box geoms loads its covers and self pairs from the cache the second time (the fitting
    then never runs), bit for bit the first load's; a geom 1 % larger, or the cache turned off, fits again."""
    import trimesh

    import camp_warp.capsules as capsules
    import camp_warp.robot as robot_module

    mesh = trimesh.creation.icosphere(2, 0.04)
    mesh.apply_scale([1.0, 0.6, 0.25])
    mesh.export(tmp_path / "blob.stl")

    def model(box):
        return f"""<mujoco><compiler meshdir="{tmp_path}"/><asset><mesh name="blob" file="blob.stl"/></asset>
        <worldbody><body name="a"><joint name="j1" axis="0 0 1" range="-3 3"/><geom type="box" size="{box} 0.02 0.05"/>
        <body name="b" pos="0.2 0 0"><joint name="j2" axis="0 1 0" range="-3 3"/><geom type="mesh" mesh="blob"/>
        <body name="c" pos="0.1 0 0"><joint name="j3" axis="0 1 0" range="-3 3"/><geom type="capsule" size="0.01 0.03"/>
        </body></body></body></worldbody></mujoco>"""

    monkeypatch.setenv("CAMP_WARP_COVER_CACHE", str(tmp_path / "cache"))
    first = cw.load_robot(model(0.03), arm_joints=["j1"], hand_joints=["j2", "j3"], velocity_limit=2.0)
    assert len(list((tmp_path / "cache").glob("cover-*.npz"))) == 2
    assert len(list((tmp_path / "cache").glob("pairs-*.npz"))) == 1

    def never(*args, **kwargs):
        raise AssertionError("fitted again")

    for name in ("cover_points", "cover_box", "union_volume"):
        monkeypatch.setattr(capsules, name, never)
    monkeypatch.setattr(robot_module, "_self_pairs", never)
    again = cw.load_robot(model(0.03), arm_joints=["j1"], hand_joints=["j2", "j3"], velocity_limit=2.0)
    for field in ("capsule_body", "capsule_geom", "capsule_p0", "capsule_p1", "capsule_radius", "self_pairs"):
        np.testing.assert_array_equal(getattr(again, field), getattr(first, field), strict=True)
    assert again.geom_volume_ratio == first.geom_volume_ratio and len(first.self_pairs)
    with pytest.raises(AssertionError, match="fitted again"):     # the box 1 % larger: its own cover
        cw.load_robot(model(0.0303), arm_joints=["j1"], hand_joints=["j2", "j3"], velocity_limit=2.0)
    monkeypatch.setenv("CAMP_WARP_COVER_CACHE", "0")
    with pytest.raises(AssertionError, match="fitted again"):
        cw.load_robot(model(0.03), arm_joints=["j1"], hand_joints=["j2", "j3"], velocity_limit=2.0)


def test_every_mesh_and_box_of_a_real_arm_and_hand_lies_inside_its_cover():
    """Menagerie's Gen3 (mesh links) with the LEAP hand (boxes, capsules, mesh fingertips): each geom's vertices and
    10^4 points sampled on its surface lie inside the capsules that cover it."""
    import warnings

    import trimesh

    from conftest import gen3_leap_spec

    spec = gen3_leap_spec()
    names = [j.name for j in spec.joints]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # the Gen3's unlimited joints and missing velocity limits, said
        r = cw.load_robot(spec, arm_joints=names[:7], hand_joints=names[7:])
    m = r.model
    checked = 0
    for g in np.unique(r.capsule_geom):
        gtype = m.geom_type[g]
        if gtype == mujoco.mjtGeom.mjGEOM_MESH:
            mid = m.geom_dataid[g]
            verts = m.mesh_vert[m.mesh_vertadr[mid]: m.mesh_vertadr[mid] + m.mesh_vertnum[mid]].astype(float)
            hull = trimesh.Trimesh(vertices=verts).convex_hull
        elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
            hull = trimesh.creation.box(extents=2 * m.geom_size[g])
            verts = hull.vertices
        else:
            continue
        pts = np.vstack([verts, trimesh.sample.sample_surface(hull, 10_000, seed=int(g))[0]])
        rot = quat_to_mat(m.geom_quat[g])
        idx = np.flatnonzero(r.capsule_geom == g)
        caps = [CapsuleShape(rot.T @ (r.capsule_p0[i] - m.geom_pos[g]), rot.T @ (r.capsule_p1[i] - m.geom_pos[g]),
                             r.capsule_radius[i]) for i in idx]
        inside = point_in_capsules(pts, caps)
        assert inside.all(), (m.geom(g).name, int((~inside).sum()))
        checked += 1
    assert checked >= 20
