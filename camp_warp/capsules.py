"""Conservative, tight capsule covers of MuJoCo collision geoms.

Capsules and spheres are taken exactly. A box, a cylinder or a mesh (its convex hull, which is what MuJoCo collides)
is covered by a row or grid of parallel capsules: the geom is cut into prisms along one axis, and each piece gets
the smallest capsule (over a scan of radii, with the axis through the centre of the piece's smallest enclosing
circle) that contains all of the piece's vertices. A convex piece whose vertices lie in a capsule lies in it, so
the cover is conservative; trying every axis and a few grid sizes and keeping the smallest total volume keeps it
tight (a flat box gets several thin capsules, not one fat one).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

MAX_CAPSULES_PER_GEOM = 8
_CYLINDER_SIDES = 32


@dataclass(frozen=True)
class CapsuleShape:
    """One capsule in some frame: the segment ``p0``-``p1`` (3,) swept by a ball of ``radius``."""

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    @property
    def volume(self) -> float:
        length = float(np.linalg.norm(self.p1 - self.p0))
        return np.pi * self.radius**2 * length + 4.0 / 3.0 * np.pi * self.radius**3


def _enclosing_circle_center(pts: np.ndarray) -> np.ndarray:
    """Approximate centre of the smallest circle enclosing 2-D points (Badoiu-Clarkson iterations)."""
    c = 0.5 * (pts.min(0) + pts.max(0))
    for k in range(1, 100):
        far = pts[np.argmax(np.sum((pts - c) ** 2, axis=1))]
        c = c + (far - c) / (k + 1)
    return c


def _fit_piece(verts: np.ndarray, axis: int, symmetric: bool = False) -> CapsuleShape:
    """Smallest capsule along coordinate ``axis`` containing the convex hull of ``verts`` (local coordinates).

    ``symmetric`` says the cross-section is centrally symmetric (a box cell), so its bounding-box centre is the
    centre of its enclosing circle.
    """
    others = [i for i in range(3) if i != axis]
    proj = verts[:, others]
    c2 = 0.5 * (proj.min(0) + proj.max(0)) if symmetric else _enclosing_circle_center(proj)
    rho = np.linalg.norm(verts[:, others] - c2, axis=1)
    s = verts[:, axis]
    rho_max = float(rho.max())
    best = None
    span = float(s.max() - s.min())
    for r in np.linspace(max(rho_max, 1e-9), max(rho_max, 1e-9) + 0.5 * span + 1e-9, 41):
        reach = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
        a = float(np.min(s + reach))
        b = float(np.max(s - reach))
        if a > b:  # a sphere is enough; put it where it contains every vertex, if it can
            mid = 0.5 * (a + b)
            if np.all((s - mid) ** 2 + rho**2 <= r * r * (1 + 1e-12)):
                a = b = mid
            else:
                continue
        vol = np.pi * r * r * (b - a) + 4.0 / 3.0 * np.pi * r**3
        if best is None or vol < best[0]:
            best = (vol, a, b, r)
    _, a, b, r = best
    p0 = np.zeros(3)
    p1 = np.zeros(3)
    p0[others] = c2
    p1[others] = c2
    p0[axis], p1[axis] = a, b
    # Tiny outward margin against rounding, so that the cover stays conservative in float32.
    return CapsuleShape(p0, p1, r * (1 + 1e-6) + 1e-7)


def _clip_hull(hull_eq: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Vertices of {x : hull_eq x <= 0} intersected with the box lo <= x <= hi, or None when it is empty."""
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    box = []
    for i in range(3):
        e = np.zeros(4)
        e[i], e[3] = 1.0, -hi[i]
        box.append(e)
        e = np.zeros(4)
        e[i], e[3] = -1.0, lo[i]
        box.append(e)
    hs = np.vstack([hull_eq, np.array(box)])
    a, b = hs[:, :3], -hs[:, 3]
    norm = np.linalg.norm(a, axis=1)
    # Chebyshev centre: a strictly interior point, needed by HalfspaceIntersection.
    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[a, norm], b_ub=b, bounds=[(None, None)] * 3 + [(0, None)])
    if not res.success or res.x[3] < 1e-9:
        return None
    return HalfspaceIntersection(hs, res.x[:3]).intersections


def union_volume(caps: list[CapsuleShape], n: int = 40000) -> float:
    """Volume of a union of capsules, by quasi-Monte Carlo over their bounding box (deterministic)."""
    lo = np.min([np.minimum(c.p0, c.p1) - c.radius for c in caps], axis=0)
    hi = np.max([np.maximum(c.p0, c.p1) + c.radius for c in caps], axis=0)
    u = _halton(n)
    pts = lo + u * (hi - lo)
    return float(point_in_capsules(pts, caps).mean() * np.prod(hi - lo))


def _halton(n: int) -> np.ndarray:
    out = np.empty((n, 3))
    for d, base in enumerate((2, 3, 5)):
        i = np.arange(1, n + 1)
        f, r = np.ones(n), np.zeros(n)
        while np.any(i > 0):
            f = f / base
            r = r + f * (i % base)
            i = i // base
        out[:, d] = r
    return out


# Each extra capsule costs compute in every later kernel (and self pairs grow with its square).
_CAPSULE_PRICE = 0.12


def _cover(pieces, symmetric: bool = False) -> list[CapsuleShape]:
    """Best cover over axes and grid sizes; ``pieces(axis, n1, n2)`` yields the vertex sets of the cells."""
    best = None
    for axis in range(3):
        for n1, n2 in itertools.product(range(1, 5), range(1, 5)):
            if n1 * n2 > MAX_CAPSULES_PER_GEOM:
                continue
            caps = [_fit_piece(v, axis, symmetric) for v in pieces(axis, n1, n2)]
            if not caps:
                continue
            score = union_volume(caps, 8000) * (1.0 + _CAPSULE_PRICE * (len(caps) - 1))
            if best is None or score < best[0]:
                best = (score, caps)
    return best[1]


def _grid_cells(lo: np.ndarray, hi: np.ndarray, axis: int, n1: int, n2: int):
    others = [i for i in range(3) if i != axis]
    e1 = np.linspace(lo[others[0]], hi[others[0]], n1 + 1)
    e2 = np.linspace(lo[others[1]], hi[others[1]], n2 + 1)
    for i, j in itertools.product(range(n1), range(n2)):
        clo, chi = lo.copy(), hi.copy()
        clo[others[0]], chi[others[0]] = e1[i], e1[i + 1]
        clo[others[1]], chi[others[1]] = e2[j], e2[j + 1]
        yield clo, chi


def cover_box(half: np.ndarray) -> list[CapsuleShape]:
    """Capsules (in the box frame) covering a box of half-extents ``half``."""
    half = np.asarray(half, float)

    def pieces(axis, n1, n2):
        for clo, chi in _grid_cells(-half, half, axis, n1, n2):
            yield np.array(list(itertools.product(*zip(clo, chi))), float)

    return _cover(pieces, symmetric=True)


def _hull_pieces(points: np.ndarray):
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    lo, hi = points.min(0), points.max(0)

    def pieces(axis, n1, n2):
        for clo, chi in _grid_cells(lo, hi, axis, n1, n2):
            v = _clip_hull(hull.equations, clo, chi)
            if v is not None and len(v) >= 4:
                yield v

    return pieces


def cover_cylinder(radius: float, half_height: float) -> list[CapsuleShape]:
    """Capsules covering a z-axis cylinder; the circle is replaced by a circumscribed polygon (conservative)."""
    ang = np.linspace(0.0, 2 * np.pi, _CYLINDER_SIDES, endpoint=False)
    rr = radius / np.cos(np.pi / _CYLINDER_SIDES)
    ring = np.c_[rr * np.cos(ang), rr * np.sin(ang)]
    pts = np.vstack([np.c_[ring, np.full(len(ring), -half_height)], np.c_[ring, np.full(len(ring), half_height)]])
    # Along the axis one capsule of the cylinder's radius is always a candidate: it is exact in cross-section.
    single = _fit_piece(pts, 2)
    caps = _cover(_hull_pieces(pts))
    if union_volume(caps, 8000) * (1 + _CAPSULE_PRICE * (len(caps) - 1)) > union_volume([single], 8000):
        return [single]
    return caps


def cover_points(points: np.ndarray) -> tuple[list[CapsuleShape], np.ndarray, np.ndarray]:
    """Capsules covering the convex hull of a mesh's vertices, in the mesh frame.

    The cut axes are those of the hull's oriented bounding box (found with trimesh). Returns the capsules and
    the rotation/translation of that box frame (for reference in tests).
    """
    import trimesh

    hull = trimesh.Trimesh(vertices=np.asarray(points, float)).convex_hull
    to_box, _ = trimesh.bounds.oriented_bounds(hull)
    rot, trans = to_box[:3, :3], to_box[:3, 3]
    local = hull.vertices @ rot.T + trans
    caps = _cover(_hull_pieces(local))
    inv_r = rot.T
    out = [CapsuleShape((c.p0 - trans) @ inv_r.T, (c.p1 - trans) @ inv_r.T, c.radius) for c in caps]
    return out, rot, trans


def point_in_capsules(points: np.ndarray, caps: list[CapsuleShape]) -> np.ndarray:
    """Boolean mask (N,): which points lie inside at least one capsule."""
    inside = np.zeros(len(points), bool)
    for c in caps:
        d = c.p1 - c.p0
        dd = float(d @ d)
        t = np.clip(((points - c.p0) @ d) / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(points))
        closest = c.p0 + t[:, None] * d
        inside |= np.sum((points - closest) ** 2, axis=1) <= c.radius**2
    return inside
