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
