"""Hand shortcuts: the hand straightened along complete candidates where that stays free (not in the paper).
"""

from __future__ import annotations

import numpy as np

from camp_warp.checkers import Checker


SHORTCUT_SPANS = (32, 16, 8, 4, 2)   # node spans tried, longest first, each at two offsets


def shortcut_hands(paths: list[np.ndarray], scene_of: np.ndarray, checker: Checker, n_arm: int
                   ) -> list[np.ndarray]:
    """Straightens the hand along complete candidates (2L-1 nodes each): for every span in SHORTCUT_SPANS, the
    hand on each run of that many nodes is replaced by the straight line between the run's end hands, where all
    its nodes and the midpoints between consecutive nodes stay free (the arm is left as it is). The runs of one
    span share only their ends, so all runs of all candidates are checked in one launch per span and offset.

    Where a guide crosses open space, the tree search leaves the hand wandering (random targets in 16-D), and
    the optimisation's weight anchor keeps much of that: on narrow-passage seed 10 the candidates' hand paths
    were 8-12 rad long for a 1.9 rad change.
    """
    if not len(paths):
        return [p.copy() for p in paths]
    paths = np.array(paths, dtype=float)                       # (C, n, width): every candidate at once
    c_count, n = paths.shape[:2]
    for span in SHORTCUT_SPANS:
        for offset in (0, span // 2):
            starts = [(i, min(i + span, n - 1)) for i in range(offset, n - 2, span) if min(i + span, n - 1) - i >= 2]
            if not starts:
                continue
            # Runs of one length together (only the last run of a candidate can be shorter): (C, R, length, width).
            groups = []
            for length in sorted({j - i + 1 for i, j in starts}):
                first = np.array([i for i, j in starts if j - i + 1 == length])
                seg = paths[:, first[:, None] + np.arange(length)]
                u = np.linspace(0.0, 1.0, length)[:, None]
                seg[..., n_arm:] = (1 - u) * seg[:, :, :1, n_arm:] + u * seg[:, :, -1:, n_arm:]
                pts = np.concatenate([seg[:, :, 1:-1], 0.5 * (seg[:, :, 1:] + seg[:, :, :-1])], axis=2)
                groups.append((first, seg, pts))
            tests = np.concatenate([pts.reshape(-1, pts.shape[-1]) for _, _, pts in groups])
            scen = np.concatenate([np.repeat(scene_of, pts.shape[1] * pts.shape[2]) for _, _, pts in groups])
            free = checker.free(tests, scen)
            at = 0
            for first, seg, pts in groups:
                size = pts.shape[1] * pts.shape[2]
                ok = free[at: at + c_count * size].reshape(c_count, pts.shape[1], pts.shape[2]).all(axis=2)
                at += c_count * size
                c, r = np.nonzero(ok)
                paths[c[:, None], first[r][:, None] + np.arange(seg.shape[2])] = seg[c, r]
    return list(paths)
