import numpy as np
import pytest
import warp as wp
from conftest import cached_scene, devices

import camp_warp as cw
from camp_warp.io import put_obstacles, put_robot
from camp_warp.optimize import StageWeights, TrajectoryOptimizer
from camp_warp.types import Scene
from camp_warp.vmp import decode, encode, make_basis, resample

MARGIN = 0.03


def _objective(robot, scene, basis, w, w0, q_first, q_last, sw, duration):
    """Float64 NumPy reference of the objective (distances from the public distance functions)."""
    q = decode(w, q_first, q_last, basis)
    dq = np.diff(q, axis=1)
    acc = (-q[:, :-4] + 16 * q[:, 1:-3] - 30 * q[:, 2:-2] + 16 * q[:, 3:-1] - q[:, 4:]) / 12.0
    qual = np.sum(dq ** 2) + np.sum(acc ** 2)
    # Every capsule against every obstacle (one single-obstacle scene each), and every self pair.
    col = np.sum(np.maximum(MARGIN - cw.self_distance(robot, q, device="cpu"), 0) ** 2)
    for o in scene.obstacles:
        one = Scene("one", 0, robot, (o,), scene.q_start, scene.q_goal, scene.witness)
        col += np.sum(np.maximum(MARGIN - cw.world_distance(one, q, device="cpu"), 0) ** 2)
    vstep = robot.velocity_limit * duration / (q.shape[1] - 1)
    lim = np.sum(np.maximum(q - robot.upper, 0) ** 2) + np.sum(np.maximum(robot.lower - q, 0) ** 2) \
        + np.sum(np.maximum(np.abs(dq) - vstep, 0) ** 2)
    dev = sw.arm_anchor * np.sum((w - w0)[:, :, :robot.n_arm] ** 2) \
        + sw.hand_anchor * np.sum((w - w0)[:, :, robot.n_arm:] ** 2)
    return sw.quality * qual + sw.collision * col + sw.limit * lim + dev


def _setup(device, robot, representation="vmp", T=40):
    # Spheres and a hand posture perturbed off symmetry: distances here are differentiable (a capsule parallel to
    # a box face, or two parallel fingers, has a kink where the closest point jumps along it).
    sc = cached_scene("multi_sphere_avoidance", 0)
    basis = make_basis(robot.n_arm, robot.n_hand, T, 8, 6, representation)
    rng = np.random.default_rng(0)
    nodes = np.stack([sc.q_start, sc.witness + rng.normal(0, 0.08, 22), sc.q_goal])
    traj = resample(np.stack([nodes, nodes[::-1]]), np.array([0.0, 0.5, 1.0]), T)
    w0 = encode(traj, basis, 1e-6, 1e-3)
    w = w0 + rng.normal(0, 0.05, w0.shape) * (np.arange(w0.shape[1]) < 6)[None, :, None]
    sw = StageWeights(quality=0.7, collision=50.0, limit=20.0, arm_anchor=3.0, hand_anchor=0.5)
    ra = put_robot(robot, device)
    obs = put_obstacles([sc.obstacles], device)
    opt = TrajectoryOptimizer(robot, ra, obs, basis, np.zeros(2, int), traj[:, 0], traj[:, -1], w0, [sw, sw],
                              MARGIN, duration=0.4, learning_rate=0.01)
    opt.w.assign(w.astype(np.float32))
    return sc, basis, traj, w0, w.astype(np.float32).astype(float), sw, opt


def test_vmp_endpoints_are_exact_and_encoding_fits(robot):
    basis = make_basis(6, 16, 200, 30, 20)
    rng = np.random.default_rng(1)
    nodes = rng.uniform(-1, 1, (3, 7, 22))
    traj = resample(nodes, np.linspace(0, 1, 7), 200)
    w = encode(traj, basis, 1e-6, 1e-3)
    for weights in (w, w + rng.normal(0, 1.0, w.shape)):
        q = decode(weights, traj[:, 0], traj[:, -1], basis)
        np.testing.assert_allclose(q[:, 0], traj[:, 0], atol=1e-12)
        np.testing.assert_allclose(q[:, -1], traj[:, -1], atol=1e-12)
    fit = decode(w, traj[:, 0], traj[:, -1], basis)
    # A random 7-knot polyline (corners of up to 2 rad) is fitted closely; the error sits at its corners.
    assert np.sqrt(np.mean((fit - traj) ** 2)) < 0.03 and np.abs(fit - traj).max() < 0.15
    # 30 arm and 20 hand basis functions: 30 * 6 + 20 * 16 = 500 weights, the hand's zero-padded to 30.
    assert basis.matrices.shape == (2, 200, 30) and basis.n_basis.tolist() == [30, 20]
    assert basis.joint_basis.tolist() == [0] * 6 + [1] * 16 and basis.n_basis[basis.joint_basis].sum() == 500
    assert not basis.matrices[1, :, 20:].any() and basis.matrices[1, :, :20].any(axis=0).all()
    assert w.shape == (3, 30, 22) and not w[:, 20:, 6:].any()       # the padding carries no weight


@pytest.mark.parametrize("representation", ["vmp", "joint"])
def test_encoding_is_the_least_squares_minimiser_of_eq_9(representation):
    from camp_warp.vmp import Basis, gaussian_basis, linear_reference, second_difference

    rng = np.random.default_rng(4)
    t, lw, lc = 40, 1e-3, 0.5
    phase = np.r_[0.0, np.sort(rng.uniform(0, 1, t - 2)), 1.0]   # uneven: the smoothness term sees D h != 0
    made = make_basis(2, 3, t, 7, 5, representation)
    if representation == "vmp":
        mats = np.zeros_like(made.matrices)
        mats[0, :, :7], mats[1, :, :5] = gaussian_basis(phase, 7), gaussian_basis(phase, 5)
        made = Basis(phase, mats, made.n_basis, made.joint_basis)
    else:
        made = Basis(phase, made.matrices, made.n_basis, made.joint_basis)
    q = rng.normal(size=(3, t, 5)).cumsum(axis=1)
    w = encode(q, made, lw, lc)
    h, d = linear_reference(q[:, 0], q[:, -1], phase), second_difference(t)
    for c in range(3):
        for j in range(5):
            r = made.joint_basis[j]
            k = made.n_basis[r]
            b = made.matrices[r, :, :k]
            # min ||h + B w - q||^2 + lw ||w||^2 + lc ||D (h + B w)||^2 as one stacked float64 least-squares problem
            lhs = np.vstack([b, np.sqrt(lw) * np.eye(k), np.sqrt(lc) * d @ b])
            rhs = np.r_[q[c, :, j] - h[c, :, j], np.zeros(k), -np.sqrt(lc) * d @ h[c, :, j]]
            ref = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
            np.testing.assert_allclose(w[c, :k, j], ref, rtol=1e-7, atol=1e-7)
            assert not w[c, k:, j].any()


@pytest.mark.parametrize("device", devices())
def test_decode_kernel_matches_numpy(device, robot):
    sc, basis, traj, w0, w, sw, opt = _setup(device, robot)
    np.testing.assert_allclose(opt.decoded(), decode(w, traj[:, 0], traj[:, -1], basis), atol=1e-5)


@pytest.mark.parametrize("device", devices())
def test_decode_kernel_clamps_to_the_joint_limits(device, robot):
    """Weights far from the encoding push waypoints past the limits: the raw waypoints are the float64 decode,
    and the waypoints are those clamped to the limits."""
    sc, basis, traj, w0, w, sw, opt = _setup(device, robot)
    wide = (w + np.random.default_rng(5).normal(0, 3.0, w.shape)).astype(np.float32)
    opt.w.assign(wide)
    q = opt.decoded()
    raw = decode(wide.astype(float), traj[:, 0], traj[:, -1], basis)
    outside = (raw < robot.lower) | (raw > robot.upper)
    assert outside.sum() > 200
    np.testing.assert_allclose(opt.q_raw.numpy(), raw, atol=2e-5)
    np.testing.assert_allclose(q, np.clip(raw, robot.lower, robot.upper), atol=2e-5)


@pytest.mark.parametrize("device", devices())
def test_joint_limit_term_and_its_gradient_on_the_raw_waypoints(device, robot):
    """Past the limits, the limit term is limit * sum of squared excesses of the raw (unclamped) waypoints, and its
    weight gradient is that of the float64 reference along random directions (only the limit weight on, and a
    duration long enough that the velocity bound never binds)."""
    sc, basis, traj, w0, _, _, _ = _setup(device, robot)
    sw = StageWeights(quality=0.0, collision=0.0, limit=20.0, arm_anchor=0.0, hand_anchor=0.0)
    opt = TrajectoryOptimizer(robot, put_robot(robot, device), put_obstacles([sc.obstacles], device), basis,
                              np.zeros(2, int), traj[:, 0], traj[:, -1], w0, [sw, sw], MARGIN, duration=1e4,
                              learning_rate=0.01)
    rng = np.random.default_rng(6)
    rows = (np.arange(w0.shape[1])[:, None] < basis.n_basis[basis.joint_basis][None, :])[None]
    w = (w0 + rng.normal(0, 1.5, w0.shape) * rows).astype(np.float32).astype(float)
    opt.w.assign(w.astype(np.float32))

    def excess(weights):
        raw = decode(weights, traj[:, 0], traj[:, -1], basis)
        return 20.0 * (np.maximum(raw - robot.upper, 0) ** 2 + np.maximum(robot.lower - raw, 0) ** 2).sum(axis=(1, 2))

    raw = decode(w, traj[:, 0], traj[:, -1], basis)
    assert ((raw < robot.lower) | (raw > robot.upper)).sum() > 100
    np.testing.assert_allclose(opt.objective(), excess(w), rtol=1e-4)
    g = opt.gradient()
    for _ in range(4):
        u = rng.normal(size=w.shape) * rows
        h = 1e-5
        fd = (excess(w + h * u).sum() - excess(w - h * u).sum()) / (2 * h)
        assert float(np.sum(g * u)) == pytest.approx(fd, rel=1e-3)


def test_adam_steps_match_numpy(robot):
    """Each iteration's Adam step (bias-corrected, beta 0.9 / 0.999, eps 1e-8) against float64 NumPy, fed the
    kernel's own gradient at the same weights."""
    sc, basis, traj, w0, w, sw, opt = _setup("cpu", robot)
    m, v, ours = np.zeros_like(w), np.zeros_like(w), opt.weights()
    for step in range(1, 6):
        g = opt.gradient()
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g ** 2
        ours = ours - opt.lr * (m / (1 - 0.9 ** step)) / (np.sqrt(v / (1 - 0.999 ** step)) + 1e-8)
        opt.run(1)
        np.testing.assert_allclose(opt.weights(), ours, atol=2e-6)
    assert np.abs(ours - w).max() > 4 * opt.lr      # five steps of about lr each moved the weights


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("representation", ["vmp", "joint"])
def test_weight_gradient_matches_finite_differences(device, representation, robot):
    sc, basis, traj, w0, w, sw, opt = _setup(device, robot, representation, T=24 if representation == "joint" else 40)
    g = opt.gradient()
    rng = np.random.default_rng(2)
    # Directional derivatives along random directions (float64 reference objective).
    for _ in range(4):
        u = rng.normal(size=w.shape) * (np.arange(w.shape[1]) < basis.n_basis.max())[None, :, None]
        for r in (0, 1):
            u[:, basis.n_basis[r]:, basis.joint_basis == r] = 0.0
        h = 1e-4
        jp = _objective(robot, sc, basis, w + h * u, w0, traj[:, 0], traj[:, -1], sw, 0.4)
        jm = _objective(robot, sc, basis, w - h * u, w0, traj[:, 0], traj[:, -1], sw, 0.4)
        fd = (jp - jm) / (2 * h)
        an = float(np.sum(g * u))
        assert abs(fd - an) <= 2e-2 * max(1.0, abs(fd)), (fd, an)
    assert np.abs(g).max() > 0


@pytest.mark.parametrize("term", ["quality", "anchors", "velocity"])
def test_each_objective_term_and_its_gradient_alone(term, robot):
    """With one term's weight alone on, the objective is the float64 reference's and its weight gradient the
    reference's directional derivatives, tightly: in the full objective a small term's error would hide in the
    tolerance of the large ones."""
    sc, basis, traj, w0, w, _, _ = _setup("cpu", robot)
    on = {"quality": dict(quality=0.7), "anchors": dict(arm_anchor=3.0, hand_anchor=0.5),
          "velocity": dict(limit=20.0)}[term]
    sw = StageWeights(**{**dict(quality=0.0, collision=0.0, limit=0.0, arm_anchor=0.0, hand_anchor=0.0), **on})
    duration = 0.05 if term == "velocity" else 1e4          # short enough for the velocity bound to bind
    opt = TrajectoryOptimizer(robot, put_robot(robot, "cpu"), put_obstacles([sc.obstacles], "cpu"), basis,
                              np.zeros(2, int), traj[:, 0], traj[:, -1], w0, [sw, sw], MARGIN, duration=duration,
                              learning_rate=0.01)
    opt.w.assign(w.astype(np.float32))

    def objective(weights):
        return _objective(robot, sc, basis, weights, w0, traj[:, 0], traj[:, -1], sw, duration)

    assert objective(w) > 1e-3
    np.testing.assert_allclose(opt.objective().sum(), objective(w), rtol=1e-4)
    g = opt.gradient()
    rng = np.random.default_rng(8)
    rows = (np.arange(w0.shape[1])[:, None] < basis.n_basis[basis.joint_basis][None, :])[None]
    for _ in range(4):
        u = rng.normal(size=w.shape) * rows
        h = 1e-4
        fd = (objective(w + h * u) - objective(w - h * u)) / (2 * h)
        assert float(np.sum(g * u)) == pytest.approx(fd, rel=1e-3)


@pytest.mark.parametrize("device", devices())
def test_iterations_reduce_the_objective(device, robot):
    sc, basis, traj, w0, w, sw, opt = _setup(device, robot)
    before = _objective(robot, sc, basis, w, w0, traj[:, 0], traj[:, -1], sw, 0.4)
    opt.run(60)
    after = _objective(robot, sc, basis, opt.weights(), w0, traj[:, 0], traj[:, -1], sw, 0.4)
    assert after < 0.8 * before
    q = opt.decoded()
    np.testing.assert_allclose(q[:, 0], traj[:, 0], atol=1e-5)
    np.testing.assert_allclose(q[:, -1], traj[:, -1], atol=1e-5)


@pytest.mark.parametrize("device", devices())
def test_objective_matches_the_float64_reference(device, robot):
    sc, basis, traj, w0, w, sw, opt = _setup(device, robot)
    j = opt.objective()
    assert j.shape == (2,)
    ref = _objective(robot, sc, basis, w, w0, traj[:, 0], traj[:, -1], sw, 0.4)
    assert float(j.sum()) == pytest.approx(ref, rel=2e-3)
    for c in range(2):
        one = _objective(robot, sc, basis, w[c:c + 1], w0[c:c + 1], traj[c:c + 1, 0], traj[c:c + 1, -1], sw, 0.4)
        assert j[c] == pytest.approx(one, rel=2e-3)


def _obstacles_near(robot, q, rng, n):
    """``n`` obstacles of every primitive type (and convex meshes), each placed near a capsule of one of the
    configurations ``q`` (N, n) and turned at random, so that most are within the margin of some capsule."""
    import trimesh

    from camp_warp.robot import qpos_from_q, world_capsules_mujoco
    from camp_warp.types import Obstacle

    e0, e1 = world_capsules_mujoco((robot.capsule_body, robot.capsule_p0, robot.capsule_p1), robot.model,
                                   qpos_from_q(robot, q))
    out = []
    for k in range(n):
        kind = ("box", "sphere", "capsule", "cylinder", "plane", "mesh")[k % 6]
        i, c = rng.integers(len(q)), rng.integers(robot.ncapsule)
        pos = 0.5 * (e0[i, c] + e1[i, c]) + rng.normal(0, 0.03, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        if kind == "mesh":
            hull = trimesh.convex.convex_hull(rng.uniform(-0.05, 0.05, (14, 3)))
            out.append(Obstacle("mesh", pos, quat, np.zeros(3), f"o{k}", vertices=hull.vertices, faces=hull.faces))
            continue
        size = {"box": rng.uniform(0.02, 0.06, 3), "sphere": [rng.uniform(0.02, 0.05), 0, 0],
                "capsule": [rng.uniform(0.01, 0.03), rng.uniform(0.02, 0.06), 0],
                "cylinder": [rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.06), 0], "plane": [0, 0, 0]}[kind]
        out.append(Obstacle(kind, pos, quat, np.asarray(size, float), f"o{k}"))
    return tuple(out)


@pytest.mark.parametrize("which", ["default", "slide"])
def test_collision_gradient_over_scenes_and_obstacle_types(which, robot):
    # The collision term of the waypoint gradient (capsule wrenches turned into joint rates, hinges and slides) and
    # its penalty, for candidates of several scenes with 0 to 9 obstacles of every type and a collision weight of
    # their own, against the sum over single obstacles of the public distance gradients (each checked against
    # MuJoCo and finite differences in test_kernels) and the self pairs'.
    from test_kernels import SLIDE_ROBOT

    if which == "slide":
        robot = cw.load_robot(SLIDE_ROBOT, arm_joints=["x", "y", "rz", "ry"], hand_joints=["pz", "f1a", "f1s", "f2a"])
    rng = np.random.default_rng(7)
    T, cand_scene, weights = 12, np.array([2, 0, 3, 2]), (1.0, 2.0, 0.5, 3.0)
    low, high = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    q0, q1 = rng.uniform(low, high, (2, len(cand_scene), robot.n))
    lines = q0[:, None] + np.linspace(0, 1, T)[None, :, None] * (q1 - q0)[:, None]        # the decoded candidates
    sets = [_obstacles_near(robot, lines[cand_scene == s].reshape(-1, robot.n), rng, n) if n else ()
            for s, n in enumerate((6, 0, 9, 3))]
    basis = make_basis(robot.n_arm, robot.n_hand, T, 5, 4)
    sws = [StageWeights(quality=0.0, collision=c, limit=0.0, arm_anchor=0.0, hand_anchor=0.0) for c in weights]
    opt = TrajectoryOptimizer(robot, put_robot(robot, "cpu"), put_obstacles(sets, "cpu"), basis, cand_scene, q0, q1,
                              np.zeros((len(cand_scene), basis.width, robot.n)), sws, MARGIN, duration=1e4,
                              learning_rate=0.0)
    opt.gradient()
    q = opt.q.numpy().astype(float).reshape(len(cand_scene), T, robot.n)
    qgrad = opt.qgrad.numpy().astype(float).reshape(q.shape)
    penalty = opt.penalty.numpy().astype(float).reshape(len(cand_scene), T, -1)[..., :robot.ncapsule]
    z = np.zeros(robot.n)
    active = 0
    for c, s in enumerate(cand_scene):
        grad, pen = np.zeros((T, robot.n)), np.zeros((T, robot.ncapsule))
        for o in sets[s]:
            d, g = cw.world_distance(Scene("one", 0, robot, (o,), z, z, z), q[c], device="cpu", grad=True)
            depth = np.maximum(MARGIN - d, 0)
            pen += depth ** 2
            grad += np.einsum("tk,tkj->tj", -2 * depth, g)
            active += int((depth > 0).sum())
        if robot.npair:
            d, g = cw.self_distance(robot, q[c], device="cpu", grad=True)
            grad += np.einsum("tp,tpj->tj", -2 * np.maximum(MARGIN - d, 0), g)
        np.testing.assert_allclose(penalty[c], pen, atol=1e-6)
        np.testing.assert_allclose(qgrad[c], weights[c] * grad, atol=2e-5 * max(1.0, np.abs(weights[c] * grad).max()))
    assert active > 20                      # the obstacles are near enough to be felt


@pytest.mark.parametrize("device", devices())
def test_a_deadline_stops_the_iterations_and_otherwise_changes_nothing(device, robot):
    """With a deadline far ahead the iterations are those of a run without one, bit for bit (the clock is read
    between chunks); with one already passed none start; with one that passes mid-stage the run stops at the
    next reading of the clock."""
    import time

    runs = []
    for deadline in (None, time.perf_counter() + 3600):
        opt = _setup(device, robot)[-1]
        assert opt.run(60, deadline) == 60
        runs.append(opt.weights())
    np.testing.assert_array_equal(runs[0], runs[1])
    opt = _setup(device, robot)[-1]
    start = opt.weights()
    assert opt.run(60, time.perf_counter() - 1.0) == 0
    np.testing.assert_array_equal(opt.weights(), start)
    opt = _setup(device, robot)[-1]
    opt.run(1)                                       # kernels loaded (and, on CUDA, the graph captured) first
    t0 = time.perf_counter()
    opt.run(opt.CLOCK_EVERY)
    chunk = time.perf_counter() - t0
    done = opt.run(100 * opt.CLOCK_EVERY, time.perf_counter() + 2.5 * chunk)
    every = opt.CLOCK_EVERY if wp.get_device(device).is_cuda else 1    # the CPU reads the clock every iteration
    assert opt.CLOCK_EVERY <= done < 100 * opt.CLOCK_EVERY and done % every == 0
