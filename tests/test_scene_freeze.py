"""The benchmark scenes are frozen: seeds 0-4 of every task must keep their obstacles, start, goal and witness.

The tables compare against the paper only as long as the scenes stay those the calibration measured. A change to
a task generator that moves any of them fails here; if the change is meant, regenerate the record with
``python tests/test_scene_freeze.py --write`` and say in the commit what changed and why.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import camp_warp as cw

RECORD = Path(__file__).with_name("data") / "frozen_scenes.json"
SEEDS = range(5)


def describe(make) -> dict:
    out = {}
    for task in cw.TASKS:
        for seed in SEEDS:
            s = make(task, seed)
            out[f"{task}/{seed}"] = {"obstacles": s.obstacle_hash(), "q_start": s.q_start.tolist(),
                                     "q_goal": s.q_goal.tolist(), "witness": s.witness.tolist()}
    return out


@pytest.fixture(scope="module")
def current():
    from conftest import cached_scene      # the same scenes as the other scene tests, generated once

    return describe(cached_scene)


def test_scenes_of_seeds_0_to_4_are_unchanged(current):
    frozen = json.loads(RECORD.read_text())
    assert sorted(frozen) == sorted(current)
    for key, want in frozen.items():
        got = current[key]
        assert got["obstacles"] == want["obstacles"], f"{key}: the obstacles changed"
        # Start, goal and witness come from float32 IK: equal to well below a micro-radian on one platform,
        # compared with a tolerance that still catches any change of the generator.
        for field in ("q_start", "q_goal", "witness"):
            np.testing.assert_allclose(got[field], want[field], rtol=0, atol=1e-4, err_msg=f"{key} {field}")


def test_scene_generation_runs_on_the_cpu_whatever_the_default_device(monkeypatch):
    # A seed must give the same scene on every machine, so no step may use the default device (a GPU where there
    # is one, whose float32 results differ from the CPU's in the last bits).
    import camp_warp.collision as collision

    asked = []
    real = collision.resolve_device
    monkeypatch.setattr(collision, "resolve_device", lambda device=None: asked.append(device) or real(device))
    robot = cw.load_robot()                    # a fresh cache: the hand bounds are computed again
    for task in cw.TASKS:
        cw.make_scene(task, 0, robot=robot)
    assert asked and set(asked) == {"cpu"}


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/test_scene_freeze.py --write")
    RECORD.parent.mkdir(exist_ok=True)
    RECORD.write_text(json.dumps(describe(cw.make_scene), indent=1) + "\n")
    print(f"wrote {RECORD}")
