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
    assert smooth.sum() > 0.8 * smooth.size
    assert np.quantile(err, 0.99) < 2e-3 and np.median(err) < 1e-4
    assert np.abs(g).max() > 0.1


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
