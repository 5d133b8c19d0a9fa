"""Which optimiser for the coarse-to-fine stage: Adam against L-BFGS and gradient descent, on real candidates.

CAMP is planned on a few scenes up to the coarse stage; the coarse stage's problems (every candidate's VMP weights,
objective weights and scene) are recorded and each optimiser runs on them from the same start, with the same
objective and gradient kernels:

- adam: the planner's update (one gradient per iteration, no host read, CUDA-graph captured);
- lbfgs: L-BFGS (memory 10) per candidate with an Armijo backtracking line search, on the host;
- gd: steepest descent with the same line search.

Reported per optimiser, after the same number of gradient evaluations: the objective against its start (median
over candidates), the share of candidates whose decoded trajectory passes the exact check (MuJoCo), the objective
evaluations and the wall time.

python benchmarks/optimizer_choice.py --tasks wall_traversal ball_in_box_pregrasp --seeds 10 12 --device cpu
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import camp_warp as cw
import camp_warp.camp.pipeline as pipeline
from camp_warp.cli import run_script
from camp_warp.optimize import TrajectoryOptimizer
from camp_warp.types import ValidationOptions


class _Recorder(TrajectoryOptimizer):
    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _Recorder.made.append((args, kwargs, self))


def record_problems(scenes, options, device):
    """The coarse-stage optimisers of CAMP on ``scenes`` (the first one built per plan), with their start."""
    pipeline.TrajectoryOptimizer = _Recorder
    try:
        _Recorder.made.clear()
        cw.plan_batch(scenes, options, device=device)
        args, kwargs, opt = _Recorder.made[0]
        w_start = opt.w0.numpy().astype(float)
    finally:
        pipeline.TrajectoryOptimizer = TrajectoryOptimizer
    return args, kwargs, w_start


def fresh(args, kwargs, w_start):
    opt = TrajectoryOptimizer(*args, **kwargs)
    opt.w.assign(np.ascontiguousarray(w_start, np.float32))
    return opt


def adam(opt, iterations):
    t0 = time.perf_counter()
    opt.run(iterations)
    opt.decoded()
    return {"gradients": iterations, "objectives": 0, "wall": time.perf_counter() - t0}


def _line_search(opt, w, j, g, d, step0, max_halvings=12, c1=1e-4):
    """Per-candidate Armijo backtracking along d from w (C, K, n); one batched objective per trial step."""
    slope = np.sum(g * d, axis=(1, 2))
    alpha = np.where(slope < 0, step0, 0.0)
    done = slope >= 0
    evals = 0
    w_new, j_new = w.copy(), j.copy()
    for _ in range(max_halvings):
        trial = w + alpha[:, None, None] * d
        opt.w.assign(np.ascontiguousarray(trial, np.float32))
        jt = opt.objective()
        evals += 1
        ok = ~done & np.isfinite(jt) & (jt <= j + c1 * alpha * slope)
        w_new[ok], j_new[ok] = trial[ok], jt[ok]
        done |= ok
        if done.all():
            break
        alpha = np.where(done, alpha, 0.5 * alpha)
    opt.w.assign(np.ascontiguousarray(w_new, np.float32))
    return w_new, j_new, evals


def lbfgs(opt, iterations, memory=10, first_step=0.01):
    t0 = time.perf_counter()
    w = opt.weights()
    j = opt.objective()
    g = opt.gradient()
    s_hist, y_hist = [], []
    evals = 1
    for it in range(iterations - 1):
        # Two-loop recursion, per candidate (the histories are stacked over candidates).
        q = g.copy()
        alphas = []
        for s, y in reversed(list(zip(s_hist, y_hist))):
            rho = 1.0 / np.maximum(np.sum(y * s, axis=(1, 2)), 1e-12)
            a = rho * np.sum(s * q, axis=(1, 2))
            q -= a[:, None, None] * y
            alphas.append((a, rho))
        if s_hist:
            s, y = s_hist[-1], y_hist[-1]
            gamma = np.sum(s * y, axis=(1, 2)) / np.maximum(np.sum(y * y, axis=(1, 2)), 1e-12)
            r = gamma[:, None, None] * q
        else:
            r = q * (first_step / np.maximum(np.abs(q).max(axis=(1, 2), keepdims=True), 1e-12))
        for (s, y), (a, rho) in zip(zip(s_hist, y_hist), reversed(alphas)):
            b = rho * np.sum(y * r, axis=(1, 2))
            r += (a - b)[:, None, None] * s
        w_new, j_new, e = _line_search(opt, w, j, g, -r, 1.0)
        evals += e
        g_new = opt.gradient()
        s_k, y_k = w_new - w, g_new - g
        keep = np.sum(s_k * y_k, axis=(1, 2)) > 1e-10
        s_k[~keep], y_k[~keep] = 0.0, 0.0
        s_hist.append(s_k)
        y_hist.append(y_k)
        if len(s_hist) > memory:
            s_hist.pop(0)
            y_hist.pop(0)
        w, j, g = w_new, j_new, g_new
    opt.decoded()
    return {"gradients": iterations, "objectives": evals, "wall": time.perf_counter() - t0}


def gd(opt, iterations, first_step=0.05):
    """Steepest descent, the direction scaled so that its largest weight change is ``first_step`` [rad]."""
    t0 = time.perf_counter()
    w = opt.weights()
    j = opt.objective()
    evals = 1
    for _ in range(iterations):
        g = opt.gradient()
        d = -g / np.maximum(np.abs(g).max(axis=(1, 2), keepdims=True), 1e-12)
        w, j, e = _line_search(opt, w, j, g, d, first_step)
        evals += e
    opt.decoded()
    return {"gradients": iterations, "objectives": evals, "wall": time.perf_counter() - t0}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["wall_traversal", "ball_in_box_pregrasp"])
    p.add_argument("--seeds", nargs=2, type=int, default=[10, 12], help="first and one-past-last seed")
    p.add_argument("--iterations", nargs="+", type=int, default=[25, 100], help="gradient evaluations")
    p.add_argument("--device", default=None)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "optimizer_choice"))
    a = p.parse_args()
    from camp_warp.device import resolve_device

    import tables

    device = resolve_device(a.device)
    robot = cw.load_robot()
    options = cw.PlanOptions()
    rows, record = [], []
    for task in a.tasks:
        scenes = [cw.make_scene(task, s, robot=robot) for s in range(*a.seeds)]
        args, kwargs, w_start = record_problems(scenes, options, device)
        cand_scene = args[4]
        j0 = fresh(args, kwargs, w_start).objective()
        for name, fn in (("adam", adam), ("lbfgs", lbfgs), ("gd", gd)):
            for iters in a.iterations:
                opt = fresh(args, kwargs, w_start)
                info = fn(opt, iters)
                j = opt.objective()
                q = opt.decoded()
                items = []
                for c in range(len(q)):
                    s = scenes[cand_scene[c]]
                    qc = q[c].astype(float)
                    qc[0], qc[-1] = s.q_start, s.q_goal
                    items.append((s, qc))
                reports = cw.validate_batch(items, ValidationOptions(duration=options.duration), device="cpu")
                valid = float(np.mean([r.success for r in reports]))
                rel = float(np.median(j / np.maximum(j0, 1e-12)))
                rows.append((task, len(q), name, iters, rel, valid, info["objectives"], info["wall"]))
                record.append({"task": task, "candidates": len(q), "optimizer": name, "gradients": iters,
                               "median_relative_objective": rel, "valid_share": valid, **info})
                print(rows[-1], flush=True)
    card = tables.device_label(device)
    lines = [f"### Optimiser choice (coarse-stage problems of CAMP, seeds {a.seeds[0]}-{a.seeds[1] - 1}, {card})",
             "", "| task | candidates | optimiser | gradient evaluations | median J / J0 | exactly valid | "
             "extra objective evaluations | wall [s] |", "|---|---|---|---|---|---|---|---|"]
    for task, n, name, iters, rel, valid, evals, wall in rows:
        lines.append(f"| {task} | {n} | {name} | {iters} | {rel:.3f} | {100 * valid:.0f} % | {evals} | {wall:.1f} |")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(record, indent=1))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(run_script(main))
