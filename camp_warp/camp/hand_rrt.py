"""Layered Hand-RRT (the paper's section IV-B), batched over every guide of every scene.

A guide is L arm configurations (layers). The hand search grows a forward tree from the start hand at layer 0
and a backward tree from the goal hand at layer L-1; a node at layer l is a hand configuration that is collision
free with the arm at layer l, and edges join adjacent layers when no hand joint changes by more than the step
bound. Each growth step samples ``hand_samples`` children per guide for one layer and checks all guides' samples
in one launch. The trees meet when a forward node at layer l and a backward node at layer l+1 are within a step.

Every step works on all guides at once, with no loop over guides: the nodes live in fixed-capacity pools
(guide, layer, MAX_NODES_PER_LAYER), and the random draws come from counter-based streams (``kernels/search``'s
``uniform_kernel``), one per guide and step, so that a guide's search depends on its own key alone, never on the
rest of the batch (or its size).
"""

from __future__ import annotations


import numpy as np
import warp as wp

from camp_warp.checkers import Checker, closest_pairs, nearest
from camp_warp.device import launch
from camp_warp.kernels import search as ks
from camp_warp.types import PlanOptions, Robot

MAX_NODES_PER_LAYER = 160
OFFSET_SHARE = 0.5     # share of the samples that also move the arm offset (when arm relaxation is on)


class _LayeredTree:
    """Node pools per (guide, layer): ``nodes`` (G, L, MAX_NODES_PER_LAYER, width), ``parents`` (index into the
    previous layer of the growth direction, -1 at the root) and ``count`` (G, L).

    A node is [arm offset (n_arm), hand (n_hand)]: its configuration at layer l is (guide arm at l + offset,
    hand). Roots have zero offset. The pools are zero-filled on demand by the operating system, so a layer's
    untouched slots cost no memory.
    """

    def __init__(self, g_count: int, n_layers: int, width: int, roots: np.ndarray, forward: bool):
        self.forward = forward
        self.root = 0 if forward else n_layers - 1
        self.nodes = np.zeros((g_count, n_layers, MAX_NODES_PER_LAYER, width))
        self.parents = np.full((g_count, n_layers, MAX_NODES_PER_LAYER), -1, np.int32)
        self.count = np.zeros((g_count, n_layers), np.int32)
        self.nodes[:, self.root, 0] = roots
        self.count[:, self.root] = 1

    def trace(self, g: int, layer: int, index: int) -> list[np.ndarray]:
        """Nodes between the root and a node, in increasing layer order."""
        out = []
        while index >= 0:
            out.append(self.nodes[g, layer, index].copy())
            index = int(self.parents[g, layer, index])
            layer = layer - 1 if self.forward else layer + 1
        return out[::-1] if self.forward else out


def _streams(device: str, keys: np.ndarray, step: int, k: int) -> np.ndarray:
    """(A, k) uniform draws in [0, 1) for guides with ``keys`` (A,) at growth step ``step`` (a counter): each row
    from its own counter-based stream, so a guide's draws do not depend on which other guides are drawn."""
    if not len(keys):
        return np.zeros((0, k))
    x = keys.astype(np.uint64) ^ (np.full(len(keys), step, np.uint64) * np.uint64(0x9E3779B97F4A7C15))
    for shift, mult in ((30, 0xBF58476D1CE4E5B9), (27, 0x94D049BB133111EB)):   # splitmix64's finaliser
        x = (x ^ (x >> np.uint64(shift))) * np.uint64(mult)
    seeds = ((x ^ (x >> np.uint64(31))) & np.uint64(0x7FFFFFFF)).astype(np.int32)
    out = wp.empty((len(keys), k), dtype=float, device=device)
    launch(ks.uniform_kernel, dim=(len(keys), k), inputs=[wp.array(seeds, dtype=int, device=device)],
           outputs=[out], device=device)
    return out.numpy().astype(np.float64)


def _normal(u: np.ndarray) -> np.ndarray:
    """Standard normals (..., k) from k uniforms in [0, 1), k even: Box-Muller on consecutive pairs."""
    radius = np.sqrt(-2.0 * np.log1p(-u[..., 0::2]))
    angle = 2.0 * np.pi * u[..., 1::2]
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1).reshape(u.shape)


def _sweep(tree: _LayeredTree, other: _LayeredTree, active: np.ndarray, keys, step_id, layers, scene_of, lo, hi,
           step, bound, samples, checker):
    """One growth sweep over all layers (away from the root) for the active guides; per layer, one launch draws
    every guide's random numbers, one finds the nearest nodes of every guide's samples and batched checks test
    them.

    RRT extension in the hand space: each sample draws a target (uniform in the joint box, a node of the other
    tree at the target layer, the straight hand, a small move, or the parent's own hand), extends the nearest node
    of the current layer towards it by at most a step, and is pushed into the layer's fiber. With arm relaxation,
    half the samples also move the arm offset (|offset| <= b_a): where the guide's arm leaves no room for the
    fingers (a fiber that is empty at the guide itself), the search can still pass.
    """
    n_layers = layers.shape[1]
    nh = lo.shape[0]
    na = layers.shape[2]
    dev = checker.ra.device
    order = range(n_layers - 1) if tree.forward else range(n_layers - 1, 0, -1)
    span = hi - lo
    for layer in order:
        nxt = layer + 1 if tree.forward else layer - 1
        interior = bound > 0 and nxt not in (0, n_layers - 1)
        drawn = np.flatnonzero(active & (tree.count[:, layer] > 0) & (tree.count[:, nxt] < MAX_NODES_PER_LAYER))
        if not len(drawn):
            continue
        # Per sample: target (nh), kind, other-tree node, picked node, noise (nh, rounded up to even), offset share,
        # offset (na).
        nz = nh + nh % 2
        per = nh + 4 + nz + na
        r = _streams(dev, keys[drawn], step_id * n_layers + layer, samples * per).reshape(len(drawn), samples, per)
        cur_n = tree.count[drawn, layer]
        target = lo + span * r[..., :nh]
        kind = r[..., nh]
        goal_n = other.count[drawn, nxt]
        pick = np.minimum((r[..., nh + 1] * np.maximum(goal_n, 1)[:, None]).astype(int),
                          np.maximum(goal_n - 1, 0)[:, None])
        towards = (kind < 0.25) & (goal_n > 0)[:, None]
        row = np.broadcast_to(drawn[:, None], kind.shape)
        target[towards] = other.nodes[row[towards], nxt, pick[towards], na:]
        lonely = (kind < 0.25) & (goal_n == 0)[:, None]       # the other tree has not reached this layer: its root
        target[lonely] = other.nodes[row[lonely], other.root, 0, na:]
        picked = np.minimum((r[..., nh + 2] * cur_n[:, None]).astype(int), (cur_n - 1)[:, None])
        noise = 0.3 * step * _normal(r[..., nh + 3: nh + 3 + nz])[..., :nh]
        u = r[..., nh + 3 + nz]
        offset = -0.5 * bound + bound * r[..., nh + 4 + nz:]
        # Nearest nodes of the current layer, all guides in one launch.
        width = tree.nodes.shape[3]
        most = int(cur_n.max())
        pidx = nearest(dev, target, tree.nodes[drawn, layer, :most, na:], cur_n)
        stay = kind > 0.8                                   # small moves around a random node
        pidx = np.where(stay, picked, pidx)
        flat = lambda a: a.reshape(len(drawn) * samples, *a.shape[2:])   # noqa: E731
        parent = tree.nodes[row, layer, pidx]               # (A, S, width)
        target = np.where(stay[..., None], parent[..., na:] + noise, target)
        # A few hold the parent's hand: where the arm slides along a slot or tube, the posture that fits one
        # layer fits the next, while almost every random move in 16-D collides.
        hold = (kind > 0.75) & (kind <= 0.8)
        target[hold] = parent[hold][:, na:]
        # And some head for the straight hand (the zero posture): the hand that passes slots and tubes along
        # its fingers, as the guides' straight retreats assume. From a hooked goal behind a slot's wall, the
        # backward tree must unhook within the few layers the retreat leaves; random targets in 16-D
        # almost never do.
        straight = (kind > 0.65) & (kind <= 0.75)
        target[straight] = np.clip(0.0, lo, hi)
        parent, target, u, offset, kind = flat(parent), flat(target), flat(u), flat(offset), flat(kind)
        x = parent.copy()
        x[:, na:] = np.clip(parent[:, na:] + np.clip(target - parent[:, na:], -step, step), lo, hi)
        if interior:
            move = u < OFFSET_SHARE
            x[move, :na] = np.clip(x[move, :na] + offset[move], -bound, bound)
            # Some return to the guide itself: in a slot the guide's own arm is often the only one that fits,
            # and an offset inherited from a roomier layer would keep the whole subtree off it.
            x[u > 1.0 - OFFSET_SHARE / 2, :na] = 0.0
        if nxt in (0, n_layers - 1):
            x[:, :na] = 0.0
        bg = np.repeat(drawn, samples)
        ref = layers[bg, nxt]
        q = np.concatenate([ref + x[:, :na], x[:, na:]], axis=1)
        # Push the samples into the layer's fiber (hand joints, and the arm within its offset bound), then keep
        # the step bound.
        raw = x
        q = checker.repel(q, scene_of[bg], np.arange(0 if interior else na, q.shape[1]))
        bx = np.concatenate([np.clip(q[:, :na] - ref, -bound, bound) if interior else x[:, :na],
                             np.clip(q[:, na:], parent[:, na:] - step, parent[:, na:] + step)], axis=1)
        both = checker.free(np.concatenate([np.concatenate([ref + bx[:, :na], bx[:, na:]], axis=1),
                                            np.concatenate([ref + raw[:, :na], raw[:, na:]], axis=1)]),
                            np.tile(scene_of[bg], 2))
        ok, raw_ok = both[: len(bx)], both[len(bx):]
        # The push can overshoot between two close walls: a sample that was free before it stays as drawn.
        kept = ~ok & raw_ok
        bx[kept] = raw[kept]
        ok |= kept
        # Edges whose midpoint is free are preferred: where a guide has any at this layer, only those are kept;
        # where it has none, the others stay, for the midpoint checks and arm relaxation to repair. (Both checks
        # cover every sample, so that a stage's launches do not depend on the batch.)
        mid = 0.5 * (parent + bx)
        mid_ok = ok & checker.free(np.concatenate([0.5 * (layers[bg, layer] + ref) + mid[:, :na], mid[:, na:]],
                                                  axis=1), scene_of[bg])
        # Per guide, the free samples, up to the layer's room, in order.
        good = (ok & mid_ok).reshape(len(drawn), samples)
        mine = np.where(good.any(axis=1)[:, None], good, ok.reshape(len(drawn), samples))
        have = tree.count[drawn, nxt]
        mine &= np.cumsum(mine, axis=1) <= (MAX_NODES_PER_LAYER - have)[:, None]
        a, s = np.nonzero(mine)
        slot = have[a] + np.cumsum(mine, axis=1)[a, s] - 1
        tree.nodes[drawn[a], nxt, slot] = bx.reshape(len(drawn), samples, width)[a, s]
        tree.parents[drawn[a], nxt, slot] = pidx[a, s]
        tree.count[drawn, nxt] += mine.sum(axis=1).astype(np.int32)


CONNECT_SPAN = 4          # a connection may bridge this many layers by linear interpolation
CONNECT_SUBSAMPLE = 48    # nodes per layer considered for connections
CONNECT_PAIRS = ks.CLOSEST_KEPT   # closest pairs tried per (layer, layer) combination (3)


def _subsample(tree: _LayeredTree, guides: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per (guide, layer): up to CONNECT_SUBSAMPLE of the layer's nodes, evenly spaced from a random start (all of
    them, in order, where there are no more): indices (A, L, CONNECT_SUBSAMPLE) and counts (A, L)."""
    count = tree.count[guides]                                             # (A, L)
    k = np.minimum(count, CONNECT_SUBSAMPLE)
    j = np.arange(CONNECT_SUBSAMPLE)
    spread = count > CONNECT_SUBSAMPLE
    first = np.where(spread, (starts * count).astype(int), 0)
    idx = (first[..., None] + (j * np.maximum(count, 1)[..., None]) // np.maximum(k, 1)[..., None])
    idx = np.where(spread[..., None], idx % np.maximum(count, 1)[..., None], j)
    return np.where(j < k[..., None], idx, 0), k


def _connect(fw: _LayeredTree, bw: _LayeredTree, active, found, keys, step_id, layers, scene_of, step, checker):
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
    guides = np.flatnonzero(active)
    if not len(guides):
        return
    dev = checker.ra.device
    r = _streams(dev, keys[guides], step_id, 2 * n_layers).reshape(len(guides), 2, n_layers)
    f_idx, f_k = _subsample(fw, guides, r[:, 0])
    b_idx, b_k = _subsample(bw, guides, r[:, 1])
    ga = guides[:, None, None]
    la = np.arange(n_layers)[None, :, None]
    f_rows = fw.nodes[ga, la, f_idx]                      # (A, L, CONNECT_SUBSAMPLE, width)
    b_rows = bw.nodes[ga, la, b_idx]
    # Block pairs in (guide, layer, l2) order.
    pairs = []
    for dl in range(1, CONNECT_SPAN + 1):
        a, l1 = np.nonzero((f_k[:, : n_layers - dl] > 0) & (b_k[:, dl:] > 0))
        pairs.append(np.stack([a, l1, l1 + dl], axis=1))
    pairs = np.concatenate(pairs)
    if not len(pairs):
        return
    pairs = pairs[np.lexsort((pairs[:, 2], pairs[:, 1], pairs[:, 0]))]
    width = f_rows.shape[3]
    f_all = f_rows.reshape(-1, width)
    b_all = b_rows.reshape(-1, width)
    f_block = pairs[:, 0] * n_layers + pairs[:, 1]
    b_block = pairs[:, 0] * n_layers + pairs[:, 2]
    f_count, b_count = f_k.reshape(-1)[f_block], b_k.reshape(-1)[b_block]
    flat, gap = closest_pairs(dev, f_all[:, na:], b_all[:, na:], f_block * CONNECT_SUBSAMPLE, f_count,
                              b_block * CONNECT_SUBSAMPLE, b_count)
    span = pairs[:, 2] - pairs[:, 1]
    # The first CONNECT_PAIRS of each pair, up to the first farther apart than the span's steps (a missing pair's
    # distance is inf, so it ends the run too).
    close = np.cumprod(gap <= (step * span)[:, None], axis=1).astype(bool)
    which, rank = np.nonzero(close)            # attempts in (pair, rank) order
    if not len(which):
        return
    k = flat[which, rank]
    i, j = k // b_count[which], k % b_count[which]
    start = f_all[f_block[which] * CONNECT_SUBSAMPLE + i]
    end = b_all[b_block[which] * CONNECT_SUBSAMPLE + j]
    g_of, first, last = guides[pairs[which, 0]], pairs[which, 1], pairs[which, 2]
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
    winners, at = np.unique(g_of[good], return_index=True)      # each guide's first free bridge
    for g, m in zip(winners, good[at]):
        node_i = f_idx[pairs[which[m], 0], first[m], i[m]]
        node_j = b_idx[pairs[which[m], 0], last[m], j[m]]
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
        rngs: one random generator per guide; each gives its guide's stream key (one draw), so that a guide's
            search does not depend on the rest of the batch.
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
    keys = np.array([rng.integers(0, 2**62) for rng in rngs], np.uint64).reshape(g_count)
    found: list[np.ndarray | None] = [None] * g_count
    zeros = np.zeros((g_count, na))
    fw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_start], axis=1), True)
    bw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_goal], axis=1), False)
    active = np.ones(g_count, bool)
    for rnd in range(options.hand_rounds):
        _sweep(fw, bw, active, keys, 3 * rnd, layers, scene_of, lo, hi, step, bound, options.hand_samples, checker)
        _sweep(bw, fw, active, keys, 3 * rnd + 1, layers, scene_of, lo, hi, step, bound, options.hand_samples,
               checker)
        _connect(fw, bw, active, found, keys, (3 * rnd + 2) * n_layers, layers, scene_of, step, checker)
        if not active.any() or (deadline is not None and time.perf_counter() > deadline):
            break
    if stats is not None:
        full = (fw.count >= MAX_NODES_PER_LAYER).any(axis=1) | (bw.count >= MAX_NODES_PER_LAYER).any(axis=1)
        stats["pool_full"] = np.array([found[g] is None for g in range(g_count)], bool) & full
    return [None if f is None else np.concatenate([layers[g] + f[:, :na], f[:, na:]], axis=1)
            for g, f in enumerate(found)]
