"""Ranking after the coarse stage: per scene, the candidates that break no constraint on the capsule model first,
then by trajectory quality; the best N_f go on to the fine stage."""

from __future__ import annotations

import numpy as np


def quality(q: np.ndarray) -> np.ndarray:
    """Trajectory quality of decoded candidates (C, T, n): adjacent differences + five-point accelerations."""
    dq = np.diff(q, axis=1)
    acc = (-q[:, :-4] + 16 * q[:, 1:-3] - 30 * q[:, 2:-2] + 16 * q[:, 3:-1] - q[:, 4:]) / 12.0
    return np.sum(dq ** 2, axis=(1, 2)) + np.sum(acc ** 2, axis=(1, 2))


def rank(cand_scene: np.ndarray, n_scenes: int, finite: np.ndarray, violation: np.ndarray, qual: np.ndarray,
         keep_per_scene: int) -> np.ndarray:
    """Indices of the candidates kept for the fine stage, scene by scene: of each scene's finite candidates,
    those without a violation first, each group by quality, ``keep_per_scene`` at most.

    Args:
        cand_scene: (C,) scene index of each candidate.
        finite: (C,) whether its weights and decoded waypoints are finite (the others are dropped).
        violation: (C,) its largest constraint violation (``Checker.violation``).
        qual: (C,) its quality (``quality``), lower is better.
    """
    keep = []
    for si in range(n_scenes):
        mine = np.flatnonzero((cand_scene == si) & finite)
        order = mine[np.lexsort((qual[mine], violation[mine] > 0))]
        keep.extend(order[:keep_per_scene].tolist())
    return np.array(keep, int)
