"""The layered Hand-RRT (camp_warp/camp/hand_rrt.py)."""

import dataclasses

import numpy as np
import pytest
from conftest import IDENTITY, SMALL, batch_checker, constructed_scene, devices

import camp_warp as cw
from camp_warp.camp.hand_rrt import layered_hand_search
from camp_warp.checkers import NODE_MARGIN, Checker
from camp_warp.io import put_obstacles
from camp_warp.scenes.tasks import HOME_ARM, POSTURES
from camp_warp.types import Obstacle


@pytest.mark.parametrize("device", devices())
def test_layered_hand_search_succeeds_where_linear_hand_interpolation_collides(robot, device):
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    mid = 0.5 * (start + goal)
    tip = cw.site_positions(robot, mid, ["index_tip"], device="cpu")[0]
    pebble = Obstacle("sphere", tip, IDENTITY, np.array([0.008, 0, 0]), "pebble")
    sc = constructed_scene(robot, [pebble], start, goal)
    check = Checker(robot, put_obstacles([sc.obstacles], device), NODE_MARGIN, backend="batch")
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


def test_a_full_node_pool_is_reported_not_silent(robot):
    """Trees that cannot meet (a hand step far below the start-goal gap) fill their layers' node pools; the search
    says which guides did, and the guide that met says nothing."""
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    sc = constructed_scene(robot, [], start, goal)
    check = batch_checker(robot, sc)
    n_layers = 4
    layers = np.tile(HOME_ARM, (2, n_layers, 1))
    hands = [start[6:], goal[6:]], [goal[6:], goal[6:] + 1e-4]   # guide 1: start and goal hands a step apart
    opts = dataclasses.replace(SMALL, n_layers=n_layers, hand_rounds=8, hand_step=1e-3)
    stats = {}
    out = layered_hand_search(layers, np.zeros(2, int), np.stack([h[0] for h in hands]),
                              np.stack([h[1] for h in hands]), robot, check, opts,
                              [np.random.default_rng(k) for k in range(2)], stats=stats)
    assert out[0] is None and out[1] is not None
    np.testing.assert_array_equal(stats["pool_full"], [True, False])


def test_no_growth_round_starts_after_the_deadline(robot, monkeypatch):
    """Trees that cannot meet grow for every round they are given (two sweeps each), and not at all once the
    deadline has passed: the first sweep returns before its first layer, and no round follows."""
    import time

    import camp_warp.camp.hand_rrt as hand_rrt

    calls = []
    real = hand_rrt._sweep
    monkeypatch.setattr(hand_rrt, "_sweep", lambda *a: calls.append(1) or real(*a))
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    check = batch_checker(robot, constructed_scene(robot, [], start, goal))
    layers = np.tile(HOME_ARM, (1, 4, 1))
    opts = dataclasses.replace(SMALL, n_layers=4, hand_rounds=6, hand_step=1e-3)
    for deadline, sweeps in ((time.perf_counter() + 3600, 12), (time.perf_counter() - 1.0, 1)):
        calls.clear()
        out = layered_hand_search(layers, np.zeros(1, int), start[None, 6:], goal[None, 6:], robot, check, opts,
                                  [np.random.default_rng(0)], deadline)
        assert out[0] is None and len(calls) == sweeps
