"""Float64 NumPy geometry used off the hot path: quaternions and segment distances (vectorised)."""

from __future__ import annotations

import numpy as np


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """MuJoCo-order quaternions (..., 4) as (w, x, y, z) to rotation matrices (..., 3, 3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def segment_segment(p0, p1, q0, q1):
    """Closest points of segments p0-p1 and q0-q1 (broadcast over leading axes).

    Returns (s, t, distance): parameters on each segment in [0, 1] and the distance between the closest points.
    """
    p0, p1, q0, q1 = (np.asarray(a, float) for a in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    eps = 1e-18
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0, 1), 0.0)
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # Clamp t and recompute s where t left [0, 1].
    t_cl = np.clip(t, 0, 1)
    s_re = np.where(a > eps, np.clip((b * t_cl - c) / np.maximum(a, eps), 0, 1), 0.0)
    s = np.where(t_cl != t, s_re, s)
    t = t_cl
    # Degenerate segments (points): the closest point on the other segment is a projection.
    s = np.where((e <= eps) & (a > eps), np.clip(-c / np.where(a > eps, a, 1.0), 0, 1), s)
    t = np.where((a <= eps) & (e > eps), np.clip(f / np.where(e > eps, e, 1.0), 0, 1), t)
    cp = p0 + s[..., None] * d1
    cq = q0 + t[..., None] * d2
    return s, t, np.linalg.norm(cp - cq, axis=-1)


def point_segment(p, a, b):
    """Distance from points p to segments a-b (broadcast)."""
    p, a, b = (np.asarray(x, float) for x in (p, a, b))
    d = b - a
    dd = np.sum(d * d, -1)
    t = np.where(dd > 0, np.clip(np.sum((p - a) * d, -1) / np.where(dd > 0, dd, 1.0), 0, 1), 0.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (..., 3) arrays, by its own products and differences (the same bits, without its axis
    handling)."""
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
