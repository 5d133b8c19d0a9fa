"""The arm guides (camp_warp/camp/guides.py): valid, reproducible, tight ends left along the fingers."""

import dataclasses

import numpy as np
import pytest
from conftest import SMALL, cached_scene

import camp_warp as cw
from camp_warp.collision import kinematics_numpy, site_positions, world_distance
from camp_warp.camp.guides import arm_checker, APPROACH_ROOM, approach_path, finger_axis, guide_margins, plan_guides
from camp_warp.camp.layering import layer_path


def test_guides_are_valid_and_reproducible():
    sc = cached_scene("ball_in_box_pregrasp", 1)
    a = plan_guides([sc], SMALL)[0]
    b = plan_guides([sc], SMALL)[0]
    assert any(g.path is not None for g in a)
    check = arm_checker(sc, sc.q_start[6:])
    for g, h in zip(a, b):
        # Its planner iterations, counted, repeat too, within the iteration limit (one check more: the last); none
        # where the straight edge between its ends was free (guide_direct).
        assert g.iterations == h.iterations and 0 <= g.iterations <= SMALL.guide_iterations + 1
        if g.path is None:
            continue
        np.testing.assert_array_equal(g.path, h.path)
        np.testing.assert_allclose(g.path[0], sc.q_start[:6])
        np.testing.assert_allclose(g.path[-1], sc.q_goal[:6])
        dense = layer_path(g.path, 200)
        assert check.free(dense).all()
        layers = layer_path(g.path, 20)
        chords = np.linalg.norm(np.diff(layers, axis=0), axis=1)
        length = np.linalg.norm(np.diff(g.path, axis=0), axis=1).sum()
        # Layers are equally spaced along the path: chords never exceed the spacing (shorter only at corners).
        assert layers.shape == (20, 6) and np.all(chords <= length / 19 + 1e-9) and chords.sum() > 0.9 * length


def test_a_free_straight_edge_is_the_guide_that_ompl_simplifies_to():
    # Ball-in-box: the retreats' far ends see each other. RRT-Connect finds a path of many states there, and OMPL's
    # simplification cuts it down to that straight edge: guide_direct gives the same guides without searching.
    sc = cached_scene("ball_in_box_pregrasp", 1)
    options = dataclasses.replace(SMALL, n_guides=6, guide_processes=1)
    direct = plan_guides([sc], options)[0]
    searched = plan_guides([sc], dataclasses.replace(options, guide_direct=False))[0]
    assert all(g.iterations == 0 for g in direct) and all(g.iterations > 0 for g in searched)
    for g, h in zip(direct, searched):
        np.testing.assert_array_equal(g.path, h.path)
    # Where the straight edge is blocked, the search runs.
    sc = cached_scene("wall_traversal", 0)
    blocked = plan_guides([sc], options)[0]
    assert any(g.iterations > 0 and g.path is not None for g in blocked)


@pytest.mark.parametrize("processes", [1, 2])
def test_a_scene_whose_scouts_find_no_arm_path_runs_no_other_search(processes):
    # Wall traversal seed 61 has no arm path (none found in 225,000 iterations at margin 0).
    hopeless = cw.make_scene("wall_traversal", 61)
    options = dataclasses.replace(SMALL, n_guides=5, guide_iterations=300, guide_processes=processes,
                                  guide_scouts=2)
    scouted = plan_guides([hopeless], options)[0]
    assert all(g.path is None for g in scouted)
    # The scouts: the two smallest margins, the last two searches.
    assert all(g.iterations > 0 for g in scouted[-2:]) and all(g.iterations == 0 for g in scouted[:-2])
    unscouted = plan_guides([hopeless], dataclasses.replace(options, guide_scouts=0))[0]
    assert all(g.path is None and g.iterations > 0 for g in unscouted)
    # Where the scout finds a path, every search runs, and gives the guide it gives without a scout.
    sc = cached_scene("wall_traversal", 0)
    both = plan_guides([hopeless, sc], options)
    alone = plan_guides([sc], dataclasses.replace(options, guide_scouts=0))[0]
    assert [g.iterations for g in both[0]] == [g.iterations for g in scouted]
    assert sum(g.path is not None for g in alone) >= 2
    for g, h in zip(both[1], alone):
        assert g.iterations == h.iterations
        assert (g.path is None) == (h.path is None)
        if g.path is not None:
            np.testing.assert_array_equal(g.path, h.path)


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
    check = arm_checker(sc, sc.q_start[6:], margin=0.002)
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
    assert check.free(dense).all()
    # The guides end with that retreat, reversed, and the guide margins run from guide_margin down to zero.
    g = plan_guides([sc], dataclasses.replace(SMALL, n_guides=1, guide_margin=0.002))[0][0]
    np.testing.assert_allclose(g.path[-len(path):], path[::-1])
    np.testing.assert_allclose(guide_margins(cw.PlanOptions(n_guides=3, guide_margin=0.004)), [0.004, 0.002, 0.0])


def test_retreat_ik_matches_the_warp_kinematics_ik():
    """The straight retreats' IK (MuJoCo's float64 kinematics, one configuration at a time) against the batched IK
    on the Warp FK kernels (``solve_ik``, float32 kinematics) stepped the same way: the same steps, to float32
    precision, on the tight goals of two tasks."""
    from camp_warp.camp.guides import APPROACH_STEP, RETREAT_ITERATIONS, retreat_lines
    from camp_warp.ik import AxisTarget, PointTarget, solve_ik

    robot = cached_scene("narrow_passage_traversal", 0).robot
    na = robot.n_arm
    active = np.r_[np.ones(na, bool), np.zeros(robot.n_hand, bool)]
    palm, local = robot.sites[robot.palm_site]
    for task in ("narrow_passage_traversal", "display_button_press"):
        sc = cached_scene(task, 0)
        line = retreat_lines([(sc, sc.q_goal)])[0]
        assert len(line) > 10
        kin = kinematics_numpy(robot, sc.q_goal[None], "cpu")
        rot = kin["xmat"][0, palm]
        p0, axis = kin["xpos"][0, palm] + rot @ local, rot @ finger_axis(robot)
        keep = [AxisTarget(robot.body_names[palm], np.eye(3)[k], rot[:, k], weight=1.0) for k in (0, 2)]
        q = sc.q_goal.copy()
        for i in range(1, len(line)):
            target = PointTarget(robot.palm_site, p0 - i * APPROACH_STEP * axis)
            q = solve_ik(robot, q[None], [target], keep, active=active, iterations=RETREAT_ITERATIONS).q[0]
            np.testing.assert_allclose(line[i], q[:na], atol=2e-5, err_msg=f"{task} step {i}")


def test_guide_enough_stops_a_scenes_searches_once_enough_have_found_a_path():
    """In one process the searches after the guide_enough-th success are skipped (the same first paths as without
    the rule; the scouts, the searches of the smallest margins, come first); over worker processes none starts once its
    scene has enough, so of 16 quick searches of an easy scene most are skipped."""
    sc = cached_scene("wall_traversal", 10)
    base = dataclasses.replace(SMALL, n_guides=6, guide_processes=1)
    every = plan_guides([sc], base)[0]
    assert sum(g.path is not None for g in every) >= 3
    some = plan_guides([sc], dataclasses.replace(base, guide_enough=2))[0]
    first = sorted([k for k in [4, 5, 0, 1, 2, 3] if every[k].path is not None][:2])
    assert [k for k, g in enumerate(some) if g.path is not None] == first
    for k in first:
        np.testing.assert_array_equal(some[k].path, every[k].path)
    pooled = plan_guides([sc, sc], dataclasses.replace(base, n_guides=16, guide_enough=1, guide_processes=2))
    for guides in pooled:
        found = sum(g.path is not None for g in guides)
        assert 1 <= found <= 8, found


def test_guide_budget_ends_each_search_after_that_many_iterations():
    """A counted limit besides the time limit: the searches that need more iterations end without a path, the
    others find the same path as without the budget."""
    sc = cached_scene("wall_traversal", 10)
    free = dataclasses.replace(SMALL, guide_iterations=None, n_guides=3, guide_scouts=0)   # each search its own
    wide = plan_guides([sc], dataclasses.replace(free, guide_budget=3000))[0]
    tight = plan_guides([sc], dataclasses.replace(free, guide_budget=3))[0]
    assert all(g.path is not None for g in wide) and max(g.iterations for g in wide) > 4
    for w, t in zip(wide, tight):
        assert t.iterations <= 4 and t.solve_time < free.guide_time_limit
        if w.iterations <= 3:
            np.testing.assert_array_equal(t.path, w.path)
        else:
            assert t.path is None
    assert sum(t.path is None for t in tight) >= 1
