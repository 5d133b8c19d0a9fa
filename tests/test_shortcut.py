"""Hand shortcuts (camp_warp/camp/shortcut.py)."""

import dataclasses

import numpy as np
from conftest import IDENTITY, SMALL, batch_checker, constructed_scene

import camp_warp as cw
from camp_warp.camp.arm_relaxation import relax_and_assemble
from camp_warp.camp.hand_rrt import layered_hand_search
from camp_warp.camp.shortcut import shortcut_hands
from camp_warp.scenes.tasks import HOME_ARM, POSTURES
from camp_warp.types import Obstacle


def test_hand_shortcuts_straighten_the_hand_and_stay_free(robot):
    """A complete candidate from the hand search around a pebble (the straight hand path hits it) comes out of
    the shortcuts with a shorter hand path that is still free at every node and midpoint."""
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM, POSTURES["flat"]]
    tip = cw.site_positions(robot, 0.5 * (start + goal), ["index_tip"], device="cpu")[0]
    pebble = Obstacle("sphere", tip, IDENTITY, np.array([0.008, 0, 0]), "pebble")
    sc = constructed_scene(robot, [pebble], start, goal)
    check = batch_checker(robot, sc)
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
