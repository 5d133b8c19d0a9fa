"""Layering (the paper's L layers): each arm guide resampled to L configurations, denser where the robot passes
close to obstacles.
"""

from __future__ import annotations

import numpy as np


def layer_path(path: np.ndarray, n_layers: int) -> np.ndarray:
    """Resamples a path (M, n_arm) into ``n_layers`` configurations equally spaced in joint-space arc length."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 0:
        return np.repeat(path[:1], n_layers, axis=0)
    u = np.linspace(0.0, s[-1], n_layers)
    return np.stack([np.interp(u, s, path[:, j]) for j in range(path.shape[1])], axis=1)


LAYER_FLOOR = 0.01       # [m] clearances below this count as this, for the layer density


LAYER_UNIFORM_SHARE = 0.5  # share of the layers spread by arc length; the rest follow 1 / clearance


def layer_paths(paths: list[np.ndarray], clearance, n_layers: int, dense: int = 64) -> np.ndarray:
    """Layers of many guides, denser where the arm and palm pass close to obstacles.

    The paper places layers on an ordered grid of path progress. Uniform arc length leaves few layers where the
    hand has to change its posture in little space (entering a box, threading a slot), so half of the progress
    follows arc length and half the integral of 1 / max(clearance, LAYER_FLOOR) along the path.

    Args:
        paths: per guide, its (M, n_arm) path.
        clearance: a function (G * dense, n_arm) arm configurations -> (G * dense,) clearance [m], called once
            for all guides (one batched check); the planner measures the whole robot with the hand moving
            linearly from the start to the goal hand along each guide.
        n_layers: L.
    Returns:
        (G, L, n_arm); the first and last layers are the path's ends.
    """
    fine = np.stack([layer_path(p, dense) for p in paths])            # (G, dense, n_arm), uniform arc length
    d = np.asarray(clearance(fine.reshape(-1, fine.shape[2])), float).reshape(len(paths), dense)
    out = np.empty((len(paths), n_layers, fine.shape[2]))
    for g in range(len(paths)):
        seg = np.linalg.norm(np.diff(fine[g], axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        if s[-1] <= 0:
            out[g] = fine[g, :1]
            continue
        rho = 1.0 / np.maximum(d[g], LAYER_FLOOR)
        r = np.r_[0.0, np.cumsum(0.5 * (rho[1:] + rho[:-1]) * seg)]
        u = s / s[-1]
        if np.isfinite(r[-1]) and r[-1] > 0:
            u = LAYER_UNIFORM_SHARE * u + (1.0 - LAYER_UNIFORM_SHARE) * r / r[-1]
        at = np.interp(np.linspace(0.0, 1.0, n_layers), u, s)
        out[g] = np.stack([np.interp(at, s, fine[g, :, j]) for j in range(fine.shape[2])], axis=1)
        out[g, 0], out[g, -1] = paths[g][0], paths[g][-1]
    return out
