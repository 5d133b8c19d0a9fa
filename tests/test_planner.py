import dataclasses
import gc
import time
import weakref

import numpy as np
import pytest
from conftest import cached_scene, devices

import camp_warp as cw
from camp_warp.collision import kinematics_numpy, site_positions, world_distance
from camp_warp.guides import (APPROACH_ROOM, LAYER_FLOOR, ArmChecker, RRTConnectSetup, approach_path, finger_axis,
                              guide_margins, layer_path, layer_paths, plan_guides)
from camp_warp.hand_search import BatchChecker, layered_hand_search, relax_and_assemble, shortcut_hands
from camp_warp.io import put_obstacles, put_robot
from camp_warp.scenes.tasks import HOME_ARM, POSTURES
from camp_warp.types import Obstacle, Scene

SMALL = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=1, hand_rounds=10, coarse_iterations=40,
                       fine_iterations=60, n_waypoints=100)
IDENTITY = np.array([1.0, 0, 0, 0])


def _scene(robot, obstacles, q_start, q_goal):
    return Scene("constructed", 0, robot, tuple(obstacles), q_start, q_goal, q_start)


def _checker(robot, scene):
    return BatchChecker(robot, put_robot(robot, "cpu"), put_obstacles([scene.obstacles], "cpu"))


def test_guides_are_valid_and_reproducible():
    sc = cached_scene("ball_in_box_pregrasp", 1)
    a = plan_guides([sc], SMALL)[0]
    b = plan_guides([sc], SMALL)[0]
    assert any(g.path is not None for g in a)
    check = ArmChecker(sc, sc.q_start[6:])
    for g, h in zip(a, b):
        if g.path is None:
            continue
        np.testing.assert_array_equal(g.path, h.path)
        np.testing.assert_allclose(g.path[0], sc.q_start[:6])
        np.testing.assert_allclose(g.path[-1], sc.q_goal[:6])
        dense = layer_path(g.path, 200)
        assert check.valid(dense).all()
        layers = layer_path(g.path, 20)
        chords = np.linalg.norm(np.diff(layers, axis=0), axis=1)
        length = np.linalg.norm(np.diff(g.path, axis=0), axis=1).sum()
        # Layers are equally spaced along the path: chords never exceed the spacing (shorter only at corners).
        assert layers.shape == (20, 6) and np.all(chords <= length / 19 + 1e-9) and chords.sum() > 0.9 * length


def test_a_dropped_rrt_connect_search_is_freed():
    # OMPL keeps the validity and edge callbacks; were they to reach the setup, OMPL's objects would hold
    # themselves through them, out of the garbage collector's reach: every search would stay in memory, and each
    # worker process would report them as leaked when it exits.
    from ompl import base as ob

    def valid(x):
        return not (0.4 < x[0] < 0.6 and x[1] < 0.8)    # a wall with a gap above it

    def motion(a, b):
        return all(valid(a + s * (b - a)) for s in np.linspace(0.0, 1.0, 50))

    search = RRTConnectSetup(np.zeros(2), np.ones(2), 3, valid, motion, 0.2, np.array([0.1, 0.1]),
                             np.array([0.9, 0.1]))
    search.ss.solve(ob.timedPlannerTerminationCondition(2.0))
    assert search.ss.haveExactSolutionPath()
    path = search.states()
    assert all(valid(x) for x in path) and all(motion(a, b) for a, b in zip(path[:-1], path[1:]))
    alive = weakref.ref(search)
    del search
    gc.collect()
    assert alive() is None


def test_worker_count_reuses_a_warm_pool_of_enough_workers(monkeypatch):
    from camp_warp.guides import worker_count

    monkeypatch.setattr("os.cpu_count", lambda: 128)
    assert worker_count(16, None) == 16 and worker_count(1000, None) == 128
    assert worker_count(16, None, [128]) == 128          # a warm pool of more workers runs 16 searches as well
    assert worker_count(16, None, [8, 32, 128]) == 32
    assert worker_count(160, None, [16]) == 128          # too few: a pool of the size needed
    assert worker_count(1, None, [128]) == 1             # one search runs in the caller's process
    assert worker_count(16, 3, [128]) == 3               # a count the caller gave is kept


def test_worker_warp_start_up_keeps_stderr_and_its_descriptors():
    import os
    import subprocess
    import sys

    from camp_warp.guides import init_warp_quietly

    before = sorted(os.listdir("/proc/self/fd")) if os.path.isdir("/proc/self/fd") else None
    init_warp_quietly()
    if before is not None:
        assert sorted(os.listdir("/proc/self/fd")) == before
    print("still here", file=sys.stderr)   # stderr is back (pytest captures it; a closed fd 2 would raise)
    # With stderr closed (a daemon's worker) the start-up gives up silencing it instead of breaking the pool.
    out = subprocess.run([sys.executable, "-c", "from camp_warp.guides import init_warp_quietly; "
                          "init_warp_quietly(); print('ok')"], stderr=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         text=True, timeout=300, preexec_fn=lambda: os.close(2))
    assert out.returncode == 0 and out.stdout.strip() == "ok"


def test_warm_up_starts_every_worker_that_the_plan_then_uses(capfd):
    from camp_warp import baselines, guides

    opts = dataclasses.replace(SMALL, guide_processes=2)
    assert cw.warm_up("cpu", opts, n_scenes=1, baselines=True) > 0
    pools = [guides._POOLS[2], baselines._POOLS[2][0]]
    started = [set(p._processes) for p in pools]
    assert [len(s) for s in started] == [2, 2]
    assert guides.start_pool(pools[0], 2) == started[0]   # each worker takes one warm-up job
    plan_guides([cached_scene("multi_sphere_avoidance", 0)], opts)
    assert set(pools[0]._processes) == started[0]          # the plan ran on the warmed workers, none new
    with pytest.raises(cw.InputError, match="n_scenes"):
        cw.warm_up("cpu", opts, n_scenes=0)
    # A pool of another size replaces the one there was: idle pools would otherwise keep their processes for good.
    workers = [list(p._processes.values()) for p in pools]
    guides._pool(3)
    baselines._pool(3, 1)
    assert list(guides._POOLS) == [3] and list(baselines._POOLS) == [3]
    assert not any(w.is_alive() for ws in workers for w in ws)
    # Workers start Warp without repeating its start-up messages (on a machine without a GPU, a CUDA warning each).
    assert "Warp CUDA warning" not in capfd.readouterr().err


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
    check = BatchChecker(robot, put_robot(robot, device), put_obstacles([sc.obstacles], device))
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
    robot = cw.load_robot()
    sc = cw.make_scene("wall_traversal", 0, robot=robot)
    check = BatchChecker(robot, put_robot(robot, device), put_obstacles([sc.obstacles], device))
    rng = np.random.default_rng(3)
    targets, nodes = [], []
    for _ in range(25):
        n = int(rng.integers(1, 41))
        block = np.round(rng.uniform(-1, 1, (n, 16)), 1)          # coarse values: many equal gaps
        block[rng.integers(0, n, n // 3)] = block[0]                # duplicated nodes
        t = np.round(rng.uniform(-1, 1, (int(rng.integers(1, 65)), 16)), 1)
        t[: len(t) // 4] = block[rng.integers(0, n, len(t) // 4)]   # targets on a node
        targets.append(t)
        nodes.append(block)
    got = check.nearest(targets, nodes)
    ties = 0
    for t, b, k in zip(targets, nodes, got):
        gap = np.abs(t[:, None, :] - b[None, :, :]).max(axis=2)
        np.testing.assert_array_equal(k, gap.argmin(axis=1))
        ties += int(((gap == gap.min(axis=1, keepdims=True)).sum(axis=1) > 1).sum())
    assert ties > 20                                                # the first-on-ties rule was exercised


@pytest.mark.parametrize("device", devices())
def test_closest_pairs_match_a_stable_sort_of_numpy_distances(device):
    """The connect step's launch against float64 NumPy: per random block pair (1 to 48 rows each side, coarse
    values and some duplicated rows, so that distances tie), the kept distances equal the smallest of NumPy's
    distance matrix bit for bit, and their indices a stable sort's (equal distances by flat index)."""
    from camp_warp.kernels.search import CLOSEST_KEPT

    robot = cw.load_robot()
    sc = cw.make_scene("wall_traversal", 0, robot=robot)
    check = BatchChecker(robot, put_robot(robot, device), put_obstacles([sc.obstacles], device))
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
    flat, gap = check.closest_pairs(np.concatenate(blocks_a), np.concatenate(blocks_b), start_a[pa],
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


def test_layered_hand_search_succeeds_where_linear_hand_interpolation_collides(robot):
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    mid = 0.5 * (start + goal)
    tip = cw.site_positions(robot, mid, ["index_tip"], device="cpu")[0]
    pebble = Obstacle("sphere", tip, IDENTITY, np.array([0.008, 0, 0]), "pebble")
    sc = _scene(robot, [pebble], start, goal)
    check = _checker(robot, sc)
    n_layers = 12
    layers = np.tile(HOME_ARM, (1, n_layers, 1))
    s = np.linspace(0, 1, n_layers)[:, None]
    linear = np.concatenate([layers[0], (1 - s) * start[6:] + s * goal[6:]], axis=1)
    assert check.free(linear[[0, -1]], np.zeros(2, int)).all()
    assert not check.free(linear, np.zeros(n_layers, int)).all()   # holding the arm, the straight hand path hits
    opts = dataclasses.replace(SMALL, n_layers=n_layers, hand_rounds=20)
    hands = layered_hand_search(layers, np.zeros(1, int), start[None, 6:], goal[None, 6:], robot, check, opts,
                                [np.random.default_rng(0)])
    q = hands[0]
    assert q is not None and q.shape == (n_layers, 22)
    np.testing.assert_allclose(q[0], start)
    np.testing.assert_allclose(q[-1], goal)
    assert check.free(q, np.zeros(n_layers, int)).all()
    assert np.abs(np.diff(q[:, 6:], axis=0)).max() <= opts.hand_step + 1e-9
    # The arm stays within its offset bound of the guide.
    assert np.abs(q[:, :6] - layers[0]).max() <= opts.arm_offset_bound + 1e-9


def test_hand_shortcuts_straighten_the_hand_and_stay_free(robot):
    """A complete candidate from the hand search around a pebble (the straight hand path hits it) comes out of
    the shortcuts with a shorter hand path that is still free at every node and midpoint."""
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    tip = cw.site_positions(robot, 0.5 * (start + goal), ["index_tip"], device="cpu")[0]
    pebble = Obstacle("sphere", tip, IDENTITY, np.array([0.008, 0, 0]), "pebble")
    sc = _scene(robot, [pebble], start, goal)
    check = _checker(robot, sc)
    n_layers = 12
    layers = np.tile(HOME_ARM, (1, n_layers, 1))
    opts = dataclasses.replace(SMALL, n_layers=n_layers, hand_rounds=20)
    rngs = [np.random.default_rng(0)]
    hands = layered_hand_search(layers, np.zeros(1, int), start[None, 6:], goal[None, 6:], robot, check, opts, rngs)
    path = relax_and_assemble(layers, hands, np.zeros(1, int), robot, check, opts, rngs).nodes[0]
    assert path is not None
    out = shortcut_hands([path], np.zeros(1, int), check, robot.n_arm)[0]
    np.testing.assert_array_equal(out[[0, -1]], path[[0, -1]])
    np.testing.assert_array_equal(out[:, :6], path[:, :6])             # the arm is left as it is
    gaps = np.vstack([out, 0.5 * (out[1:] + out[:-1])])
    assert check.free(gaps, np.zeros(len(gaps), int)).all()
    length = lambda q: np.linalg.norm(np.diff(q[:, 6:], axis=0), axis=1).sum()   # noqa: E731
    direct = np.linalg.norm(goal[6:] - start[6:])
    assert length(out) < 0.8 * length(path)
    assert length(out) > direct + 1e-3                                 # it cannot take the colliding straight line


def test_layers_crowd_where_the_clearance_is_small():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.uniform(0.05, 0.2, (6, 6)), axis=0)       # a polyline in the arm space
    total = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    calls = []

    def tight_near_the_end(qa):
        calls.append(len(qa))
        # Clearance falls from 10 cm to the floor along the path's progress, measured from its start.
        progress = np.linalg.norm(qa - path[0], axis=1) / np.linalg.norm(path[-1] - path[0])
        return np.clip(0.1 * (1.0 - progress), LAYER_FLOOR, None)

    both = layer_paths([path, path[::-1].copy()], tight_near_the_end, 20)
    assert len(calls) == 1                                        # one batched clearance check for all guides
    fwd = both[0]
    np.testing.assert_array_equal(fwd[0], path[0])
    np.testing.assert_array_equal(fwd[-1], path[-1])
    gaps = np.linalg.norm(np.diff(fwd, axis=0), axis=1)
    assert gaps[-3:].mean() < 0.6 * gaps[:3].mean()                # denser where the clearance is small
    assert gaps.min() >= 0.5 * total / 19 / 20 - 1e-9             # the arc-length share keeps every gap open
    # The reversed guide reads its own clearance row: dense near its start, as when it is layered alone.
    back = np.linalg.norm(np.diff(both[1], axis=0), axis=1)
    assert back[:3].mean() < 0.6 * back[-3:].mean()
    np.testing.assert_array_equal(both[1], layer_paths([path[::-1].copy()], tight_near_the_end, 20)[0])
    uniform = layer_paths([path], lambda qa: np.full(len(qa), 0.05), 20)[0]
    np.testing.assert_allclose(uniform, layer_path(path, 20), atol=1e-2)

def _blocked_swing(robot):
    """A guide (a pan swing) whose highest arm link grazes a small sphere only between its first two layers:
    the hand cannot help there, a small arm offset can."""
    pans = np.array([0.0, 0.6, 1.2, 1.8])
    layers = np.tile(HOME_ARM, (len(pans), 1))
    layers[:, 0] += pans
    hand = np.array(POSTURES["relaxed"])
    fk = cw.forward_kinematics(robot, np.r_[0.5 * (layers[0] + layers[1]), hand], device="cpu")
    ends = np.concatenate([fk["capsule_p0"], fk["capsule_p1"]])
    radius = np.r_[robot.capsule_radius, robot.capsule_radius]
    top = int(np.argmax(ends[:, 2] + radius))
    centre = ends[top] + np.array([0.0, 0.0, radius[top] + 0.003])   # 2 mm into the link at the midpoint
    pebble = Obstacle("sphere", centre, IDENTITY, np.array([0.005, 0, 0]), "pebble")
    sc = _scene(robot, [pebble], np.r_[layers[0], hand], np.r_[layers[-1], hand])
    return sc, layers[None], [np.tile(hand, (len(pans), 1))]


def test_arm_relaxation_repairs_a_window_the_hand_cannot(robot):
    sc, layers, hands = _blocked_swing(robot)
    check = _checker(robot, sc)
    opts = dataclasses.replace(SMALL, n_layers=layers.shape[1], relaxation_samples=512)
    fixed = relax_and_assemble(layers, hands, np.zeros(1, int), robot, check,
                               dataclasses.replace(opts, arm_relaxation=False), [np.random.default_rng(0)])
    assert fixed.blocked[0] == 1 and fixed.repaired[0] == 0 and fixed.nodes[0] is None
    relaxed = relax_and_assemble(layers, hands, np.zeros(1, int), robot, check, opts, [np.random.default_rng(0)])
    assert relaxed.blocked[0] == 1 and relaxed.repaired[0] == 1
    nodes = relaxed.nodes[0]
    assert nodes is not None and nodes.shape == (2 * layers.shape[1] - 1, 22)
    offset = nodes[0::2, :6] - layers[0]
    assert np.abs(offset).max() <= opts.arm_offset_bound + 1e-9 and np.abs(offset).max() > 0
    np.testing.assert_allclose(nodes[0], sc.q_start)
    np.testing.assert_allclose(nodes[-1], sc.q_goal)
    rep = cw.validate(sc, nodes, device="cpu")
    assert rep.env_collision_free


def test_plan_wall_traversal_passes_the_exact_check():
    sc = cached_scene("wall_traversal", 10)
    t0 = time.perf_counter()
    res = cw.plan(sc, SMALL, device="cpu")
    wall = time.perf_counter() - t0
    assert res.success, res.failure
    assert res.trajectory.shape == (100, 22) and res.trajectory.dtype == np.float64
    np.testing.assert_array_equal(res.trajectory[0], sc.q_start)
    np.testing.assert_array_equal(res.trajectory[-1], sc.q_goal)
    again = cw.validate(sc, res.trajectory, cw.ValidationOptions(duration=SMALL.duration), device="cpu")
    assert again.success
    assert res.counts["n_valid_initial"] >= 1 and res.failure is None
    assert set(res.stage_times) >= {"guides", "hand_search", "arm_relaxation", "encode", "coarse", "fine",
                                    "validation"}
    # The paper's P.T.: neither the exact check nor the guides' path simplification is on its clock.
    assert res.stage_times["guides_simplify"] > 0
    assert 0 < res.planning_time <= wall - res.stage_times["validation"] - res.stage_times["guides_simplify"]


def test_plan_batch_equals_planning_alone():
    scenes = [cached_scene("wall_traversal", s) for s in (11, 12)]
    together = cw.plan_batch(scenes, SMALL, device="cpu")
    assert all(r.success for r in together), [r.failure for r in together]
    for sc, r in zip(scenes, together):
        alone = cw.plan(sc, SMALL, device="cpu")
        assert alone.success and alone.counts == r.counts
        np.testing.assert_allclose(alone.trajectory, r.trajectory, atol=1e-6)


def test_finger_axis_is_the_straight_fingers_direction(robot):
    axis = finger_axis(robot)
    q = np.zeros((1, robot.n))
    kin = kinematics_numpy(robot, q, "cpu")
    axis_world = kin["xmat"][0, robot.sites[robot.palm_site][0]] @ axis
    assert np.isclose(np.linalg.norm(axis), 1.0)
    # With the fingers straight, each long finger's pip joint, and its tip, lie on a line along the axis.
    for finger in ("index", "middle", "ring", "little"):
        pip = kin["janchor"][0, robot.joint_names.index(f"{finger}_pip")]
        tip = site_positions(robot, q, [f"{finger}_tip"], device="cpu")[0, 0]
        assert (tip - pip) @ axis_world / np.linalg.norm(tip - pip) > np.cos(np.radians(2.0))


def test_approach_path_leaves_a_tight_end_straight_along_the_fingers(robot):
    sc = cw.make_scene("narrow_passage_traversal", 0, robot=robot)
    check = ArmChecker(sc, sc.q_start[6:], margin=0.002)
    assert len(approach_path(sc, sc.q_start, check)) == 1        # the start has room: nothing to leave
    path = approach_path(sc, sc.q_goal, check)
    np.testing.assert_array_equal(path[0], sc.q_goal[:6])
    q = np.repeat(sc.q_goal[None], len(path), axis=0)
    q[:, :6] = path
    palm = site_positions(robot, q, [robot.palm_site], device="cpu")[:, 0]
    kin = kinematics_numpy(robot, q, "cpu")
    rot = kin["xmat"][:, robot.sites[robot.palm_site][0]]
    axis = rot[0] @ finger_axis(robot)
    back = (palm[0] - palm) @ axis
    lateral = np.linalg.norm((palm - palm[0]) + back[:, None] * axis, axis=1)
    palm_body = robot.sites[robot.palm_site][0]
    hand = robot.body_dofs[robot.capsule_body][:, 6:].any(axis=1) | (robot.capsule_body == palm_body)
    straight = world_distance(sc, np.c_[path[-2:], np.zeros((2, robot.n_hand))], device="cpu")[:, hand].min(axis=1)
    assert straight[1] >= APPROACH_ROOM > straight[0]        # out just as far as the straight hand has room
    assert np.all(np.diff(back) > 0) and lateral.max() < 1e-3   # straight back along the fingers
    assert np.abs(rot - rot[0]).max() < 0.02                      # the palm keeps its orientation
    dense = layer_path(path, 4 * len(path))
    assert check.valid(dense).all()
    # The guides end with that retreat, reversed, and the guide margins run from guide_margin down to zero.
    g = plan_guides([sc], dataclasses.replace(SMALL, n_guides=1, guide_margin=0.002))[0][0]
    np.testing.assert_allclose(g.path[-len(path):], path[::-1])
    np.testing.assert_allclose(guide_margins(cw.PlanOptions(n_guides=3, guide_margin=0.004)), [0.004, 0.002, 0.0])


def test_bad_plan_inputs(robot, monkeypatch):
    sc = cached_scene("wall_traversal", 0)
    crossed = sc.q_start.copy()
    crossed[10], crossed[13] = 0.35, -0.26   # index and middle finger abducted into each other
    with pytest.raises(cw.CampError, match=r"start is in collision .*self -\d.*capsules index_proximal_col\[\d+\] "
                       r"and middle_proximal_col\[\d+\] nearest each other\)$"):
        cw.plan(dataclasses.replace(sc, q_start=crossed), SMALL, device="cpu")
    # A start in an obstacle names the capsule and the obstacle: a small ball around the thumb's tip.
    tip = site_positions(robot, sc.q_start, ["thumb_tip"], device="cpu")[0]
    ball = Obstacle("sphere", tip, np.array([1.0, 0, 0, 0]), np.array([0.004, 0, 0]), "probe")
    with pytest.raises(cw.CampError, match=r"start is in collision .*environment -\d.*capsule thumb\w*\[\d+\] nearest "
                       r"obstacle 4 \(sphere 'probe'\)\)$"):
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
            m.setattr(cw.planner, "plan_guides", lambda *a: pytest.fail("planning began"))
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


def test_launches_per_stage_do_not_grow_with_the_batch():
    """Four scenes plan with as many kernel launches per stage (after the guides) as one: no loop over scenes.
    The four are copies of one scene, so their searches behave alike and any per-scene loop would show as a
    four-fold count."""
    one = [cached_scene("wall_traversal", 10)]
    four = [cached_scene("wall_traversal", 10) for _ in range(4)]
    a = cw.plan_batch(one, SMALL, device="cpu")[0]
    b = cw.plan_batch(four, SMALL, device="cpu")
    assert a.success and all(r.success for r in b)
    after = {s: n for s, n in a.launches.items() if s != "guides"}
    assert all(after.get(s, 0) > 0 for s in ("layering", "hand_search", "shortcut", "coarse", "ranking", "fine"))
    assert after == {s: n for s, n in b[0].launches.items() if s != "guides"}


def test_time_limit_stops_the_plan_with_a_named_failure():
    sc = cached_scene("wall_traversal", 10)
    res = cw.plan(sc, dataclasses.replace(SMALL, time_limit=1e-3), device="cpu")
    assert not res.success and res.trajectory is None
    assert res.failure.startswith("time limit: 0.001 s passed during the arm guides")
    assert "hand_search" not in res.stage_times         # nothing after the guides ran
    assert res.counts["n_guides_found"] == 2            # what the guides found is counted all the same


def test_candidates_that_all_diverge_are_named_as_such():
    """A learning rate that sends every candidate to NaN: the failure says so, not that the exact check failed."""
    sc = cached_scene("wall_traversal", 10)
    res = cw.plan(sc, dataclasses.replace(SMALL, learning_rate=1e30), device="cpu")
    assert not res.success and res.counts["n_dropped_invalid"] == res.counts["n_candidates"] > 0
    assert res.failure.startswith(f"optimisation: all {res.counts['n_candidates']} candidates became NaN or infinite")


def test_waypoints_held_at_a_float32_joint_limit_pass_the_exact_check(robot):
    # The optimiser clamps waypoints to float32 copies of the limits, some of which round outward: a waypoint held
    # there would fail the exact check by a few 1e-9 rad unless the planner clips it to the exact limits.
    from camp_warp.planner import pinned

    sc = cached_scene("wall_traversal", 0)
    out = np.flatnonzero(robot.upper.astype(np.float32) > robot.upper + 1e-9)
    assert out.size
    q = np.linspace(sc.q_start, sc.q_goal, 30).astype(np.float32)
    q[10:20, out] = robot.upper[out].astype(np.float32)
    assert not cw.validate(sc, q.astype(float), device="cpu").joint_limits_ok
    fixed = pinned(sc, q)
    assert fixed.dtype == np.float64 and cw.validate(sc, fixed, device="cpu").joint_limits_ok
    np.testing.assert_array_equal(fixed[[0, -1]], [sc.q_start, sc.q_goal])
    np.testing.assert_allclose(fixed, q, atol=1e-6)


def test_normalized_trajectory_length():
    """Eq. (14): summed joint-space step lengths over the start-goal distance, against a plain loop."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(30, 22))
    steps = sum(np.sqrt(sum((q[t + 1, j] - q[t, j]) ** 2 for j in range(22))) for t in range(29))
    direct = np.sqrt(sum((q[-1, j] - q[0, j]) ** 2 for j in range(22)))
    assert cw.normalized_trajectory_length(q) == pytest.approx(steps / direct, rel=1e-12)
    assert cw.normalized_trajectory_length(np.linspace(q[0], q[-1], 7)) == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(cw.InputError, match="start and goal coincide"):
        cw.normalized_trajectory_length(np.stack([q[0], q[1], q[0]]))
    q[4, 2] = np.nan
    with pytest.raises(cw.InputError, match="NaN or infinite"):
        cw.normalized_trajectory_length(q)
    with pytest.raises(cw.InputError, match=r"shape \(T >= 2, n\)"):
        cw.normalized_trajectory_length(q[0])
