"""The layered Hand-RRT's growth step on the device: sampling, extension, the repaired sample's bounds, midpoints and
insertion into fixed-capacity node pools, for every (guide, sample) of one layer at once, with no host transfer.

Node pools are (G, L, CAP, width) float64 (a node is [arm offset, hand]), with parents (G, L, CAP) and counts (G, L).
A step grows the guides still searching, ``guides`` (A,): their samples are rows i = a * S + s. Every random number comes from the counter-based stream of (seed[g], s): a sample's
draws depend on its guide's seed and its own index only.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

DRAWS = wp.constant(1024)   # stream offsets reserved per sample (a hand of up to 1000 joints)


@wp.kernel
def sample_kernel(
    nodes: wp.array4d(dtype=wp.float64),        # (G, L, CAP, W) the growing tree
    count: wp.array2d(dtype=int),               # (G, L)
    other: wp.array4d(dtype=wp.float64),        # the other tree
    other_count: wp.array2d(dtype=int),
    other_root: int,                            # the other tree's root layer
    layer: int,                                 # the layer grown from ...
    nxt: int,                                   # ... and the one grown into
    guides: wp.array(dtype=int),                # (A,) the guides still searching: sample rows i = a * S + s
    seed: wp.array(dtype=int),                  # (G,) this step's stream of each guide
    layers: wp.array3d(dtype=wp.float64),       # (G, L, na) the guides' arms
    scene_of: wp.array(dtype=int),              # (G,)
    lo: wp.array(dtype=wp.float64),             # (nh,) hand joint limits
    hi: wp.array(dtype=wp.float64),
    step: wp.float64,                           # hand step bound
    bound: wp.float64,                          # arm offset bound (0: none)
    interior: int,                              # 1: samples may move the arm offset
    at_end: int,                                # 1: nxt is the first or last layer (zero offset)
    offset_share: wp.float64,
    # out, per sample row i:
    drawn: wp.array(dtype=int),                 # (A,) 1 where the guide grows at this step
    target: wp.array2d(dtype=wp.float64),       # (A*S, nh) scratch
    raw: wp.array2d(dtype=wp.float64),          # (A*S, W) the extended node, before the push
    pidx: wp.array(dtype=int),                  # (A*S,) its parent in ``layer``
    q32: wp.array2d(dtype=float),               # (A*S, n) its configuration, for the push
    item: wp.array(dtype=int),                  # (2*A*S,) scene of each check row
):
    """RRT extension of one sample: a target (uniform in the joint box; a node of the other tree at ``nxt`` or,
    before that tree reaches it, its root; a small move around a random node; the parent's own hand; the straight
    hand), the nearest node of ``layer`` in the max norm (the first on ties; the random node for a small move),
    one step towards the target, and, with arm relaxation, an arm offset move."""
    a, s = wp.tid()
    S = raw.shape[0] // guides.shape[0]
    g = guides[a]
    i = a * S + s
    na = layers.shape[2]
    nh = lo.shape[0]
    cap = nodes.shape[2]
    item[i] = scene_of[g]
    item[raw.shape[0] + i] = scene_of[g]
    cur_n = count[g, layer]
    grows = int(0)
    if cur_n > 0 and count[g, nxt] < cap:
        grows = 1
    if s == 0:
        drawn[a] = grows
    if grows == 0:       # a placeholder inside the limits, so that the shared launches stay valid
        pidx[i] = 0
        for j in range(na):
            raw[i, j] = wp.float64(0.0)
            q32[i, j] = float(layers[g, nxt, j])
        for j in range(nh):
            raw[i, na + j] = lo[j]
            q32[i, na + j] = float(lo[j])
        return
    state = wp.rand_init(seed[g], s * DRAWS)
    kind = wp.float64(wp.randf(state))
    for j in range(nh):
        target[i, j] = lo[j] + (hi[j] - lo[j]) * wp.float64(wp.randf(state))
    goal_n = other_count[g, nxt]
    u_goal = wp.float64(wp.randf(state))
    u_pick = wp.float64(wp.randf(state))
    if kind < wp.float64(0.25):
        if goal_n > 0:
            k = wp.min(int(u_goal * wp.float64(goal_n)), goal_n - 1)
            for j in range(nh):
                target[i, j] = other[g, nxt, k, na + j]
        else:
            for j in range(nh):
                target[i, j] = other[g, other_root, 0, na + j]
    # Nearest node of the current layer to the target (hand joints, max norm, first on ties).
    best = int(0)
    low = wp.float64(0.0)
    for k in range(cur_n):
        gap = wp.float64(0.0)
        for j in range(nh):
            gap = wp.max(gap, wp.abs(target[i, j] - nodes[g, layer, k, na + j]))
        if k == 0 or gap < low:
            low = gap
            best = k
    if kind > wp.float64(0.8):           # small moves around a random node
        best = wp.min(int(u_pick * wp.float64(cur_n)), cur_n - 1)
    pidx[i] = best
    for j in range(nh):
        noise = wp.float64(0.3) * step * wp.float64(wp.randn(state))
        p = nodes[g, layer, best, na + j]
        t = target[i, j]
        if kind > wp.float64(0.8):
            t = p + noise
        elif kind > wp.float64(0.75):    # hold the parent's hand
            t = p
        elif kind > wp.float64(0.65):    # head for the straight hand
            t = wp.clamp(wp.float64(0.0), lo[j], hi[j])
        x = wp.clamp(p + wp.clamp(t - p, -step, step), lo[j], hi[j])
        raw[i, na + j] = x
        q32[i, na + j] = float(x)
    u = wp.float64(wp.randf(state))
    for j in range(na):
        arm = nodes[g, layer, best, j]
        off = -wp.float64(0.5) * bound + bound * wp.float64(wp.randf(state))
        if interior != 0:
            if u < offset_share:
                arm = wp.clamp(arm + off, -bound, bound)
            if u > wp.float64(1.0) - offset_share / wp.float64(2.0):
                arm = wp.float64(0.0)
        if at_end != 0:
            arm = wp.float64(0.0)
        raw[i, j] = arm
        q32[i, j] = float(layers[g, nxt, j] + arm)


@wp.kernel
def bounded_kernel(
    nodes: wp.array4d(dtype=wp.float64),        # (G, L, CAP, W) the growing tree
    guides: wp.array(dtype=int),                # (A,)
    layer: int,
    nxt: int,
    layers: wp.array3d(dtype=wp.float64),
    lower: wp.array(dtype=wp.float64),          # (n,) all joint limits
    upper: wp.array(dtype=wp.float64),
    step: wp.float64,
    bound: wp.float64,
    interior: int,
    raw: wp.array2d(dtype=wp.float64),          # (A*S, W)
    pidx: wp.array(dtype=int),
    q32: wp.array2d(dtype=float),               # (A*S, n) the pushed samples
    # out:
    bx: wp.array2d(dtype=wp.float64),           # (A*S, W) the pushed node within its bounds
    check: wp.array2d(dtype=wp.float64),        # (2*A*S, n) rows i: pushed, A*S + i: as drawn
):
    """The pushed sample within the limits, its arm offset within the bound (interior layers; elsewhere the drawn
    offset) and its hand within a step of the parent; and both configurations to check."""
    i = wp.tid()
    S = raw.shape[0] // guides.shape[0]
    g = guides[i // S]
    na = layers.shape[2]
    nw = raw.shape[1]
    p = pidx[i]
    for j in range(nw):
        q = wp.clamp(wp.float64(q32[i, j]), lower[j], upper[j])
        v = raw[i, j]
        if j < na:
            ref = layers[g, nxt, j]
            if interior != 0:
                v = wp.clamp(q - ref, -bound, bound)
            check[i, j] = ref + v
            check[raw.shape[0] + i, j] = ref + raw[i, j]
        else:
            par = nodes[g, layer, p, j]
            v = wp.clamp(q, par - step, par + step)
            check[i, j] = v
            check[raw.shape[0] + i, j] = raw[i, j]
        bx[i, j] = v


@wp.kernel
def midpoint_kernel(
    nodes: wp.array4d(dtype=wp.float64),
    guides: wp.array(dtype=int),
    layer: int,
    nxt: int,
    layers: wp.array3d(dtype=wp.float64),
    raw: wp.array2d(dtype=wp.float64),
    pidx: wp.array(dtype=int),
    verdict: wp.array(dtype=int),               # (2*A*S,) free as pushed, free as drawn
    # out:
    bx: wp.array2d(dtype=wp.float64),           # in and out: as drawn where only that was free
    ok: wp.array(dtype=int),                    # (A*S,)
    mid: wp.array2d(dtype=wp.float64),          # (A*S, n) the edge's midpoint configuration
):
    """A sample the push made worse (it can overshoot between two close walls) stays as drawn; then the midpoint of
    its edge from the parent, at the arm between the two layers'."""
    i = wp.tid()
    nb = raw.shape[0]
    S = nb // guides.shape[0]
    g = guides[i // S]
    na = layers.shape[2]
    good = verdict[i]
    if good == 0 and verdict[nb + i] != 0:
        for j in range(raw.shape[1]):
            bx[i, j] = raw[i, j]
        good = 1
    ok[i] = good
    p = pidx[i]
    half = wp.float64(0.5)
    for j in range(raw.shape[1]):
        m = half * (nodes[g, layer, p, j] + bx[i, j])
        if j < na:
            m = half * (layers[g, layer, j] + layers[g, nxt, j]) + m
        mid[i, j] = m


@wp.kernel
def insert_kernel(
    nodes: wp.array4d(dtype=wp.float64),        # in and out
    parents: wp.array3d(dtype=int),
    count: wp.array2d(dtype=int),
    guides: wp.array(dtype=int),
    nxt: int,
    drawn: wp.array(dtype=int),
    bx: wp.array2d(dtype=wp.float64),
    pidx: wp.array(dtype=int),
    ok: wp.array(dtype=int),
    mid_ok: wp.array(dtype=int),
):
    """Per guide, its free samples in order, up to the layer's room: those whose edge midpoint is free too, where it
    has any (else all free ones, for the midpoint checks and arm relaxation to repair)."""
    a = wp.tid()
    if drawn[a] == 0:
        return
    g = guides[a]
    S = bx.shape[0] // guides.shape[0]
    cap = nodes.shape[2]
    any_mid = int(0)
    for s in range(S):
        if ok[a * S + s] != 0 and mid_ok[a * S + s] != 0:
            any_mid = 1
    c = count[g, nxt]
    for s in range(S):
        i = a * S + s
        take = ok[i] != 0 and (any_mid == 0 or mid_ok[i] != 0)
        if take and c < cap:
            for j in range(bx.shape[1]):
                nodes[g, nxt, c, j] = bx[i, j]
            parents[g, nxt, c] = pidx[i]
            c += 1
    count[g, nxt] = c


@wp.kernel
def subsample_kernel(
    nodes: wp.array4d(dtype=wp.float64),
    count: wp.array2d(dtype=int),
    guides: wp.array(dtype=int),                # (A,) the guides to subsample
    start: wp.array2d(dtype=wp.float64),        # (A, L) uniform in [0, 1): where the even spacing starts
    # out:
    rows: wp.array4d(dtype=wp.float64),         # (A, L, K, W)
    index: wp.array3d(dtype=int),               # (A, L, K) each row's node index (0 past the layer's count)
):
    """Up to K of a layer's nodes for the connection attempts: all, in order, where it has no more than K; else K
    evenly spaced from a random start."""
    a, l, j = wp.tid()
    g = guides[a]
    n = count[g, l]
    kk = rows.shape[2]
    idx = j
    if n > kk:
        first = int(start[a, l] * wp.float64(n))
        idx = (first + (j * n) // kk) % n
    elif j >= n:
        idx = 0
    index[a, l, j] = idx
    for c in range(rows.shape[3]):
        rows[a, l, j, c] = nodes[g, l, idx, c]


@wp.kernel
def trace_kernel(
    nodes: wp.array4d(dtype=wp.float64),
    parents: wp.array3d(dtype=int),
    guide: wp.array(dtype=int),                 # (M,) per joined guide: its index,
    layer: wp.array(dtype=int),                 # the layer of its end node in this tree,
    node: wp.array(dtype=int),                  # and that node
    forward: int,                               # 1: walk down to layer 0; 0: up to the last layer
    path: wp.array3d(dtype=wp.float64),         # (M, L, W) out: the rows between the root and the end node
):
    m = wp.tid()
    g = guide[m]
    l = layer[m]
    k = node[m]
    while k >= 0:
        for c in range(path.shape[2]):
            path[m, l, c] = nodes[g, l, k, c]
        k = parents[g, l, k]
        if forward != 0:
            l = l - 1
        else:
            l = l + 1


@wp.kernel
def gather_rows_kernel(
    src: wp.array2d(dtype=wp.float64),
    index: wp.array(dtype=int),
    out: wp.array2d(dtype=wp.float64),
):
    r, c = wp.tid()
    out[r, c] = src[index[r], c]


@wp.kernel
def roots_kernel(
    nodes: wp.array4d(dtype=wp.float64),
    count: wp.array2d(dtype=int),
    layer: int,
    roots: wp.array2d(dtype=wp.float64),     # (G, W)
):
    g, c = wp.tid()
    nodes[g, layer, 0, c] = roots[g, c]
    if c == 0:
        count[g, layer] = 1
