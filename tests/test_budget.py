"""Sizes that cannot fit are refused before any work starts (camp_warp/budget.py), naming the options, the estimate
and the memory available; what fits is planned as before."""

import dataclasses

import pytest
from conftest import cached_scene

import camp_warp as cw
from camp_warp import budget


def _no_work(monkeypatch):
    monkeypatch.setattr("camp_warp.camp.pipeline.plan_guides", lambda *a: pytest.fail("planning began"))
    monkeypatch.setattr("camp_warp.baselines.search.run_searches", lambda *a: pytest.fail("planning began"))


def test_a_small_memory_refuses_what_a_large_one_accepts(monkeypatch):
    scene = cached_scene("wall_traversal", 0)
    long = cw.PlanOptions(n_waypoints=20_000)
    _no_work(monkeypatch)
    monkeypatch.setattr(budget, "available_memory", lambda device: 10**12)
    budget.check_plan([scene], long, "camp", "cpu")                    # fits in a terabyte
    monkeypatch.setattr(budget, "available_memory", lambda device: 50 * 10**6)
    with pytest.raises(budget.BudgetError) as e:
        cw.plan(scene, long, device="cpu")
    message = str(e.value)
    assert "its optimisation would hold" in message and "n_waypoints=20000" in message
    assert "max_candidates=8" in message and "cpu has 50 MB available" in message
    need = max(budget.plan_needs(scene.robot, long, 1, "camp", scene), key=lambda n: n.bytes).bytes
    assert f"{need / 1e9:.3g} GB" in message
    with pytest.raises(budget.BudgetError, match=r"its trajectories would hold .*n_waypoints=20000"):
        cw.plan(scene, long, method="chomp", device="cpu")
    # The environment variable sets the budget too.
    monkeypatch.undo()
    _no_work(monkeypatch)
    monkeypatch.setenv("CAMP_WARP_MEMORY", "5e7")
    with pytest.raises(budget.BudgetError, match="cpu has 50 MB available"):
        cw.plan(scene, long, device="cpu")
    monkeypatch.setenv("CAMP_WARP_MEMORY", "lots")
    with pytest.raises(cw.InputError, match="CAMP_WARP_MEMORY must be a number of bytes"):
        cw.plan(scene, long, device="cpu")


@pytest.mark.parametrize("change, option", [(dict(n_guides=10**7), "n_guides=10000000"),
                                            (dict(n_layers=10**23), "n_layers=100000000000000000000000"),
                                            (dict(n_waypoints=10**8), "n_waypoints=100000000")])
def test_sizes_no_machine_holds_are_refused_at_once(monkeypatch, change, option):
    """The sizes that used to run for minutes, then fail on memory or never return (with this machine's own
    memory)."""
    _no_work(monkeypatch)
    with pytest.raises(budget.BudgetError) as e:
        cw.plan(cached_scene("wall_traversal", 0), cw.PlanOptions(**change), device="cpu")
    assert option in str(e.value) and "available" in str(e.value)


def test_the_paper_settings_for_a_hundred_scenes_fit_an_80_gb_card_many_times_over():
    from camp_warp.camp.hand_rrt import MAX_NODES_PER_LAYER

    assert budget.NODES_PER_LAYER == MAX_NODES_PER_LAYER    # the estimate counts the pools the search fills
    scene = cached_scene("wall_traversal", 0)
    needs = budget.plan_needs(scene.robot, cw.PlanOptions(), 100, "camp", scene)
    assert {n.stage for n in needs} == {"arm guides", "layering", "hand search", "arm relaxation", "optimisation"}
    assert all(0 < n.bytes < 12e9 for n in needs), [(n.stage, n.bytes) for n in needs]
    # Each estimate grows with its options.
    more = budget.plan_needs(scene.robot, dataclasses.replace(cw.PlanOptions(), n_waypoints=400), 100, "camp", scene)
    assert more[-1].bytes == 2 * needs[-1].bytes


def test_a_robot_too_large_to_find_its_self_pairs_is_refused(monkeypatch):
    with pytest.raises(budget.BudgetError, match=r"10000 collision capsules: .* 49995000 capsule pairs"):
        budget.check_self_pairs(10_000, 49_995_000, 512)
    # The default robot's search (a few hundred pairs, 16 samples at a time) needs about 0.3 MB: refused below
    # that, when it runs (not read from the cover cache).
    monkeypatch.setenv("CAMP_WARP_COVER_CACHE", "0")
    monkeypatch.setattr(budget, "available_memory", lambda device: 10**5)
    with pytest.raises(budget.BudgetError, match=r"24 collision capsules: .* capsule pairs on different links"):
        cw.load_robot()


def test_shards_on_one_device_share_its_memory(monkeypatch):
    """Two shards on the CPU run at once: each gets half of what the device has."""
    scene = cached_scene("wall_traversal", 0)
    need = max(budget.plan_needs(scene.robot, cw.PlanOptions(), 1, "camp", scene), key=lambda n: n.bytes).bytes
    monkeypatch.setattr(budget, "available_memory", lambda device: int(1.5 * need))
    budget.check_plan([scene], cw.PlanOptions(), "camp", "cpu")
    with pytest.raises(budget.BudgetError, match=r"cannot fit on cpu \(shared by 2 shards\)"):
        budget.check_plan([scene], cw.PlanOptions(), "camp", "cpu", share=2)
