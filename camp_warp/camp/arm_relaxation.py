"""Midpoint checks and local arm relaxation, batched over every guide of every scene.

Each segment's midpoint (the average of its two ends) is checked; where it collides, local arm relaxation
jointly samples (hand, arm offset |delta| <= b_a) at l, l+1/2 and l+1 and keeps the first sample whose three
configurations and four connecting midpoints are free. The first and last layers keep delta = 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from camp_warp.checkers import Checker
from camp_warp.types import PlanOptions, Robot


@dataclass
class HandSearchResult:
    """Per guide: the candidate path as 2L-1 nodes (layers and midpoints), or None."""

    nodes: list[np.ndarray | None]           # (2L-1, n) per guide
    layer_success: np.ndarray                # (G,) bool: the hand search connected the trees
    # (G,) windows repaired by local replanning: arm relaxation, or the hand alone with arm_relaxation=False
    repaired: np.ndarray
    blocked: np.ndarray                      # (G,) windows whose midpoint collided
    stats: dict = field(default_factory=dict)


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
                       checker: Checker, options: PlanOptions, rngs, deadline: float | None = None
                       ) -> HandSearchResult:
    """Midpoint checks and local arm relaxation; candidate paths as 2L-1 nodes (layers and midpoints).

    Window w joins layers w and w+1 through their midpoint. It is blocked when the midpoint collides, or when
    the straight joint-space segment between the midpoint and either layer does (checked at its middle: the
    candidate is later interpolated through these points). Consecutive blocked windows share layers, so each
    run of them is replanned as one local window (``_relax``) and spliced back whole. No relaxation round starts
    after ``deadline`` (a ``time.perf_counter()`` value), nor a stage of one: the runs not repaired by then leave
    their guide incomplete.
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
        fixes = _relax(paths, refs, runs, scene_of, robot, checker, options, rngs, deadline)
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


def _relax(paths, refs, runs, scene_of, robot, checker, options, rngs, deadline=None):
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
    joints = np.arange(n) if options.arm_relaxation else np.arange(na, n)
    last = len(paths[runs[0][0]]) - 1
    n_windows = last // 2
    # How far each run may widen into the free windows around it: half of each gap to the next run of its guide.
    # (Runs come in guide order, and a guide's runs in window order, disjoint: its neighbours in the list.)
    lim = {}
    for r, (g, w0, w1) in enumerate(runs):
        before = runs[r - 1][2] if r > 0 and runs[r - 1][0] == g else -1
        after = runs[r + 1][1] if r + 1 < len(runs) and runs[r + 1][0] == g else n_windows
        lim[r] = (w0 - (w0 - before - 1) // 2 if before >= 0 else 0,
                  w1 + (after - w1 - 1) // 2 if after < n_windows else n_windows - 1)
    out: list = [None] * len(runs)
    for _round in range(RELAX_ROUNDS):
        todo = [r for r in range(len(runs)) if out[r] is None]
        if not todo or (deadline is not None and time.perf_counter() > deadline):   # no round starts past it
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
            if deadline is not None and time.perf_counter() > deadline:   # nor a stage: the runs left stay unrepaired
                return out
            x, pidx, prev, nxt, has_next, at_end = _stage_samples(stage, k, span, base, ref, kept, paths, refs,
                                                                  rngs, robot, options, bound, last)
            rows = len(stage)
            scen = np.repeat(scene_of[[runs[r][0] for r in stage]], m)
            drawn = x
            pushed = checker.repel(drawn.reshape(-1, n), scen, joints).reshape(rows, m, n)
            # Each sample is tried as pushed and as drawn: the push can overshoot between two close walls.
            both = np.stack([pushed, drawn], axis=1)                                  # (R, 2, m, n)
            ref_k = np.stack([ref[r][k] for r in stage])                              # (R, n_arm)
            both[..., :na] = np.clip(both[..., :na], (ref_k - bound)[:, None, None], (ref_k + bound)[:, None, None])
            base_k = np.stack([base[r][k] for r in stage])
            both = np.where(at_end[:, None, None, None], base_k[:, None, None], both)
            step_ok = np.abs(both[..., na:] - prev[:, None, :, na:]).max(axis=-1) <= step           # (R, 2, m)
            step_ok &= ~has_next[:, None, None] | \
                (np.abs(both[..., na:] - nxt[:, None, None, na:]).max(axis=-1) <= step)
            scen2 = scen.reshape(rows, m)

            def passes(variant: int, tried: np.ndarray) -> np.ndarray:
                """(R, m): the samples of ``variant`` in ``tried`` whose node, midpoint from the parent and, for a
                run's last node, midpoint to the anchor after the run are free (one check of them all)."""
                out = np.zeros((rows, m), bool)
                ri, si = np.nonzero(tried)
                if not len(ri):
                    return out
                node, p = both[ri, variant, si], prev[ri, si]
                last_node = has_next[ri]
                q = np.concatenate([node, 0.5 * (p + node), 0.5 * (node[last_node] + nxt[ri[last_node]])])
                sc = scen2[ri, si]
                ok = checker.free(q, np.concatenate([sc, sc, sc[last_node]]))
                count = len(ri)
                verdict = ok[:count] & ok[count: 2 * count]
                verdict[last_node] &= ok[2 * count:]
                out[ri, si] = verdict
                return out

            # The drawn sample only where its pushed twin fails: the node kept is the same.
            good_pushed = passes(0, step_ok[:, 0])
            good_drawn = passes(1, step_ok[:, 1] & ~good_pushed)
            use_drawn = ~good_pushed & good_drawn
            nodes = np.where(use_drawn[..., None], both[:, 1], both[:, 0])
            good = good_pushed | good_drawn
            for i, r in enumerate(stage):
                if not good[i].any():
                    alive.discard(r)
                    continue
                kept[r].append((nodes[i][good[i]], pidx[i][good[i]]))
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


def _stage_samples(stage, k, span, base, ref, kept, paths, refs, rngs, robot, options, bound, last):
    """Stage k's samples of every run in ``stage``: (R, m, n) drawn nodes, (R, m) parent indices, (R, m, n) parent
    nodes, (R, n) the anchor after the run where node k is the run's last (``has_next``), and whether node k is the
    start or the goal (``at_end``), held fixed. Each run draws from its guide's stream in the order of the runs,
    so a guide's draws do not depend on the other guides."""
    na, n = robot.n_arm, robot.n
    m = options.relaxation_samples
    step = options.hand_step
    rows = len(stage)
    x = np.empty((rows, m, n))
    pidx = np.zeros((rows, m), int)
    prev = np.empty((rows, m, n))
    nxt = np.zeros((rows, n))
    has_next = np.zeros(rows, bool)
    at_end = np.zeros(rows, bool)
    nh = n - na
    base_k = np.empty((rows, n))
    inner = np.zeros(rows, bool)        # node k lies strictly between the start and the goal: it is sampled
    scale = np.empty((rows, m, 1))
    near = np.zeros((rows, m), bool)
    noise = np.empty((rows, m, nh))
    wiggle = np.empty((rows, m, na))
    anchor = np.zeros((rows, nh))       # the hand after the run, where the run ends before the goal
    share = np.ones((rows, 1, 1))       # the stages left to it
    to_anchor = np.zeros(rows, bool)
    a_k = np.empty((rows, na))
    a_prev = np.empty((rows, na))
    # Per run, in the order of the runs: its draws from its guide's stream, in their fixed order, and the rows it
    # needs; the arithmetic on them follows for all runs at once (element by element the same operations).
    for i, r in enumerate(stage):
        g, w0, _ = span[r]
        rng, b = rngs[g], base[r]
        if k == 0:
            prev[i] = paths[g][2 * w0 - 1] if w0 > 0 else b[0]
        else:
            nodes_prev = kept[r][k - 1][0]
            pidx[i] = rng.integers(0, len(nodes_prev), m)
            prev[i] = nodes_prev[pidx[i]]
        base_k[i] = b[k]
        index = 2 * w0 + k
        at_end[i] = index in (0, last)
        if 0 < index < last:
            inner[i] = True
            scale[i] = rng.uniform(0.0, 1.0, (m, 1))
            near[i] = rng.random(m) < 0.5            # half the samples stay close to the parent's hand
            after_run = 2 * w0 + len(b)
            if after_run <= last:
                anchor[i], share[i], to_anchor[i] = paths[g][after_run][na:], len(b) - k, True
            noise[i] = rng.normal(0, 0.5 * step, (m, nh))
            a = ref[r]
            a_k[i] = a[k]
            a_prev[i] = a[k - 1] if k else (refs[g][2 * w0 - 1] if w0 > 0 else a[0])
            wiggle[i] = rng.uniform(-bound, bound, (m, na))
        after = 2 * w0 + k + 1
        if k == len(b) - 1 and after <= last:
            nxt[i], has_next[i] = paths[g][after], True
    x[:] = base_k[:, None]
    if inner.any():
        j = np.flatnonzero(inner)
        # ... stepping towards the anchor after the run by an equal share of the stages left, so that the last
        # node can reach it within a step.
        toward = prev[j, :, na:]
        t = np.flatnonzero(to_anchor[j])
        toward[t] = toward[t] + (anchor[j[t]][:, None] - toward[t]) / share[j[t]]
        hand = np.where(near[j][..., None], toward, x[j, :, na:])
        hand += scale[j] * noise[j]
        # Arm: the reference plus an offset, near the parent's offset for the samples near the parent.
        offset = np.where(near[j][..., None], prev[j, :, :na] - a_prev[j][:, None],
                          (base_k[j, :na] - a_k[j])[:, None])
        x[j, :, na:] = hand
        x[j, :, :na] = a_k[j][:, None] + np.clip(offset + scale[j] * wiggle[j], -bound, bound)
    x[:] = np.clip(x, robot.lower, robot.upper)
    return x, pidx, prev, nxt, has_next, at_end
