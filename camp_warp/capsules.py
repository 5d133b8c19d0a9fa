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


def _enclosing_circle_centers(pts: np.ndarray) -> np.ndarray:
    """Approximate centres (P, 2) of the smallest circles enclosing P sets of 2-D points (P, V, 2), by
    Badoiu-Clarkson iterations, all sets at once."""
    x, y = pts[:, :, 0], pts[:, :, 1]
    dx, dy = np.empty(x.shape), np.empty(y.shape)
    c = 0.5 * (pts.min(1) + pts.max(1))
    rows = np.arange(len(pts))
    for k in range(1, 100):
        np.subtract(x, c[:, :1], out=dx)
        np.subtract(y, c[:, 1:], out=dy)
        dx *= dx
        dy *= dy
        dx += dy
        far = pts[rows, np.argmax(dx, axis=1)]
        c = c + (far - c) / (k + 1)
    return c


def _linspace_rows(start: np.ndarray, stop: np.ndarray, num: int) -> np.ndarray:
    """``np.linspace(start[i], stop[i], num)`` for every i (P,) as rows (P, num), each the numbers it gives."""
    delta = stop - start
    step = delta / (num - 1)
    y = np.arange(num, dtype=float)
    y = np.where((step == 0)[:, None], y / (num - 1) * delta[:, None], y * step[:, None]) + start[:, None]
    y[:, -1] = stop
    return y


def _fit_pieces(pieces: list[np.ndarray], axis: int, symmetric: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """For each vertex set (V_i, 3), in local coordinates, the smallest capsule along coordinate ``axis`` that
    contains its convex hull; all at once. Returns the capsules' ends (P, 2, 3) and radii (P,).

    ``symmetric`` says the cross-sections are centrally symmetric (box cells), so their bounding-box centres are the
    centres of their enclosing circles.
    """
    if not pieces:
        return np.zeros((0, 2, 3)), np.zeros(0)
    others = [i for i in range(3) if i != axis]
    sizes = np.array([len(v) for v in pieces])
    # Padded with copies of each set's first vertex, which move no minimum, maximum or farthest point.
    verts = np.stack([v if len(v) == sizes.max() else np.concatenate([v, np.repeat(v[:1], sizes.max() - len(v), 0)])
                      for v in pieces])
    proj = verts[:, :, others]                                   # (P, V, 2)
    c2 = 0.5 * (proj.min(1) + proj.max(1)) if symmetric else _enclosing_circle_centers(proj)
    ends, radius = np.empty((len(pieces), 2, 3)), np.empty(len(pieces))
    # The radius scans in groups of sets of about one size, so that little of the padding is scanned.
    order = np.argsort(sizes, kind="stable")
    first = 0
    while first < len(order):
        last = first + 1
        while last < len(order) and sizes[order[last]] <= 1.3 * sizes[order[first]] + 16:
            last += 1
        group = order[first:last]
        ends[group], radius[group] = _scan_radii(verts[group, : sizes[group].max()], c2[group], axis, others)
        first = last
    return ends, radius


def _scan_radii(verts: np.ndarray, c2: np.ndarray, axis: int, others: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The smallest capsules (ends (P, 2, 3), radii (P,)) along ``axis`` through the centres ``c2`` (P, 2) that
    contain the vertex sets (P, V, 3), over a scan of 41 radii each."""
    dx, dy = verts[:, :, others[0]] - c2[:, :1], verts[:, :, others[1]] - c2[:, 1:]
    rho = np.sqrt(dx * dx + dy * dy)                             # (P, V)
    s = verts[:, :, axis]
    start = np.maximum(rho.max(1), 1e-9)
    # Each radius's numbers are the ones a loop over the radii computes.
    radii = _linspace_rows(start, start + 0.5 * (s.max(1) - s.min(1)) + 1e-9, 41)        # (P, 41)
    # In place, in two (P, 41, V) buffers: fresh temporaries of this size cost more than the arithmetic.
    reach = np.subtract(radii[:, :, None] * radii[:, :, None], (rho * rho)[:, None, :])
    np.maximum(reach, 0.0, out=reach)
    np.sqrt(reach, out=reach)
    end = np.add(s[:, None, :], reach)
    a = end.min(2)
    b = np.subtract(s[:, None, :], reach, out=end).max(2)
    sphere = a > b   # a sphere is enough; put it where it contains every vertex, if it can
    mid = 0.5 * (a + b)
    fits = np.ones_like(sphere)                                 # (read only where a sphere is enough)
    p, k = np.nonzero(sphere)
    fits[p, k] = np.all((s[p] - mid[p, k, None]) ** 2 + (rho ** 2)[p]
                        <= (radii[p, k] * radii[p, k] * (1 + 1e-12))[:, None], axis=1)
    a, b = np.where(sphere, mid, a), np.where(sphere, mid, b)
    vol = np.pi * radii * radii * (b - a) + 4.0 / 3.0 * np.pi * radii ** 3
    vol[sphere & ~fits] = np.inf
    k = np.argmin(vol, axis=1)      # the first of equal volumes, as a loop over the radii keeps it
    rows = np.arange(len(verts))
    ends = np.zeros((len(verts), 2, 3))
    ends[:, :, others] = c2[:, None, :]
    ends[:, 0, axis], ends[:, 1, axis] = a[rows, k], b[rows, k]
    # Tiny outward margin against rounding, so that the cover stays conservative in float32.
    return ends, radii[rows, k] * (1 + 1e-6) + 1e-7


# Box corners and edges as index patterns over (lo, hi) per axis.
_CORNERS = np.array(list(itertools.product((0, 1), repeat=3)))
_BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                       if np.sum(_CORNERS[i] != _CORNERS[j]) == 1])


def _hull_parts(hull) -> tuple:
    """What ``_clip_hull`` reads of a hull, computed once per hull: its facet planes, vertices, edges (start and
    direction), the tolerance of its inside tests, and memos of which vertices lie on which side of a plane
    x[axis] = value and of where the edges cross it (cells of one grid share planes, and grids share them too)."""
    parts = getattr(hull, "_camp_parts", None)
    if parts is None:
        tri = hull.simplices
        edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1), axis=0)
        u = hull.points[edges[:, 0]]
        parts = (hull.equations, hull.points[hull.vertices], u, hull.points[edges[:, 1]] - u,
                 1e-12 * max(1.0, float(np.abs(hull.points).max())), {}, {})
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
    eq, pts, u, d, tol, sides, crossings = _hull_parts(hull)

    def in_box(x):
        return np.all((x >= lo - tol) & (x <= hi + tol), axis=-1)

    def in_hull(x):
        return np.all(x @ eq[:, :3].T + eq[:, 3] <= tol, axis=-1)

    inside = None
    for axis in range(3):            # in_box(pts), one memo of each of the six face planes
        for bound, above in ((float(lo[axis]), True), (float(hi[axis]), False)):
            side = sides.get((axis, bound, above))
            if side is None:
                side = sides[axis, bound, above] = (pts[:, axis] >= bound - tol if above else
                                                    pts[:, axis] <= bound + tol)
            inside = side if inside is None else inside & side
    found = [pts[inside]]
    corners = np.where(_CORNERS == 0, lo, hi)
    found.append(corners[in_hull(corners)])
    # Hull edges (from the facets' triangles) through the box's six face planes.
    through = []
    for axis in range(3):
        for plane in (float(lo[axis]), float(hi[axis])):
            x = crossings.get((axis, plane))
            if x is None:
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (plane - u[:, axis]) / d[:, axis]
                ok = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
                x = u[ok] + t[ok, None] * d[ok]
                x[:, axis] = plane
                crossings[axis, plane] = x
            through.append(x)
    through = np.concatenate(through)
    found.append(through[in_box(through)])
    # Box edges through the hull's facets: each edge's part inside the hull (the parameters where it enters and
    # leaves, clipped against every facet plane at once); its ends are the points.
    p0, p1 = corners[_BOX_EDGES[:, 0]], corners[_BOX_EDGES[:, 1]]
    e = p1 - p0
    a = p0 @ eq[:, :3].T + eq[:, 3]                 # (12, F): the facet's value at the edge's start
    b = e @ eq[:, :3].T                             # its change along the edge
    with np.errstate(divide="ignore", invalid="ignore"):
        t = a / b                                   # where the edge meets the facet's plane is at -t
    t_lo = np.maximum(0.0, -np.min(np.where(b < 0, t, np.inf), axis=1))
    t_hi = np.minimum(1.0, -np.max(np.where(b > 0, t, -np.inf), axis=1))
    crosses = (t_lo <= t_hi) & ~np.any((b == 0) & (a > tol), axis=1)
    for tt in (t_lo, t_hi):
        found.append((p0 + tt[:, None] * e)[crosses])
    out = np.concatenate(found)
    if len(out) < 4 or np.any(out.max(axis=0) - out.min(axis=0) < 2e-9):
        return None
    return out


def union_volume(caps: list[CapsuleShape], n: int = 40000) -> float:
    """Volume of a union of capsules, by quasi-Monte Carlo over their bounding box (deterministic)."""
    p0, p1 = np.array([c.p0 for c in caps]), np.array([c.p1 for c in caps])
    radius = np.array([c.radius for c in caps])
    if np.count_nonzero(np.any(p0 != p1, axis=0)) <= 1:      # the segments all run along one axis
        return _aligned_union_volume(np.stack([p0, p1], axis=1), radius, n)
    lo = np.min(np.minimum(p0, p1) - radius[:, None], axis=0)
    hi = np.max(np.maximum(p0, p1) + radius[:, None], axis=0)
    return float(point_in_capsules(lo + _halton(n) * (hi - lo), caps).mean() * np.prod(hi - lo))


def _aligned_union_volume(ends: np.ndarray, radius: np.ndarray, n: int, scratch: np.ndarray | None = None) -> float:
    """``union_volume`` of capsules (ends (K, 2, 3), radii (K,)) whose segments all run along one coordinate axis,
    the number it gives; ``scratch`` (3, >= K, >= n) holds the temporaries."""
    p0, p1 = ends[:, 0], ends[:, 1]
    lo = np.min(np.minimum(p0, p1) - radius[:, None], axis=0)
    hi = np.max(np.maximum(p0, p1) + radius[:, None], axis=0)
    moving = np.flatnonzero(np.any(p0 != p1, axis=0))
    if scratch is None:
        scratch = np.empty((3, len(radius), n))
    inside = _in_aligned_capsules(lo[:, None] + _halton_columns(n) * (hi - lo)[:, None], p0, p1,
                                  np.array([float(r) ** 2 for r in radius]), int(moving[0]) if len(moving) else 0,
                                  scratch[:, : len(radius), :n])
    return float(np.count_nonzero(inside) / n * np.prod(hi - lo))


def _in_aligned_capsules(cols: np.ndarray, p0: np.ndarray, p1: np.ndarray, radius2: np.ndarray, axis: int,
                         out: np.ndarray) -> np.ndarray:
    """``point_in_capsules`` for points given as columns (3, N) and K capsules (ends (K, 3), squared radii (K,))
    whose segments all run along coordinate ``axis``, all capsules at once, with ``out`` (3, K, N) as scratch.

    Each number is the one ``point_in_capsules`` computes: the other two components of a segment are zero, so its
    dot products are one product each, and its closest points differ from its start only along ``axis``.
    """
    d = (p1 - p0)[:, axis, None]                    # (K, 1)
    dd = d * d
    # In place: fresh temporaries of this size cost more than the arithmetic.
    sq = [np.subtract(cols[i], p0[:, i, None], out=out[i]) for i in range(3)]
    t = sq[axis]
    t *= d
    with np.errstate(divide="ignore", invalid="ignore"):
        t /= dd
    np.clip(t, 0.0, 1.0, out=t)
    t[dd[:, 0] == 0] = 0.0
    t *= d
    t += p0[:, axis, None]                          # the closest point along the axis
    np.subtract(cols[axis], t, out=t)
    for q in sq:
        q *= q
    sq[0] += sq[1]                                  # left to right, as np.sum(axis=1) adds
    sq[0] += sq[2]
    return np.any(sq[0] <= radius2[:, None], axis=0)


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


@functools.lru_cache(maxsize=4)
def _halton_columns(n: int) -> np.ndarray:
    """``_halton(n)`` as contiguous columns (3, n) (read-only)."""
    out = np.ascontiguousarray(_halton(n).T)
    out.flags.writeable = False
    return out


# Each extra capsule costs compute in every later kernel (and self pairs grow with its square).
_CAPSULE_PRICE = 0.12
# The grids (n1, n2) of cells a geom is cut into, across the two axes besides the capsules' own.
_GRIDS = [(n1, n2) for n1, n2 in itertools.product(range(1, 5), range(1, 5)) if n1 * n2 <= MAX_CAPSULES_PER_GEOM]


def _cover(pieces, symmetric: bool = False) -> list[CapsuleShape]:
    """Best cover over axes and grid sizes; ``pieces(axis, n1, n2)`` gives the vertex sets (V, 3) of the
    cells."""
    best = None
    scratch = np.empty((3, MAX_CAPSULES_PER_GEOM, 8000))
    for axis in range(3):
        cells = [list(pieces(axis, n1, n2)) for n1, n2 in _GRIDS]
        ends, radius = _fit_pieces([v for c in cells for v in c], axis, symmetric)
        first = 0
        for c in cells:
            last = first + len(c)
            if c:
                score = (_aligned_union_volume(ends[first:last], radius[first:last], 8000, scratch)
                         * (1.0 + _CAPSULE_PRICE * (len(c) - 1)))
                if best is None or score < best[0]:
                    best = (score, ends[first:last], radius[first:last])
            first = last
    return _shapes(best[1], best[2])


def _shapes(ends: np.ndarray, radius: np.ndarray) -> list[CapsuleShape]:
    return [CapsuleShape(p0, p1, float(r)) for (p0, p1), r in zip(ends, radius)]


def _grid_cells(lo: np.ndarray, hi: np.ndarray, axis: int, n1: int, n2: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (n1 * n2, 3) of the cells of the box lo-hi cut n1 x n2 across ``axis``, row by
    row."""
    others = [i for i in range(3) if i != axis]
    e1 = np.linspace(lo[others[0]], hi[others[0]], n1 + 1)
    e2 = np.linspace(lo[others[1]], hi[others[1]], n2 + 1)
    clo, chi = np.empty((n1 * n2, 3)), np.empty((n1 * n2, 3))
    clo[:], chi[:] = lo, hi
    clo[:, others[0]], chi[:, others[0]] = np.repeat(e1[:-1], n2), np.repeat(e1[1:], n2)
    clo[:, others[1]], chi[:, others[1]] = np.resize(e2[:-1], n1 * n2), np.resize(e2[1:], n1 * n2)
    return clo, chi


def cover_box(half: np.ndarray) -> list[CapsuleShape]:
    """Capsules (in the box frame) covering a box of half-extents ``half``."""
    half = np.asarray(half, float)

    def pieces(axis, n1, n2):
        clo, chi = _grid_cells(-half, half, axis, n1, n2)
        return np.where(_CORNERS == 0, clo[:, None], chi[:, None])       # (cells, 8, 3)

    return _cover(pieces, symmetric=True)


def _hull_pieces(points: np.ndarray):
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    lo, hi = points.min(0), points.max(0)

    def pieces(axis, n1, n2):
        for clo, chi in zip(*_grid_cells(lo, hi, axis, n1, n2)):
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
    single = _shapes(*_fit_pieces([pts], 2))[0]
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

    return _cover_hull(trimesh.Trimesh(vertices=np.asarray(points, float)).convex_hull)


def _cover_hull(hull) -> tuple[list[CapsuleShape], np.ndarray, np.ndarray]:
    """``cover_points`` of the vertices of a convex ``trimesh.Trimesh``."""
    import trimesh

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
        diff = points - closest           # its squares added left to right, as np.sum(axis=1) adds them
        inside |= diff[:, 0] ** 2 + diff[:, 1] ** 2 + diff[:, 2] ** 2 <= c.radius**2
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

    hull = trimesh.Trimesh(vertices=verts).convex_hull
    shapes, _, _ = _cover_hull(hull)
    return shapes, union_volume(shapes) / float(hull.volume)
