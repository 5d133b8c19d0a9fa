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
from camp_warp.io import ObstacleArrays, RobotArrays
from camp_warp.types import PlanOptions, Robot

NODE_MARGIN = 0.002   # [m] nodes keep this clearance from obstacles, for robustness against the exact check


class BatchChecker:
    """Collision-free test for configurations of many scenes in one launch (capsule model)."""

    def __init__(self, robot: Robot, ra: RobotArrays, obs: ObstacleArrays, margin: float = NODE_MARGIN):
        self.robot, self.ra, self.obs, self.margin = robot, ra, obs, margin
        self.launches = 0

    def free(self, q: np.ndarray, scene_index: np.ndarray) -> np.ndarray:
        """(B,) bool for configurations q (B, n) of scenes ``scene_index`` (B,)."""
        if len(q) == 0:
            return np.zeros(0, bool)
        dev = self.ra.device
        qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=dev)
        item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=dev)
        kin = forward_kinematics_device(self.ra, qd, self.robot.ncapsule)
        d, _, _ = world_distance_device(self.ra, self.obs, item, kin, self.robot.ncapsule, False)
        ds, _ = self_distance_device(self.ra, kin, self.robot.npair, False)
        self.launches += 4
        r = self.robot
        within = np.all((q >= r.lower) & (q <= r.upper), axis=1)
        own = ds.numpy().min(axis=1) > 0.0 if r.npair else np.ones(len(q), bool)
        return within & (d.numpy().min(axis=1) > self.margin) & own

    def repel(self, q: np.ndarray, scene_index: np.ndarray, joints: np.ndarray, iterations: int = 4,
              margin: float = 0.008, max_step: float = 0.08) -> np.ndarray:
        """Moves the given joints of configurations q (B, n) out of collision by a few gradient steps on the
        soft penalty sum (margin - d)^2 over capsule distances (environment and self): a cheap projection of
        samples onto the feasible fiber. One launch per kernel per iteration for the whole batch."""
        if len(q) == 0:
            return q
        dev = self.ra.device
        r = self.robot
        q = np.array(q, float)
        item = wp.array(np.ascontiguousarray(scene_index, np.int32), dtype=int, device=dev)
        for _ in range(iterations):
            qd = wp.array(np.ascontiguousarray(q, np.float32), dtype=float, device=dev)
            kin = forward_kinematics_device(self.ra, qd, r.ncapsule)
            d, _, g = world_distance_device(self.ra, self.obs, item, kin, r.ncapsule, True)
            ds, gs = self_distance_device(self.ra, kin, r.npair, True)
            self.launches += 4
            pen = np.maximum(margin - d.numpy(), 0.0)
            grad = -2.0 * np.einsum("bc,bcj->bj", pen, g.numpy())
            if r.npair:
                pen_s = np.maximum(0.002 - ds.numpy(), 0.0)
                grad -= 2.0 * np.einsum("bc,bcj->bj", pen_s, gs.numpy())
            move = np.zeros_like(q)
            move[:, joints] = -grad[:, joints]
            norm = np.abs(move).max(axis=1, keepdims=True)
            move *= np.minimum(1.0, max_step / np.maximum(norm, 1e-12)) * (norm > 0)
            q = np.clip(q + move, r.lower, r.upper)
        return q


@dataclass
class HandSearchResult:
    """Per guide: the candidate path as 2L-1 nodes (layers and midpoints), or None."""

    nodes: list[np.ndarray | None]           # (2L-1, n) per guide
    layer_success: np.ndarray                # (G,) bool: the hand search connected the trees
    repaired: np.ndarray                     # (G,) windows repaired by arm relaxation
    blocked: np.ndarray                      # (G,) windows whose midpoint collided
    stats: dict = field(default_factory=dict)


class _LayeredTree:
    """Nodes per (guide, layer) with parent indices into the previous layer of the growth direction."""

    def __init__(self, g_count: int, n_layers: int, n_hand: int, roots: np.ndarray, forward: bool):
        self.forward = forward
        self.nodes = [[np.zeros((0, n_hand)) for _ in range(n_layers)] for _ in range(g_count)]
        self.parents = [[np.zeros(0, int) for _ in range(n_layers)] for _ in range(g_count)]
        root = 0 if forward else n_layers - 1
        for g in range(g_count):
            self.nodes[g][root] = roots[g][None]
            self.parents[g][root] = np.array([-1])

    def trace(self, g: int, layer: int, index: int) -> list[np.ndarray]:
        """Hand configurations between the root and a node, in increasing layer order."""
        out = []
        while index >= 0:
            out.append(self.nodes[g][layer][index])
            index = self.parents[g][layer][index]
            layer = layer - 1 if self.forward else layer + 1
        return out[::-1] if self.forward else out


MAX_NODES_PER_LAYER = 160


def _sweep(tree: _LayeredTree, active: np.ndarray, rngs, layers, scene_of, bias, lo, hi, step, samples, checker):
    """One growth sweep over all layers (away from the root) for the active guides; one check per layer."""
    n_layers = layers.shape[1]
    nh = lo.shape[0]
    order = range(n_layers - 1) if tree.forward else range(n_layers - 1, 0, -1)
    for layer in order:
        nxt = layer + 1 if tree.forward else layer - 1
        batch_g, batch_parent, batch_h = [], [], []
        for g in np.flatnonzero(active):
            cur = tree.nodes[g][layer]
            if not len(cur) or len(tree.nodes[g][nxt]) >= MAX_NODES_PER_LAYER:
                continue
            rng = rngs[g]
            pidx = rng.integers(0, len(cur), samples)
            target = rng.uniform(lo, hi, (samples, nh))
            kind = rng.random(samples)
            target[kind < 0.25] = bias[g]                  # towards the other tree's root hand
            stay = kind > 0.8                              # small moves around the parent
            target[stay] = cur[pidx[stay]] + rng.normal(0, 0.3 * step, (int(stay.sum()), nh))
            child = np.clip(cur[pidx] + np.clip(target - cur[pidx], -step, step), lo, hi)
            batch_g.append(np.full(samples, g))
            batch_parent.append(pidx)
            batch_h.append(child)
        if not batch_g:
            continue
        bg, bp, bh = np.concatenate(batch_g), np.concatenate(batch_parent), np.concatenate(batch_h)
        q = np.concatenate([layers[bg, nxt], bh], axis=1)
        # Push the samples into the layer's hand fiber (hand joints only), then keep the step bound.
        na = q.shape[1] - nh
        q = checker.repel(q, scene_of[bg], np.arange(na, q.shape[1]))
        parent_h = np.concatenate([tree.nodes[g][layer][p][None] for g, p in zip(bg, bp)]) if len(bg) else bh
        bh = np.clip(q[:, na:], parent_h - step, parent_h + step)
        ok = checker.free(np.concatenate([layers[bg, nxt], bh], axis=1), scene_of[bg])
        for g in np.unique(bg[ok]):
            room = MAX_NODES_PER_LAYER - len(tree.nodes[g][nxt])
            idx = np.flatnonzero(ok & (bg == g))[:room]
            tree.nodes[g][nxt] = np.vstack([tree.nodes[g][nxt], bh[idx]])
            tree.parents[g][nxt] = np.concatenate([tree.parents[g][nxt], bp[idx]])


CONNECT_SPAN = 4          # a connection may bridge this many layers by linear interpolation
CONNECT_SUBSAMPLE = 48    # nodes per layer considered for connections
CONNECT_PAIRS = 3         # closest pairs tried per (layer, layer) combination


def _connect(fw: _LayeredTree, bw: _LayeredTree, active, found, rngs, layers, scene_of, step, checker):
    """Tries to join the trees: a forward node at layer l and a backward node at layer l + k (k <= CONNECT_SPAN)
    whose hands differ by at most k steps, bridged by linear interpolation; all bridges of all guides are checked
    in one launch, and each guide keeps its first bridge that is free."""
    n_layers = layers.shape[1]
    attempts = []   # (g, l, i, l2, j, bridge hands (k - 1, nh))
    for g in np.flatnonzero(active):
        rng = rngs[g]
        pick = {}
        for tree, name in ((fw, "f"), (bw, "b")):
            for layer in range(n_layers):
                nodes = tree.nodes[g][layer]
                idx = np.arange(len(nodes))
                if len(idx) > CONNECT_SUBSAMPLE:
                    idx = rng.choice(len(nodes), CONNECT_SUBSAMPLE, replace=False)
                pick[name, layer] = idx
        for layer in range(n_layers - 1):
            ia = pick["f", layer]
            if not len(ia):
                continue
            a = fw.nodes[g][layer][ia]
            for l2 in range(layer + 1, min(n_layers, layer + 1 + CONNECT_SPAN)):
                ib = pick["b", l2]
                if not len(ib):
                    continue
                b = bw.nodes[g][l2][ib]
                gap = np.abs(a[:, None, :] - b[None, :, :]).max(axis=2)
                span = l2 - layer
                flat = np.argsort(gap, axis=None)[:CONNECT_PAIRS]
                for f in flat:
                    i, j = np.unravel_index(f, gap.shape)
                    if gap[i, j] > step * span:
                        break
                    s = (np.arange(1, span) / span)[:, None]
                    attempts.append((g, layer, ia[i], l2, ib[j], a[i] + s * (b[j] - a[i])))
    if not attempts:
        return
    bridges = [(k, layers[t[0], t[1] + 1: t[3]], t[5]) for k, t in enumerate(attempts) if len(t[5])]
    ok_attempt = np.ones(len(attempts), bool)
    if bridges:
        q = np.concatenate([np.concatenate([arm, hand], axis=1) for _, arm, hand in bridges])
        owner = np.concatenate([np.full(len(hand), k) for k, _, hand in bridges])
        scen = np.array([scene_of[attempts[k][0]] for k in owner])
        free = checker.free(q, scen)
        for k in np.unique(owner[~free]):
            ok_attempt[k] = False
    for k, (g, layer, i, l2, j, hands) in enumerate(attempts):
        if ok_attempt[k] and active[g]:
            found[g] = np.array(fw.trace(g, layer, i) + list(hands) + bw.trace(g, l2, j))
            active[g] = False


def layered_hand_search(layers: np.ndarray, scene_of: np.ndarray, h_start: np.ndarray, h_goal: np.ndarray,
                        robot: Robot, checker: BatchChecker, options: PlanOptions, rngs) -> list[np.ndarray | None]:
    """Hand paths (L, n_hand) per guide, or None where the trees did not meet.

    Args:
        layers: (G, L, n_arm) arm configurations of each guide's layers.
        scene_of: (G,) scene index of each guide.
        h_start, h_goal: (G, n_hand) hands at the first and last layer.
        rngs: one random generator per guide, so that a guide's search does not depend on the rest of the batch.
    """
    na = robot.n_arm
    lo, hi = robot.lower[na:], robot.upper[na:]
    step = options.hand_step
    g_count, n_layers, _ = layers.shape
    found: list[np.ndarray | None] = [None] * g_count
    fw = _LayeredTree(g_count, n_layers, robot.n_hand, h_start, True)
    bw = _LayeredTree(g_count, n_layers, robot.n_hand, h_goal, False)
    active = np.ones(g_count, bool)
    for _round in range(options.hand_rounds):
        _sweep(fw, active, rngs, layers, scene_of, h_goal, lo, hi, step, options.hand_samples, checker)
        _sweep(bw, active, rngs, layers, scene_of, h_start, lo, hi, step, options.hand_samples, checker)
        _connect(fw, bw, active, found, rngs, layers, scene_of, step, checker)
        if not active.any():
            break
    return found


def relax_and_assemble(layers: np.ndarray, hands: list[np.ndarray | None], scene_of: np.ndarray, robot: Robot,
                       checker: BatchChecker, options: PlanOptions, rngs) -> HandSearchResult:
    """Midpoint checks and local arm relaxation; candidate paths as 2L-1 nodes (layers and midpoints)."""
    g_count, n_layers, _ = layers.shape
    paths: list[np.ndarray | None] = []
    for g in range(g_count):
        if hands[g] is None:
            paths.append(None)
            continue
        q = np.concatenate([layers[g], hands[g]], axis=1)
        nodes = np.empty((2 * n_layers - 1, robot.n))
        nodes[0::2] = q
        nodes[1::2] = 0.5 * (q[:-1] + q[1:])
        paths.append(nodes)
    blocked = np.zeros(g_count, int)
    repaired = np.zeros(g_count, int)
    # All midpoints of all guides in one check.
    live = [g for g in range(g_count) if paths[g] is not None]
    if live:
        mids = np.concatenate([paths[g][1::2] for g in live])
        mid_scene = np.repeat(scene_of[live], n_layers - 1)
        ok = checker.free(mids, mid_scene).reshape(len(live), n_layers - 1)
    windows = [(g, w) for k, g in enumerate(live) for w in np.flatnonzero(~ok[k])]
    for g, _w in windows:
        blocked[g] += 1
    if windows:
        fixes = _relax(paths, windows, scene_of, robot, checker, options, rngs, n_layers)
        for (g, w), fix in zip(windows, fixes):
            if fix is not None:
                paths[g][2 * w: 2 * w + 3] = fix
                repaired[g] += 1
    # A candidate is complete when every node and the midpoint between every two consecutive nodes is free
    # (repairs of two adjacent windows share a layer, so the spliced path is checked whole).
    live = [g for g in range(g_count) if paths[g] is not None and repaired[g] == blocked[g]]
    complete = set()
    if live:
        q = np.concatenate([np.vstack([paths[g], 0.5 * (paths[g][:-1] + paths[g][1:])]) for g in live])
        per = 2 * (2 * n_layers - 1) - 1
        ok = checker.free(q, np.repeat(scene_of[live], per)).reshape(len(live), per).all(axis=1)
        complete = {g for g, good in zip(live, ok) if good}
    paths = [p if g in complete else None for g, p in enumerate(paths)]
    return HandSearchResult(paths, np.array([h is not None for h in hands]), repaired, blocked)


def _relax(paths, windows, scene_of, robot, checker, options, rngs, n_layers):
    """For each blocked window, the first joint (hand, arm offset) sample that clears it, or None.

    All windows of all guides are sampled, pushed out of collision and checked together (one batch each).
    """
    na = robot.n_arm
    m = options.relaxation_samples
    bound = options.arm_offset_bound if options.arm_relaxation else 0.0
    lo, hi = robot.lower, robot.upper
    samples, bases = [], []
    for g, w in windows:
        rng = rngs[g]
        base = paths[g][2 * w: 2 * w + 3]                    # l, l+1/2, l+1
        x = np.repeat(base[None], m, axis=0).copy()
        # Perturbations of every size from none to the full bound, so that small repairs are found too.
        scale = rng.uniform(0.0, 1.0, (m, 1, 1))
        x[:, :, na:] += scale * rng.normal(0, 0.5 * options.hand_step, (m, 3, robot.n_hand))
        x[:, :, :na] += scale * rng.uniform(-bound, bound, (m, 3, na))
        samples.append(np.clip(x, lo, hi))
        bases.append(base)
    # Push every window configuration out of collision (arm offsets too, when relaxation is on), in one batch.
    joints = np.arange(robot.n) if options.arm_relaxation else np.arange(na, robot.n)
    flat = np.concatenate([x.reshape(-1, robot.n) for x in samples])
    scen = np.concatenate([np.full(m * 3, scene_of[g]) for g, _ in windows])
    pushed = checker.repel(flat, scen, joints).reshape(len(windows), m, 3, robot.n)
    tests, steps = [], []
    for k, (g, w) in enumerate(windows):
        x, base, nodes = pushed[k], bases[k], paths[g]
        x[:, :, :na] = np.clip(x[:, :, :na], base[None, :, :na] - bound, base[None, :, :na] + bound)
        if w == 0:                     # the start stays where it is
            x[:, 0] = base[0]
        if w == n_layers - 2:          # and so does the goal
            x[:, 2] = base[2]
        prev = np.broadcast_to(nodes[2 * w - 2] if w > 0 else base[0], (m, robot.n))
        nxt = np.broadcast_to(nodes[2 * w + 4] if w < n_layers - 2 else base[2], (m, robot.n))
        # The three window configurations and the midpoints of the four connections.
        tests.append(np.stack([x[:, 0], x[:, 1], x[:, 2], 0.5 * (prev + x[:, 0]), 0.5 * (x[:, 0] + x[:, 1]),
                               0.5 * (x[:, 1] + x[:, 2]), 0.5 * (x[:, 2] + nxt)], axis=1).reshape(-1, robot.n))
        steps.append((np.abs(x[:, 0, na:] - prev[:, na:]).max(1) <= options.hand_step)
                     & (np.abs(x[:, 2, na:] - nxt[:, na:]).max(1) <= options.hand_step))
    scen = np.concatenate([np.full(m * 7, scene_of[g]) for g, _ in windows])
    ok = checker.free(np.concatenate(tests), scen).reshape(len(windows), m, 7).all(axis=2)
    out = []
    for k in range(len(windows)):
        good = np.flatnonzero(ok[k] & steps[k])
        out.append(pushed[k][good[0]] if len(good) else None)
    return out
