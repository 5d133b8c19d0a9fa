"""The capsule-model checks (camp_warp/checkers.py) against float64 NumPy."""

import dataclasses

import numpy as np
import pytest
from conftest import cached_scene, devices

import camp_warp as cw
from camp_warp.collision import world_distance
from camp_warp.checkers import NODE_MARGIN, Checker, arm_capsule_mask, closest_pairs, nearest
from camp_warp.io import put_obstacles


@pytest.mark.parametrize("device", devices())
def test_checker_reductions_match_float64_numpy(device):
    """The device-side reductions of the hand search's checker against float64 NumPy on the per-capsule and
    per-pair distances and gradients: the free verdict, and one repulsion step (penalty gradient, step cap,
    limits), on random configurations around a cluttered scene's start, many of them colliding."""
    sc = cached_scene("multi_sphere_avoidance", 2)
    robot = sc.robot
    rng = np.random.default_rng(7)
    q = np.clip(sc.q_start + rng.normal(0, 0.3, (300, robot.n)), robot.lower - 0.05, robot.upper + 0.05)
    q[:100] = np.clip(q[:100], robot.lower, robot.upper)
    check = Checker(robot, put_obstacles([sc.obstacles], device), NODE_MARGIN, backend="batch")
    d, g = world_distance(sc, q, device=device, grad=True)
    ds, gs = cw.self_distance(robot, q, device=device, grad=True)
    d, g, ds, gs = (np.asarray(a, np.float64) for a in (d, g, ds, gs))
    within = np.all((q >= robot.lower) & (q <= robot.upper), axis=1)
    ref = within & (d.min(axis=1) > check.margin) & (ds.min(axis=1) > 0)
    assert 20 < ref.sum() < 280                          # both verdicts occur
    np.testing.assert_array_equal(check.free(q, np.zeros(len(q), int)), ref)

    q0 = np.clip(q, robot.lower, robot.upper)
    d, g = world_distance(sc, q0, device=device, grad=True)
    ds, gs = cw.self_distance(robot, q0, device=device, grad=True)
    push = 2 * np.einsum("bc,bcj->bj", np.maximum(0.008 - d, 0), g.astype(float))
    push += 2 * np.einsum("bc,bcj->bj", np.maximum(0.002 - ds, 0), gs.astype(float))
    # The hand alone under the default step cap, then every joint under a cap that most pushes reach.
    for joints, max_step in ((np.arange(robot.n_arm, robot.n), 0.08), (np.arange(robot.n), 0.002)):
        fixed = np.setdiff1d(np.arange(robot.n), joints)
        move = push.copy()
        move[:, fixed] = 0
        norm = np.abs(move).max(axis=1, keepdims=True)
        move *= np.minimum(1.0, max_step / np.maximum(norm, 1e-12))
        expect = np.clip(q0 + move, robot.lower, robot.upper)
        got = check.repel(q0, np.zeros(len(q0), int), joints, iterations=1, max_step=max_step)
        assert (norm[:, 0] > 0).sum() > 50                   # many samples are pushed
        np.testing.assert_allclose(got, expect, atol=2e-5)
        kept = np.clip(q0.astype(np.float32), robot.lower, robot.upper)
        np.testing.assert_array_equal(got[:, fixed], kept[:, fixed])
        assert np.all((got >= robot.lower) & (got <= robot.upper))      # the exact limits, not float32 copies
    assert (norm[:, 0] > max_step).sum() > 50                # ... and many capped


@pytest.mark.parametrize("device", devices())
def test_nearest_node_matches_numpy_argmin_with_ties(device):
    """The hand search's nearest-node launch against NumPy's argmin of the max-norm gap, block by block: random
    blocks of 1 to 40 nodes, with duplicated nodes and targets on a node, so that equal gaps occur."""
    rng = np.random.default_rng(3)
    targets, nodes, counts = np.zeros((25, 64, 16)), np.zeros((25, 40, 16)), np.zeros(25, int)
    for k in range(25):
        n = counts[k] = int(rng.integers(1, 41))
        block = np.round(rng.uniform(-1, 1, (n, 16)), 1)          # coarse values: many equal gaps
        block[rng.integers(0, n, n // 3)] = block[0]                # duplicated nodes
        t = np.round(rng.uniform(-1, 1, (64, 16)), 1)
        t[:16] = block[rng.integers(0, n, 16)]                      # targets on a node
        targets[k], nodes[k, :n] = t, block
        nodes[k, n:] = t[20]                                        # rows past a block's count: never read
    got = nearest(device, targets, nodes, counts)
    ties = 0
    for t, b, n, k in zip(targets, nodes, counts, got):
        gap = np.abs(t[:, None, :] - b[None, :n, :]).max(axis=2)
        np.testing.assert_array_equal(k, gap.argmin(axis=1))
        ties += int(((gap == gap.min(axis=1, keepdims=True)).sum(axis=1) > 1).sum())
    assert ties > 20                                                # the first-on-ties rule was exercised


@pytest.mark.parametrize("device", devices())
def test_closest_pairs_match_a_stable_sort_of_numpy_distances(device):
    """The connect step's launch against float64 NumPy: per random block pair (1 to 48 rows each side, coarse
    values and some duplicated rows, so that distances tie), the kept distances equal the smallest of NumPy's
    distance matrix bit for bit, and their indices a stable sort's (equal distances by flat index)."""
    from camp_warp.kernels.search import CLOSEST_KEPT

    rng = np.random.default_rng(5)
    blocks_a, blocks_b, pairs = [], [], []
    for _ in range(12):
        for blocks in (blocks_a, blocks_b):
            n = int(rng.integers(1, 49))
            x = np.round(rng.uniform(-1, 1, (n, 16)), 1)       # coarse values: many equal distances
            if rng.random() < 0.5:
                x[rng.integers(0, n, n // 2)] = x[0]           # duplicated rows: equal distances
            blocks.append(x)
    for _ in range(40):
        pairs.append((int(rng.integers(0, 12)), int(rng.integers(0, 12))))
    blocks_a.append(np.round(rng.uniform(-1, 1, (1, 16)), 1))    # blocks of 1 and 2 rows: fewer pairs than kept
    blocks_b += [np.round(rng.uniform(-1, 1, (n, 16)), 1) for n in (1, 2)]
    pairs += [(12, 12), (12, 13), (12, 0)]
    start_a = np.r_[0, np.cumsum([len(x) for x in blocks_a])[:-1]]
    start_b = np.r_[0, np.cumsum([len(x) for x in blocks_b])[:-1]]
    pa, pb = np.array(pairs).T
    flat, gap = closest_pairs(device, np.concatenate(blocks_a), np.concatenate(blocks_b), start_a[pa],
                                    [len(blocks_a[k]) for k in pa], start_b[pb], [len(blocks_b[k]) for k in pb])
    tied = short = 0
    for p, (ka, kb) in enumerate(pairs):
        d = np.abs(blocks_a[ka][:, None] - blocks_b[kb][None]).max(axis=2).ravel()
        m = min(CLOSEST_KEPT, d.size)
        np.testing.assert_array_equal(gap[p, :m], np.sort(d)[:m])
        np.testing.assert_array_equal(d[flat[p, :m]], gap[p, :m])
        assert np.all(np.isinf(gap[p, m:])) and np.all(flat[p, m:] == -1)
        np.testing.assert_array_equal(flat[p, :m], np.argsort(d, kind="stable")[:m])
        tied += int(np.any(np.diff(gap[p, :m]) == 0))
        short += m < CLOSEST_KEPT
    assert tied > 10 and short >= 2                              # the tie rule and the padding were exercised


def test_the_two_backends_give_equal_verdicts_and_distances():
    """The probe (CPU, OMPL's checks) and the batch backend, with every obstacle type, the whole robot and the arm
    and palm only (a held hand), a margin and none, against float64 NumPy on the same kernels' distances."""
    from camp_warp.obstacles import Obstacle

    sc = cached_scene("multi_sphere_avoidance", 2)
    robot = sc.robot
    extra = (Obstacle("box", np.array([0.45, -0.2, 0.3]), np.array([0.9, 0.1, 0.2, 0.3]), np.array([0.05, 0.2, 0.1])),
             Obstacle("capsule", np.array([0.3, 0.3, 0.4]), np.array([1.0, 0, 0, 0]), np.array([0.04, 0.2, 0])),
             Obstacle("cylinder", np.array([0.5, 0.1, 0.6]), np.array([0.7, 0.7, 0, 0]), np.array([0.05, 0.1, 0])),
             Obstacle("plane", np.array([0, 0, -0.3]), np.array([1.0, 0, 0, 0]), np.zeros(3)))
    obs = put_obstacles([sc.obstacles, sc.obstacles + extra], "cpu")
    rng = np.random.default_rng(11)
    q = np.clip(sc.q_start + rng.normal(0, 0.15, (400, robot.n)), robot.lower - 0.03, robot.upper + 0.03)
    q[:300] = np.clip(q[:300], robot.lower, robot.upper)
    scene = rng.integers(0, 2, len(q))
    arm_mask = arm_capsule_mask(robot)
    hand = sc.q_start[robot.n_arm:]
    for margin in (0.0, 0.004):
        for capsules, held in ((None, None), (arm_mask, hand)):
            x = q if held is None else q[:, : robot.n_arm]
            probe = Checker(robot, obs, margin, capsules=capsules, hand=held, backend="probe")
            batch = Checker(robot, obs, margin, capsules=capsules, hand=held, backend="batch")
            exact = Checker(robot, obs, margin, capsules=capsules, hand=held, exact_below=np.inf, backend="probe")
            verdicts = [c.free(x, scene) for c in (probe, batch, exact)]
            full = x if held is None else np.c_[x, np.tile(held, (len(x), 1))]
            env, own = exact.distances(x, scene)
            k = x.shape[1]
            within = np.all((x >= robot.lower[:k]) & (x <= robot.upper[:k]), axis=1)
            ref = within & (env.astype(np.float64) > margin) & (own.astype(np.float64) > 0)
            assert 40 < ref.sum() < 360, ref.sum()             # both verdicts occur
            for v in verdicts:
                np.testing.assert_array_equal(v, ref)
            for a, b in zip(probe.distances(x, scene), batch.distances(x, scene)):
                np.testing.assert_array_equal(a, b)
            # Clearance: the exact distances of world_distance, scene by scene, over the capsules asked for.
            scenes = (sc, dataclasses.replace(sc, obstacles=sc.obstacles + extra))
            d = np.empty((len(x), robot.ncapsule), np.float32)
            for k, s in enumerate(scenes):
                d[scene == k] = world_distance(s, full[scene == k], device="cpu")
            mine = np.flatnonzero(np.ones(robot.ncapsule, bool) if capsules is None else capsules)
            np.testing.assert_array_equal(batch.clearance(x, scene), d[:, mine].min(axis=1))
            np.testing.assert_array_equal(probe.clearance(x, scene, arm_mask), d[:, arm_mask].min(axis=1))


def test_violation_is_the_deepest_penetration_plus_the_limit_excess():
    sc = cached_scene("multi_sphere_avoidance", 2)
    robot = sc.robot
    rng = np.random.default_rng(13)
    q = np.clip(sc.q_start + rng.normal(0, 0.3, (6, 15, robot.n)), robot.lower - 0.02, robot.upper + 0.02)
    check = Checker(robot, put_obstacles([sc.obstacles], "cpu"), NODE_MARGIN, backend="batch")
    got = check.violation(q, np.zeros(6, int))
    flat = q.reshape(-1, robot.n)
    d = world_distance(sc, flat, device="cpu").astype(np.float64).reshape(6, -1)
    ds = cw.self_distance(robot, flat, device="cpu").astype(np.float64).reshape(6, -1)
    ref = np.maximum(np.maximum(-d.min(axis=1), -ds.min(axis=1)), 0.0)
    ref += np.maximum(q - robot.upper, 0).max(axis=(1, 2)) + np.maximum(robot.lower - q, 0).max(axis=(1, 2))
    assert (ref > 0).sum() >= 3                            # candidates that penetrate or leave their limits
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7)


@pytest.mark.parametrize("device", devices())
def test_fused_free_test_matches_the_measured_distances_with_every_obstacle_type(device):
    """The one-launch free test (bounding-ball and one-value bounds, first-failure exits) against float64 NumPy on
    the unfused kernels' distances (``world_distance``, ``self_distance``), with obstacles of every type placed
    across the robot (a mesh whose vertices lie far from its origin included); and ``all_free`` of random motions
    against ``free(...).all()``, the first configuration in collision anywhere along them."""
    import trimesh

    from camp_warp.obstacles import Obstacle

    sc = cached_scene("multi_sphere_avoidance", 2)
    robot = sc.robot
    rng = np.random.default_rng(5)
    hull = trimesh.convex.convex_hull(rng.uniform(-0.05, 0.05, (14, 3)) + np.array([0.25, 0.0, 0.0]))
    extra = (Obstacle("box", np.array([0.45, -0.2, 0.3]), np.array([0.9, 0.1, 0.2, 0.3]), np.array([0.05, 0.2, 0.1])),
             Obstacle("capsule", np.array([0.3, 0.3, 0.4]), np.array([1.0, 0, 0, 0]), np.array([0.04, 0.2, 0])),
             Obstacle("cylinder", np.array([0.5, 0.1, 0.6]), np.array([0.7, 0.7, 0, 0]), np.array([0.05, 0.1, 0])),
             Obstacle("mesh", np.array([0.2, 0.2, 0.5]), np.array([0.8, 0.0, 0.6, 0.0]), np.zeros(3), "hull",
                      vertices=hull.vertices, faces=hull.faces),
             Obstacle("plane", np.array([0, 0, -0.3]), np.array([1.0, 0, 0, 0]), np.zeros(3)))
    scenes = (sc, dataclasses.replace(sc, obstacles=sc.obstacles + extra))
    q = np.clip(sc.q_start + rng.normal(0, 0.25, (500, robot.n)), robot.lower - 0.03, robot.upper + 0.03)
    q[:400] = np.clip(q[:400], robot.lower, robot.upper)
    scene = rng.integers(0, 2, len(q))
    d = np.empty((len(q), robot.ncapsule))
    for k, s in enumerate(scenes):
        d[scene == k] = world_distance(s, q[scene == k], device=device)
    own = np.asarray(cw.self_distance(robot, q, device=device), np.float64)
    within = np.all((q >= robot.lower) & (q <= robot.upper), axis=1)
    obs = put_obstacles([s.obstacles for s in scenes], device)
    for margin in (0.0, 0.01):
        ref = within & (d.min(axis=1) > np.float32(margin)) & (own.min(axis=1) > 0)
        assert 50 < ref.sum() < 450, ref.sum()                    # both verdicts occur
        check = Checker(robot, obs, margin, backend="batch")
        np.testing.assert_array_equal(check.free(q, scene), ref)
        # Motions of 12 configurations; about half are free throughout.
        for k in range(40):
            rows = rng.choice(len(q), 12, replace=False)
            if k % 2:
                rows = rng.choice(np.flatnonzero(ref & (scene == scene[rows[0]])), 12)
            assert check.all_free(q[rows], scene[rows]) == bool(ref[rows].all())


@pytest.mark.parametrize("device", devices())
def test_a_kept_push_replays_to_the_same_bits_as_a_fresh_one(device):
    """``repel_device(reuse=True)`` records the push of a batch of rows once (a CUDA graph, or CPU replays) and
    replays it on whatever those rows hold at the next call: each replay equals a push launched afresh, bit for
    bit, for every set of movable joints."""
    import warp as wp

    scenes = [cached_scene("ball_in_box_pregrasp", 3), cached_scene("narrow_passage_traversal", 4)]
    robot = scenes[0].robot
    checker = Checker(robot, put_obstacles([s.obstacles for s in scenes], device), NODE_MARGIN)
    rng = np.random.default_rng(11)
    item = wp.array(np.repeat(np.arange(2, dtype=np.int32), 40), dtype=int, device=device)
    kept = wp.empty((80, robot.n), dtype=float, device=device)
    for trial, joints in enumerate([np.arange(robot.n), np.arange(robot.n_arm, robot.n)] * 2):
        # Near each scene's witness (where the hand meets the obstacles), so that many samples penetrate.
        q = np.concatenate([s.witness + rng.normal(0.0, 0.15, (40, robot.n)) for s in scenes])
        q = np.clip(q, robot.lower, robot.upper).astype(np.float32)
        fresh = wp.array(q, dtype=float, device=device)
        checker.repel_device(fresh, item, joints)
        kept.assign(q)
        checker.repel_device(kept, item, joints, reuse=True)
        assert np.any(fresh.numpy() != q), trial                # the push moved something
        np.testing.assert_array_equal(kept.numpy(), fresh.numpy())
    assert len(checker._pushes) == 2                            # one per set of movable joints, replayed


@pytest.mark.parametrize("device", devices())
def test_repel_of_host_rows_equals_a_fresh_push_of_those_rows(device):
    """``Checker.repel`` (the arm relaxation's): on CUDA its rows go into kept buffers of a power-of-two capacity
    pushed whole, rows left from an earlier, larger call included; each call's rows come back as a fresh push of
    exactly them gives them, bit for bit."""
    import warp as wp

    scenes = [cached_scene("ball_in_box_pregrasp", 3), cached_scene("narrow_passage_traversal", 4)]
    robot = scenes[0].robot
    checker = Checker(robot, put_obstacles([s.obstacles for s in scenes], device), NODE_MARGIN)
    rng = np.random.default_rng(5)
    joints = np.arange(robot.n)
    for rows in (700, 300, 1500):
        scene_index = rng.integers(0, 2, rows).astype(np.int32)
        q = np.stack([scenes[k].witness for k in scene_index]) + rng.normal(0.0, 0.15, (rows, robot.n))
        q = np.clip(q, robot.lower, robot.upper)
        fresh = wp.array(q.astype(np.float32), dtype=float, device=device)
        checker.repel_device(fresh, wp.array(scene_index, dtype=int, device=device), joints)
        expected = np.clip(fresh.numpy().astype(float), robot.lower, robot.upper)
        np.testing.assert_array_equal(checker.repel(q, scene_index, joints), expected)
