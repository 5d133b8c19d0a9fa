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
    after ``deadline`` (a ``time.perf_counter()`` value): the runs not repaired by then leave their guide incomplete.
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
