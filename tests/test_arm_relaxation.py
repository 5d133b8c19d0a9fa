"""Midpoint checks and local arm relaxation (camp_warp/camp/arm_relaxation.py)."""

import dataclasses

import numpy as np
from conftest import IDENTITY, SMALL, batch_checker, constructed_scene

import camp_warp as cw
from camp_warp.camp.arm_relaxation import relax_and_assemble
from camp_warp.scenes.tasks import HOME_ARM, POSTURES
from camp_warp.types import Obstacle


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
    sc = constructed_scene(robot, [pebble], np.r_[layers[0], hand], np.r_[layers[-1], hand])
    return sc, layers[None], [np.tile(hand, (len(pans), 1))]


def test_arm_relaxation_repairs_a_window_the_hand_cannot(robot):
    sc, layers, hands = _blocked_swing(robot)
    check = batch_checker(robot, sc)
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


def test_no_relaxation_round_starts_after_the_deadline(robot):
    """The window the arm relaxation repairs stays blocked, its guide incomplete, when the deadline has passed."""
    import time

    sc, layers, hands = _blocked_swing(robot)
    check = batch_checker(robot, sc)
    opts = dataclasses.replace(SMALL, n_layers=layers.shape[1], relaxation_samples=512)
    late = relax_and_assemble(layers, hands, np.zeros(1, int), robot, check, opts, [np.random.default_rng(0)],
                              deadline=time.perf_counter() - 1.0)
    assert late.blocked[0] == 1 and late.repaired[0] == 0 and late.nodes[0] is None
    ahead = relax_and_assemble(layers, hands, np.zeros(1, int), robot, check, opts, [np.random.default_rng(0)],
                               deadline=time.perf_counter() + 3600)
    assert ahead.repaired[0] == 1 and ahead.nodes[0] is not None


def _stage_samples_per_run(stage, k, span, base, ref, kept, paths, refs, rngs, robot, options, bound, last):
    """The stage sampling written run by run (the reference the batched ``_stage_samples`` must equal)."""
    na, n = robot.n_arm, robot.n
    m, step = options.relaxation_samples, options.hand_step
    rows = len(stage)
    x, pidx, prev = np.empty((rows, m, n)), np.zeros((rows, m), int), np.empty((rows, m, n))
    nxt, has_next, at_end = np.zeros((rows, n)), np.zeros(rows, bool), np.zeros(rows, bool)
    for i, r in enumerate(stage):
        g, w0, _ = span[r]
        rng, b = rngs[g], base[r]
        if k == 0:
            prev[i] = paths[g][2 * w0 - 1] if w0 > 0 else b[0]
        else:
            nodes_prev = kept[r][k - 1][0]
            pidx[i] = rng.integers(0, len(nodes_prev), m)
            prev[i] = nodes_prev[pidx[i]]
        xi = np.repeat(b[k][None], m, axis=0)
        index = 2 * w0 + k
        at_end[i] = index in (0, last)
        if 0 < index < last:
            scale = rng.uniform(0.0, 1.0, (m, 1))
            near = rng.random(m) < 0.5
            after_run = 2 * w0 + len(b)
            toward = prev[i, :, na:]
            if after_run <= last:
                toward = toward + (paths[g][after_run][na:] - toward) / (len(b) - k)
            xi[:, na:] = np.where(near[:, None], toward, xi[:, na:])
            xi[:, na:] += scale * rng.normal(0, 0.5 * step, (m, n - na))
            a = ref[r]
            a_prev = a[k - 1] if k else (refs[g][2 * w0 - 1] if w0 > 0 else a[0])
            offset = np.where(near[:, None], prev[i, :, :na] - a_prev, b[k, :na] - a[k])
            xi[:, :na] = a[k] + np.clip(offset + scale * rng.uniform(-bound, bound, (m, na)), -bound, bound)
        x[i] = np.clip(xi, robot.lower, robot.upper)
        after = 2 * w0 + k + 1
        if k == len(b) - 1 and after <= last:
            nxt[i], has_next[i] = paths[g][after], True
    return x, pidx, prev, nxt, has_next, at_end


def test_stage_samples_of_all_runs_at_once_equal_them_run_by_run(robot):
    """The relaxation's sampling of a stage, batched over its runs, draws the same numbers from each guide's
    stream and gives the same samples, bit for bit, as drawing them run by run: runs at the start, at the goal,
    in the middle, with and without an anchor after them, at every stage."""
    from camp_warp.camp.arm_relaxation import _stage_samples

    rng = np.random.default_rng(3)
    options = dataclasses.replace(SMALL, relaxation_samples=17)
    n_nodes = 2 * 6 - 1
    last = n_nodes - 1
    paths = [rng.uniform(robot.lower, robot.upper, (n_nodes, robot.n)) for _ in range(4)]
    refs = [p[:, : robot.n_arm] + rng.normal(0, 0.02, (n_nodes, robot.n_arm)) for p in paths]
    # (guide, first window, last window): windows w span nodes 2w .. 2w + 2.
    runs = [(0, 0, 1), (1, 2, 3), (1, 4, 4), (2, 1, 4), (3, 0, 4)]
    span = dict(enumerate(runs))
    base = {r: paths[g][2 * w0: 2 * w1 + 3] for r, (g, w0, w1) in span.items()}
    ref = {r: refs[g][2 * w0: 2 * w1 + 3] for r, (g, w0, w1) in span.items()}
    kept = {r: [(rng.uniform(robot.lower, robot.upper, (int(rng.integers(1, 9)), robot.n)), None)
                for _ in range(len(base[r]))] for r in span}
    for k in range(max(len(b) for b in base.values())):
        stage = [r for r in span if k < len(base[r])]
        seeds = rng.integers(0, 2**32, 4)
        args = (stage, k, span, base, ref, kept, paths, refs)
        got = _stage_samples(*args, [np.random.default_rng(s) for s in seeds], robot, options, 0.1, last)
        want = _stage_samples_per_run(*args, [np.random.default_rng(s) for s in seeds], robot, options, 0.1, last)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
