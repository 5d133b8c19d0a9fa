"""The entry points (camp_warp/api.py)."""


import numpy as np
import pytest
from conftest import SMALL, cached_scene

import camp_warp as cw


def test_normalized_trajectory_length():
    """Eq. (14): summed joint-space step lengths over the start-goal distance, against a plain loop."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(30, 22))
    steps = sum(np.sqrt(sum((q[t + 1, j] - q[t, j]) ** 2 for j in range(22))) for t in range(29))
    direct = np.sqrt(sum((q[-1, j] - q[0, j]) ** 2 for j in range(22)))
    assert cw.normalized_trajectory_length(q) == pytest.approx(steps / direct, rel=1e-12)
    assert cw.normalized_trajectory_length(np.linspace(q[0], q[-1], 7)) == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(cw.InputError, match="start and goal coincide"):
        cw.normalized_trajectory_length(np.stack([q[0], q[1], q[0]]))
    q[4, 2] = np.nan
    with pytest.raises(cw.InputError, match="NaN or infinite"):
        cw.normalized_trajectory_length(q)
    with pytest.raises(cw.InputError, match=r"shape \(T >= 2, n\)"):
        cw.normalized_trajectory_length(q[0])


def test_progress_reports_each_stage_then_done(capsys):
    events = []
    scene = cached_scene("wall_traversal", 10)
    result = cw.plan(scene, SMALL, device="cpu", progress=lambda *e: events.append(e))
    stages = [e[0] for e in events]
    assert stages[0] == "guides" and stages[-1] == "done" and result.success
    assert stages[:-1] == [s for s in ("guides", "layering", "hand_search", "arm_relaxation", "shortcut", "coarse",
                                       "ranking", "fine", "validation") if s in stages]    # in order, none twice
    assert {"hand_search", "coarse", "fine", "validation"} <= set(stages)
    assert all(n == 1 and 0 <= step <= steps == 9 for _, step, steps, n in events)
    assert capsys.readouterr().err == ""           # a function, no bar
    cw.plan_batch([scene, cached_scene("wall_traversal", 11)], SMALL, device="cpu", progress=True)
    err = capsys.readouterr().err
    assert "CAMP, 2 scenes" in err and "exact check" in err
    cw.plan(scene, SMALL, device="cpu")
    assert capsys.readouterr().err == ""           # quiet by default
    with pytest.raises(cw.InputError, match="progress takes True"):
        cw.plan(scene, SMALL, device="cpu", progress="yes")
