"""CAMP on seeded scenes of each task, with plan_batch: success rate, planning time, stage split.

python benchmarks/camp_tasks.py --tasks wall_traversal ball_in_box_pregrasp --seeds 10 20 --device cpu
Prints a markdown table and writes benchmarks/results/camp_tasks.json (every trial).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import camp_warp as cw


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tasks", nargs="*", default=list(cw.TASKS))
    p.add_argument("--seeds", nargs=2, type=int, default=[0, 20], help="first and one-past-last seed")
    p.add_argument("--device", default=None)
    p.add_argument("--per-scene", action="store_true", help="plan scenes one at a time instead of one batch")
    p.add_argument("--guide-time", type=float, default=None, help="override the 10 s RRT-Connect limit")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "camp_tasks"),
                   help="writes OUT.json (every trial) and OUT.md (the table)")
    a = p.parse_args()
    robot = cw.load_robot()
    options = cw.PlanOptions() if a.guide_time is None else cw.PlanOptions(guide_time_limit=a.guide_time)
    trials, rows = [], []
    for task in a.tasks:
        scenes = [cw.make_scene(task, s, robot=robot) for s in range(*a.seeds)]
        t0 = time.perf_counter()
        if a.per_scene:
            results = [cw.plan(s, options, device=a.device) for s in scenes]
        else:
            results = cw.plan_batch(scenes, options, device=a.device)
        batch_time = time.perf_counter() - t0
        for s, r in zip(scenes, results):
            ntl = cw.normalized_trajectory_length(r.trajectory) if r.success else None
            trials.append({"task": task, "seed": s.seed, "success": r.success, "failure": r.failure,
                           "planning_time": r.planning_time, "stage_times": r.stage_times, "counts": r.counts,
                           "ntl": ntl})
        ok = [r for r in results if r.success]
        stages = {k: float(np.mean([r.stage_times.get(k, 0.0) for r in results])) for k in results[0].stage_times}
        rows.append((task, len(ok), len(results), float(np.median([r.planning_time for r in results])), batch_time,
                     float(np.mean([cw.normalized_trajectory_length(r.trajectory) for r in ok])) if ok else None,
                     stages))
        print(f"{task}: {len(ok)}/{len(results)} in {batch_time:.1f} s", flush=True)
    import warp as wp

    from camp_warp.device import resolve_device

    device = resolve_device(a.device)
    card = wp.get_device(device).name
    lines = [f"CAMP, {'one scene at a time' if a.per_scene else 'plan_batch per task'}, seeds {a.seeds[0]}-"
             f"{a.seeds[1] - 1}, device {device} ({card})", "",
             "| task | success | median P.T. per scene [s] | batch wall [s] | N.T.L. | mean stage split [s] |",
             "|---|---|---|---|---|---|"]
    for task, n_ok, n, pt, bt, ntl, stages in rows:
        split = ", ".join(f"{k} {v:.1f}" for k, v in stages.items())
        lines.append(f"| {task} | {n_ok}/{n} ({100 * n_ok / n:.0f} %) | {pt:.2f} | {bt:.1f} | "
                     f"{'-' if ntl is None else f'{ntl:.3f}'} | {split} |")
    print("\n" + "\n".join(lines))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(trials, indent=2))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
