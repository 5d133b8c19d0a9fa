"""One robot from an arm and a hand, MJCF or URDF (camp_warp/assemble.py, `camp-warp robot`)."""

import subprocess
import sys
import warnings

import mujoco
import numpy as np
import pytest
import trimesh
from conftest import GEN3_LEAP
from PIL import Image

import camp_warp as cw
from camp_warp.assemble import assemble, read_model
from camp_warp.errors import RobotModelError
from camp_warp.render import gl_backend

# A three-joint arm with a fixed flange link, its last link a mesh given by a package:// path, as vendors ship them.
ARM_URDF = """<robot name="toy_arm">
  <link name="base"><collision><geometry><box size="0.12 0.12 0.08"/></geometry></collision></link>
  <link name="upper"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial><collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <link name="fore"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial><collision><origin xyz="0 0 0.12"/><geometry><mesh filename="package://toy_arm_description/meshes/fore.stl"/>
    </geometry></collision></link>
  <link name="wrist"><inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial><collision><origin xyz="0 0 0.03"/><geometry><box size="0.06 0.06 0.06"/></geometry></collision></link>
  <link name="flange"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.04"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="10" velocity="1.5"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="2.0"/></joint>
  <joint name="wrist_roll" type="revolute"><parent link="fore"/><child link="wrist"/><origin xyz="0 0 0.24"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="5" velocity="2.5"/></joint>
  <joint name="flange_fixed" type="fixed"><parent link="wrist"/><child link="flange"/>
    <origin xyz="0 0 0.06" rpy="0 0 1.5707963267948966"/></joint>
</robot>
"""

# The same arm as MJCF (the frames MuJoCo's URDF import gives), for the covers' comparison.
ARM_MJCF = """<mujoco model="toy_arm"><compiler angle="radian" meshdir="{meshdir}"/>
  <asset><mesh name="fore" file="fore.stl"/></asset>
  <worldbody><body name="base"><geom type="box" size="0.06 0.06 0.04"/>
    <body name="upper" pos="0 0 0.04"><joint name="shoulder" axis="0 0 1" range="-2.5 2.5"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <geom type="cylinder" size="0.04 0.15" pos="0 0 0.15"/>
      <body name="fore" pos="0 0 0.3"><joint name="elbow" axis="0 1 0" range="-2 2"/>
        <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
        <geom type="mesh" mesh="fore" pos="0 0 0.12"/>
        <body name="wrist" pos="0 0 0.24"><joint name="wrist_roll" axis="0 0 1" range="-3 3"/>
          <inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.01 0.01"/>
          <geom type="box" size="0.03 0.03 0.03" pos="0 0 0.03"/>
        </body></body></body></body></worldbody></mujoco>
"""

# A two-finger hand, its joints' velocity limits in a camp_velocity_limit numeric.
HAND_MJCF = """<mujoco model="toy_hand"><compiler angle="radian"/>
  <custom><numeric name="camp_velocity_limit" data="3 3 4 4"/></custom>
  <worldbody><body name="palm"><geom type="box" size="0.04 0.02 0.01" pos="0 0 0.01"/>
    <body name="f1" pos="0.025 0 0.02"><joint name="f1_base" axis="1 0 0" range="-0.3 1.2"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
      <body name="f1_tip" pos="0 0 0.04"><joint name="f1_tip" axis="1 0 0" range="0 1.4"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/><site name="f1_tip_site" pos="0 0 0.03"/></body></body>
    <body name="f2" pos="-0.025 0 0.02"><joint name="f2_base" axis="1 0 0" range="-0.3 1.2"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
      <body name="f2_tip" pos="0 0 0.04"><joint name="f2_tip" axis="1 0 0" range="0 1.4"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/><site name="f2_tip_site" pos="0 0 0.03"/></body></body>
    <site name="palm_site" pos="0 0 0.02"/></body></worldbody></mujoco>
"""


@pytest.fixture()
def toy(tmp_path):
    """The toy arm as a ROS package (description/urdf/arm.urdf, description/meshes/fore.stl) and the hand."""
    package = tmp_path / "toy_arm_description"
    (package / "urdf").mkdir(parents=True)
    (package / "meshes").mkdir()
    trimesh.creation.box((0.05, 0.04, 0.2)).export(package / "meshes" / "fore.stl")
    (package / "urdf" / "arm.urdf").write_text(ARM_URDF)
    (package / "urdf" / "arm.xml").write_text(ARM_MJCF.format(meshdir=package / "meshes"))
    (tmp_path / "hand.xml").write_text(HAND_MJCF)
    return package / "urdf" / "arm.urdf", package / "urdf" / "arm.xml", tmp_path / "hand.xml"


def test_a_urdf_arm_and_an_mjcf_hand_make_one_robot_that_loads_without_joint_lists(toy, tmp_path):
    urdf, _, hand = toy
    spec = assemble(urdf, hand, mount="flange", pos=(0.0, 0.0, 0.01), quat=(0.0, 1.0, 0.0, 0.0))
    out = tmp_path / "elsewhere" / "robot.xml"
    out.parent.mkdir()
    out.write_text(spec.to_xml())             # written away from the URDF: the mesh path must still resolve
    with warnings.catch_warnings():
        warnings.simplefilter("error")        # every limit is stated: nothing may be assumed
        robot = cw.load_robot(str(out))
    assert robot.joint_names == ("shoulder", "elbow", "wrist_roll", "hand/f1_base", "hand/f1_tip", "hand/f2_base",
                                 "hand/f2_tip")
    assert (robot.n_arm, robot.n_hand) == (3, 4) and robot.assumed_limits == ()
    np.testing.assert_array_equal(robot.velocity_limit, [1.5, 2.0, 2.5, 3, 3, 4, 4])    # URDF's, then the hand's
    np.testing.assert_allclose(robot.lower[:3], [-2.5, -2, -3])
    np.testing.assert_allclose(robot.upper[:3], [2.5, 2, 3])
    # Nothing visual is left, and the hand's base sits at the flange's frame composed with the given transform.
    model = robot.model
    assert all(model.geom_contype[g] or model.geom_conaffinity[g] for g in range(model.ngeom))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    flange, palm = model.body("flange").id, model.body("hand/palm").id
    offset = np.zeros(3)
    mujoco.mju_rotVecQuat(offset, np.array([0.0, 0.0, 0.01]), data.xquat[flange])
    np.testing.assert_allclose(data.xpos[palm], data.xpos[flange] + offset, atol=1e-12)
    expected = np.zeros(4)
    mujoco.mju_mulQuat(expected, data.xquat[flange], np.array([0.0, 1.0, 0.0, 0.0]))
    assert abs(abs(np.dot(expected, data.xquat[palm])) - 1.0) < 1e-12


def test_urdf_and_mjcf_of_the_same_arm_give_the_same_covers(toy):
    urdf, mjcf, _ = toy
    joints = dict(arm_joints=["shoulder", "elbow"], hand_joints=["wrist_roll"], velocity_limit=1.0)
    a, b = cw.load_robot(str(urdf), **joints), cw.load_robot(str(mjcf), **joints)
    names = [[r.model.body(int(k)).name for k in r.capsule_body] for r in (a, b)]
    assert names[0] == names[1] and a.ncapsule == b.ncapsule > 0
    for field in ("capsule_p0", "capsule_p1", "capsule_radius"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-9, err_msg=field)
    np.testing.assert_array_equal(a.self_pairs, b.self_pairs)


def test_a_missing_package_or_mount_is_named(toy, tmp_path):
    urdf, _, hand = toy
    lost = tmp_path / "lost.urdf"
    lost.write_text(ARM_URDF.replace("toy_arm_description", "nowhere_description"))
    with pytest.raises(RobotModelError, match="no package 'nowhere_description'.*ROS_PACKAGE_PATH"):
        read_model(lost)
    with pytest.raises(RobotModelError, match="no site or body 'tool0'.*'flange'"):
        assemble(urdf, hand, mount="tool0")
    with pytest.raises(RobotModelError, match="nonzero quat"):
        assemble(urdf, hand, mount="flange", quat=(0, 0, 0, 0))


def test_the_robot_command_writes_a_model_and_reports_it(toy, tmp_path):
    urdf, _, hand = toy
    out = tmp_path / "robot.xml"
    run = subprocess.run([sys.executable, "-m", "camp_warp.cli", "robot", str(urdf), str(hand), "--mount", "flange",
                          "--pos", "0", "0", "0.01", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "arm ['shoulder', 'elbow', 'wrist_roll'], hand ['hand/f1_base'" in run.stdout
    assert "self pairs checked" in run.stdout and "assumed" not in run.stdout
    assert "geoms within max(3 mm, 10 % of their smallest extent)" in run.stdout
    assert cw.load_robot(str(out)).n_hand == 4
    # The picture of the covers, where OpenGL renders here; a line that says why not where it does not.
    picture = out.with_suffix(".covers.png")
    if gl_backend() is None:
        assert "no picture of the covers" in run.stdout and not picture.exists()
    else:
        assert f"covers drawn over the robot: {picture}" in run.stdout
        assert Image.open(picture).size == (640, 480)


def test_menagerie_gen3_and_leap_assemble_and_say_what_they_assume(tmp_path):
    spec = assemble(GEN3_LEAP / "kinova_gen3" / "gen3.xml", GEN3_LEAP / "leap_hand" / "right_hand.xml",
                    mount="bracelet_link", pos=(0.0, 0.0, -0.06))
    (tmp_path / "robot.xml").write_text(spec.to_xml())
    with pytest.warns(cw.AssumedLimitWarning, match="joint 'joint_1': range -2pi..2pi"):
        robot = cw.load_robot(str(tmp_path / "robot.xml"))
    assert (robot.n_arm, robot.n_hand) == (7, 16) and robot.joint_names[7].startswith("hand/")


def test_a_mount_site_oriented_by_euler_and_a_plain_relative_mesh_path(toy, tmp_path, monkeypatch):
    """A mount site whose orientation is given as euler angles puts the hand in that orientation, and a URDF whose
    mesh path is relative to its own folder loads from any working folder."""
    urdf, _, hand = toy
    plain = urdf.parent / "plain.urdf"
    plain.write_text(ARM_URDF.replace("package://toy_arm_description/meshes/fore.stl", "../meshes/fore.stl"))
    monkeypatch.chdir(tmp_path)
    spec = read_model(plain)
    spec.body("flange").add_site(name="tool", pos=[0.0, 0.0, 0.02], euler=[90.0, 0.0, 0.0])
    model = assemble(spec, hand, mount="tool").compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    site, palm = model.site("tool").id, model.body("hand/palm").id
    np.testing.assert_allclose(data.xpos[palm], data.site_xpos[site], atol=1e-12)
    np.testing.assert_allclose(data.xmat[palm], data.site_xmat[site], atol=1e-12)
    assert not np.allclose(data.site_xmat[site], data.xmat[model.body("flange").id])   # the euler turn is there
