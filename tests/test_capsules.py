"""The cover fitting's batched pieces (camp_warp/capsules.py) against plain float64 NumPy references: each gives the
numbers, bit for bit, that a loop over one piece, one radius or one capsule at a time gives."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, HalfspaceIntersection

from camp_warp import capsules as cap
from camp_warp.capsules import CapsuleShape, point_in_capsules, union_volume
from camp_warp.geometry import point_segment


def _fit_one(verts, axis, symmetric):
    """The smallest capsule along ``axis`` around one vertex set: its enclosing circle by Badoiu-Clarkson, then a
    loop over 41 radii keeping the first of the smallest volumes."""
    others = [i for i in range(3) if i != axis]
    proj = verts[:, others]
    c2 = 0.5 * (proj.min(0) + proj.max(0))
    if not symmetric:
        for k in range(1, 100):
            far = proj[np.argmax(np.sum((proj - c2) ** 2, axis=1))]
            c2 = c2 + (far - c2) / (k + 1)
    rho = np.linalg.norm(proj - c2, axis=1)
    s = verts[:, axis]
    start = max(float(rho.max()), 1e-9)
    best = None
    for r in np.linspace(start, start + 0.5 * float(s.max() - s.min()) + 1e-9, 41):
        reach = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
        a, b = np.min(s + reach), np.max(s - reach)
        if a > b:                       # a sphere: where it holds every vertex, if it can
            a = b = 0.5 * (a + b)
            if not np.all((s - a) ** 2 + rho ** 2 <= r * r * (1 + 1e-12)):
                continue
        vol = np.pi * r * r * (b - a) + 4.0 / 3.0 * np.pi * np.array([r]) ** 3
        if best is None or vol[0] < best[0]:
            best = (vol[0], a, b, r)
    p0, p1 = np.zeros(3), np.zeros(3)
    p0[others] = p1[others] = c2
    p0[axis], p1[axis] = best[1], best[2]
    return p0, p1, float(best[3]) * (1 + 1e-6) + 1e-7


def _halton(n):
    """The first n points of the 3-D Halton sequence, one radical inverse at a time."""
    out = np.zeros((n, 3))
    for d, base in enumerate((2, 3, 5)):
        for i in range(1, n + 1):
            f, k = 1.0, i
            while k:
                f /= base
                out[i - 1, d] += f * (k % base)
                k //= base
    return out


@pytest.mark.parametrize("symmetric", [False, True])
def test_pieces_are_fitted_as_one_at_a_time(symmetric):
    rng = np.random.default_rng(3)
    for axis in range(3):
        # Sets of different sizes (padded together), flat and round ones, and one whose best is a sphere.
        pieces = [rng.normal(size=(n, 3)) * rng.uniform(0.002, 0.05, 3) + rng.normal(0, 0.02, 3)
                  for n in (8, 8, 5, 40, 200, 13)]
        pieces.append(rng.normal(size=(30, 3)) * 0.01)
        if symmetric:          # box cells: their corners
            pieces = [np.array(np.meshgrid(*zip(v.min(0), v.max(0)), indexing="ij")).reshape(3, -1).T
                      for v in pieces]
        ends, radius = cap._fit_pieces(pieces, axis, symmetric)
        for v, (p0, p1), r in zip(pieces, ends, radius):
            q0, q1, q = _fit_one(v, axis, symmetric)
            np.testing.assert_array_equal(p0, q0)
            np.testing.assert_array_equal(p1, q1)
            assert r == q


def test_rows_of_linspace_are_numpys():
    rng = np.random.default_rng(4)
    start = rng.uniform(1e-9, 0.1, 50)
    stop = start + rng.uniform(0.0, 0.1, 50)
    stop[:3] = start[:3]                  # no step at all
    stop[3] = np.nextafter(start[3], 1)   # a step below the smallest number
    rows = cap._linspace_rows(start, stop, 41)
    for a, b, row in zip(start, stop, rows):
        np.testing.assert_array_equal(row, np.linspace(a, b, 41))


def _capsules_along(axis, rng, k):
    caps = []
    for i in range(k):
        p0 = rng.normal(0, 0.03, 3)
        p1 = p0.copy()
        if i % 3:                         # every third is a sphere
            p1[axis] += rng.uniform(0.0, 0.08)
        caps.append(CapsuleShape(p0, p1, float(rng.uniform(0.005, 0.03))))
    return caps


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_union_volume_of_parallel_capsules_is_the_one_of_any_capsules(axis):
    """Capsules along one axis take a shortcut; it counts the same Halton points inside as the test of every point
    against every capsule does, on an independent Halton sequence."""
    rng = np.random.default_rng(axis)
    for k in (1, 2, 5, 8):
        caps = _capsules_along(axis, rng, k)
        lo = np.min([np.minimum(c.p0, c.p1) - c.radius for c in caps], axis=0)
        hi = np.max([np.maximum(c.p0, c.p1) + c.radius for c in caps], axis=0)
        n = 3000
        inside = point_in_capsules(lo + _halton(n) * (hi - lo), caps)
        assert 0 < inside.sum() < n
        assert union_volume(caps, n) == float(inside.mean() * np.prod(hi - lo))


def test_point_in_capsules_against_segment_distances():
    rng = np.random.default_rng(5)
    caps = _capsules_along(2, rng, 3) + [CapsuleShape(rng.normal(0, 0.03, 3), rng.normal(0, 0.03, 3), 0.02)]
    pts = rng.normal(0, 0.05, (20000, 3))
    near = np.min([point_segment(pts, c.p0, c.p1) - c.radius for c in caps], axis=0)
    inside = point_in_capsules(pts, caps)
    clear = np.abs(near) > 1e-12         # none on a surface to rounding
    assert clear.mean() > 0.999 and 0.05 < inside.mean() < 0.95
    np.testing.assert_array_equal(inside[clear], near[clear] <= 0)


def test_hull_clipped_to_cells_holds_the_intersections_vertices():
    """Each cell's points hold every vertex of the hull-cell intersection (scipy's halfspace intersection) and lie
    in both; a hull's memos of planes and crossings give the points a fresh hull gives."""
    rng = np.random.default_rng(6)
    points = rng.normal(size=(300, 3)) * [0.05, 0.03, 0.02]
    lo, hi = points.min(0), points.max(0)
    hull, fresh = ConvexHull(points), None
    checked = 0
    for axis in range(3):
        for n1, n2 in cap._GRIDS:
            for clo, chi in zip(*cap._grid_cells(lo, hi, axis, n1, n2)):
                got = cap._clip_hull(hull, clo, chi)
                fresh = ConvexHull(points)
                np.testing.assert_array_equal(got, cap._clip_hull(fresh, clo, chi))
                box = np.hstack([np.vstack([-np.eye(3), np.eye(3)]), np.r_[clo, -chi][:, None]])
                halfspaces = np.vstack([hull.equations, box])
                centre = got.mean(0)
                assert np.all(halfspaces[:, :3] @ centre + halfspaces[:, 3] < 0)
                vertices = HalfspaceIntersection(halfspaces, centre).intersections
                gap = np.min(np.linalg.norm(vertices[:, None] - got[None], axis=2), axis=1)
                assert gap.max() < 1e-12
                assert np.all(halfspaces[:, :3] @ got.T + halfspaces[:, 3:] <= 1e-12)
                checked += 1
    assert checked == 153
