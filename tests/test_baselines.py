import collections
import dataclasses
import time

import numpy as np
import pytest

import camp_warp as cw
from conftest import cached_scene
from camp_warp.baselines import (
    BASELINES,
    BaselineOptions,
    astar,
    obstacle_sdf,
    plan_batch_p_then_a_then_h,
    plan_batch_rrt_connect,
    resample_polyline,
)
from camp_warp.baselines.search import SearchJob as _SearchJob
from camp_warp.baselines.search import _search
from camp_warp.workers import simplification_wall
from camp_warp.scenes.tasks import HOME_ARM, POSTURES
from camp_warp.types import Obstacle, Scene

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
T = 48
SMALL = cw.PlanOptions(n_guides=2, guide_iterations=2000, guide_processes=1, n_waypoints=T, fine_candidates=2)
SMALL_BASELINE = BaselineOptions(chomp_candidates=3, chomp_iterations=100, default_preshape="open")
N_CONTROL = 10


def control_scene(robot, seed: int) -> Scene:
    """The easy control: the arm swings about 1.1 rad sideways while the hand goes from relaxed to compact; a
    3 cm sphere sits 2 cm deep in the back of the palm at mid-swing, away from the fingers, so the straight joint
    line collides and a small detour of the arm clears it. Start and goal keep 6-10 cm from it."""
    rng = np.random.default_rng([seed, 77])
    start = np.r_[HOME_ARM, POSTURES["relaxed"]]
    goal = np.r_[HOME_ARM + np.array([rng.uniform(1.0, 1.3), rng.uniform(-0.1, 0.1), rng.uniform(-0.15, 0.0), 0, 0,
                                      0]), POSTURES["compact"]]
    fk = cw.forward_kinematics(robot, 0.5 * (start + goal), device="cpu")
    caps = np.flatnonzero(robot.capsule_body == robot.body_names.index("palm"))
    c = int(caps[len(caps) // 2])
    back = 0.5 * (fk["capsule_p0"][c] + fk["capsule_p1"][c])
    radius = 0.03
    centre = back + np.r_[rng.uniform(-0.01, 0.01, 2), robot.capsule_radius[c] + radius - 0.02]
    pebble = Obstacle("sphere", centre, IDENTITY, np.array([radius, 0, 0]), "pebble")
    return Scene("control", seed, robot, (pebble,), start, goal, start)


@pytest.fixture(scope="module")
def controls(robot):
    scenes = [control_scene(robot, s) for s in range(N_CONTROL)]
    s = np.linspace(0.0, 1.0, 200)[:, None]
    for sc in scenes:
        line = (1 - s) * sc.q_start + s * sc.q_goal
        d = cw.world_distance(sc, line, device="cpu").min(axis=1)
        # Free ends, a colliding straight line: returning the line would fail.
        assert d[0] > 0.05 and d[-1] > 0.05 and d.min() < -0.015
    return scenes


@pytest.fixture(scope="module")
def control_results(controls):
    return {m: f(controls, SMALL, "cpu", SMALL_BASELINE) for m, f in BASELINES.items()}


def _arc_fraction(arm):
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(arm, axis=0), axis=1))]
    return s / s[-1]


@pytest.mark.parametrize("method", list(BASELINES))
def test_baseline_solves_the_easy_control(method, controls, control_results):
    results = control_results[method]
    assert len(results) == N_CONTROL
    solved = sum(r.success for r in results)
    assert solved >= 0.9 * N_CONTROL, [r.failure for r in results]
    for sc, r in zip(controls, results):
        assert r.planning_time > 0 and r.stage_times["validation"] >= 0 and len(r.stage_times) >= 3
        if not r.success:
            assert r.trajectory is None and r.failure
            continue
        q = r.trajectory
        assert q.shape == (T, 22) and q.dtype == np.float64 and r.failure is None
        np.testing.assert_array_equal(q[0], sc.q_start)
        np.testing.assert_array_equal(q[-1], sc.q_goal)
        assert r.report.success and r.report.velocity_ok
        if method == "a_then_h":
            # The hand is linear from the start to the goal hand in the arm path's arc length.
            u = _arc_fraction(q[:, :6])[:, None]
            np.testing.assert_allclose(q[:, 6:], sc.q_start[6:] + u * (sc.q_goal[6:] - sc.q_start[6:]), atol=1e-9)
        if method == "p_then_a_then_h":
            # Hand to the preshape at the start arm, the arm with the preshape, the hand to the goal at the goal arm.
            pre = np.all(np.abs(q[:, 6:] - POSTURES["open"]) < 1e-9, axis=1)
            first, last = np.flatnonzero(pre)[[0, -1]]
            assert pre[first: last + 1].all() and 0 < first < last < T - 1
            np.testing.assert_array_equal(q[: first + 1, :6], np.tile(sc.q_start[:6], (first + 1, 1)))
            np.testing.assert_array_equal(q[last:, :6], np.tile(sc.q_goal[:6], (T - last, 1)))


@pytest.mark.parametrize("method", list(BASELINES))
def test_baseline_repeats_alone_and_in_a_batch(method, controls, control_results):
    """Random streams follow the seed and the scene only: two scenes planned alone repeat their batch results."""
    again = BASELINES[method]([controls[3], controls[7]], SMALL, "cpu", SMALL_BASELINE)
    for k, r in zip((3, 7), again):
        before = control_results[method][k]
        assert r.success == before.success
        if r.success:
            np.testing.assert_array_equal(r.trajectory, before.trajectory)


def test_rrt_connect_depends_on_the_seed(controls, control_results):
    other = plan_batch_rrt_connect([controls[0]], dataclasses.replace(SMALL, seed=1), "cpu")[0]
    assert other.success and control_results["rrt_connect"][0].success
    assert not np.array_equal(other.trajectory, control_results["rrt_connect"][0].trajectory)


def test_rrt_connect_in_worker_processes(controls, control_results):
    """Two worker processes give the serial run's trajectories (the lowest-numbered instance with a path wins);
    with time limits, the first instance to find a path stops the others."""
    par = plan_batch_rrt_connect(controls[:2], dataclasses.replace(SMALL, guide_processes=2), "cpu")
    for r, before in zip(par, control_results["rrt_connect"][:2]):
        assert r.success and before.success
        np.testing.assert_array_equal(r.trajectory, before.trajectory)
    timed = plan_batch_rrt_connect(controls[:2], dataclasses.replace(SMALL, guide_processes=2, guide_iterations=None,
                                                                      n_guides=4), "cpu",
                                   BaselineOptions(rrt_time_limit=20.0))
    assert all(r.success for r in timed)
    assert timed[0].stage_times["rrt"] < 20.0
    # The shared flags reach the workers: once one instance has a path the others stop, so few of the four find
    # one (each alone would, within seconds, on these easy scenes).
    assert all(r.counts["n_found"] < 4 for r in timed), [r.counts for r in timed]


def test_rrt_instance_stops_once_another_has_a_path(controls):
    """The shared solved-flags end an instance: in time-limited runs once any other instance of its search has a
    path, in iteration-limited runs only once a lower-numbered one has."""
    hard = cached_scene("ball_in_box_pregrasp", 0)
    job = _SearchJob(hard, None, 1, 60.0, None, 1.0, 0.002, 0.004, False, 1, (0, 3), True, np.inf)
    for flags, first_wins in (([0, 0, 1], True), ([1, 0, 0], False)):
        t0 = time.perf_counter()
        out = _search(dataclasses.replace(job, first_wins=first_wins), flags)
        assert out.path is None and time.perf_counter() - t0 < 10.0
    easy = dataclasses.replace(job, scene=controls[0], iterations=2000)
    assert _search(dataclasses.replace(easy, first_wins=False), [0, 0, 1]).path is not None
    assert _search(dataclasses.replace(easy, first_wins=True), [0, 0, 1]).path is None


def test_a_search_ends_at_its_wall_time_limit_however_many_instances_share_a_core():
    """Four instances in one process, one after another: the search's 1 s limit runs from its first instance's
    start, so the later instances get what is left of it, not 1 s each."""
    hard = cached_scene("ball_in_box_pregrasp", 0)
    timed = dataclasses.replace(SMALL, n_guides=4, guide_iterations=None)
    t0 = time.perf_counter()
    r = plan_batch_rrt_connect([hard], timed, "cpu", BaselineOptions(rrt_time_limit=1.0))[0]
    assert not r.success and "within 1 s" in r.failure
    assert time.perf_counter() - t0 < 3.0 and r.planning_time < 2.0


def test_the_call_time_limit_fails_every_scene(controls):
    """Once PlanOptions.time_limit has passed, every scene of the call fails with a time-limit failure, as in
    CAMP, also where the method found a trajectory after it."""
    late = dataclasses.replace(SMALL, time_limit=0.01)
    for method in ("chomp", "astar_chomp", "a_then_h"):
        for r in BASELINES[method](controls[:2], late, "cpu", SMALL_BASELINE):
            assert not r.success and r.trajectory is None
            assert r.failure.startswith("time limit: 0.01 s passed during"), (method, r.failure)
    hard = cached_scene("ball_in_box_pregrasp", 0)
    timed = dataclasses.replace(SMALL, n_guides=2, guide_iterations=None, time_limit=0.5)
    r = plan_batch_rrt_connect([hard], timed, "cpu")[0]   # rrt_time_limit 50 s: the call's limit ends it
    assert r.failure.startswith("time limit: 0.5 s passed during the RRT-Connect searches"), r.failure
    assert r.planning_time < 2.0


def test_simplification_is_left_out_of_the_planning_time():
    """P.T. excludes path simplification (the paper's definition): of a pool stage, the simplifications of the
    worker that ended last; in one process, every simplification."""
    Outcome = collections.namedtuple("Outcome", "worker ended simplify_time")
    pool = [Outcome(1, 5.0, 0.5), Outcome(2, 7.0, 0.25), Outcome(1, 6.0, 1.0), Outcome(2, 3.0, 2.0), None]
    assert simplification_wall(pool) == 2.25 and simplification_wall([]) == 0.0
    # One process: the planning time is the stage's wall time less every instance's simplification.
    scene = cached_scene("wall_traversal", 0)
    t0 = time.perf_counter()
    r = plan_batch_rrt_connect([scene], dataclasses.replace(SMALL, n_guides=2), "cpu")[0]
    wall = time.perf_counter() - t0
    assert r.success and r.stage_times["rrt_simplify_wall"] >= r.stage_times["rrt_simplify"] > 0
    assert r.planning_time <= wall - r.stage_times["validation"] - r.stage_times["rrt_simplify_wall"]


def test_resample_polyline_keeps_vertices_and_a_uniform_velocity_ratio():
    rng = np.random.default_rng(0)
    v = np.cumsum(rng.uniform(-0.5, 0.5, (6, 4)), axis=0)
    limit = np.array([1.0, 2.0, 1.0, 4.0])
    q = resample_polyline(v, 40, limit)
    assert q.shape == (40, 4)
    np.testing.assert_array_equal(q[0], v[0])
    np.testing.assert_array_equal(q[-1], v[-1])
    for x in v:   # every vertex is a waypoint: the trajectory is the polyline
        assert np.min(np.abs(q - x).max(axis=1)) < 1e-12
    # Each step's duration at the velocity limits is nearly the same (whole intervals per segment: up to 14 %
    # apart here; 68 % if the limits were ignored, 51 % with as many intervals on every segment).
    ratio = (np.abs(np.diff(q, axis=0)) / limit).max(axis=1)
    assert ratio.max() < 1.2 * ratio.min()
    # More vertices than waypoints: samples on the polyline, equally spaced in its duration at the limits.
    v = np.cumsum(rng.uniform(0.1, 0.5, (60, 4)), axis=0)            # increasing in every joint
    dense = resample_polyline(v, 20, limit)
    assert dense.shape == (20, 4)
    np.testing.assert_array_equal(dense[[0, -1]], v[[0, -1]])
    s = np.r_[0.0, np.cumsum(np.max(np.diff(v, axis=0) / limit, axis=1))]   # duration from the start
    at = np.interp(dense[:, 0], v[:, 0], s)                                  # where each waypoint lies along it
    for j in range(1, 4):                                                    # on the polyline in every joint
        np.testing.assert_allclose(dense[:, j], np.interp(at, s, v[:, j]), atol=1e-12)
    np.testing.assert_allclose(np.diff(at), s[-1] / 19, rtol=1e-9)


def test_obstacle_sdf_matches_closed_forms():
    turn = np.array([np.cos(np.pi / 8), 0.0, 0.0, np.sin(np.pi / 8)])   # 45 degrees about z
    box = Obstacle("box", np.array([1.0, 0.0, 0.0]), turn, np.array([0.1, 0.2, 0.3]))
    ball = Obstacle("sphere", np.array([0.0, 1.0, 0.0]), IDENTITY, np.array([0.2, 0, 0]))
    rod = Obstacle("capsule", np.zeros(3), IDENTITY, np.array([0.05, 0.3, 0]))
    can = Obstacle("cylinder", np.array([0.0, 0.0, 2.0]), IDENTITY, np.array([0.1, 0.2, 0]))
    d = np.array([1 / np.sqrt(2), 1 / np.sqrt(2), 0.0])
    cases = [(box, np.array([1.0, 0.0, 0.0]) + 0.5 * d, 0.4), (box, np.array([1.0, 0.0, 0.0]), -0.1),
             (ball, np.array([0.0, 1.5, 0.0]), 0.3), (rod, np.array([0.2, 0.0, 0.5]), np.hypot(0.2, 0.2) - 0.05),
             (can, np.array([0.3, 0.0, 2.1]), 0.2), (can, np.array([0.0, 0.0, 2.5]), 0.3)]
    for o, p, expected in cases:
        np.testing.assert_allclose(obstacle_sdf([o], p[None])[0], expected, atol=1e-9)
    both = obstacle_sdf([box, ball], np.array([[0.0, 1.5, 0.0]]))
    np.testing.assert_allclose(both, [0.3], atol=1e-9)


def test_astar_goes_around_a_wall_and_reports_no_path():
    free = np.ones((9, 9, 1), bool)
    free[4, :7] = False                               # a wall with a gap at y = 7, 8
    path = astar(free, (0, 0, 0), (8, 0, 0))
    assert path[0] == (0, 0, 0) and path[-1] == (8, 0, 0)
    assert all(free[c] for c in path) and max(c[1] for c in path) >= 7
    steps = np.abs(np.diff(np.array(path), axis=0))
    assert steps.max() <= 1
    free[4, 7:] = False
    assert astar(free, (0, 0, 0), (8, 0, 0)) is None


def test_bad_baseline_inputs_raise(robot, controls):
    sc = controls[0]
    with pytest.raises(cw.CampError, match="at least one scene"):
        BASELINES["chomp"]([], SMALL, "cpu")
    blocked = dataclasses.replace(sc, obstacles=(Obstacle("sphere", cw.site_positions(robot, sc.q_start,
                                  ["palm_center"], device="cpu")[0], IDENTITY, np.array([0.02, 0, 0])),))
    for method in BASELINES:
        with pytest.raises(cw.CampError, match="start is in collision"):
            BASELINES[method]([blocked], SMALL, "cpu")
    with pytest.raises(cw.CampError, match="chomp_candidates"):
        BASELINES["chomp"]([sc], SMALL, "cpu", BaselineOptions(chomp_candidates=0))
    with pytest.raises(cw.CampError, match="unknown preshape postures.*fist"):
        plan_batch_p_then_a_then_h([sc], SMALL, "cpu", BaselineOptions(default_preshape="fist"))
    # preshapes is task -> posture, as a dict or as pairs; either gives the same options.
    as_dict = BaselineOptions(preshapes={"wall_traversal": "flat", "custom": "open"})
    assert as_dict.preshapes == (("wall_traversal", "flat"), ("custom", "open"))
    assert as_dict.preshape("wall_traversal") == "flat" and as_dict.preshape("other") == "compact"
    with pytest.raises(cw.InputError, match="preshapes maps task names to posture names"):
        BaselineOptions(preshapes=("wall_traversal", "flat"))
    with pytest.raises(cw.CampError, match="unknown preshape postures.*'fist'"):
        BaselineOptions(preshapes={"wall_traversal": "fist"})
    with pytest.raises(cw.CampError, match="rrt_time_limit"):
        plan_batch_rrt_connect([sc], SMALL, "cpu", BaselineOptions(rrt_time_limit=0.0))
    with pytest.raises(cw.InputError, match="check_margin must be a finite number >= 0, got nan"):
        BaselineOptions(check_margin=float("nan"))
    with pytest.raises(cw.InputError, match="chomp_iterations must be an integer >= 0, got 2.5"):
        BaselineOptions(chomp_iterations=2.5)
    assert set(BASELINES) == {"rrt_connect", "a_then_h", "p_then_a_then_h", "chomp", "astar_chomp"}


def test_p_then_a_then_h_reports_a_preshape_that_collides_at_the_goal(robot, controls):
    """A preshape that collides at the goal arm fails before any search, and says so."""
    sc = controls[0]
    palm, tip = cw.site_positions(robot, np.r_[sc.q_goal[:6], POSTURES["flat"]], ["palm_center", "index_tip"],
                                  device="cpu")
    post = Obstacle("sphere", tip + 0.01 * (tip - palm) / np.linalg.norm(tip - palm), IDENTITY,
                    np.array([0.012, 0, 0]))
    assert cw.world_distance(dataclasses.replace(sc, obstacles=(post,)), sc.q_goal, device="cpu").min() > 0
    options = BaselineOptions(default_preshape="flat")
    r = plan_batch_p_then_a_then_h([dataclasses.replace(sc, obstacles=(post,))], SMALL, "cpu", options)[0]
    assert not r.success and r.failure == "arm planning: the goal arm with the 'flat' preshape is in collision"
    assert r.counts["n_instances"] == 0


@pytest.mark.parametrize("method", ["a_then_h", "chomp"])
def test_plan_dispatches_to_the_baseline(method, controls, control_results):
    """``cw.plan(..., method=...)`` is the baseline itself: the same trajectory as calling it directly."""
    got = cw.plan(controls[0], SMALL, method=method, device="cpu", baseline=SMALL_BASELINE)
    want = control_results[method][0]
    assert got.success == want.success
    np.testing.assert_array_equal(got.trajectory, want.trajectory)


def test_baselines_take_fewer_waypoints_than_camps_basis_has_functions(controls):
    """The basis sizes are CAMP's: a baseline plans 20 waypoints with the default 30 and 20 basis functions."""
    options = dataclasses.replace(SMALL, n_waypoints=20)
    r = cw.plan(controls[0], options, method="chomp", device="cpu", baseline=SMALL_BASELINE)
    assert r.success and r.trajectory.shape == (20, controls[0].robot.n)
    with pytest.raises(cw.InputError, match="arm_basis \\(30\\) is more basis functions"):
        cw.plan(controls[0], options, device="cpu")
