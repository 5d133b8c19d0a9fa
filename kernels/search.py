"""Per-configuration reductions for the hand search's batched checks, so that only (B,) or (B, n) values leave the
device: the free test over every capsule and self pair, and the repulsion step's penalty gradient.

The distance kernels write one value (and one gradient row) per capsule and per self pair; for the default robot
that is 24 + 218 rows of 22 floats per configuration, which the host would otherwise read back and sum.
"""

import warp as wp

from camp_warp.kernels.distance import BOUND_SLACK, capsule_clear, capsule_pair
from camp_warp.kernels.fk import fk_row

wp.set_module_options({"enable_backward": False})


@wp.kernel
def free_kernel(
    # Model:
    body_parent: wp.array(dtype=int),
    body_pos: wp.array(dtype=wp.vec3),
    body_quat: wp.array(dtype=wp.quat),
    body_jntadr: wp.array(dtype=int),
    body_jntnum: wp.array(dtype=int),
    jnt_type: wp.array(dtype=int),
    jnt_qidx: wp.array(dtype=int),
    jnt_pos: wp.array(dtype=wp.vec3),
    jnt_axis: wp.array(dtype=wp.vec3),
    jnt_qpos0: wp.array(dtype=float),
    capsule_body: wp.array(dtype=int),
    capsule_p0: wp.array(dtype=wp.vec3),
    capsule_p1: wp.array(dtype=wp.vec3),
    capsule_radius: wp.array(dtype=float),
    lower: wp.array(dtype=wp.float64),     # (n,) exact joint limits
    upper: wp.array(dtype=wp.float64),
    # The check:
    checked: wp.array(dtype=int),          # capsules checked against the obstacles
    pairs: wp.array(dtype=wp.vec2i),       # self pairs checked
    npair: int,
    nbody: int,                            # the bodies the checked capsules and pairs hang from are among the first nbody
    margin: float,
    # Scenes:
    item_scene: wp.array(dtype=int),
    obs_start: wp.array(dtype=int),
    obs_type: wp.array(dtype=int),
    obs_pos: wp.array(dtype=wp.vec3),
    obs_quat: wp.array(dtype=wp.quat),
    obs_size: wp.array(dtype=wp.vec3),
    obs_plane_start: wp.array(dtype=int),
    obs_planes: wp.array(dtype=wp.vec4),
    obs_radius: wp.array(dtype=float),
    # Data in:
    q_in: wp.array2d(dtype=wp.float64),    # (B, k): the first k joints; the rest are ``held``
    held: wp.array(dtype=wp.float64),      # (n - k,)
    stop_at_first: int,                    # 1: once any configuration is found in collision, skip the rest
    # Scratch, (B, n), (B, nbody) and (B, ncapsule):
    q32: wp.array2d(dtype=float),
    xpos: wp.array2d(dtype=wp.vec3),
    xquat: wp.array2d(dtype=wp.quat),
    janchor: wp.array2d(dtype=wp.vec3),
    jaxis: wp.array2d(dtype=wp.vec3),
    p0: wp.array2d(dtype=wp.vec3),
    p1: wp.array2d(dtype=wp.vec3),
    # Data out:
    ok: wp.array(dtype=int),               # (B,) 1 where free
    any_bad: wp.array(dtype=int),          # (1,) set to 1 where a configuration is not free (never cleared here)
):
    """The free test of configuration i in one thread: within the joint limits (the first k joints), every checked
    capsule more than ``margin`` from its scene's obstacles and no checked self pair touching, stopping at the
    first failure. The same verdicts as ``fk_bodies_kernel``, ``capsules_kernel``, ``world_distance_kernel`` and
    ``self_distance_kernel`` read against the margin (the same functions on the same float32 values).

    With ``stop_at_first`` a thread returns at once once ``any_bad`` is set: Warp's CPU device runs the threads in
    order, so a motion's check ends at its first configuration in collision (on CUDA it only saves work)."""
    i = wp.tid()
    if stop_at_first != 0 and any_bad[0] != 0:
        ok[i] = 0
        return
    k = q_in.shape[1]
    n = q32.shape[1]
    good = int(1)
    for j in range(n):
        if j < k:
            x = q_in[i, j]
            if x < lower[j] or x > upper[j]:
                good = 0
            q32[i, j] = float(x)
        else:
            q32[i, j] = float(held[j - k])
    if good != 0:
        fk_row(i, body_parent, body_pos, body_quat, body_jntadr, body_jntnum, jnt_type, jnt_qidx, jnt_pos, jnt_axis,
               jnt_qpos0, q32, xpos, xquat, janchor, jaxis, nbody)
        s = item_scene[i]
        for m in range(checked.shape[0]):
            c = checked[m]
            b = capsule_body[c]
            a0 = xpos[i, b] + wp.quat_rotate(xquat[i, b], capsule_p0[c])   # capsules_kernel's endpoints
            a1 = xpos[i, b] + wp.quat_rotate(xquat[i, b], capsule_p1[c])
            p0[i, c] = a0
            p1[i, c] = a1
            if capsule_clear(a0, a1, capsule_radius[c], s, obs_start, obs_type, obs_pos, obs_quat, obs_size,
                             obs_plane_start, obs_planes, obs_radius, margin) == 0:
                good = 0
                break
    if good != 0:
        for p in range(npair):
            ca = pairs[p][0]
            cb = pairs[p][1]
            a0 = p0[i, ca]
            a1 = p1[i, ca]
            b0 = p0[i, cb]
            b1 = p1[i, cb]
            # Passed over where the capsules' bounding balls are apart (by more than BOUND_SLACK).
            reach = 0.5 * (wp.length(a1 - a0) + wp.length(b1 - b0)) + capsule_radius[ca] + capsule_radius[cb]
            if wp.length(0.5 * (a0 + a1) - 0.5 * (b0 + b1)) - reach > BOUND_SLACK:
                continue
            if capsule_pair(a0, a1, capsule_radius[ca], b0, b1, capsule_radius[cb]).dist <= 0.0:
                good = 0
                break
    ok[i] = good
    if good == 0:
        any_bad[0] = 1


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
    col0: int,                               # the first column compared (the ones before are not)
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
            for c in range(col0, a.shape[1]):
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


@wp.kernel
def uniform_kernel(
    seed: wp.array(dtype=int),               # (A,) one stream per row
    out: wp.array2d(dtype=float),            # (A, k) out: uniform in [0, 1)
):
    """Counter-based draws: value j of row a depends only on (seed[a], j), never on the other rows or the launch."""
    a, j = wp.tid()
    state = wp.rand_init(seed[a], j)
    out[a, j] = wp.randf(state)


@wp.kernel
def row_min_kernel(
    values: wp.array2d(dtype=float),            # (B, m)
    cols: wp.array(dtype=int),                  # (k,) k >= 1 columns of values
    out: wp.array(dtype=float),                 # (B,) out: the smallest of values[b, cols]
):
    """Per row, the smallest value among the given columns (a distance read back as one number per configuration
    instead of a row per capsule)."""
    b = wp.tid()
    best = values[b, cols[0]]
    for k in range(1, cols.shape[0]):
        best = wp.min(best, values[b, cols[k]])
    out[b] = best
