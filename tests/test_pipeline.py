"""CAMP end to end (camp_warp/camp/pipeline.py): exact check, batches, launches, limits, failures."""

import dataclasses
import time

import numpy as np
from conftest import SMALL, cached_scene

import camp_warp as cw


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


def test_a_batch_in_chunks_plans_as_one_chunk():
    """Chunks of one scene (the second chunk's guides searched in the worker processes while the first chunk's
    later stages run) give each scene the result of the batch in one chunk; the stage times are the call's."""
    scenes = [cached_scene("wall_traversal", s) for s in (11, 12)]
    whole = cw.plan_batch(scenes, SMALL, device="cpu")
    events = []
    chunked = cw.plan_batch(scenes, dataclasses.replace(SMALL, chunk_scenes=1, guide_processes=2), device="cpu",
                            progress=lambda *e: events.append(e))
    for a, b in zip(whole, chunked):
        assert a.success and b.success, (a.failure, b.failure)
        assert a.counts == b.counts
        np.testing.assert_allclose(a.trajectory, b.trajectory, atol=1e-6)
    assert chunked[0].stage_times == chunked[1].stage_times and "guides_waited" in chunked[0].stage_times
    assert 0 < chunked[0].planning_time < chunked[1].planning_time
    steps = [e[1] for e in events]
    assert steps == sorted(steps) and events[-1][:3] == ("done", 2 * len(cw.progress.CAMP_STAGES),
                                                         2 * len(cw.progress.CAMP_STAGES))
    assert [e[0] for e in events].count("validation") == 2


def test_no_chunk_starts_after_the_time_limit():
    """A limit that passes during the first chunk's guides (wall traversal seed 61 has no arm path: its searches
    run until they are stopped): that chunk stops there, and the later chunks start nothing (their guides are not
    searched ahead either); every scene names the limit."""
    scenes = [cached_scene("wall_traversal", s) for s in (61, 11, 12)]
    options = dataclasses.replace(SMALL, chunk_scenes=1, guide_processes=2, guide_iterations=None,
                                  guide_budget=None, guide_time_limit=30.0, time_limit=1.0)
    t0 = time.perf_counter()
    results = cw.plan_batch(scenes, options, device="cpu")
    wall = time.perf_counter() - t0
    assert all(not r.success and r.failure.startswith("time limit") for r in results), [r.failure for r in results]
    assert wall <= 1.0 * 1.1 + 2.5, wall
    assert results[1].stage_times == results[0].stage_times and "hand_search" not in results[0].stage_times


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
    assert res.counts["n_guides_found"] == 0            # the searches ended at the limit, before any path


def test_candidates_that_all_diverge_are_named_as_such():
    """A learning rate that sends every candidate to NaN: the failure says so, not that the exact check failed."""
    sc = cached_scene("wall_traversal", 10)
    res = cw.plan(sc, dataclasses.replace(SMALL, learning_rate=1e30), device="cpu")
    assert not res.success and res.counts["n_dropped_invalid"] == res.counts["n_candidates"] > 0
    assert res.failure.startswith(f"optimisation: all {res.counts['n_candidates']} candidates became NaN or infinite")


def test_waypoints_held_at_a_float32_joint_limit_pass_the_exact_check(robot):
    # The optimiser clamps waypoints to float32 copies of the limits, some of which round outward: a waypoint held
    # there would fail the exact check by a few 1e-9 rad unless the planner clips it to the exact limits.
    from camp_warp.camp.pipeline import pinned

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


class _NoEdge:
    """The guides' checker with every edge blocked (single states stay free): no search can connect."""

    def __init__(self, checker):
        self.checker = checker

    def clearance(self, q):
        return self.checker.clearance(q)

    def free(self, q):
        q = np.atleast_2d(q)
        return self.checker.free(q) if len(q) == 1 else np.zeros(len(q), bool)

    def all_free(self, q):
        return bool(self.free(q).all())


def test_the_time_limit_binds_inside_the_arm_guides(monkeypatch):
    """Searches that cannot connect end at the call's time limit, not at their own 60 s: the plan returns within
    limit x 1.1 + 2.5 s (2 cores, pytest), failing in the guides by name."""
    import camp_warp.camp.guides as guides

    real = guides.arm_checker
    monkeypatch.setattr(guides, "arm_checker", lambda *a, **k: _NoEdge(real(*a, **k)))
    options = dataclasses.replace(SMALL, guide_iterations=None, guide_budget=None, guide_time_limit=60.0,
                                  time_limit=3.0)
    scene = cached_scene("wall_traversal", 10)
    cw.warm_up("cpu", options)
    t0 = time.perf_counter()
    result = cw.plan(scene, options, device="cpu")
    took = time.perf_counter() - t0
    assert took <= 3.0 * 1.1 + 2.5, took
    assert not result.success and result.failure.startswith("time limit: 3 s passed during the arm guides")
    assert result.counts["n_guides_found"] == 0


STAGE_ORDER = ("guides", "guides_simplify", "layering", "hand_search", "arm_relaxation", "shortcut", "encode",
               "coarse", "fine", "validation")


def _cut_inside(stage: str, name: str, options, patch=None):
    """Plans wall traversal seed 10 with ``options`` under a time limit that the stages before ``stage`` leave room
    for (twice what they took in a plan without the limit, plus 2 s): the plan fails on the limit, naming
    ``name``, within limit x 1.1 + 2.5 s (2 cores, pytest), with no later stage run."""
    scene = cached_scene("wall_traversal", 10)
    cw.warm_up("cpu", options)
    free = cw.plan(scene, SMALL, device="cpu")
    before = sum(free.stage_times.get(s, 0.0) for s in STAGE_ORDER[: STAGE_ORDER.index(stage)])
    limit = round(2 * before + 2.0, 1)
    if patch is not None:     # what slows the stage down comes after the plan that measured the stages before it
        patch()
    t0 = time.perf_counter()
    result = cw.plan(scene, dataclasses.replace(options, time_limit=limit), device="cpu")
    took = time.perf_counter() - t0
    assert took <= limit * 1.1 + 2.5, (took, limit)
    assert not result.success and result.trajectory is None
    assert result.failure.startswith(f"time limit: {limit:g} s passed during {name}"), result.failure
    later = STAGE_ORDER[STAGE_ORDER.index(stage) + 1:]
    assert not any(s in result.stage_times for s in later if s != "guides_simplify"), result.stage_times
    return result


def test_the_time_limit_binds_inside_the_hand_search(monkeypatch):
    """Trees that never join (their connection step is skipped) and rounds without end: the limit ends the search
    between two layers of a sweep."""
    import camp_warp.camp.hand_rrt as hand_rrt

    _cut_inside("hand_search", "the hand search", dataclasses.replace(SMALL, hand_rounds=10**6),
                lambda: monkeypatch.setattr(hand_rrt, "_connect", lambda *args: None))


def test_the_time_limit_binds_inside_the_arm_relaxation(monkeypatch):
    """Every window blocked and each stage of the local search slowed to 0.3 s (a round of it takes over 10 s): the
    limit ends the relaxation between two stages."""
    import camp_warp.camp.arm_relaxation as relaxation

    real_checks, real_samples = relaxation._node_checks, relaxation._stage_samples
    calls = []

    def blocked(paths, scene_of, live, checker):
        calls.append(1)
        gaps = real_checks(paths, scene_of, live, checker)
        return [np.zeros_like(g) for g in gaps] if len(calls) == 1 else gaps

    def slow(*args):
        time.sleep(0.3)
        return real_samples(*args)

    def patch():
        monkeypatch.setattr(relaxation, "_node_checks", blocked)
        monkeypatch.setattr(relaxation, "_stage_samples", slow)

    _cut_inside("arm_relaxation", "the arm relaxation", SMALL, patch)


def test_the_time_limit_binds_inside_the_coarse_optimisation():
    """10^6 coarse iterations: the clock, read every 25 iterations, ends the stage."""
    _cut_inside("coarse", "the coarse optimisation", dataclasses.replace(SMALL, coarse_iterations=10**6))


def test_the_time_limit_binds_inside_the_fine_optimisation():
    _cut_inside("fine", "the fine optimisation", dataclasses.replace(SMALL, fine_iterations=10**6))


def test_workers_are_idle_within_a_second_of_a_plan_cut_by_its_time_limit():
    """The searches of a scene whose guides cannot connect (wall traversal seed 61: no path in 60 s) run in the
    worker processes; the plan returns at its time limit, and within 1 s both workers take new jobs."""
    from camp_warp import workers

    options = dataclasses.replace(SMALL, guide_iterations=None, guide_budget=None, guide_time_limit=60.0,
                                  guide_processes=2, time_limit=3.0)
    scene = cached_scene("wall_traversal", 61)
    cw.warm_up("cpu", options)
    t0 = time.perf_counter()
    result = cw.plan(scene, options, device="cpu")
    assert time.perf_counter() - t0 <= 3.0 * 1.1 + 2.5
    assert not result.success and result.failure.startswith("time limit: 3 s passed during the arm guides")
    # Two jobs that each hold their worker for a second: both workers take one only if both are free by then.
    t1 = time.perf_counter()
    pids = workers.run(2, workers._ready, [time.time() + 1.0] * 2)
    assert len(set(pids)) == 2 and time.perf_counter() - t1 <= 2.0


def test_a_check_cut_short_by_the_time_limit_is_never_a_success(monkeypatch):
    from camp_warp.validation import CutShort

    def cut(*args, **kwargs):
        raise CutShort("the exact check stopped at its deadline after 0 of 10 configurations")

    monkeypatch.setattr("camp_warp.camp.pipeline.validate_batch", cut)
    result = cw.plan(cached_scene("wall_traversal", 10), SMALL, device="cpu")
    assert not result.success and result.trajectory is None
    assert result.failure == "time limit: the exact check was cut short"
    assert "validation" in result.stage_times
