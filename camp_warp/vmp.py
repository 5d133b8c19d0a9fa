"""Via-point movement primitives: q_r(t) = h_r(t) + g(t) W_r^T phi_r(t) for r in {arm, hand}.

h_r is the straight line between the endpoints, phi_r normalised Gaussians, g(t) = 4 t (1 - t) vanishes at both
ends, so the endpoints are exact whatever the weights. ``representation="joint"`` uses the identity on the interior
waypoints instead (every interior waypoint is a free variable), for the paper's ablation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Basis:
    """Basis matrices, zero-padded to a common width."""

    phase: np.ndarray        # (T,) in [0, 1]
    matrices: np.ndarray     # (2, T, K): 0 arm, 1 hand; row t is g(t) phi(t)
    n_basis: np.ndarray      # (2,) true widths K_a, K_h
    joint_basis: np.ndarray  # (n,) 0 for arm joints, 1 for hand joints

    @property
    def width(self) -> int:
        return self.matrices.shape[2]


def gaussian_basis(phase: np.ndarray, k: int) -> np.ndarray:
    """(T, k): g(t) phi(t), normalised Gaussians with centres spread over [0, 1]."""
    centres = np.linspace(0.0, 1.0, k)
    width = 0.7 / max(k - 1, 1)
    psi = np.exp(-0.5 * ((phase[:, None] - centres[None, :]) / width) ** 2)
    phi = psi / psi.sum(axis=1, keepdims=True)
    return (4.0 * phase * (1.0 - phase))[:, None] * phi


def make_basis(n_arm: int, n_hand: int, n_waypoints: int, arm_basis: int, hand_basis: int,
               representation: str = "vmp") -> Basis:
    phase = np.linspace(0.0, 1.0, n_waypoints)
    if representation == "vmp":
        mats = [gaussian_basis(phase, arm_basis), gaussian_basis(phase, hand_basis)]
    elif representation == "joint":
        eye = np.zeros((n_waypoints, n_waypoints - 2))
        eye[1:-1] = np.eye(n_waypoints - 2)
        mats = [eye, eye]
    else:
        from camp_warp.errors import InputError

        raise InputError(f"representation must be 'vmp' or 'joint', got {representation!r}")
    width = max(m.shape[1] for m in mats)
    out = np.zeros((2, n_waypoints, width))
    for r, m in enumerate(mats):
        out[r, :, : m.shape[1]] = m
    return Basis(phase, out, np.array([m.shape[1] for m in mats]),
                 np.r_[np.zeros(n_arm, int), np.ones(n_hand, int)])


def linear_reference(q_first: np.ndarray, q_last: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """(C, T, n) straight lines between the endpoints (C, n)."""
    return q_first[:, None, :] + phase[None, :, None] * (q_last - q_first)[:, None, :]


def second_difference(t: int) -> np.ndarray:
    d = np.zeros((t - 2, t))
    for i in range(t - 2):
        d[i, i: i + 3] = (1.0, -2.0, 1.0)
    return d


def encode(q: np.ndarray, basis: Basis, weight_reg: float, smooth_reg: float) -> np.ndarray:
    """Weights (C, K, n) fitting trajectories q (C, T, n) by the regularised least squares of eq. (9).

    min ||H + B W - Q||^2 + weight_reg ||W||^2 + smooth_reg ||D (H + B W)||^2, solved in closed form.
    """
    h = linear_reference(q[:, 0], q[:, -1], basis.phase)
    d = second_difference(len(basis.phase))
    # D H by its three bands, summed in the order of the contraction over t (the same bits as np.einsum("st,ctj->
    # csj", d, h), whose dense D costs 0.4 s for 800 candidates).
    dh = (h[:, :-2] - 2.0 * h[:, 1:-1]) + h[:, 2:]
    w = np.zeros((q.shape[0], basis.width, q.shape[2]))
    for r in (0, 1):
        cols = np.flatnonzero(basis.joint_basis == r)
        k = basis.n_basis[r]
        b = basis.matrices[r, :, :k]
        db = d @ b
        a = b.T @ b + weight_reg * np.eye(k) + smooth_reg * db.T @ db
        rhs = np.einsum("tk,ctj->ckj", b, q[:, :, cols] - h[:, :, cols]) \
            - smooth_reg * np.einsum("sk,csj->ckj", db, dh[:, :, cols])
        w[:, :k, cols] = np.linalg.solve(a[None], rhs)
    return w


def decode(w: np.ndarray, q_first: np.ndarray, q_last: np.ndarray, basis: Basis) -> np.ndarray:
    """Host reference of the decode kernel: (C, T, n)."""
    h = linear_reference(q_first, q_last, basis.phase)
    mats = basis.matrices[basis.joint_basis]            # (n, T, K)
    return h + np.einsum("jtk,ckj->ctj", mats, w)


def resample(nodes: np.ndarray, params: np.ndarray, n_waypoints: int) -> np.ndarray:
    """Endpoint-preserving linear resampling of paths (C, M, n) given at increasing params (M,) in [0, 1]."""
    phase = np.linspace(0.0, 1.0, n_waypoints)
    idx = np.clip(np.searchsorted(params, phase, side="right") - 1, 0, len(params) - 2)
    frac = ((phase - params[idx]) / (params[idx + 1] - params[idx]))[None, :, None]
    return nodes[:, idx] * (1.0 - frac) + nodes[:, idx + 1] * frac
