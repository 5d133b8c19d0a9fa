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
    paths = [p.copy() for p in paths]
    if not paths:
        return paths
    n = len(paths[0])
    for span in SHORTCUT_SPANS:
        for offset in (0, span // 2):
            runs = [(c, i, min(i + span, n - 1)) for c in range(len(paths))
                    for i in range(offset, n - 2, span) if min(i + span, n - 1) - i >= 2]
            if not runs:
                continue
            tests, owner, scen, proposals = [], [], [], []
            for k, (c, i, j) in enumerate(runs):
                p = paths[c]
                s = np.linspace(0.0, 1.0, j - i + 1)[:, None]
                seg = p[i: j + 1].copy()
                seg[:, n_arm:] = (1 - s) * p[i, n_arm:] + s * p[j, n_arm:]
                proposals.append(seg)
                pts = np.vstack([seg[1:-1], 0.5 * (seg[1:] + seg[:-1])])
                tests.append(pts)
                owner.append(np.full(len(pts), k))
                scen.append(np.full(len(pts), scene_of[c]))
            free = checker.free(np.concatenate(tests), np.concatenate(scen))
            bad = set(np.concatenate(owner)[~free].tolist())
            for k, (c, i, j) in enumerate(runs):
                if k not in bad:
                    paths[c][i: j + 1] = proposals[k]
    return paths
