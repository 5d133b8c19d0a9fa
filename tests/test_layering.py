"""Layering (camp_warp/camp/layering.py)."""


import numpy as np

from camp_warp.camp.layering import LAYER_FLOOR, layer_path, layer_paths


def test_layers_crowd_where_the_clearance_is_small():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.uniform(0.05, 0.2, (6, 6)), axis=0)       # a polyline in the arm space
    total = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    calls = []

    def tight_near_the_end(qa):
        calls.append(len(qa))
        # Clearance falls from 10 cm to the floor along the path's progress, measured from its start.
        progress = np.linalg.norm(qa - path[0], axis=1) / np.linalg.norm(path[-1] - path[0])
        return np.clip(0.1 * (1.0 - progress), LAYER_FLOOR, None)

    both = layer_paths([path, path[::-1].copy()], tight_near_the_end, 20)
    assert len(calls) == 1                                        # one batched clearance check for all guides
    fwd = both[0]
    np.testing.assert_array_equal(fwd[0], path[0])
    np.testing.assert_array_equal(fwd[-1], path[-1])
    gaps = np.linalg.norm(np.diff(fwd, axis=0), axis=1)
    assert gaps[-3:].mean() < 0.6 * gaps[:3].mean()                # denser where the clearance is small
    assert gaps.min() >= 0.5 * total / 19 / 20 - 1e-9             # the arc-length share keeps every gap open
    # The reversed guide reads its own clearance row: dense near its start, as when it is layered alone.
    back = np.linalg.norm(np.diff(both[1], axis=0), axis=1)
    assert back[:3].mean() < 0.6 * back[-3:].mean()
    np.testing.assert_array_equal(both[1], layer_paths([path[::-1].copy()], tight_near_the_end, 20)[0])
    uniform = layer_paths([path], lambda qa: np.full(len(qa), 0.05), 20)[0]
    np.testing.assert_allclose(uniform, layer_path(path, 20), atol=1e-2)
