"""Conservative, tight capsule covers of MuJoCo collision geoms.

Capsules and spheres are taken exactly. A box, a cylinder or a mesh (its convex hull, which is what MuJoCo collides)
is covered by a row or grid of parallel capsules: the geom is cut into prisms along one axis, and each piece gets
the smallest capsule (over a scan of radii, with the axis through the centre of the piece's smallest enclosing
circle) that contains all of the piece's vertices. A convex piece whose vertices lie in a capsule lies in it, so
the cover is conservative; trying every axis and a few grid sizes and keeping the smallest total volume keeps it
tight (a flat box gets several thin capsules, not one fat one).
"""

from __future__ import annotations

import functools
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
    span = float(s.max() - s.min())
    # The scan of radii, all at once (each radius's numbers are the ones a loop over them computes).
    radii = np.linspace(max(rho_max, 1e-9), max(rho_max, 1e-9) + 0.5 * span + 1e-9, 41)
    reach = np.sqrt(np.maximum(radii[:, None] * radii[:, None] - rho * rho, 0.0))     # (41, V)
    a = np.min(s + reach, axis=1)
    b = np.max(s - reach, axis=1)
    sphere = a > b   # a sphere is enough; put it where it contains every vertex, if it can
    mid = 0.5 * (a + b)
    fits = np.all((s - mid[:, None]) ** 2 + rho ** 2 <= (radii * radii * (1 + 1e-12))[:, None], axis=1)
    a, b = np.where(sphere, mid, a), np.where(sphere, mid, b)
    vol = np.pi * radii * radii * (b - a) + 4.0 / 3.0 * np.pi * radii ** 3
    vol[sphere & ~fits] = np.inf
    k = int(np.argmin(vol))      # the first of equal volumes, as the loop kept it
    a, b, r = float(a[k]), float(b[k]), float(radii[k])
    p0 = np.zeros(3)
    p1 = np.zeros(3)
    p0[others] = c2
    p1[others] = c2
    p0[axis], p1[axis] = a, b
    # Tiny outward margin against rounding, so that the cover stays conservative in float32.
    return CapsuleShape(p0, p1, r * (1 + 1e-6) + 1e-7)


# Box corners and edges as index patterns over (lo, hi) per axis.
_CORNERS = np.array(list(itertools.product((0, 1), repeat=3)))
_BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                       if np.sum(_CORNERS[i] != _CORNERS[j]) == 1])


def _hull_parts(hull) -> tuple:
    """What ``_clip_hull`` reads of a hull, computed once per hull: its facet planes, vertices, edges (start and
    direction) and the tolerance of its inside tests."""
    parts = getattr(hull, "_camp_parts", None)
    if parts is None:
        tri = hull.simplices
        edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1), axis=0)
        u = hull.points[edges[:, 0]]
        parts = (hull.equations, hull.points[hull.vertices], u, hull.points[edges[:, 1]] - u,
                 1e-12 * max(1.0, float(np.abs(hull.points).max())))
        hull._camp_parts = parts
    return parts


def _clip_hull(hull, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Vertices of a convex hull (scipy ``ConvexHull``) intersected with the box lo <= x <= hi, or None when the
    intersection has no interior (thinner than 1e-9 m).

    Every vertex of the intersection is where three of the two polytopes' planes meet inside both: a hull vertex
    inside the box, a box corner inside the hull, a hull edge through a box face, or a box edge through a hull
    facet. All four kinds are found at once, so the points returned contain the intersection's vertices (and
    points on its boundary besides, which change nothing of a cover that contains them).
    """
    eq, pts, u, d, tol = _hull_parts(hull)

    def in_box(x):
        return np.all((x >= lo - tol) & (x <= hi + tol), axis=-1)

    def in_hull(x):
        return np.all(x @ eq[:, :3].T + eq[:, 3] <= tol, axis=-1)

    found = [pts[in_box(pts)]]
    corners = np.where(_CORNERS == 0, lo, hi)
    found.append(corners[in_hull(corners)])
    # Hull edges (from the facets' triangles) through the box's six face planes.
    for axis in range(3):
        for plane in (lo[axis], hi[axis]):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (plane - u[:, axis]) / d[:, axis]
            ok = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
            x = u[ok] + t[ok, None] * d[ok]
            x[:, axis] = plane
            found.append(x[in_box(x)])
    # Box edges through the hull's facets: each edge's part inside the hull (the parameters where it enters and
    # leaves, clipped against every facet plane at once); its ends are the points.
    p0, p1 = corners[_BOX_EDGES[:, 0]], corners[_BOX_EDGES[:, 1]]
    e = p1 - p0
    a = p0 @ eq[:, :3].T + eq[:, 3]                 # (12, F): the facet's value at the edge's start
    b = e @ eq[:, :3].T                             # its change along the edge
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -a / b
    t_lo = np.maximum(0.0, np.max(np.where(b < 0, t, -np.inf), axis=1))
    t_hi = np.minimum(1.0, np.min(np.where(b > 0, t, np.inf), axis=1))
    crosses = (t_lo <= t_hi) & ~np.any((b == 0) & (a > tol), axis=1)
    for tt in (t_lo, t_hi):
        found.append((p0 + tt[:, None] * e)[crosses])
    out = np.concatenate(found)
    if len(out) < 4 or np.any(out.max(axis=0) - out.min(axis=0) < 2e-9):
        return None
    return out


def union_volume(caps: list[CapsuleShape], n: int = 40000) -> float:
    """Volume of a union of capsules, by quasi-Monte Carlo over their bounding box (deterministic)."""
    lo = np.min([np.minimum(c.p0, c.p1) - c.radius for c in caps], axis=0)
    hi = np.max([np.maximum(c.p0, c.p1) + c.radius for c in caps], axis=0)
    u = _halton(n)
    pts = lo + u * (hi - lo)
    return float(point_in_capsules(pts, caps).mean() * np.prod(hi - lo))


@functools.lru_cache(maxsize=4)
def _halton(n: int) -> np.ndarray:
    """The first n points of the 3-D Halton sequence (bases 2, 3, 5), computed once per n (read-only)."""
    out = np.empty((n, 3))
    for d, base in enumerate((2, 3, 5)):
        i = np.arange(1, n + 1)
        f, r = np.ones(n), np.zeros(n)
        while np.any(i > 0):
            f = f / base
            r = r + f * (i % base)
            i = i // base
        out[:, d] = r
    out.flags.writeable = False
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
            v = _clip_hull(hull, clo, chi)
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


# A geom's cover with its volume over the geom's (Robot.geom_volume_ratio), per geom type.
def box_cover_and_ratio(half: np.ndarray) -> tuple[list[CapsuleShape], float]:
    shapes = cover_box(half)
    return shapes, union_volume(shapes) / float(8 * np.prod(half))


def cylinder_cover_and_ratio(radius_half_height: np.ndarray) -> tuple[list[CapsuleShape], float]:
    r, h = float(radius_half_height[0]), float(radius_half_height[1])
    shapes = cover_cylinder(r, h)
    return shapes, union_volume(shapes) / float(np.pi * radius_half_height[0] ** 2 * 2 * radius_half_height[1])


def mesh_cover_and_ratio(verts: np.ndarray) -> tuple[list[CapsuleShape], float]:
    """(Against the volume of the vertices' convex hull, which is what MuJoCo collides.)"""
    import trimesh

    shapes, _, _ = cover_points(verts)
    return shapes, union_volume(shapes) / float(trimesh.Trimesh(vertices=verts).convex_hull.volume)
