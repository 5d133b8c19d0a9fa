"""Layered Hand-RRT, midpoint checks and local arm relaxation, batched over every guide of every scene.

A guide is L arm configurations (layers). The hand search grows a forward tree from the start hand at layer 0
and a backward tree from the goal hand at layer L-1; a node at layer l is a hand configuration that is collision
free with the arm at layer l, and edges join adjacent layers when no hand joint changes by more than the step
bound. Each growth step samples ``hand_samples`` children per guide for one layer and checks all guides' samples
in one launch. The trees meet when a forward node at layer l and a backward node at layer l+1 are within a step.

Then each segment's midpoint (the average of its two ends) is checked; where it collides, local arm relaxation
jointly samples (hand, arm offset |delta| <= b_a) at l, l+1/2 and l+1 and keeps the first sample whose three
configurations and four connecting midpoints are free. The first and last layers keep delta = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from camp_warp.collision import forward_kinematics_device, self_distance_device, world_distance_device
from camp_warp.device import launch
from camp_warp.io import ObstacleArrays, RobotArrays
from camp_warp.kernels import search as ks
from camp_warp.types import PlanOptions, Robot

NODE_MARGIN = 0.002   # [m] nodes keep this clearance from obstacles, for robustness against the exact check


class BatchChecker:
    """Collision-free test for configurations of many scenes in one launch (capsule model).

    Every call reads back only per-configuration values ((B,) verdicts, (B, n) configurations): the per-capsule
    and per-pair distances and gradients are reduced on the device (``kernels/search.py``).
    """

    def __init__(self, robot: Robot, ra: RobotArrays, obs: ObstacleArrays, margin: float = NODE_MARGIN):
        self.robot, self.ra, self.obs, self.margin = robot, ra, obs, margin
        self.launches = 0
        dev = ra.device
        self._lower = wp.array(robot.lower.astype(np.float32), dtype=float, device=dev)
        self._upper = wp.array(robot.upper.astype(np.float32), dtype=float, device=dev)

    def _put(self, q: np.ndarray, scene_index: np.ndarray) -> tuple[wp.array, wp.array]:
        dev = self.ra.device
        qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=dev)
        item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=dev)
        return qd, item

    def free(self, q: np.ndarray, scene_index: np.ndarray) -> np.ndarray:
        """(B,) bool for configurations q (B, n) of scenes ``scene_index`` (B,)."""
        if len(q) == 0:
            return np.zeros(0, bool)
        r, dev = self.robot, self.ra.device
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, False, exact_below=self.margin)
        ds, _ = self_distance_device(self.ra, kin, r.npair, False)
        ok = wp.empty(len(q), dtype=int, device=dev)
        launch(ks.clear_kernel, dim=len(q), inputs=[d, self.margin, ds, r.npair], outputs=[ok], device=dev)
        self.launches += 5
        within = np.all((q >= r.lower) & (q <= r.upper), axis=1)
        return within & (ok.numpy() != 0)

    def nearest(self, targets: list[np.ndarray], nodes: list[np.ndarray]) -> list[np.ndarray]:
        """Per block k: for each row of ``targets[k]`` (S_k, h), the index of the nearest row of ``nodes[k]``
        (N_k >= 1, h) in the max norm, the first on ties; all blocks in one launch."""
        dev = self.ra.device
        sizes, counts = [len(t) for t in targets], [len(n) for n in nodes]
        owner = np.repeat(np.arange(len(targets), dtype=np.int32), sizes)
        best = wp.empty(int(sum(sizes)), dtype=int, device=dev)
        launch(ks.nearest_node_kernel, dim=len(best),
               inputs=[wp.array(np.concatenate(targets), dtype=wp.float64, device=dev),
                       wp.array(owner, dtype=int, device=dev),
                       wp.array(np.concatenate(nodes), dtype=wp.float64, device=dev),
                       wp.array(np.r_[0, np.cumsum(counts)[:-1]].astype(np.int32), dtype=int, device=dev),
                       wp.array(np.asarray(counts, np.int32), dtype=int, device=dev)],
               outputs=[best], device=dev)
        self.launches += 1
        return np.split(best.numpy().astype(int), np.cumsum(sizes)[:-1])

    def closest_pairs(self, a: np.ndarray, b: np.ndarray, a_start: np.ndarray, a_count: np.ndarray,
                      b_start: np.ndarray, b_count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per block pair p (rows a_start[p]:+a_count[p] of ``a`` against b_start[p]:+b_count[p] of ``b``, each at
        least one row), the ``ks.CLOSEST_KEPT`` closest row pairs in the max norm, nearest first, equal distances
        by flat index: (P, K) flat indices i * b_count[p] + j (-1 where fewer) and (P, K) float64 distances (inf
        where fewer); all pairs in one launch."""
        dev = self.ra.device
        n = len(a_start)
        flat = wp.empty((n, ks.CLOSEST_KEPT), dtype=int, device=dev)
        gap = wp.empty((n, ks.CLOSEST_KEPT), dtype=wp.float64, device=dev)
        launch(ks.closest_pairs_kernel, dim=n,
               inputs=[wp.array(np.ascontiguousarray(a), dtype=wp.float64, device=dev),
                       wp.array(np.ascontiguousarray(b), dtype=wp.float64, device=dev),
                       *(wp.array(np.asarray(x, np.int32), dtype=int, device=dev)
                         for x in (a_start, a_count, b_start, b_count))],
               outputs=[flat, gap], device=dev)
        self.launches += 1
        return flat.numpy().astype(int), gap.numpy()

    def clearance(self, q: np.ndarray, scene_index: np.ndarray, capsules: np.ndarray) -> np.ndarray:
        """(B,) smallest environment distance of the selected capsules (a bool mask) for configurations q."""
        qd, item = self._put(q, scene_index)
        kin = forward_kinematics_device(self.ra, qd, self.robot.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, self.robot.ncapsule, False)
        self.launches += 3
        return d.numpy()[:, capsules].min(axis=1)

    def repel(self, q: np.ndarray, scene_index: np.ndarray, joints: np.ndarray, iterations: int = 4,
              margin: float = 0.008, max_step: float = 0.08) -> np.ndarray:
        """Moves the given joints of configurations q (B, n) out of collision by a few gradient steps on the
        soft penalty sum (margin - d)^2 over capsule distances (environment, and self pairs under 2 mm): a cheap
        projection of samples onto the feasible fiber. Each step moves no joint by more than ``max_step`` and
        stays within the limits. The iterations run on the device, one launch per kernel each, for the whole
        batch; the configurations come back once, in float32 precision (within the exact limits)."""
        if len(q) == 0:
            return q
        r, dev = self.robot, self.ra.device
        qd, item = self._put(q, scene_index)
        mask = np.zeros(r.n, np.int32)
        mask[joints] = 1
        movable = wp.array(mask, dtype=int, device=dev)
        move = wp.empty((len(q), r.n), dtype=float, device=dev)
        rows = wp.empty((len(q), r.ncapsule + r.npair), dtype=int, device=dev)
        nrows = wp.empty(len(q), dtype=int, device=dev)
        self_margin = 0.002
        for _ in range(iterations):
            # The penalty reads only the distances below its margins, and their gradients: the rest are not computed.
            kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
            d, _, g = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, True, grad_below=margin,
                                            exact_below=margin, exact_creases=False)   # a push out
            ds, gs = self_distance_device(self.ra, kin, r.npair, True, grad_below=self_margin)
            launch(ks.penetrating_rows_kernel, dim=len(q), inputs=[d, margin, ds, r.npair, self_margin],
                   outputs=[rows, nrows], device=dev)
            launch(ks.penalty_move_kernel, dim=(len(q), r.n),
                   inputs=[d, g, margin, ds, gs, self_margin, rows, nrows, movable], outputs=[move], device=dev)
            launch(ks.apply_move_kernel, dim=len(q), inputs=[qd, move, max_step, self._lower, self._upper],
                   device=dev)
            self.launches += 7
        # Held at a limit, a joint sits at its float32 copy, which can lie a few 1e-9 rad outside (where ``free``,
        # which compares with the exact limits, would reject the sample).
        return np.clip(qd.numpy().astype(float), r.lower, r.upper)


@dataclass
class HandSearchResult:
    """Per guide: the candidate path as 2L-1 nodes (layers and midpoints), or None."""

    nodes: list[np.ndarray | None]           # (2L-1, n) per guide
    layer_success: np.ndarray                # (G,) bool: the hand search connected the trees
    # (G,) windows repaired by local replanning: arm relaxation, or the hand alone with arm_relaxation=False
    repaired: np.ndarray
    blocked: np.ndarray                      # (G,) windows whose midpoint collided
    stats: dict = field(default_factory=dict)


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
        nearest = checker.nearest([d[2] for d in draws], [d[1][:, na:] for d in draws])
        # The rest is elementwise, so it runs on all guides' samples at once: the same operations on the same
        # values as guide by guide. Guide k's samples are rows k * samples ... (k + 1) * samples - 1.
        drawn = np.array([d[0] for d in draws])
        cur_n = np.array([len(d[1]) for d in draws])
        cur_all = np.concatenate([d[1] for d in draws])
        target, kind, stay = (np.concatenate([d[k] for d in draws]) for k in (2, 3, 4))
        pidx = np.concatenate(nearest)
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
    flat, gap = checker.closest_pairs(f_all[:, na:], b_all[:, na:], f_start[pairs[:, 3]], f_count[pairs[:, 3]],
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
                        robot: Robot, checker: BatchChecker, options: PlanOptions, rngs,
                        deadline: float | None = None) -> list[np.ndarray | None]:
    """Configurations (L, n) per guide (the guide's arm plus the found offsets, and the hands), or None where
    the trees did not meet.

    Args:
        layers: (G, L, n_arm) arm configurations of each guide's layers.
        scene_of: (G,) scene index of each guide.
        h_start, h_goal: (G, n_hand) hands at the first and last layer.
        rngs: one random generator per guide, so that a guide's search does not depend on the rest of the batch.
        deadline: a ``time.perf_counter()`` value after which no further growth round starts.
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
    return [None if f is None else np.concatenate([layers[g] + f[:, :na], f[:, na:]], axis=1)
            for g, f in enumerate(found)]


RELAX_ROUNDS = 3   # fresh local searches for a run of blocked windows that found no repair


def _node_checks(paths: list[np.ndarray], scene_of, live, checker) -> list[np.ndarray]:
    """Per live path (2L-1 nodes): (2L-2,) bool, whether each gap between consecutive nodes is free, judged at
    both its ends and its midpoint; all paths in one check."""
    q = np.concatenate([np.vstack([paths[g], 0.5 * (paths[g][:-1] + paths[g][1:])]) for g in live])
    per = 2 * len(paths[live[0]]) - 1
    ok = checker.free(q, np.repeat(scene_of[live], per)).reshape(len(live), per)
    n = len(paths[live[0]])
    node_ok, gap_ok = ok[:, :n], ok[:, n:]
    return [gap_ok[k] & node_ok[k, :-1] & node_ok[k, 1:] for k in range(len(live))]


def relax_and_assemble(layers: np.ndarray, hands: list[np.ndarray | None], scene_of: np.ndarray, robot: Robot,
                       checker: BatchChecker, options: PlanOptions, rngs) -> HandSearchResult:
    """Midpoint checks and local arm relaxation; candidate paths as 2L-1 nodes (layers and midpoints).

    Window w joins layers w and w+1 through their midpoint. It is blocked when the midpoint collides, or when
    the straight joint-space segment between the midpoint and either layer does (checked at its middle: the
    candidate is later interpolated through these points). Consecutive blocked windows share layers, so each
    run of them is replanned as one local window (``_relax``) and spliced back whole.
    """
    g_count, n_layers, _ = layers.shape
    paths: list[np.ndarray | None] = []
    for g in range(g_count):
        if hands[g] is None:
            paths.append(None)
            continue
        q = hands[g] if hands[g].shape[1] == robot.n else np.concatenate([layers[g], hands[g]], axis=1)
        nodes = np.empty((2 * n_layers - 1, robot.n))
        nodes[0::2] = q
        nodes[1::2] = 0.5 * (q[:-1] + q[1:])
        paths.append(nodes)
    blocked = np.zeros(g_count, int)
    repaired = np.zeros(g_count, int)
    live = [g for g in range(g_count) if paths[g] is not None]
    runs = []    # (g, first window, last window)
    if live:
        for g, gaps in zip(live, _node_checks(paths, scene_of, live, checker)):
            bad = ~(gaps[0::2] & gaps[1::2])                  # per window: both of its half gaps
            blocked[g] = int(bad.sum())
            w = 0
            while w < n_layers - 1:
                if bad[w]:
                    end = w
                    while end + 1 < n_layers - 1 and bad[end + 1]:
                        end += 1
                    runs.append((g, w, end))
                    w = end + 1
                else:
                    w += 1
    failed = {g for g, _, _ in runs}
    if runs:
        refs = {}
        for g, _, _ in runs:
            ref = np.empty((2 * n_layers - 1, robot.n_arm))
            ref[0::2] = layers[g]
            ref[1::2] = 0.5 * (layers[g][:-1] + layers[g][1:])
            refs[g] = ref
        fixes = _relax(paths, refs, runs, scene_of, robot, checker, options, rngs)
        done = {}
        for (g, b0, b1), fix in zip(runs, fixes):
            done.setdefault(g, []).append(fix)
            if fix is not None:
                w0, w1, nodes = fix
                paths[g][2 * w0: 2 * w1 + 3] = nodes
                repaired[g] += b1 - b0 + 1
        failed = {g for g, fx in done.items() if any(f is None for f in fx)}
    # A candidate is complete when every node and the midpoint between every two consecutive nodes is free.
    live = [g for g in range(g_count) if paths[g] is not None and g not in failed]
    complete = set()
    if live:
        complete = {g for g, gaps in zip(live, _node_checks(paths, scene_of, live, checker)) if gaps.all()}
    paths = [p if g in complete else None for g, p in enumerate(paths)]
    return HandSearchResult(paths, np.array([h is not None for h in hands]), repaired, blocked)


def _relax(paths, refs, runs, scene_of, robot, checker, options, rngs):
    """Replans each run of blocked windows: (w0, w1, new nodes 2*w0 .. 2*w1+2) for the windows w0..w1 it
    replanned (the run, widened in later rounds), or None where no repair was found.

    A layered local search, the window's analogue of the Hand-RRT: node k of the run is sampled around its
    original (hand perturbed, arm offset |delta| <= b_a from the guide's arm, ``refs``), pushed out of collision, and kept
    when it is free, the segment from a kept node k-1 (its parent) is free at its middle, and the hand moves at
    most a step; the last node must also reach the node after the run. The nodes before and after the run are
    the unchanged anchors; the start and the goal stay fixed. Stage k of every run is sampled, pushed and checked
    in one batch.
    """
    na, n = robot.n_arm, robot.n
    m = options.relaxation_samples
    bound = options.arm_offset_bound if options.arm_relaxation else 0.0
    step = options.hand_step
    lo, hi = robot.lower, robot.upper
    joints = np.arange(n) if options.arm_relaxation else np.arange(na, n)
    last = len(paths[runs[0][0]]) - 1
    n_windows = last // 2
    # How far each run may widen into the free windows around it: half of each gap to the next run of its guide.
    lim = {}
    for r, (g, w0, w1) in enumerate(runs):
        before = max([e for gg, _, e in runs if gg == g and e < w0], default=-1)
        after = min([b for gg, b, _ in runs if gg == g and b > w1], default=n_windows)
        lim[r] = (w0 - (w0 - before - 1) // 2 if before >= 0 else 0,
                  w1 + (after - w1 - 1) // 2 if after < n_windows else n_windows - 1)
    out: list = [None] * len(runs)
    for _round in range(RELAX_ROUNDS):
        todo = [r for r in range(len(runs)) if out[r] is None]
        if not todo:
            break
        # Each fresh search widens the run by a window on each side: a hand change squeezed into the blocked
        # window (fingers flattening at a slot's mouth) gets room to spread over its neighbours.
        span = {r: (runs[r][0], max(runs[r][1] - _round, lim[r][0]), min(runs[r][2] + _round, lim[r][1]))
                for r in todo}
        base = {r: paths[span[r][0]][2 * span[r][1]: 2 * span[r][2] + 3] for r in todo}
        ref = {r: refs[span[r][0]][2 * span[r][1]: 2 * span[r][2] + 3] for r in todo}
        kept = {r: [] for r in todo}       # per stage: (nodes (s, n), parent index (s,))
        alive = set(todo)
        for k in range(max(len(b) for b in base.values())):
            stage = [r for r in todo if r in alive and k < len(base[r])]
            if not stage:
                break
            xs, parents, prevs, nexts = [], [], [], []
            for r in stage:
                g, w0, _ = span[r]
                rng, b = rngs[g], base[r]
                if k == 0:
                    prev = np.repeat(paths[g][2 * w0 - 1: 2 * w0] if w0 > 0 else b[:1], m, axis=0)
                    pidx = np.zeros(m, int)
                else:
                    nodes_prev = kept[r][k - 1][0]
                    pidx = rng.integers(0, len(nodes_prev), m)
                    prev = nodes_prev[pidx]
                x = np.repeat(b[k][None], m, axis=0)
                index = 2 * w0 + k
                if 0 < index < last:
                    scale = rng.uniform(0.0, 1.0, (m, 1))
                    near = rng.random(m) < 0.5            # half the samples stay close to the parent's hand
                    # ... stepping towards the anchor after the run by an equal share of the stages left, so
                    # that the last node can reach it within a step.
                    after_run = 2 * w0 + len(b)
                    toward = prev[:, na:]
                    if after_run <= last:
                        toward = toward + (paths[g][after_run][na:] - toward) / (len(b) - k)
                    x[:, na:] = np.where(near[:, None], toward, x[:, na:])
                    x[:, na:] += scale * rng.normal(0, 0.5 * step, (m, n - na))
                    # Arm: the reference plus an offset, near the parent's offset for the samples near the parent.
                    a = ref[r]
                    a_prev = a[k - 1] if k else (refs[g][2 * w0 - 1] if w0 > 0 else a[0])
                    offset = np.where(near[:, None], prev[:, :na] - a_prev, b[k, :na] - a[k])
                    x[:, :na] = a[k] + np.clip(offset + scale * rng.uniform(-bound, bound, (m, na)), -bound, bound)
                xs.append(np.clip(x, lo, hi))
                parents.append(pidx)
                prevs.append(prev)
                after = 2 * w0 + k + 1
                nexts.append(paths[g][after] if k == len(b) - 1 and after <= last else None)
            scen = np.concatenate([np.full(m, scene_of[runs[r][0]]) for r in stage])
            drawn = np.concatenate(xs).reshape(len(stage), m, n)
            pushed = checker.repel(drawn.reshape(-1, n), scen, joints).reshape(len(stage), m, n)
            # Each sample is tried as pushed and as drawn: the push can overshoot between two close walls.
            tests, owners, step_ok = [], [], []
            for i, r in enumerate(stage):
                g, w0, _ = span[r]
                b = base[r]
                index = 2 * w0 + k
                for x in (pushed[i], drawn[i]):
                    x[:, :na] = np.clip(x[:, :na], ref[r][k] - bound, ref[r][k] + bound)
                    if index in (0, last):
                        x[:] = b[k]
                    ok = np.abs(x[:, na:] - prevs[i][:, na:]).max(axis=1) <= step
                    parts = [x, 0.5 * (prevs[i] + x)]
                    if nexts[i] is not None:
                        ok &= np.abs(x[:, na:] - nexts[i][na:]).max(axis=1) <= step
                        parts.append(0.5 * (x + nexts[i]))
                    tests.append(np.stack(parts, axis=1).reshape(-1, n))
                    step_ok.append(ok)
                owners.append(len(parts))
            scen = np.concatenate([np.full(2 * m * c, scene_of[runs[r][0]]) for r, c in zip(stage, owners)])
            free = checker.free(np.concatenate(tests), scen)
            at = 0
            for i, r in enumerate(stage):
                c = owners[i]
                good_pushed = free[at: at + m * c].reshape(m, c).all(axis=1) & step_ok[2 * i]
                good_drawn = free[at + m * c: at + 2 * m * c].reshape(m, c).all(axis=1) & step_ok[2 * i + 1]
                at += 2 * m * c
                pushed[i][~good_pushed & good_drawn] = drawn[i][~good_pushed & good_drawn]
                good = good_pushed | good_drawn
                if not good.any():
                    alive.discard(r)
                    continue
                kept[r].append((pushed[i][good], parents[i][good]))
        for r in todo:
            if r not in alive or len(kept[r]) < len(base[r]):
                continue
            chain, j = [], 0
            for k in range(len(base[r]) - 1, -1, -1):
                nodes_k, parent_k = kept[r][k]
                chain.append(nodes_k[j])
                j = parent_k[j]
            out[r] = (span[r][1], span[r][2], np.array(chain[::-1]))
    return out


SHORTCUT_SPANS = (32, 16, 8, 4, 2)   # node spans tried, longest first, each at two offsets


def shortcut_hands(paths: list[np.ndarray], scene_of: np.ndarray, checker: BatchChecker, n_arm: int
                   ) -> list[np.ndarray]:
    """Straightens the hand along complete candidates (2L-1 nodes each): for every span in SHORTCUT_SPANS, the
    hand on each run of that many nodes is replaced by the straight line between the run's end hands, where all
    its nodes and the midpoints between consecutive nodes stay free (the arm is left as it is). The runs of one
    span share only their ends, so all runs of all candidates are checked in one launch per span and offset.

    Where a guide crosses open space, the tree search leaves the hand wandering (random targets in 16-D), and
    the optimisation's weight anchor keeps much of that: on narrow-passage seed 10 the candidates' hand paths
    were 8-12 rad long for a 1.9 rad change.
    """
    paths = [p.copy() for p in paths]
    if not paths:
        return paths
    n = len(paths[0])
    for span in SHORTCUT_SPANS:
        for offset in (0, span // 2):
            runs = [(c, i, min(i + span, n - 1)) for c in range(len(paths))
                    for i in range(offset, n - 2, span) if min(i + span, n - 1) - i >= 2]
            if not runs:
                continue
            tests, owner, scen, proposals = [], [], [], []
            for k, (c, i, j) in enumerate(runs):
                p = paths[c]
                s = np.linspace(0.0, 1.0, j - i + 1)[:, None]
                seg = p[i: j + 1].copy()
                seg[:, n_arm:] = (1 - s) * p[i, n_arm:] + s * p[j, n_arm:]
                proposals.append(seg)
                pts = np.vstack([seg[1:-1], 0.5 * (seg[1:] + seg[:-1])])
                tests.append(pts)
                owner.append(np.full(len(pts), k))
                scen.append(np.full(len(pts), scene_of[c]))
            free = checker.free(np.concatenate(tests), np.concatenate(scen))
            bad = set(np.concatenate(owner)[~free].tolist())
            for k, (c, i, j) in enumerate(runs):
                if k not in bad:
                    paths[c][i: j + 1] = proposals[k]
    return paths
