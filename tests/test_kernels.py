import mujoco
import numpy as np
import pytest
import warp as wp
from conftest import devices, random_q

import camp_warp as cw
from camp_warp.collision import DistanceProbe, KinematicsProbe, kinematics_numpy, world_distance_batch
from camp_warp.io import put_obstacles, put_robot
from camp_warp.geometry import segment_segment
from camp_warp.robot import qpos_from_q, world_capsules_mujoco
from camp_warp.types import Obstacle, Scene

DEVICES = devices()


def _quat_close(a, b, atol):
    return np.all(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)) < atol)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("which", ["default", "menagerie"])
def test_fk_matches_mujoco(device, which, robot, request):
    r = robot if which == "default" else request.getfixturevalue("menagerie_robot")
    q = random_q(r, 256, seed=1)
    fk = cw.forward_kinematics(r, q, device=device)
    m = r.model
    d = mujoco.MjData(m)
    for i, qp in enumerate(qpos_from_q(r, q)):
        d.qpos[:] = qp
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(fk["xpos"][i], d.xpos, atol=1e-5)
        assert _quat_close(fk["xquat"][i], d.xquat, 1e-5)
        np.testing.assert_allclose(fk["geom_xpos"][i], d.geom_xpos, atol=1e-5)
        gx = np.array([mujoco.mju_quat2Mat_ret(x) if hasattr(mujoco, "mju_quat2Mat_ret") else _mat(x)
                       for x in fk["geom_xquat"][i]])
        np.testing.assert_allclose(gx.reshape(-1, 9), d.geom_xmat, atol=1e-5)
    w0, w1 = world_capsules_mujoco((r.capsule_body, r.capsule_p0, r.capsule_p1), m, qpos_from_q(r, q[:16]))
    np.testing.assert_allclose(fk["capsule_p0"][:16], w0, atol=1e-5)
    np.testing.assert_allclose(fk["capsule_p1"][:16], w1, atol=1e-5)


def _mat(quat):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out


def _random_obstacles(rng, n=8):
    types = ["box", "sphere", "capsule", "cylinder", "plane"]
    obs = []
    for k in range(n):
        t = types[k % len(types)]
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        pos = rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 0.8])
        size = {"box": rng.uniform(0.03, 0.15, 3), "sphere": [rng.uniform(0.03, 0.12), 0, 0],
                "capsule": [rng.uniform(0.02, 0.06), rng.uniform(0.03, 0.12), 0],
                "cylinder": [rng.uniform(0.03, 0.1), rng.uniform(0.03, 0.12), 0], "plane": [0, 0, 0]}[t]
        if t == "plane":
            pos = np.array([0.0, 0.0, -0.3])
        obs.append(Obstacle(t, pos, q, np.asarray(size, float), f"o{k}"))
    return tuple(obs)


def _mujoco_world_distance(scene, q):
    """Reference: min over obstacles of mj_geomDistance for each robot geom (default robot: one capsule per geom)."""
    model = mujoco.MjModel.from_xml_string(scene.to_mjcf())
    data = mujoco.MjData(model)
    r = scene.robot
    names = [model.geom(g).name for g in range(model.ngeom)]
    obstacle_geoms = [g for g, n in enumerate(names) if n.startswith("obstacle_")]
    robot_geoms = [names.index(r.model.geom(int(g)).name) for g in r.capsule_geom]
    out = np.empty((len(q), len(robot_geoms)))
    for i, qp in enumerate(qpos_from_q(r, q)):
        data.qpos[:] = qp
        mujoco.mj_kinematics(model, data)
        for c, g in enumerate(robot_geoms):
            out[i, c] = min(mujoco.mj_geomDistance(model, data, g, o, 10.0, None) for o in obstacle_geoms)
    return out


@pytest.mark.parametrize("device", DEVICES)
def test_world_distance_matches_mujoco(device, robot):
    rng = np.random.default_rng(2)
    scene = Scene("test", 0, robot, _random_obstacles(rng), np.zeros(22), np.zeros(22), np.zeros(22))
    q = random_q(robot, 48, seed=3)
    ours = cw.world_distance(scene, q, device=device)
    ref = _mujoco_world_distance(scene, q)
    assert ours.shape == (48, robot.ncapsule)
    apart = ref > 1e-3
    assert apart.sum() > 500 and (~apart).sum() > 5   # both separated and penetrating pairs are exercised
    np.testing.assert_allclose(ours[apart], ref[apart], atol=1e-4)
    # Penetrating: the sign agrees (depths are defined differently inside, MuJoCo reports contact depth).
    assert np.all(ours[ref < -1e-3] < 0)


@pytest.mark.parametrize("device", DEVICES)
def test_world_distance_gradient_matches_finite_differences(device, robot):
    rng = np.random.default_rng(4)
    scene = Scene("test", 0, robot, _random_obstacles(rng), np.zeros(22), np.zeros(22), np.zeros(22))
    q = random_q(robot, 6, seed=5)
    d, g = cw.world_distance(scene, q, device=device, grad=True)
    assert g.shape == (6, robot.ncapsule, robot.n)
    h = 1e-3
    eye = np.eye(robot.n) * h
    qp = (q[:, None, :] + eye[None]).reshape(-1, robot.n)
    qm = (q[:, None, :] - eye[None]).reshape(-1, robot.n)
    dp = cw.world_distance(scene, qp, device=device).reshape(6, robot.n, -1)
    dm = cw.world_distance(scene, qm, device=device).reshape(6, robot.n, -1)
    fd = np.transpose((dp - dm) / (2 * h), (0, 2, 1))
    # Skip entries where the nearest obstacle switches inside the stencil (a kink of the min).
    smooth = np.abs(dp + dm - 2 * d[:, None, :]).max(axis=1) < 2e-4
    err = np.abs(fd - g)[smooth]
    moving = np.abs(fd[smooth]) > 1e-2           # most entries are zero by the tree's structure (a finger joint
    assert smooth.sum() > 0.8 * smooth.size      # moves no arm capsule): the median is over the others
    assert np.quantile(err, 0.99) < 2e-3 and np.median(err[moving]) < 1e-4 and moving.sum() > 100
    assert np.abs(g).max() > 0.1


@pytest.mark.parametrize("which", ["default", "slide"])
def test_plane_and_capsule_obstacle_gradients_match_float64_finite_differences(which, robot):
    # Strict (worst-row) check of the two obstacle types that the crease test leaves out: float64 closed forms on
    # MuJoCo's capsule ends, central differences at 1e-6, leaving out only rows whose closest feature switches.
    from camp_warp.geometry import quat_to_mat

    if which == "slide":
        robot = cw.load_robot(SLIDE_ROBOT, arm_joints=["x", "y", "rz", "ry"], hand_joints=["pz", "f1a", "f1s", "f2a"])
    rng = np.random.default_rng(0)
    q = random_q(robot, 16, seed=1)
    caps = (robot.capsule_body, robot.capsule_p0, robot.capsule_p1)
    e0, e1 = world_capsules_mujoco(caps, robot.model, qpos_from_q(robot, q))
    z = np.zeros(robot.n)
    for kind in ("plane", "capsule"):
        for _ in range(3):
            i, c = rng.integers(len(q)), rng.integers(robot.ncapsule)
            pos = 0.5 * (e0[i, c] + e1[i, c]) + rng.normal(0, 0.03, 3)
            quat = rng.normal(size=4)
            quat /= np.linalg.norm(quat)
            size = np.array([0.02, 0.05, 0.0]) if kind == "capsule" else np.zeros(3)
            d, g = cw.world_distance(Scene("t", 0, robot, (Obstacle(kind, pos, quat, size, "o"),), z, z, z), q,
                                     device="cpu", grad=True)
            frame = quat_to_mat(quat)

            def ref(qs):
                a, b = world_capsules_mujoco(caps, robot.model, qpos_from_q(robot, qs))
                la, lb = (a - pos) @ frame, (b - pos) @ frame
                if kind == "plane":
                    out = np.minimum(la[..., 2], lb[..., 2])
                else:
                    out = segment_segment(la, lb, np.array([0, 0, -size[1]]), np.array([0, 0, size[1]]))[2] - size[0]
                return out - robot.capsule_radius

            base = ref(q)
            np.testing.assert_allclose(d, base, atol=5e-6)
            fd, kink = np.zeros(g.shape), np.zeros(base.shape, bool)
            for k in range(robot.n):
                step = np.zeros(robot.n)
                step[k] = 1e-6
                up, down = ref(q + step), ref(q - step)
                fd[..., k] = (up - down) / 2e-6
                kink |= np.abs(up + down - 2 * base) > 1e-9
            assert (~kink).sum() > 0.8 * kink.size and np.abs(fd[~kink]).max() > 0.1
            np.testing.assert_allclose(g[~kink], fd[~kink], atol=2e-4)


def _sdf64(o, p, planes):
    """Float64 signed distance of local points p (..., 3) to a box, a cylinder or a mesh's face planes."""
    if o.type == "box":
        d = np.abs(p) - o.size
        return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)
    if o.type == "cylinder":
        dr = np.linalg.norm(p[..., :2], axis=-1) - o.size[0]
        dz = np.abs(p[..., 2]) - o.size[1]
        return np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0)
    return (p @ planes[:, :3].T - planes[:, 3]).max(-1)


def _segment_distance64(o, planes, a, b):
    """min over t in [0, 1] of the SDF along local segments a-b (S, 3): a scan, then golden sections in float64
    (the SDF is convex along a line), to far below the finite-difference step."""
    t = np.linspace(0, 1, 201)
    f = _sdf64(o, a[:, None] + t[None, :, None] * (b - a)[:, None], planes)
    k = f.argmin(axis=1)
    lo, hi = t[np.maximum(k - 1, 0)], t[np.minimum(k + 1, 200)]
    g = (np.sqrt(5) - 1) / 2
    at = lambda x: _sdf64(o, a + x[:, None] * (b - a), planes)
    for _ in range(80):
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = at(x1) < at(x2)
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
    return np.minimum(at(0.5 * (lo + hi)), f.min(axis=1))


def test_world_distance_gradient_where_the_sdf_has_a_crease(robot):
    """Capsules whose axes run through boxes, cylinders and convex meshes: there the SDF is a maximum of smooth
    pieces, and the closest point along the axis often sits where two cross (and for a mesh's face planes, outside
    too). The gradient is compared with float64 central differences of a float64 reference distance built on
    MuJoCo's capsule ends."""
    import trimesh

    from camp_warp.geometry import quat_to_mat

    rng = np.random.default_rng(21)
    q = random_q(robot, 12, seed=22)
    caps = (robot.capsule_body, robot.capsule_p0, robot.capsule_p1)
    e0, e1 = world_capsules_mujoco(caps, robot.model, qpos_from_q(robot, q))
    obstacles = []
    for k in range(9):                      # centred near capsule axes, so that many axes pass inside
        i, c = rng.integers(len(q)), rng.integers(robot.ncapsule)
        pos = 0.5 * (e0[i, c] + e1[i, c]) + rng.normal(0, 0.03, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        kind = ("box", "cylinder", "mesh")[k % 3]
        if kind == "mesh":
            hull = trimesh.convex.convex_hull(rng.uniform(-0.06, 0.06, (14, 3)))
            obstacles.append(Obstacle("mesh", pos, quat, np.zeros(3), f"m{k}", vertices=hull.vertices,
                                      faces=hull.faces))
        else:
            size = rng.uniform(0.02, 0.08, 3) if kind == "box" else np.r_[rng.uniform(0.02, 0.06, 2), 0]
            obstacles.append(Obstacle(kind, pos, quat, size, f"o{k}"))
    hulls = [trimesh.Trimesh(o.vertices, o.faces).convex_hull if o.type == "mesh" else None for o in obstacles]
    planes = [None if m is None else np.c_[m.face_normals, np.einsum("ij,ij->i", m.face_normals,
                                                                     m.vertices[m.faces[:, 0]])] for m in hulls]
    scene = Scene("test", 0, robot, tuple(obstacles), np.zeros(22), np.zeros(22), np.zeros(22))
    d, g = cw.world_distance(scene, q, device="cpu", grad=True)

    def reference(qs):            # (len(qs), ncapsule) float64: min over the obstacles, minus the radius
        a, b = world_capsules_mujoco(caps, robot.model, qpos_from_q(robot, qs))
        out = np.full(a.shape[:2], np.inf)
        for o, pl in zip(obstacles, planes):
            rot = quat_to_mat(o.quat)
            la, lb = ((a - o.pos) @ rot).reshape(-1, 3), ((b - o.pos) @ rot).reshape(-1, 3)
            out = np.minimum(out, _segment_distance64(o, pl, la, lb).reshape(out.shape))
        return out - robot.capsule_radius

    base = reference(q)
    np.testing.assert_allclose(d, base, atol=2e-6)
    h = 1e-6
    fd = np.zeros_like(g, dtype=float)
    crease = np.zeros(base.shape, bool)       # the nearest obstacle or the minimiser's crease moves within +-h
    for k in range(robot.n):
        step = np.zeros(robot.n)
        step[k] = h
        up, down = reference(q + step), reference(q - step)
        fd[..., k] = (up - down) / (2 * h)
        crease |= np.abs(up + down - 2 * base) > 1e-9
    rows = (base < 0.02) & ~crease
    inside = rows & (base + robot.capsule_radius < 0)
    assert rows.sum() > 60 and inside.sum() > 20
    err = np.abs(g - fd).max(axis=2)[rows]
    assert err.max() < 2e-3, f"{(err > 2e-3).sum()} of {rows.sum()} capsule rows off, worst {err.max():.3g}"
    assert np.abs(fd[rows]).max() > 0.3


# Slide joints, two joints on one body, joint anchors off the body origin and nonzero reference positions: none of
# which the default or Menagerie robots have.
SLIDE_ROBOT = """<mujoco><worldbody>
 <body name="base" pos="0 0 0.1">
  <joint name="x" type="slide" axis="1 0 0" range="-0.5 0.5" ref="0.1"/>
  <geom name="g_base" type="capsule" fromto="0 0 0 0 0 0.2" size="0.03"/>
  <body name="carriage" pos="0 0 0.2" quat="0.9 0.1 0.2 0.3">
   <joint name="y" type="slide" axis="0 1 0.3" pos="0.05 0 0" range="-0.4 0.4"/>
   <joint name="rz" type="hinge" axis="0 0 1" pos="0.02 0.03 0" range="-3 3" ref="0.3"/>
   <geom name="g_car" type="capsule" fromto="0 0 0 0.3 0 0" size="0.025"/>
   <body name="link" pos="0.3 0 0">
    <joint name="ry" type="hinge" axis="0 1 0" pos="0 0 0.01" range="-2 2"/>
    <geom name="g_link" type="capsule" fromto="0 0 0 0 0 0.25" size="0.02"/>
    <body name="palm" pos="0 0 0.25">
     <joint name="pz" type="slide" axis="0.2 0 1" range="-0.05 0.05" ref="0.01"/>
     <geom name="g_palm" type="capsule" fromto="-0.04 0 0 0.04 0 0" size="0.015"/>
     <body name="f1" pos="0.03 0 0.02">
      <joint name="f1a" type="hinge" axis="0 1 0" pos="0 0 0.005" range="-1.5 1.5"/>
      <joint name="f1s" type="slide" axis="0 0 1" range="-0.02 0.02" ref="0.005"/>
      <geom name="g_f1" type="capsule" fromto="0 0 0 0 0 0.06" size="0.008"/>
     </body>
     <body name="f2" pos="-0.03 0 0.02">
      <joint name="f2a" type="hinge" axis="0 1 0" range="-1.5 1.5" ref="-0.2"/>
      <geom name="g_f2" type="capsule" fromto="0 0 0 0 0 0.06" size="0.008"/>
     </body>
    </body>
   </body>
  </body>
 </body></worldbody></mujoco>"""


def test_slide_joints_and_offset_anchors_match_mujoco():
    """FK (bodies, joint anchors and axes, capsule ends) against MuJoCo, and the world and self distance gradients
    against float64 central differences of distances on MuJoCo's capsule ends, on a robot with slide joints."""
    from camp_warp.geometry import point_segment

    r = cw.load_robot(SLIDE_ROBOT, arm_joints=["x", "y", "rz", "ry"], hand_joints=["pz", "f1a", "f1s", "f2a"])
    assert (r.model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE).sum() == 4 and np.abs(r.model.qpos0).max() > 0
    q = np.random.default_rng(30).uniform(r.lower, r.upper, (64, r.n))
    fk = cw.forward_kinematics(r, q, device="cpu")
    kin = kinematics_numpy(r, q, "cpu")
    m, data = r.model, mujoco.MjData(r.model)
    joints = [m.joint(name).id for name in r.joint_names]
    for i, qp in enumerate(qpos_from_q(r, q)):
        data.qpos[:] = qp
        mujoco.mj_kinematics(m, data)
        np.testing.assert_allclose(fk["xpos"][i], data.xpos, atol=1e-5)
        assert _quat_close(fk["xquat"][i], data.xquat, 1e-5)
        np.testing.assert_allclose(kin["janchor"][i], data.xanchor[joints], atol=1e-5)
        np.testing.assert_allclose(kin["jaxis"][i], data.xaxis[joints], atol=1e-5)
    caps = (r.capsule_body, r.capsule_p0, r.capsule_p1)
    w0, w1 = world_capsules_mujoco(caps, m, qpos_from_q(r, q))
    np.testing.assert_allclose(fk["capsule_p0"], w0, atol=1e-5)
    np.testing.assert_allclose(fk["capsule_p1"], w1, atol=1e-5)

    spheres = [(np.array([0.15, 0.05, 0.45]), 0.06), (np.array([-0.1, -0.2, 0.3]), 0.08),
               (np.array([0.3, 0.2, 0.2]), 0.05)]
    scene = Scene("t", 0, r, tuple(Obstacle("sphere", c, np.array([1.0, 0, 0, 0]), np.array([rad, 0, 0]))
                                   for c, rad in spheres), np.zeros(r.n), np.zeros(r.n), np.zeros(r.n))
    a, b = r.self_pairs[:, 0], r.self_pairs[:, 1]

    def world(qs):
        e0, e1 = world_capsules_mujoco(caps, m, qpos_from_q(r, qs))
        return np.min([point_segment(c, e0, e1) - rad for c, rad in spheres], axis=0) - r.capsule_radius

    def own(qs):
        e0, e1 = world_capsules_mujoco(caps, m, qpos_from_q(r, qs))
        return segment_segment(e0[:, a], e1[:, a], e0[:, b], e1[:, b])[2] - r.capsule_radius[a] - r.capsule_radius[b]

    qs, h = q[:24], 1e-6
    for ours, reference in ((cw.world_distance(scene, qs, device="cpu", grad=True), world),
                            (cw.self_distance(r, qs, device="cpu", grad=True), own)):
        d, g = ours
        base = reference(qs)
        np.testing.assert_allclose(d, base, atol=2e-6)
        fd = np.stack([(reference(qs + h * e) - reference(qs - h * e)) / (2 * h) for e in np.eye(r.n)], axis=-1)
        smooth = np.all(np.abs([reference(qs + h * e) + reference(qs - h * e) - 2 * base for e in np.eye(r.n)])
                        < 1e-9, axis=0)
        assert smooth.mean() > 0.9
        np.testing.assert_allclose(g[smooth], fd[smooth], atol=2e-3)
        slide = m.jnt_type[joints] == mujoco.mjtJoint.mjJNT_SLIDE
        assert np.abs(fd[smooth][..., slide]).max() > 0.5        # the slide joints' columns are exercised


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("which", ["default", "menagerie"])
def test_self_distance_matches_float64_reference(device, which, robot, request):
    r = robot if which == "default" else request.getfixturevalue("menagerie_robot")
    q = random_q(r, 64, seed=6)
    ours = cw.self_distance(r, q, device=device)
    w0, w1 = world_capsules_mujoco((r.capsule_body, r.capsule_p0, r.capsule_p1), r.model, qpos_from_q(r, q))
    a, b = r.self_pairs[:, 0], r.self_pairs[:, 1]
    _, _, dist = segment_segment(w0[:, a], w1[:, a], w0[:, b], w1[:, b])
    ref = dist - r.capsule_radius[a] - r.capsule_radius[b]
    np.testing.assert_allclose(ours, ref, atol=2e-5)
    assert (ref < 0).any() and (ref > 0).any()


@pytest.mark.parametrize("device", DEVICES)
def test_self_distance_gradient(device, robot):
    q = random_q(robot, 4, seed=7)
    d, g = cw.self_distance(robot, q, device=device, grad=True)
    h = 1e-3
    k = np.arange(robot.n)
    for j in k:
        dq = np.zeros(robot.n)
        dq[j] = h
        fd = (cw.self_distance(robot, q + dq, device=device) - cw.self_distance(robot, q - dq, device=device)) / (2 * h)
        smooth = np.abs(cw.self_distance(robot, q + dq, device=device) + cw.self_distance(robot, q - dq, device=device)
                        - 2 * d) < 2e-4
        assert np.quantile(np.abs(fd - g[..., j])[smooth], 0.99) < 2e-3


@pytest.mark.parametrize("device", DEVICES)
def test_world_distance_batch_over_scenes(device, robot):
    rng = np.random.default_rng(8)
    scenes = [Scene("test", s, robot, _random_obstacles(rng, n), np.zeros(22), np.zeros(22), np.zeros(22))
              for s, n in enumerate((3, 7, 5))]
    q = random_q(robot, 3 * 2 * 5, seed=9).reshape(3, 2, 5, robot.n)
    d, g = world_distance_batch(scenes, q, device=device, grad=True)
    assert d.shape == (3, 2, 5, robot.ncapsule) and g.shape == (3, 2, 5, robot.ncapsule, robot.n)
    for s, scene in enumerate(scenes):
        ds, gs = cw.world_distance(scene, q[s], device=device, grad=True)
        np.testing.assert_allclose(d[s], ds, atol=1e-6)
        np.testing.assert_allclose(g[s], gs, atol=1e-6)
    assert not np.allclose(d[0], d[1])


def test_distance_probe_equals_one_shot_launches(robot):
    """The searches' probe (kept arrays, replayed launches) gives the one-shot functions' distances bit for bit,
    over batches that shrink, grow past its capacity and mix scenes."""
    rng = np.random.default_rng(10)
    scenes = [Scene("test", s, robot, _random_obstacles(rng, n), np.zeros(22), np.zeros(22), np.zeros(22))
              for s, n in enumerate((3, 6))]
    ra, obs = put_robot(robot, "cpu"), put_obstacles([s.obstacles for s in scenes], "cpu")
    probe = DistanceProbe(robot, ra, obs, capacity=4)
    part = DistanceProbe(robot, ra, obs, capsules=5, pairs=np.arange(3, robot.npair, 4), capacity=4)
    for k, nb in enumerate((1, 4, 3, 11, 2, 30, 1)):
        q = random_q(robot, nb, seed=20 + k)
        index = rng.integers(0, 2, nb)
        world, own = probe(q, index)
        assert world.shape == (nb, robot.ncapsule) and own.shape == (nb, robot.npair)
        for s, scene in enumerate(scenes):
            mine = index == s
            if mine.any():
                np.testing.assert_array_equal(world[mine], cw.world_distance(scene, q[mine], device="cpu"))
        own_ref = cw.self_distance(robot, q, device="cpu")
        np.testing.assert_array_equal(own, own_ref)
        world_part, own_part = part(q, index)           # a subset: the same numbers for the chosen columns
        np.testing.assert_array_equal(world_part, world[:, :5])
        np.testing.assert_array_equal(own_part, own_ref[:, 3::4])
    assert probe.capacity >= 30
    world, _ = probe(q)      # no scene index: the first scene
    np.testing.assert_array_equal(world, cw.world_distance(scenes[0], q, device="cpu"))


@pytest.mark.parametrize("device", devices())
def test_kinematics_probe_equals_one_shot_launches(robot, device):
    """IK's probe (one FK for the obstacle and self distances, replayed launches) gives the one-shot functions'
    kinematics, distances and gradients bit for bit, call after call; without obstacles it measures none."""
    rng = np.random.default_rng(12)
    scene = Scene("test", 0, robot, _random_obstacles(rng, 5), np.zeros(22), np.zeros(22), np.zeros(22))
    probe = KinematicsProbe(robot, 6, scene, device)
    for k in range(3):
        q = random_q(robot, 6, seed=40 + k)
        fk, world, own = probe(q)
        ref = kinematics_numpy(robot, q, device)
        assert sorted(fk) == sorted(ref)
        for key in ref:
            np.testing.assert_array_equal(fk[key], ref[key], err_msg=key)
        for got, want in zip(world, cw.world_distance(scene, q, device=device, grad=True)):
            np.testing.assert_array_equal(got, want)
        for got, want in zip(own, cw.self_distance(robot, q, device=device, grad=True)):
            np.testing.assert_array_equal(got, want)
    bare = KinematicsProbe(robot, 6, None, device)
    assert bare(q)[1] is None
    np.testing.assert_array_equal(bare(q)[2][0], own[0])
    with pytest.raises(cw.InputError, match="shape"):
        probe(q[:2])


def _spread_obstacles(rng, n):
    """Boxes, cylinders, convex meshes and spheres around the arm's reach: most far from a given capsule, some
    near, some overlapping it."""
    import trimesh

    obs = []
    for k in range(n):
        t = ("box", "cylinder", "mesh", "sphere")[k % 4]
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        pos = rng.uniform([-0.8, -0.8, -0.1], [0.8, 0.8, 1.0])
        if t == "mesh":
            hull = trimesh.convex.convex_hull(rng.uniform(-0.12, 0.12, (12, 3)))
            obs.append(Obstacle(t, pos, quat, np.zeros(3), f"o{k}", vertices=hull.vertices, faces=hull.faces))
            continue
        size = {"box": rng.uniform(0.02, 0.3, 3), "cylinder": [rng.uniform(0.02, 0.15), rng.uniform(0.02, 0.3), 0],
                "sphere": [rng.uniform(0.03, 0.12), 0, 0]}[t]
        obs.append(Obstacle(t, pos, quat, np.asarray(size, float), f"o{k}"))
    return tuple(obs)


def test_mesh_distances_never_exceed_mujocos(robot):
    # A convex mesh is measured by its face planes: exact where the closest point lies in a face, an underestimate
    # near edges and corners (conservative), never more than MuJoCo's distance.
    import trimesh

    rng = np.random.default_rng(3)
    q = random_q(robot, 24, seed=4)
    e0, e1 = world_capsules_mujoco((robot.capsule_body, robot.capsule_p0, robot.capsule_p1), robot.model,
                                   qpos_from_q(robot, q))
    exact = 0
    for k in range(3):
        i, c = rng.integers(len(q)), rng.integers(robot.ncapsule)
        quat = rng.normal(size=4)
        hull = trimesh.convex.convex_hull(rng.uniform(-0.06, 0.06, (14, 3)))
        mesh = Obstacle("mesh", 0.5 * (e0[i, c] + e1[i, c]) + rng.normal(0, 0.05, 3), quat / np.linalg.norm(quat),
                        np.zeros(3), f"m{k}", vertices=hull.vertices, faces=hull.faces)
        scene = Scene("mesh", 0, robot, (mesh,), *[np.zeros(22)] * 3)
        ours, ref = cw.world_distance(scene, q, device="cpu"), _mujoco_world_distance(scene, q)
        apart = ref > 1e-3
        assert apart.sum() > 300
        assert np.all(ours[apart] <= ref[apart] + 1e-5)
        exact += int((np.abs(ours - ref)[apart] < 1e-4).sum())
    assert exact > 50                                    # and equal where a face is closest


def test_the_obstacle_push_is_the_exact_gradient_except_inside_creases(robot):
    # IK and the hand search's repair read the push (exact_creases=False): the same distances, and the same
    # gradient wherever the capsule is outside every obstacle (meshes aside: their face-plane creases reach
    # outside); inside, where creases are, the two differ.
    rng = np.random.default_rng(12)
    scene = Scene("test", 0, robot, _spread_obstacles(rng, 12) + _random_obstacles(rng, 5), *[np.zeros(22)] * 3)
    q = random_q(robot, 64, seed=13)
    exact = KinematicsProbe(robot, len(q), scene, device="cpu")
    push = KinematicsProbe(robot, len(q), scene, device="cpu", exact_creases=False)
    d1, g1 = (a.copy() for a in exact(q)[1])
    d2, g2 = (a.copy() for a in push(q)[1])
    np.testing.assert_array_equal(d1, d2)
    mesh = np.array([o.type == "mesh" for o in scene.obstacles])
    nearest_mesh = np.zeros(d1.shape, bool)
    for o in np.flatnonzero(mesh):
        alone = Scene("one", 0, robot, (scene.obstacles[o],), *[np.zeros(22)] * 3)
        nearest_mesh |= cw.world_distance(alone, q, device="cpu") == d1
    outside = (d1 > 1e-3) & ~nearest_mesh
    assert outside.sum() > 500 and (d1 < -1e-3).sum() > 20
    np.testing.assert_allclose(g2[outside], g1[outside], atol=5e-4)         # float32: computed another way
    assert not np.allclose(g2[d1 < -1e-3], g1[d1 < -1e-3], atol=1e-3)    # inside, the two differ somewhere


def test_skipped_obstacles_change_no_distance(robot):
    """The nearest-obstacle search skips obstacles whose cheap bound is beyond the nearest: with many obstacles,
    each capsule's distance and gradient are those of its nearest obstacle alone, bit for bit (the first on ties)."""
    rng = np.random.default_rng(11)
    obstacles = _spread_obstacles(rng, 16)
    q = random_q(robot, 48, seed=12)
    zero = np.zeros(22)
    d, g = cw.world_distance(Scene("test", 0, robot, obstacles, zero, zero, zero), q, device="cpu", grad=True)
    alone = [cw.world_distance(Scene("test", 0, robot, (o,), zero, zero, zero), q, device="cpu", grad=True)
             for o in obstacles]
    d_alone = np.stack([a[0] for a in alone])                 # (obstacles, B, ncapsule)
    nearest = np.argmin(d_alone, axis=0)
    np.testing.assert_array_equal(d, d_alone.min(axis=0))
    g_alone = np.stack([a[1] for a in alone])
    np.testing.assert_array_equal(g, np.take_along_axis(g_alone, nearest[None, ..., None], axis=0)[0])
    assert len(np.unique(nearest)) > 8 and (d < 0).any()     # many obstacles are someone's nearest; some overlap
    # The kernel's own record of the nearest obstacle (what a message about a start in collision names).
    from camp_warp.collision import forward_kinematics_device, world_distance_device
    ra = put_robot(robot, "cpu")
    kin = forward_kinematics_device(ra, wp.array(q.astype(np.float32), dtype=float, device="cpu"), robot.ncapsule)
    _, found, _ = world_distance_device(ra, put_obstacles([obstacles], "cpu"), wp.zeros(len(q), dtype=int,
                                        device="cpu"), kin, robot.ncapsule, False)
    np.testing.assert_array_equal(found.numpy(), nearest)


def test_distances_and_gradients_below_a_margin(robot):
    """With ``grad_below``, the gradient rows of the distances below it are the full gradient's, bit for bit (the
    hand search's push reads no others); with ``exact_below``, the distances up to it are exact and the rest are
    above it (all that a check against that margin reads)."""
    from camp_warp.collision import forward_kinematics_device, self_distance_device, world_distance_device

    rng = np.random.default_rng(13)
    scene = Scene("test", 0, robot, _spread_obstacles(rng, 8), np.zeros(22), np.zeros(22), np.zeros(22))
    ra, obs = put_robot(robot, "cpu"), put_obstacles([scene.obstacles], "cpu")
    q = random_q(robot, 64, seed=14)
    kin = forward_kinematics_device(ra, wp.array(q.astype(np.float32), dtype=float, device="cpu"), robot.ncapsule)
    item = wp.zeros(len(q), dtype=int, device="cpu")
    d, _, g = world_distance_device(ra, obs, item, kin, robot.ncapsule, True)
    _, _, g_part = world_distance_device(ra, obs, item, kin, robot.ncapsule, True, grad_below=0.05)
    ds, gs = self_distance_device(ra, kin, robot.npair, True)
    _, gs_part = self_distance_device(ra, kin, robot.npair, True, grad_below=0.002)
    near, near_self = d.numpy() < 0.05, ds.numpy() < 0.002
    assert 0 < near.sum() < near.size and 0 < near_self.sum() < near_self.size
    np.testing.assert_array_equal(g_part.numpy()[near], g.numpy()[near])
    np.testing.assert_array_equal(gs_part.numpy()[near_self], gs.numpy()[near_self])
    # exact_below: the distances up to it are exact, the others only known to be above it.
    for limit in (-0.01, 0.0, 0.03, 0.1):
        d_part = world_distance_device(ra, obs, item, kin, robot.ncapsule, False, exact_below=limit)[0].numpy()
        exact = d.numpy() <= limit
        assert 0 < exact.sum() < exact.size
        np.testing.assert_array_equal(d_part[exact], d.numpy()[exact])
        assert (d_part[~exact] > limit).all()


def test_bad_configurations(robot):
    scene = Scene("test", 0, robot, _random_obstacles(np.random.default_rng(0), 2), np.zeros(22), np.zeros(22),
                  np.zeros(22))
    with pytest.raises(cw.InputError, match="expected"):
        cw.world_distance(scene, np.zeros((4, 21)), device="cpu")
    bad = np.zeros((3, 22))
    bad[1, 4] = np.nan
    with pytest.raises(cw.InputError, match="non-finite.*wrist_2"):
        cw.self_distance(robot, bad, device="cpu")
    with pytest.raises(cw.DeviceError, match="unknown device"):
        cw.world_distance(scene, np.zeros(22), device="tpu:3")
    with pytest.raises(cw.InputError, match=r"world_distance measures a Scene's obstacles; got Robot \(self_distance"):
        cw.world_distance(robot, np.zeros(22), device="cpu")
    with pytest.raises(cw.InputError, match=r"self_distance takes a Robot; got Scene \(pass scene.robot\)"):
        cw.self_distance(scene, np.zeros(22), device="cpu")
    with pytest.raises(cw.InputError, match="type"):
        cw.world_distance(Scene("t", 0, robot, (Obstacle("torus", np.zeros(3), np.array([1.0, 0, 0, 0]),
                                                          np.ones(3)),), np.zeros(22), np.zeros(22), np.zeros(22)),
                          np.zeros(22), device="cpu")


@pytest.mark.parametrize("which", ["default", "slide"])
def test_ik_point_jacobian_matches_mujoco(which, robot):
    """The IK's dp/dq of points fixed in a body, from the kernels' joint anchors and axes, against mj_jac."""
    from camp_warp.ik import _point_jacobian

    r = robot if which == "default" else cw.load_robot(SLIDE_ROBOT, arm_joints=["x", "y", "rz", "ry"],
                                                       hand_joints=["pz", "f1a", "f1s", "f2a"])
    rng = np.random.default_rng(31)
    q = random_q(r, 16, seed=32)
    kin = kinematics_numpy(r, q, "cpu")
    m, data = r.model, mujoco.MjData(r.model)
    dofs = m.jnt_dofadr[[m.joint(name).id for name in r.joint_names]]
    bodies = np.unique(r.capsule_body)
    for body in bodies:
        local = rng.normal(0, 0.05, 3)
        p = kin["xpos"][:, body] + np.einsum("bij,j->bi", kin["xmat"][:, body], local)
        ours = _point_jacobian(kin, r, int(body), p)
        for i, qp in enumerate(qpos_from_q(r, q)):
            data.qpos[:] = qp
            mujoco.mj_kinematics(m, data)
            mujoco.mj_comPos(m, data)
            jacp = np.zeros((3, m.nv))
            mujoco.mj_jac(m, data, jacp, None, data.xpos[body] + data.xmat[body].reshape(3, 3) @ local, int(body))
            np.testing.assert_allclose(ours[i], jacp[:, dofs], atol=2e-5)
    assert len(bodies) > 3


@pytest.mark.parametrize("device", DEVICES)
def test_row_min_matches_numpy(device):
    """The device reduction behind Checker.distances and clearance: the smallest of chosen columns per row, equal to
    NumPy's on random float32 rows (columns in any order, repeated, or one alone)."""
    from camp_warp.checkers import _row_min

    rng = np.random.default_rng(7)
    values = rng.normal(0.0, 1.0, (513, 37)).astype(np.float32)
    dev_values = wp.array(values, dtype=float, device=device)
    for cols in (np.arange(37), rng.permutation(37)[:5], np.array([3]), np.array([9, 2, 9, 30])):
        np.testing.assert_array_equal(_row_min(dev_values, cols), values[:, cols].min(axis=1))
