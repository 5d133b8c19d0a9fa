"""Per-configuration reductions for the hand search's batched checks, so that only (B,) or (B, n) values leave the
device: the free test over every capsule and self pair, and the repulsion step's penalty gradient.

The distance kernels write one value (and one gradient row) per capsule and per self pair; for the default robot
that is 24 + 218 rows of 22 floats per configuration, which the host would otherwise read back and sum.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def clear_kernel(
    dist: wp.array2d(dtype=float),      # (B, ncapsule) environment distances
    margin: float,
    dself: wp.array2d(dtype=float),     # (B, npair) self distances (npair may be 0)
    nself: int,
    ok: wp.array(dtype=int),            # (B,) out: 1 where every capsule clears the margin and no pair touches
):
    b = wp.tid()
    good = int(1)
    for c in range(dist.shape[1]):
        if dist[b, c] <= margin:
            good = 0
    for p in range(nself):
        if dself[b, p] <= 0.0:
            good = 0
    ok[b] = good


@wp.kernel
def penetrating_rows_kernel(
    dist: wp.array2d(dtype=float),      # (B, ncapsule)
    margin: float,
    dself: wp.array2d(dtype=float),     # (B, npair)
    nself: int,
    self_margin: float,
    rows: wp.array2d(dtype=int),        # (B, ncapsule + nself) out: the rows below their margin, capsules first
    nrows: wp.array(dtype=int),         # (B,) out: how many
):
    """Per configuration, the distance rows below their margin, in order: capsule c as c, self pair p as
    ncapsule + p. The push's per-joint sums then run over these few rows instead of all of them."""
    b = wp.tid()
    m = int(0)
    ncap = dist.shape[1]
    for c in range(ncap):
        if margin - dist[b, c] > 0.0:
            rows[b, m] = c
            m += 1
    for p in range(nself):
        if self_margin - dself[b, p] > 0.0:
            rows[b, m] = ncap + p
            m += 1
    nrows[b] = m


@wp.kernel
def penalty_move_kernel(
    dist: wp.array2d(dtype=float),      # (B, ncapsule)
    grad: wp.array3d(dtype=float),      # (B, ncapsule, n) d dist / d q
    margin: float,
    dself: wp.array2d(dtype=float),     # (B, npair)
    gself: wp.array3d(dtype=float),     # (B, npair, n), unread when no row is a self pair
    self_margin: float,
    rows: wp.array2d(dtype=int),        # (B, ...) from penetrating_rows_kernel
    nrows: wp.array(dtype=int),
    movable: wp.array(dtype=int),       # (n,) 1 for the joints the step may move
    move: wp.array2d(dtype=float),      # (B, n) out: minus the gradient of sum (margin - d)^2 over penetrating rows
):
    b, j = wp.tid()
    s = float(0.0)
    ncap = dist.shape[1]
    if movable[j] != 0:
        for m in range(nrows[b]):
            k = rows[b, m]
            if k < ncap:
                s += (margin - dist[b, k]) * grad[b, k, j]
            else:
                s += (self_margin - dself[b, k - ncap]) * gself[b, k - ncap, j]
    move[b, j] = 2.0 * s


@wp.kernel
def apply_move_kernel(
    q: wp.array2d(dtype=float),         # (B, n) in and out
    move: wp.array2d(dtype=float),      # (B, n)
    max_step: float,                    # largest joint change of one step [rad]
    lower: wp.array(dtype=float),       # (n,) joint limits
    upper: wp.array(dtype=float),
):
    """q += move, scaled so that no joint moves by more than max_step, then clipped to the limits."""
    b = wp.tid()
    n = q.shape[1]
    norm = float(0.0)
    for j in range(n):
        norm = wp.max(norm, wp.abs(move[b, j]))
    scale = float(0.0)
    if norm > 0.0:
        scale = wp.min(1.0, max_step / norm)
    for j in range(n):
        q[b, j] = wp.clamp(q[b, j] + scale * move[b, j], lower[j], upper[j])


@wp.kernel
def nearest_node_kernel(
    targets: wp.array2d(dtype=wp.float64),   # (S, h) sample targets of every guide
    owner: wp.array(dtype=int),              # (S,) the guide (block) of each sample
    nodes: wp.array2d(dtype=wp.float64),     # (N, h) the blocks' nodes, one block per guide
    start: wp.array(dtype=int),              # (G,) first row of each block
    count: wp.array(dtype=int),              # (G,) rows of each block (at least 1)
    best: wp.array(dtype=int),               # (S,) out: index in its block of the node nearest each target
):
    # Nearest in the max norm over the h coordinates, the first one on ties: in float64, the same index NumPy's
    # argmin of max(|target - node|) gives (subtraction is rounded alike, abs and max are exact).
    s = wp.tid()
    g = owner[s]
    first = start[g]
    pick = int(0)
    low = wp.float64(0.0)
    for i in range(count[g]):
        gap = wp.float64(0.0)
        for j in range(targets.shape[1]):
            d = wp.abs(targets[s, j] - nodes[first + i, j])
            if d > gap:
                gap = d
        if i == 0 or gap < low:
            low = gap
            pick = i
    best[s] = pick


CLOSEST_KEPT = 3   # closest pairs closest_pairs_kernel keeps per block pair


@wp.kernel
def closest_pairs_kernel(
    a: wp.array2d(dtype=wp.float64),         # (Na, h) rows of every A block
    b: wp.array2d(dtype=wp.float64),         # (Nb, h) rows of every B block
    a_start: wp.array(dtype=int),            # (P,) first row and row count of the pair's A block
    a_count: wp.array(dtype=int),
    b_start: wp.array(dtype=int),            # (P,) the same for its B block
    b_count: wp.array(dtype=int),
    flat: wp.array2d(dtype=int),             # (P, CLOSEST_KEPT) out: i * b_count + j of the closest (i, j), nearest first
    gap: wp.array2d(dtype=wp.float64),       # (P, CLOSEST_KEPT) out: their max-norm distances (inf where fewer)
):
    """Per block pair, the CLOSEST_KEPT closest (A row, B row) pairs in the max norm, ordered by distance and, among
    equal distances, by flat index: a stable sort's first CLOSEST_KEPT. In float64 the distances are NumPy's bit for
    bit (subtraction is rounded alike, abs and max are exact)."""
    p = wp.tid()
    v0 = wp.float64(wp.inf)
    v1 = wp.float64(wp.inf)
    v2 = wp.float64(wp.inf)
    k0 = int(-1)
    k1 = int(-1)
    k2 = int(-1)
    na = a_count[p]
    nb = b_count[p]
    for i in range(na):
        ra = a_start[p] + i
        for j in range(nb):
            rb = b_start[p] + j
            d = wp.float64(0.0)
            for c in range(a.shape[1]):
                e = wp.abs(a[ra, c] - b[rb, c])
                if e > d:
                    d = e
            k = i * nb + j
            # Strictly less: a later pair never passes an equal earlier one.
            if d < v2:
                if d < v1:
                    v2 = v1
                    k2 = k1
                    if d < v0:
                        v1 = v0
                        k1 = k0
                        v0 = d
                        k0 = k
                    else:
                        v1 = d
                        k1 = k
                else:
                    v2 = d
                    k2 = k
    flat[p, 0] = k0
    flat[p, 1] = k1
    flat[p, 2] = k2
    gap[p, 0] = v0
    gap[p, 1] = v1
    gap[p, 2] = v2
