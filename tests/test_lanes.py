"""Planning lanes (camp_warp/lanes.py): kept processes that plan shards of a batch on one device at once."""

import dataclasses
import os

import numpy as np
import pytest

import camp_warp as cw
from camp_warp import lanes

SMALL = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=1, hand_rounds=10, coarse_iterations=40,
                       fine_iterations=60, n_waypoints=100)


@pytest.fixture(scope="module")
def scenes(robot):
    return [cw.make_scene(t, s, robot=robot) for t, s in
            (("wall_traversal", 12), ("ball_in_box_pregrasp", 3), ("wall_traversal", 11))]


def _same(one, other):
    assert any(r.success for r in one)
    for a, b in zip(one, other):
        assert a.success == b.success and a.failure == b.failure and a.counts == b.counts
        if a.success:
            np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_lanes_plan_what_one_process_plans_and_are_kept(scenes):
    try:
        cw.warm_up("cpu", SMALL, n_scenes=3, lanes=2)
        kept = [lane.proc.pid for lane in lanes.lanes("cpu", 2)]
        one = cw.plan_batch(scenes, SMALL, device="cpu")
        two = cw.plan_batch(scenes, SMALL, device="cpu", lanes=2)
        _same(one, two)
        assert [r.device for r in two] == ["cpu"] * 3
        # The same processes plan the next call, with their Warp and pools already loaded.
        again = cw.plan_batch(scenes[::-1], SMALL, device="cpu", lanes=2)
        assert [lane.proc.pid for lane in lanes.lanes("cpu", 2)] == kept
        _same(one[::-1], again)
    finally:
        lanes.shutdown()
    assert not lanes._LANES


def test_a_dead_lane_fails_its_own_scenes_and_is_started_again(scenes):
    try:
        cw.warm_up("cpu", SMALL, n_scenes=2, lanes=2)
        first, second = lanes.lanes("cpu", 2)
        second.proc.kill()
        second.proc.join()
        # The killed lane is replaced before the call: the call plans every scene.
        out = cw.plan_batch(scenes[:2], SMALL, device="cpu", lanes=2)
        assert all(r.failure is None or "lane" not in r.failure for r in out)
        kept = lanes.lanes("cpu", 2)
        assert kept[0] is first and kept[1] is not second and kept[1].alive()
        # A lane that has died by the time it is sent its shard fails that shard only.
        kept[1].proc.kill()
        kept[1].proc.join()
        outcomes = lanes._exchange(kept, [("plan", "cpu", [scenes[1]], SMALL, "camp", None)] * 2)
        assert outcomes[0][1] is None and outcomes[0][0][0].success
        assert outcomes[1] == (None, f"the lane process died (exit code {kept[1].proc.exitcode})")
    finally:
        lanes.shutdown()


def test_lane_arguments_are_checked(scenes):
    with pytest.raises(cw.InputError, match="lanes"):
        cw.plan_batch(scenes, SMALL, device="cpu", lanes=0)
    with pytest.raises(cw.InputError, match="lanes plan on one device"):
        cw.plan_batch(scenes, SMALL, devices=["cpu", "cpu"], lanes=2)
    assert not lanes._LANES


def test_lanes_share_the_hosts_cores_among_their_guide_searches():
    cores = os.cpu_count() or 1
    auto = lanes.lane_options(dataclasses.replace(SMALL, guide_processes=None), 4)
    assert auto.guide_processes == max(2, cores // 4)
    assert lanes.lane_options(SMALL, 4) == SMALL   # a set value is kept


def test_cuda_batches_plan_from_lanes_by_default_and_the_cpu_in_one_process():
    cores = os.cpu_count() or 1
    assert lanes.auto_lanes("cpu", 1000) == 1
    assert lanes.auto_lanes("cuda:0", 1) == 1
    assert lanes.auto_lanes("cuda:0", 1000) == max(1, min(lanes.CUDA_LANES, cores // 4))
    assert lanes.auto_lanes("cuda:0", 2 * lanes.SCENES_PER_LANE) == max(1, min(2, cores // 4))
