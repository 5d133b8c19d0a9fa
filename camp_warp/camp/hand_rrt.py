"""Layered Hand-RRT (the paper's section IV-B), batched over every guide of every scene.

A guide is L arm configurations (layers). The hand search grows a forward tree from the start hand at layer 0
and a backward tree from the goal hand at layer L-1; a node at layer l is a hand configuration that is collision
free with the arm at layer l, and edges join adjacent layers when no hand joint changes by more than the step
bound. Each growth step samples ``hand_samples`` children per guide for one layer and checks all guides' samples
in one launch. The trees meet when a forward node at layer l and a backward node at layer l+1 are within a step.

Every step works on all guides at once, on the checker's device, with no loop over guides and no host transfer
inside a sweep (``kernels/hand_search``): the nodes live in fixed-capacity pools (guide, layer,
MAX_NODES_PER_LAYER) on the device, and the random draws come from counter-based streams, one per guide and step,
so that a guide's search depends on its own key alone, never on the rest of the batch (or its size). The host
reads the node counts and the connection candidates once per round.
"""

from __future__ import annotations


import logging
import time

import numpy as np
import warp as wp

from camp_warp.checkers import Checker, closest_pairs
from camp_warp.device import launch
from camp_warp.kernels import hand_search as kh
from camp_warp.kernels import search as ks
from camp_warp.types import PlanOptions, Robot

LOG = logging.getLogger("camp_warp")

MAX_NODES_PER_LAYER = 160
OFFSET_SHARE = 0.5     # share of the samples that also move the arm offset (when arm relaxation is on)


class _LayeredTree:
    """Node pools per (guide, layer) on the device: ``nodes`` (G, L, MAX_NODES_PER_LAYER, width) float64,
    ``parents`` (index into the previous layer of the growth direction, -1 at the root) and ``count`` (G, L).

    A node is [arm offset (n_arm), hand (n_hand)]: its configuration at layer l is (guide arm at l + offset,
    hand). Roots have zero offset.
    """

    def __init__(self, g_count: int, n_layers: int, width: int, roots: np.ndarray, forward: bool, device: str):
        self.forward = forward
        self.root = 0 if forward else n_layers - 1
        self.nodes = wp.zeros((g_count, n_layers, MAX_NODES_PER_LAYER, width), dtype=wp.float64, device=device)
        self.parents = wp.full((g_count, n_layers, MAX_NODES_PER_LAYER), -1, dtype=int, device=device)
        self.count = wp.zeros((g_count, n_layers), dtype=int, device=device)
        launch(kh.roots_kernel, dim=(g_count, width),
               inputs=[self.nodes, self.count, self.root, wp.array(np.ascontiguousarray(roots, np.float64),
                                                                   dtype=wp.float64, device=device)], device=device)


def _seeds(keys: np.ndarray, step: int) -> np.ndarray:
    """(G,) int32 stream seeds of every guide at growth step ``step`` (a counter), from its key alone."""
    x = keys.astype(np.uint64) ^ (np.full(len(keys), step, np.uint64) * np.uint64(0x9E3779B97F4A7C15))
    for shift, mult in ((30, 0xBF58476D1CE4E5B9), (27, 0x94D049BB133111EB)):   # splitmix64's finaliser
        x = (x ^ (x >> np.uint64(shift))) * np.uint64(mult)
    return ((x ^ (x >> np.uint64(31))) & np.uint64(0x7FFFFFFF)).astype(np.int32)


def _uniform(device: str, keys: np.ndarray, step: int, k: int) -> np.ndarray:
    """(A, k) uniform draws in [0, 1) for guides with ``keys`` (A,) at step ``step``, each row from its own stream."""
    out = wp.empty((len(keys), k), dtype=float, device=device)
    launch(ks.uniform_kernel, dim=(len(keys), k), inputs=[wp.array(_seeds(keys, step), dtype=int, device=device)],
           outputs=[out], device=device)
    return out.numpy().astype(np.float64)


class _Search:
    """What every step of one hand search shares on the device: the guides' arms, scenes and limits, the active
    flags, and the scratch rows of one layer step (G * hand_samples samples)."""

    def __init__(self, layers, scene_of, robot: Robot, checker: Checker, options: PlanOptions, keys):
        dev = self.device = checker.ra.device
        na = robot.n_arm
        g, n_layers = layers.shape[:2]
        self.checker, self.keys, self.robot = checker, keys, robot
        self.n_layers, self.na, self.samples = n_layers, na, options.hand_samples
        self.step = float(options.hand_step)
        self.bound = float(options.arm_offset_bound if options.arm_relaxation else 0.0)
        self.layers_np, self.scene_of_np = layers, np.asarray(scene_of)
        self.layers = wp.array(np.ascontiguousarray(layers, np.float64), dtype=wp.float64, device=dev)
        self.scene_of = wp.array(np.asarray(scene_of, np.int32), dtype=int, device=dev)
        self.lo = wp.array(robot.lower[na:], dtype=wp.float64, device=dev)
        self.hi = wp.array(robot.upper[na:], dtype=wp.float64, device=dev)
        self.lower = wp.array(robot.lower, dtype=wp.float64, device=dev)
        self.upper = wp.array(robot.upper, dtype=wp.float64, device=dev)
        self.active = np.ones(g, bool)
        rows, n, nh = g * self.samples, robot.n, robot.n_hand
        self.drawn = wp.empty(g, dtype=int, device=dev)
        self.target = wp.empty((rows, nh), dtype=wp.float64, device=dev)
        self.raw = wp.empty((rows, n), dtype=wp.float64, device=dev)
        self.bx = wp.empty((rows, n), dtype=wp.float64, device=dev)
        self.pidx = wp.empty(rows, dtype=int, device=dev)
        self.q32 = wp.empty((rows, n), dtype=float, device=dev)
        self.item = wp.empty(2 * rows, dtype=int, device=dev)
        self.check = wp.empty((2 * rows, n), dtype=wp.float64, device=dev)
        self.ok = wp.empty(rows, dtype=int, device=dev)
        self.mid = wp.empty((rows, n), dtype=wp.float64, device=dev)

    def rows(self, a: int) -> dict:
        """The scratch arrays' first rows for ``a`` guides (views)."""
        nb = a * self.samples
        return {k: getattr(self, k)[: (2 if k in ("item", "check") else 1) * nb]
                for k in ("target", "raw", "bx", "pidx", "q32", "item", "check", "ok", "mid")} | \
            {"drawn": self.drawn[:a]}


def _sweep(tree: _LayeredTree, other: _LayeredTree, run: _Search, step_id: int, deadline: float | None = None
           ) -> bool:
    """One growth sweep over all layers (away from the root) for the active guides: per layer, one launch samples
    and extends every guide's samples, the push (``Checker.repel_device``) moves them into the layer's fiber, and
    two fused free tests check them and their edges' midpoints; one launch inserts the kept ones. Nothing is read
    back. No layer starts after ``deadline`` (a ``time.perf_counter()`` value); returns whether the sweep ended.

    RRT extension in the hand space: each sample draws a target (uniform in the joint box, a node of the other
    tree at the target layer, the straight hand, a small move, or the parent's own hand), extends the nearest node
    of the current layer towards it by at most a step, and is pushed into the layer's fiber. With arm relaxation,
    half the samples also move the arm offset (|offset| <= b_a): where the guide's arm leaves no room for the
    fingers (a fiber that is empty at the guide itself), the search can still pass. Only the guides still searching
    are sampled. A sample that the push made worse stays as drawn; edges whose midpoint is free are preferred (where a guide has any at this layer, only
    those are kept; where it has none, the others stay, for the midpoint checks and arm relaxation to repair).
    """
    n_layers, na, dev, c = run.n_layers, run.na, run.device, run.checker
    order = range(n_layers - 1) if tree.forward else range(n_layers - 1, 0, -1)
    growing = np.flatnonzero(run.active)
    if not len(growing):
        return True
    guides = wp.array(growing.astype(np.int32), dtype=int, device=dev)
    r = run.rows(len(growing))
    nb = r["raw"].shape[0]
    for layer in order:
        if deadline is not None and time.perf_counter() > deadline:
            return False
        nxt = layer + 1 if tree.forward else layer - 1
        interior = int(run.bound > 0 and nxt not in (0, n_layers - 1))
        seeds = wp.array(_seeds(run.keys, step_id * n_layers + layer), dtype=int, device=dev)
        launch(kh.sample_kernel, dim=(len(growing), run.samples),
               inputs=[tree.nodes, tree.count, other.nodes, other.count, other.root, layer, nxt, guides, seeds,
                       run.layers, run.scene_of, run.lo, run.hi, run.step, run.bound, interior,
                       int(nxt in (0, n_layers - 1)), OFFSET_SHARE],
               outputs=[r["drawn"], r["target"], r["raw"], r["pidx"], r["q32"], r["item"]], device=dev)
        c.repel_device(r["q32"], r["item"][:nb], np.arange(0 if interior else na, run.robot.n), reuse=True)
        launch(kh.bounded_kernel, dim=nb,
               inputs=[tree.nodes, guides, layer, nxt, run.layers, run.lower, run.upper, run.step, run.bound,
                       interior, r["raw"], r["pidx"], r["q32"]], outputs=[r["bx"], r["check"]], device=dev)
        verdict = c.free_device(r["check"], r["item"])
        launch(kh.midpoint_kernel, dim=nb,
               inputs=[tree.nodes, guides, layer, nxt, run.layers, r["raw"], r["pidx"], verdict],
               outputs=[r["bx"], r["ok"], r["mid"]], device=dev)
        mid_ok = c.free_device(r["mid"], r["item"][:nb])
        launch(kh.insert_kernel, dim=len(growing),
               inputs=[tree.nodes, tree.parents, tree.count, guides, nxt, r["drawn"], r["bx"], r["pidx"], r["ok"],
                       mid_ok], device=dev)
    return True


CONNECT_SPAN = 4          # a connection may bridge this many layers by linear interpolation
CONNECT_SUBSAMPLE = 48    # nodes per layer considered for connections
CONNECT_PAIRS = ks.CLOSEST_KEPT   # closest pairs tried per (layer, layer) combination (3)


def _gather(device: str, rows: wp.array, index: np.ndarray) -> np.ndarray:
    out = wp.empty((len(index), rows.shape[1]), dtype=wp.float64, device=device)
    if len(index):
        launch(kh.gather_rows_kernel, dim=out.shape, inputs=[rows, wp.array(index.astype(np.int32), dtype=int,
               device=device)], outputs=[out], device=device)
    return out.numpy()


def _bridges_free(run: _Search, start: np.ndarray, end: np.ndarray, g_of: np.ndarray, first: np.ndarray,
                  spans: np.ndarray) -> np.ndarray:
    """Whether each bridge (from ``start`` at layer ``first`` to ``end`` at ``first + span``, both [offset, hand],
    of guide ``g_of``) is free: every interior node and the midpoint of every layer-to-layer step along it (ends
    included), all bridges in one check."""
    na, layers, scene_of = run.na, run.layers_np, run.scene_of_np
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
    free = run.checker.free(np.concatenate(tests), np.concatenate(scen))
    ok = np.ones(len(start), bool)
    ok[np.concatenate(owner)[~free]] = False
    return ok


def _connect(fw: _LayeredTree, bw: _LayeredTree, run: _Search, found, step_id: int) -> None:
    """Tries to join the trees: a forward node at layer l and a backward node at layer l + k (k <= CONNECT_SPAN)
    whose hands differ by at most k steps, bridged by linear interpolation (of hand and arm offset); each guide
    keeps its first bridge that is free, the bridges of all guides checked together, a few per guide at a time.

    Per (layer, layer + k) pair of a guide, the bridges tried are the CONNECT_PAIRS closest pairs of the two
    layers' subsampled nodes (up to CONNECT_SUBSAMPLE, evenly spaced from a random start), nearest first and, among
    equal distances, the first in (forward node, backward node) order: one launch finds them for every pair of
    every guide, on the device; the host reads the counts, the closest pairs and the bridges' end nodes.
    """
    n_layers, na, dev = run.n_layers, run.na, run.device
    guides = np.flatnonzero(run.active)
    if not len(guides):
        return
    kk = CONNECT_SUBSAMPLE
    starts = _uniform(dev, run.keys[guides], step_id, 2 * n_layers).reshape(len(guides), 2, n_layers)
    width = run.robot.n
    g_dev = wp.array(guides.astype(np.int32), dtype=int, device=dev)
    subs = []
    for tree, k in ((fw, 0), (bw, 1)):
        rows = wp.empty((len(guides), n_layers, kk, width), dtype=wp.float64, device=dev)
        index = wp.empty((len(guides), n_layers, kk), dtype=int, device=dev)
        launch(kh.subsample_kernel, dim=(len(guides), n_layers, kk),
               inputs=[tree.nodes, tree.count, g_dev, wp.array(np.ascontiguousarray(starts[:, k]), dtype=wp.float64,
                                                              device=dev)],
               outputs=[rows, index], device=dev)
        subs.append((rows.reshape((len(guides) * n_layers * kk, width)), index,
                     np.minimum(tree.count.numpy()[guides], kk)))
    (f_rows, f_index, f_k), (b_rows, b_index, b_k) = subs
    # Block pairs in (guide, layer, l2) order.
    pairs = []
    for dl in range(1, CONNECT_SPAN + 1):
        a, l1 = np.nonzero((f_k[:, : n_layers - dl] > 0) & (b_k[:, dl:] > 0))
        pairs.append(np.stack([a, l1, l1 + dl], axis=1))
    pairs = np.concatenate(pairs)
    if not len(pairs):
        return
    pairs = pairs[np.lexsort((pairs[:, 2], pairs[:, 1], pairs[:, 0]))]
    f_block = pairs[:, 0] * n_layers + pairs[:, 1]
    b_block = pairs[:, 0] * n_layers + pairs[:, 2]
    f_count, b_count = f_k.reshape(-1)[f_block], b_k.reshape(-1)[b_block]
    flat, gap = closest_pairs(dev, f_rows, b_rows, f_block * kk, f_count, b_block * kk, b_count, col0=na)
    span = pairs[:, 2] - pairs[:, 1]
    # The first CONNECT_PAIRS of each pair, up to the first farther apart than the span's steps (a missing pair's
    # distance is inf, so it ends the run too).
    close = np.cumprod(gap <= (run.step * span)[:, None], axis=1).astype(bool)
    which, rank = np.nonzero(close)            # attempts in (pair, rank) order
    if not len(which):
        return
    k = flat[which, rank]
    i, j = k // b_count[which], k % b_count[which]
    g_of, first, last = guides[pairs[which, 0]], pairs[which, 1], pairs[which, 2]
    spans = span[which]
    # Each guide keeps its first free bridge in attempt order. Attempts are checked in rounds, a few per undecided
    # guide at a time (4, then 16, 64, ...), so that a guide whose first bridge is free costs one check: the winner
    # is the one that checking every attempt would pick.
    owner_of = pairs[which, 0]                                   # attempts are grouped by guide, in order
    begin = np.searchsorted(owner_of, np.arange(len(guides)))
    end_at = np.searchsorted(owner_of, np.arange(len(guides)), side="right")
    pos, chunk = begin.copy(), 4
    winner_attempt = np.full(len(guides), -1)
    start = np.empty((len(which), width))
    end = np.empty((len(which), width))
    while True:
        open_ = np.flatnonzero((winner_attempt < 0) & (pos < end_at))
        if not len(open_):
            break
        take = np.minimum(pos[open_] + chunk, end_at[open_])
        lens = take - pos[open_]
        now = np.repeat(pos[open_] - np.cumsum(lens) + lens, lens) + np.arange(lens.sum())
        start[now] = _gather(dev, f_rows, f_block[which[now]] * kk + i[now])
        end[now] = _gather(dev, b_rows, b_block[which[now]] * kk + j[now])
        ok = _bridges_free(run, start[now], end[now], g_of[now], first[now], spans[now])
        hit = now[ok]
        # The first free attempt of each guide in this round (attempts of one guide are consecutive, in order).
        owners, at = np.unique(owner_of[hit], return_index=True)
        winner_attempt[owners] = hit[at]
        pos[open_] = take
        chunk *= 4
    m = winner_attempt[winner_attempt >= 0]
    if not len(m):
        return
    winners = g_of[m]
    a_of = pairs[which[m], 0]
    node_i = f_index.numpy()[a_of, first[m], i[m]]
    node_j = b_index.numpy()[a_of, last[m], j[m]]
    path = wp.zeros((len(winners), n_layers, width), dtype=wp.float64, device=dev)
    for tree, lay, node in ((fw, first[m], node_i), (bw, last[m], node_j)):
        launch(kh.trace_kernel, dim=len(winners),
               inputs=[tree.nodes, tree.parents, wp.array(winners.astype(np.int32), dtype=int, device=dev),
                       wp.array(lay.astype(np.int32), dtype=int, device=dev),
                       wp.array(node.astype(np.int32), dtype=int, device=dev), int(tree.forward)],
               outputs=[path], device=dev)
    path = path.numpy()
    for w, (g, mm) in enumerate(zip(winners, m)):
        s = (np.arange(1, spans[mm]) / spans[mm])[:, None]
        path[w, first[mm] + 1: last[mm]] = start[mm] + s * (end[mm] - start[mm])
        found[g] = path[w]
        run.active[g] = False


def layered_hand_search(layers: np.ndarray, scene_of: np.ndarray, h_start: np.ndarray, h_goal: np.ndarray,
                        robot: Robot, checker: Checker, options: PlanOptions, rngs,
                        deadline: float | None = None, stats: dict | None = None) -> list[np.ndarray | None]:
    """Configurations (L, n) per guide (the guide's arm plus the found offsets, and the hands), or None where
    the trees did not meet.

    Args:
        layers: (G, L, n_arm) arm configurations of each guide's layers.
        scene_of: (G,) scene index of each guide.
        h_start, h_goal: (G, n_hand) hands at the first and last layer.
        robot, checker: the robot and its batch checker (on the device the search runs on).
        rngs: one random generator per guide; each gives its guide's stream key (one draw), so that a guide's
            search does not depend on the rest of the batch.
        deadline: a ``time.perf_counter()`` value after which no further layer of a sweep, and no further round,
            starts (the search then returns what had joined).
        stats: if given, filled with ``pool_full`` (G,) bool: the guides whose trees did not meet and that filled a
            layer's node pool (MAX_NODES_PER_LAYER), which stops that layer's growth, so that a failure says so.
    """
    na = robot.n_arm
    g_count, n_layers, _ = layers.shape
    keys = np.array([rng.integers(0, 2**62) for rng in rngs], np.uint64).reshape(g_count)
    found: list[np.ndarray | None] = [None] * g_count
    dev = checker.ra.device
    zeros = np.zeros((g_count, na))
    fw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_start], axis=1), True, dev)
    bw = _LayeredTree(g_count, n_layers, robot.n, np.concatenate([zeros, h_goal], axis=1), False, dev)
    run = _Search(layers, scene_of, robot, checker, options, keys)
    for rnd in range(options.hand_rounds):
        if not (_sweep(fw, bw, run, 3 * rnd, deadline) and _sweep(bw, fw, run, 3 * rnd + 1, deadline)):
            break
        _connect(fw, bw, run, found, (3 * rnd + 2) * n_layers)
        LOG.debug("hand search round %d: %d of %d guides still searching", rnd + 1, run.active.sum(), g_count)
        if not run.active.any() or (deadline is not None and time.perf_counter() > deadline):
            break
    if stats is not None:
        full = (fw.count.numpy() >= MAX_NODES_PER_LAYER).any(axis=1) | \
            (bw.count.numpy() >= MAX_NODES_PER_LAYER).any(axis=1)
        stats["pool_full"] = np.array([found[g] is None for g in range(g_count)], bool) & full
    return [None if f is None else np.concatenate([layers[g] + f[:, :na], f[:, na:]], axis=1)
            for g, f in enumerate(found)]
