"""Behaviour unchanged since the commit that ``tests/data/behaviour.json`` names, bit for bit: arm guides, the 22-D
RRT-Connect baseline and CAMP plans, recomputed with the current code under the settings it records and compared
with the arrays of ``tests/data/behaviour.npz`` (written by ``tests/data/record_behaviour.py`` in the commit that
last changed results; its docstring gives the npz layout). A change of results re-records them in its commit.

Every search is iteration-limited, so nothing depends on wall-clock limits. Bit-for-bit equality also assumes the
same numerical stack (numpy, Warp, OMPL, MuJoCo): the JSON's "environment" names the versions recorded with.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

# Planner entry points: the only places these tests name the planner's modules (update here when they move).
import camp_warp as cw
from camp_warp.camp.guides import plan_guides

make_scene = cw.make_scene
PlanOptions = cw.PlanOptions
BaselineOptions = cw.BaselineOptions
plan = cw.plan
plan_batch = cw.plan_batch

DATA = Path(__file__).resolve().parent / "data"
META = json.loads((DATA / "behaviour.json").read_text())
SETTINGS = META["settings"]


@pytest.fixture(scope="module")
def recorded():
    with np.load(DATA / META["npz"], allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


_SCENES = {}


def scene(task, seed):
    if (task, seed) not in _SCENES:
        _SCENES[task, seed] = make_scene(task, seed)
    return _SCENES[task, seed]


def _context() -> str:
    return f"(recorded at {META['commit'][:12]} with {META['environment']})"


def assert_same_array(actual, expected, what: str) -> None:
    assert actual is not None, f"{what}: None now, an array at the commit {_context()}"
    actual = np.asarray(actual)
    assert actual.dtype == expected.dtype, f"{what}: dtype {actual.dtype}, recorded {expected.dtype}"
    np.testing.assert_array_equal(actual, expected, err_msg=f"{what} {_context()}", strict=True)


def assert_same_result(prefix: str, task: str, r, recorded) -> None:
    key = f"{prefix}/{task}"
    assert bool(r.success) == bool(recorded[f"{key}/success"]), (key, r.failure)
    assert (r.trajectory is not None) == bool(recorded[f"{key}/has_trajectory"]), key
    if r.trajectory is not None:
        assert_same_array(r.trajectory, recorded[f"{key}/trajectory"], f"{key} trajectory")
    counts = dict(zip(recorded[f"{key}/counts/names"].tolist(), recorded[f"{key}/counts/values"].tolist()))
    assert {k: int(v) for k, v in r.counts.items()} == counts, key


def options(name: str) -> PlanOptions:
    return PlanOptions(**SETTINGS[name]["options"])


@pytest.mark.parametrize("name", list(SETTINGS))
def test_settings_resolve_as_recorded(name):
    """The options that the recorded settings give (defaults included) are the commit's: a changed default would
    change what the comparisons below run."""
    now = json.loads(json.dumps(dataclasses.asdict(options(name))))
    assert {k: now.get(k, "<missing>") for k in META["resolved"][name]["options"]} == \
        META["resolved"][name]["options"]
    if "baseline" in SETTINGS[name]:
        now = json.loads(json.dumps(dataclasses.asdict(BaselineOptions(**SETTINGS[name]["baseline"]))))
        assert {k: now.get(k, "<missing>") for k in META["resolved"][name]["baseline"]} == \
            META["resolved"][name]["baseline"]


def test_scenes_as_recorded(recorded):
    names = [k for k in recorded if k.startswith("scene/")]
    assert names
    for k in names:
        _, task, seed, field = k.split("/")
        assert_same_array(getattr(scene(task, int(seed)), field), recorded[k], k)


def test_guides_as_recorded(recorded):
    s = SETTINGS["guides"]
    results = plan_guides([scene(t, s["scene_seed"]) for t in s["tasks"]], options("guides"))
    assert len(results) == len(s["tasks"])
    for task, guides in zip(s["tasks"], results):
        found = recorded[f"guides/{task}/found"]
        assert [g.path is not None for g in guides] == found.tolist(), task
        for g, r in enumerate(guides):
            if r.path is not None:
                assert_same_array(r.path, recorded[f"guides/{task}/{g}/path"], f"guide {g} of {task}")


def test_rrt_connect_as_recorded(recorded):
    s = SETTINGS["rrt_connect"]
    results = plan_batch([scene(t, s["scene_seed"]) for t in s["tasks"]], options("rrt_connect"),
                         method="rrt_connect", device=s["device"], baseline=BaselineOptions(**s["baseline"]))
    assert len(results) == len(s["tasks"])
    for task, r in zip(s["tasks"], results):
        assert_same_result("rrt_connect", task, r, recorded)


@pytest.mark.parametrize("task", SETTINGS["camp"]["tasks"])
def test_camp_plan_as_recorded(task, recorded):
    s = SETTINGS["camp"]
    r = plan(scene(task, s["scene_seed"]), options("camp"), device=s["device"])
    assert_same_result("camp", task, r, recorded)
