"""The entry points (camp_warp/api.py)."""


import numpy as np
import pytest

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
