"""Layered Hand-RRT (the paper's section IV-B), batched over every guide of every scene.

A guide is L arm configurations (layers). The hand search grows a forward tree from the start hand at layer 0
and a backward tree from the goal hand at layer L-1; a node at layer l is a hand configuration that is collision
free with the arm at layer l, and edges join adjacent layers when no hand joint changes by more than the step
bound. Each growth step samples ``hand_samples`` children per guide for one layer and checks all guides' samples
in one launch. The trees meet when a forward node at layer l and a backward node at layer l+1 are within a step.
"""

from __future__ import annotations


import numpy as np

from camp_warp.checkers import Checker, closest_pairs, nearest
from camp_warp.kernels import search as ks
from camp_warp.types import PlanOptions, Robot


class _LayeredTree:
    """Nodes per (guide, layer) with parent indices into the previous layer of the growth direction.

    A node is [arm offset (n_arm), hand (n_hand)]: its configuration at layer l is (guide arm at l + offset,
    hand). Roots have zero offset.
    """

    def __init__(self, g_count: int, n_layers: int, width: int, roots: np.ndarray, forward: bool):
        self.forward = forward
        self.nodes = [[np.zeros((0, width)) for _ in range(n_layers)] for _ in range(g_count)]
        self.parents = [[np.zeros(0, int) for _ in range(n_layers)] for _ in range(g_count)]
        root = 0 if forward else n_layers - 1
        for g in range(g_count):
            self.nodes[g][root] = roots[g][None]
            self.parents[g][root] = np.array([-1])

    def trace(self, g: int, layer: int, index: int) -> list[np.ndarray]:
        """Nodes between the root and a node, in increasing layer order."""
        out = []
        while index >= 0:
            out.append(self.nodes[g][layer][index])
            index = self.parents[g][layer][index]
            layer = layer - 1 if self.forward else layer + 1
        return out[::-1] if self.forward else out


MAX_NODES_PER_LAYER = 160
OFFSET_SHARE = 0.5     # share of the samples that also move the arm offset (when arm relaxation is on)


def _sweep(tree: _LayeredTree, other: _LayeredTree, active: np.ndarray, rngs, layers, scene_of, lo, hi, step,
           bound, samples, checker):
    """One growth sweep over all layers (away from the root) for the active guides; per layer, one launch finds
    the nearest nodes of every guide's samples and one batched check tests them.

    RRT extension in the hand space: each sample draws a target (uniform in the joint box, a node of the other
    tree at the target layer, the straight hand, a small move, or the parent's own hand), extends the nearest node
    of the current layer towards it by at most a step, and is pushed into the layer's fiber. With arm relaxation,
    half the samples also move the arm offset (|offset| <= b_a): where the guide's arm leaves no room for the
    fingers (a fiber that is empty at the guide itself), the search can still pass.
    """
    n_layers = layers.shape[1]
    nh = lo.shape[0]
    na = layers.shape[2]
    order = range(n_layers - 1) if tree.forward else range(n_layers - 1, 0, -1)
    span = hi - lo
    for layer in order:
        nxt = layer + 1 if tree.forward else layer - 1
        interior = bound > 0 and nxt not in (0, n_layers - 1)
        # Each guide's random draws first, in its own generator's order; then the nearest nodes of all guides in
        # one launch; then all guides' samples together.
        draws = []
        for g in np.flatnonzero(active):
            cur = tree.nodes[g][layer]
            if not len(cur) or len(tree.nodes[g][nxt]) >= MAX_NODES_PER_LAYER:
                continue
            rng = rngs[g]
            target = lo + span * rng.random((samples, nh))      # rng.uniform(lo, hi, ...) bit for bit, faster
            kind = rng.random(samples)
            towards = np.flatnonzero(kind < 0.25)               # towards the other tree
            goal_nodes = other.nodes[g][nxt]
            if len(goal_nodes):
                target[towards] = goal_nodes[rng.integers(0, len(goal_nodes), len(towards)), na:]
            else:
                target[towards] = other.nodes[g][n_layers - 1 if tree.forward else 0][0, na:]
            stay = kind > 0.8                                   # small moves around a random node
            picked = rng.integers(0, len(cur), int(stay.sum()))
            noise = rng.normal(0, 0.3 * step, (int(stay.sum()), nh))
            u = rng.random(samples) if interior else None
            offset = -0.5 * bound + bound * rng.random((int((u < OFFSET_SHARE).sum()), na)) if interior else None
            draws.append((g, cur, target, kind, stay, picked, noise, u, offset))
        if not draws:
            continue
        nearest_node = nearest(checker.ra.device, [d[2] for d in draws], [d[1][:, na:] for d in draws])
        # The rest is elementwise, so it runs on all guides' samples at once: the same operations on the same
        # values as guide by guide. Guide k's samples are rows k * samples ... (k + 1) * samples - 1.
        drawn = np.array([d[0] for d in draws])
        cur_n = np.array([len(d[1]) for d in draws])
        cur_all = np.concatenate([d[1] for d in draws])
        target, kind, stay = (np.concatenate([d[k] for d in draws]) for k in (2, 3, 4))
        pidx = np.concatenate(nearest_node)
        pidx[stay] = np.concatenate([d[5] for d in draws])
        parent = cur_all[np.repeat(np.r_[0, np.cumsum(cur_n)[:-1]], samples) + pidx]
        target[stay] = parent[stay, na:] + np.concatenate([d[6] for d in draws])
        # A few hold the parent's hand: where the arm slides along a slot or tube, the posture that fits one
        # layer fits the next, while almost every random move in 16-D collides.
        hold = (kind > 0.75) & (kind <= 0.8)
        target[hold] = parent[hold, na:]
        # And some head for the straight hand (the zero posture): the hand that passes slots and tubes along
        # its fingers, as the guides' straight retreats assume. From a hooked goal behind a slot's wall, the
        # backward tree must unhook within the few layers the retreat leaves; random targets in 16-D
        # almost never do.
        straight = (kind > 0.65) & (kind <= 0.75)
        target[straight] = np.clip(0.0, lo, hi)
        x = parent.copy()
        x[:, na:] = np.clip(parent[:, na:] + np.clip(target - parent[:, na:], -step, step), lo, hi)
        if interior:
            u = np.concatenate([d[7] for d in draws])
            move = u < OFFSET_SHARE
            x[move, :na] = np.clip(x[move, :na] + np.concatenate([d[8] for d in draws]), -bound, bound)
            # Some return to the guide itself: in a slot the guide's own arm is often the only one that fits,
            # and an offset inherited from a roomier layer would keep the whole subtree off it.
            x[u > 1.0 - OFFSET_SHARE / 2, :na] = 0.0
        if nxt in (0, n_layers - 1):
            x[:, :na] = 0.0
        bg, bp, bx, parent_x = np.repeat(drawn, samples), pidx, x, parent
        ref = layers[bg, nxt]
        q = np.concatenate([ref + bx[:, :na], bx[:, na:]], axis=1)
        # Push the samples into the layer's fiber (hand joints, and the arm within its offset bound), then keep
        # the step bound.
        raw = bx
        q = checker.repel(q, scene_of[bg], np.arange(0 if interior else na, q.shape[1]))
        bx = np.concatenate([np.clip(q[:, :na] - ref, -bound, bound) if interior else bx[:, :na],
                             np.clip(q[:, na:], parent_x[:, na:] - step, parent_x[:, na:] + step)], axis=1)
        ok = checker.free(np.concatenate([ref + bx[:, :na], bx[:, na:]], axis=1), scene_of[bg])
        # The push can overshoot between two close walls: a sample that was free before it stays as drawn.
        kept = ~ok & checker.free(np.concatenate([ref + raw[:, :na], raw[:, na:]], axis=1), scene_of[bg])
        bx[kept] = raw[kept]
        ok |= kept
        # Edges whose midpoint is free are preferred: where a guide has any at this layer, only those are kept;
        # where it has none, the others stay, for the midpoint checks and arm relaxation to repair. (Both checks
        # cover every sample, so that a stage's launches do not depend on the batch.)
        mid = 0.5 * (parent_x + bx)
        mid_ok = ok & checker.free(np.concatenate([0.5 * (layers[bg, layer] + ref) + mid[:, :na], mid[:, na:]],
                                                  axis=1), scene_of[bg])
        # Per guide, the free samples, up to the layer's room, in order.
        mine = np.where(np.repeat((ok & mid_ok).reshape(len(drawn), samples).any(axis=1), samples), ok & mid_ok, ok)
        room = MAX_NODES_PER_LAYER - np.array([len(tree.nodes[g][nxt]) for g in drawn])
        mine = mine.reshape(len(drawn), samples)
        mine &= np.cumsum(mine, axis=1) <= room[:, None]
        for k in np.flatnonzero(mine.any(axis=1)):
            g, idx = drawn[k], k * samples + np.flatnonzero(mine[k])
            tree.nodes[g][nxt] = np.vstack([tree.nodes[g][nxt], bx[idx]])
            tree.parents[g][nxt] = np.concatenate([tree.parents[g][nxt], bp[idx]])


CONNECT_SPAN = 4          # a connection may bridge this many layers by linear interpolation
CONNECT_SUBSAMPLE = 48    # nodes per layer considered for connections
CONNECT_PAIRS = ks.CLOSEST_KEPT   # closest pairs tried per (layer, layer) combination (3)


def _connect(fw: _LayeredTree, bw: _LayeredTree, active, found, rngs, layers, scene_of, step, checker):
    """Tries to join the trees: a forward node at layer l and a backward node at layer l + k (k <= CONNECT_SPAN)
    whose hands differ by at most k steps, bridged by linear interpolation (of hand and arm offset); all bridges
    of all guides are checked in one launch, and each guide keeps its first bridge that is free.

    Per (layer, layer + k) pair of a guide, the bridges tried are the CONNECT_PAIRS closest pairs of the two
    layers' subsampled nodes, nearest first and, among equal distances, the first in (forward node, backward node)
    order: one launch finds them for every pair of every guide. Equal distances are common (a sample that holds its
    parent's hand repeats it), so the rule is explicit: NumPy's default sort orders them by whichever SIMD code the
    processor runs.
    """
    n_layers, na = layers.shape[1], layers.shape[2]
    # Each guide's subsample of every layer, in its own generator's order: forward layers, then backward ones.
    f_rows, b_rows = [], []               # per (guide, layer) block: its sampled nodes (k, width)
    f_idx, b_idx = [], []                 # and their indices in the layer
    f_at, b_at = {}, {}                   # (guide, layer) -> block index
    pairs = []                            # (g, layer, l2, forward block, backward block)
    for g in np.flatnonzero(active):
        rng = rngs[g]
        for tree, rows, index, at in ((fw, f_rows, f_idx, f_at), (bw, b_rows, b_idx, b_at)):
            for layer in range(n_layers):
                nodes = tree.nodes[g][layer]
                idx = np.arange(len(nodes))
                if len(idx) > CONNECT_SUBSAMPLE:
                    idx = rng.choice(len(nodes), CONNECT_SUBSAMPLE, replace=False)
                if len(idx):
                    at[g, layer] = len(rows)
                    rows.append(nodes[idx])
                    index.append(idx)
        for layer in range(n_layers - 1):
            if (g, layer) not in f_at:
                continue
            for l2 in range(layer + 1, min(n_layers, layer + 1 + CONNECT_SPAN)):
                if (g, l2) in b_at:
                    pairs.append((g, layer, l2, f_at[g, layer], b_at[g, l2]))
    if not pairs:
        return
    pairs = np.array(pairs, int)
    f_count, b_count = np.array([len(r) for r in f_rows]), np.array([len(r) for r in b_rows])
    f_start, b_start = np.r_[0, np.cumsum(f_count)[:-1]], np.r_[0, np.cumsum(b_count)[:-1]]
    f_all, b_all = np.concatenate(f_rows), np.concatenate(b_rows)
    flat, gap = closest_pairs(checker.ra.device, f_all[:, na:], b_all[:, na:], f_start[pairs[:, 3]], f_count[pairs[:, 3]],
                                      b_start[pairs[:, 4]], b_count[pairs[:, 4]])
    nb_p = b_count[pairs[:, 4]]
    span = pairs[:, 2] - pairs[:, 1]
    # The first CONNECT_PAIRS of each pair, up to the first farther apart than the span's steps (a missing pair's
    # distance is inf, so it ends the run too).
    close = np.cumprod(gap <= (step * span)[:, None], axis=1).astype(bool)
    which, rank = np.nonzero(close)            # attempts in (pair, rank) order, as the guides' loops made them
    if not len(which):
        return
    k = flat[which, rank]
    i, j = k // nb_p[which], k % nb_p[which]
    start = f_all[f_start[pairs[which, 3]] + i]
    end = b_all[b_start[pairs[which, 4]] + j]
    g_of, first, last = pairs[which, 0], pairs[which, 1], pairs[which, 2]
    spans = span[which]
    # Every node of a bridge and the midpoint of every layer-to-layer step along it (ends included), assembled for
    # all bridges of one span at once.
    tests, owner, scen = [], [], []
    for s_len in np.unique(spans):
        picked = np.flatnonzero(spans == s_len)
        a, b = start[picked], end[picked]
        s = (np.arange(1, s_len) / s_len)[:, None]
        mid = a[:, None] + s[None] * (b - a)[:, None]                       # (m, span - 1, width)
        chain = np.concatenate([a[:, None], mid, b[:, None]], axis=1)
        g = g_of[picked]
        arm = layers[g[:, None], first[picked][:, None] + np.arange(s_len + 1)]       # (m, span + 1, n_arm)
        q = np.concatenate([arm + chain[..., :na], chain[..., na:]], axis=2)
        pts = np.concatenate([q[:, 1:-1], 0.5 * (q[:, 1:] + q[:, :-1])], axis=1)
        tests.append(pts.reshape(-1, q.shape[2]))
        owner.append(np.repeat(picked, pts.shape[1]))
        scen.append(np.repeat(scene_of[g], pts.shape[1]))
    free = checker.free(np.concatenate(tests), np.concatenate(scen))
    ok_attempt = np.ones(len(which), bool)
    ok_attempt[np.concatenate(owner)[~free]] = False
    good = np.flatnonzero(ok_attempt)
    guides, at = np.unique(g_of[good], return_index=True)      # each guide's first free bridge
    for g, m in zip(guides, good[at]):
        node_i, node_j = f_idx[pairs[which[m], 3]][i[m]], b_idx[pairs[which[m], 4]][j[m]]
        mid = start[m] + (np.arange(1, spans[m]) / spans[m])[:, None] * (end[m] - start[m])
        found[g] = np.array(fw.trace(g, first[m], node_i) + list(mid) + bw.trace(g, last[m], node_j))
        active[g] = False


def layered_hand_search(layers: np.ndarray, scene_of: np.ndarray, h_start: np.ndarray, h_goal: np.ndarray,
                        robot: Robot, checker: Checker, options: PlanOptions, rngs,
                        deadline: float | None = None, stats: dict | None = None) -> list[np.ndarray | None]:
    """Configurations (L, n) per guide (the guide's arm plus the found offsets, and the hands), or None where
    the trees did not meet.

    Args:
        layers: (G, L, n_arm) arm configurations of each guide's layers.
        scene_of: (G,) scene index of each guide.
        h_start, h_goal: (G, n_hand) hands at the first and last layer.
        rngs: one random generator per guide, so that a guide's search does not depend on the rest of the batch.
        deadline: a ``time.perf_counter()`` value after which no further growth round starts.
        stats: if given, filled with ``pool_full`` (G,) bool: the guides whose trees did not meet and that filled a
            layer's node pool (MAX_NODES_PER_LAYER), which stops that layer's growth, so that a failure says so.
    """
    import time

    na = robot.n_arm
    lo, hi = robot.lower[na:], robot.upper[na:]
    step = options.hand_step
    bound = options.arm_offset_bound if options.arm_relaxation else 0.0
    g_count, n_layers, _ = layers.shape
    found: list[np.ndarray | None] = [None] * g_count
    zeros = np.zeros((g_count, na))
    fw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_start], axis=1), True)
    bw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_goal], axis=1), False)
    active = np.ones(g_count, bool)
    for _round in range(options.hand_rounds):
        _sweep(fw, bw, active, rngs, layers, scene_of, lo, hi, step, bound, options.hand_samples, checker)
        _sweep(bw, fw, active, rngs, layers, scene_of, lo, hi, step, bound, options.hand_samples, checker)
        _connect(fw, bw, active, found, rngs, layers, scene_of, step, checker)
        if not active.any() or (deadline is not None and time.perf_counter() > deadline):
            break
    if stats is not None:
        stats["pool_full"] = np.array([found[g] is None and any(
            len(t.nodes[g][layer]) >= MAX_NODES_PER_LAYER for t in (fw, bw) for layer in range(n_layers))
            for g in range(g_count)], bool)
    return [None if f is None else np.concatenate([layers[g] + f[:, :na], f[:, na:]], axis=1)
            for g, f in enumerate(found)]


