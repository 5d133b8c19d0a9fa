"""plan_batch over several devices: the sharding, result order and failure isolation, dry-run on CPU workers."""

import numpy as np
import pytest
import warp as wp

import camp_warp as cw
from camp_warp.multi_device import collect, resolve_devices, shards
from camp_warp.types import PlanResult

SMALL = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=1, hand_rounds=10, coarse_iterations=40,
                       fine_iterations=60, n_waypoints=100)


@pytest.mark.parametrize("n_scenes, n_devices", [(10, 3), (4, 4), (2, 4), (7, 1), (0, 2), (100, 8)])
def test_shards_are_contiguous_balanced_and_cover_every_scene(n_scenes, n_devices):
    parts = shards(n_scenes, n_devices)
    assert [i for p in parts for i in p] == list(range(n_scenes))
    assert len(parts) == min(n_scenes, n_devices)
    sizes = [len(p) for p in parts]
    assert all(sizes) and (not sizes or max(sizes) - min(sizes) <= 1)
    assert sizes == sorted(sizes, reverse=True)


def test_device_lists():
    wp.init()
    cuda = [str(d) for d in wp.get_cuda_devices()]
    assert resolve_devices("all") == (cuda or ["cpu"])
    assert resolve_devices(["cpu", "cpu"]) == ["cpu", "cpu"]
    assert resolve_devices("cpu") == ["cpu"]
    with pytest.raises(cw.InputError, match="empty"):
        resolve_devices([])
    with pytest.raises(cw.InputError, match="got None among them"):
        resolve_devices(["cpu", None])
    with pytest.raises(cw.DeviceError, match="unknown device"):
        resolve_devices(["cpu", "cuda:7"])
    with pytest.raises(cw.InputError):
        shards(3, 0)


def _result(tag):
    return PlanResult(True, np.full((2, 1), tag, float), 1.0, {}, None)


def test_a_failed_device_fails_only_its_scenes_and_order_is_kept():
    parts = shards(5, 3)                                  # [0, 1], [2, 3], [4]
    outcomes = [([_result(0), _result(1)], None), (None, "RuntimeError: out of memory\ntraceback ..."),
                ([_result(4)], None)]
    out = collect(5, parts, ["cuda:0", "cuda:1", "cuda:2"], outcomes)
    assert [r.success for r in out] == [True, True, False, False, True]
    assert [r.trajectory[0, 0] for r in out if r.success] == [0, 1, 4]
    assert out[2].failure == out[3].failure == "device cuda:1: RuntimeError: out of memory"
    assert out[2].device == "cuda:1" and out[2].trajectory is None
    with pytest.raises(cw.CampError, match="returned 1 results for 2 scenes"):
        collect(5, parts, ["a", "b", "c"], [([_result(0)], None), outcomes[1], outcomes[2]])


def test_sharded_plans_equal_one_device_in_input_order(robot):
    scenes = [cw.make_scene("wall_traversal", s, robot=robot) for s in (12, 10, 11)]
    one = cw.plan_batch(scenes, SMALL, device="cpu")
    two = cw.plan_batch(scenes, SMALL, devices=["cpu", "cpu"])
    assert [r.device for r in two] == ["cpu"] * 3
    assert any(r.success for r in one)
    for a, b in zip(one, two):
        assert a.success == b.success and a.failure == b.failure
        assert a.counts == b.counts
        if a.success:
            np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_bad_input_is_raised_before_any_worker_starts(robot):
    scene = cw.make_scene("wall_traversal", 0, robot=robot)
    with pytest.raises(cw.InputError, match="not both"):
        cw.plan_batch([scene], SMALL, device="cpu", devices=["cpu", "cpu"])
    with pytest.raises(cw.InputError):
        cw.plan_batch([], SMALL, devices=["cpu", "cpu"])
    with pytest.raises(cw.InputError, match="devices must be 'all', a device name or a list of names.*got 3"):
        cw.plan_batch([scene], SMALL, devices=3)


class _ExitInWorker:
    """Unpickles as itself in the calling process; in a device worker it ends the process, at once (``when`` =
    "start") or when the worker calls plan_batch (a stand-in for a crash or an out-of-memory kill while planning)."""

    def __init__(self, when):
        self.when = when

    def __reduce__(self):
        return (_exit_in_worker, (self.when,))


def _exit_in_worker(when):
    import multiprocessing
    import os

    if multiprocessing.current_process().name != "MainProcess":
        if when == "start":
            os._exit(3)
        import camp_warp.multi_device

        camp_warp.multi_device.plan_on_device = lambda *args, **kwargs: os._exit(3)
    return _ExitInWorker(when)


def test_a_worker_that_dies_fails_its_own_scenes_only(robot):
    """Each device has its own process: one that dies while planning fails its scenes and no others; one that
    dies before it starts raises, naming the device."""
    import dataclasses

    good = cw.make_scene("wall_traversal", 10, robot=robot)
    doomed = dataclasses.replace(good, info={"probe": _ExitInWorker("planning")})
    out = cw.plan_batch([doomed, good], SMALL, devices=["cpu", "cpu"])
    assert not out[0].success and out[0].failure == "device cpu: the worker process died (exit code 3)"
    assert out[1].success
    early = dataclasses.replace(good, info={"probe": _ExitInWorker("start")})
    with pytest.raises(cw.CampError, match=r"device cpu died while starting \(exit code 3\)"):
        cw.plan_batch([good, early], SMALL, devices=["cpu", "cpu"])


class _ReportWarpSettings:
    """In a device worker, the plan is replaced by one that fails every scene with the worker's Warp settings."""

    def __reduce__(self):
        return (_report_warp_settings, ())


def _report_warp_settings():
    import multiprocessing

    if multiprocessing.current_process().name != "MainProcess":
        import warp as wp

        import camp_warp.multi_device

        def report(scenes, *args, **kwargs):
            from camp_warp.device import init_warp

            init_warp()
            seen = f"max_unroll={wp.config.max_unroll} quiet={wp.config.quiet} cache={wp.config.kernel_cache_dir}"
            return [cw.PlanResult(False, None, 0.0, {}, seen) for _ in scenes]

        camp_warp.multi_device.plan_on_device = report
    return _ReportWarpSettings()


def test_device_workers_plan_with_the_warp_settings_of_the_caller(robot, monkeypatch):
    import dataclasses

    import warp as wp

    monkeypatch.setattr(wp.config, "max_unroll", 7)
    monkeypatch.setattr(wp.config, "quiet", False)
    scene = dataclasses.replace(cw.make_scene("wall_traversal", 0, robot=robot), info={"probe": _ReportWarpSettings()})
    out = cw.plan_batch([scene, scene], SMALL, devices=["cpu", "cpu"])
    # The kernel cache too: a worker compiles nothing that the caller already has.
    assert [r.failure for r in out] == [f"max_unroll=7 quiet=False cache={wp.config.kernel_cache_dir}"] * 2
