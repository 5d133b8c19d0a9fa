"""The arm guides alone, per search: whether it found a path, its planner iterations and its solve time, for N
distinct scenes of each task in one ``plan_guides`` call over the worker pool (as ``plan_batch`` runs them).

Tells hopeless searches (those that run to ``guide_time_limit``) from slow ones, and how many iterations the
successes needed: what an early stop of the guides may cut.

python benchmarks/guide_stats.py --scenes 100 --first-seed 5230 --tasks multi_sphere_avoidance --out /tmp/guides
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import camp_warp as cw
from camp_warp.camp.guides import plan_guides
from camp_warp.settings import replace_from_strings


def summary(results: list[list], limit: float) -> dict:
    flat = [g for gs in results for g in gs]
    ok = np.array([g.path is not None for g in flat])
    it = np.array([g.iterations for g in flat], float)
    t = np.array([g.solve_time for g in flat])
    pct = [50, 90, 99, 100]
    return {"searches": len(flat), "found": int(ok.sum()),
            "to_limit": int(np.sum(~ok & (t >= 0.95 * limit))),
            "scenes_with_a_failure": int(sum(any(g.path is None for g in gs) for gs in results)),
            "scenes_without_a_guide": int(sum(all(g.path is None for g in gs) for gs in results)),
            "success_iterations_pct_50_90_99_100": np.percentile(it[ok], pct).tolist() if ok.any() else None,
            "success_seconds_pct_50_90_99_100": np.percentile(t[ok], pct).tolist() if ok.any() else None,
            "failure_iterations": sorted(it[~ok].astype(int).tolist())[:50],
            "per_scene_found": [int(sum(g.path is not None for g in gs)) for gs in results],
            "per_guide_found": [int(sum(gs[k].path is not None for gs in results)) for k in range(len(results[0]))],
            # per scene, per search: its iterations, negative where it found no path
            "per_search_iterations": [[g.iterations if g.path is not None else -g.iterations for g in gs]
                                      for gs in results]}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--tasks", nargs="+", default=list(cw.TASKS), choices=cw.TASKS, metavar="TASK")
    p.add_argument("--first-seed", type=int, default=5000)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--out", default=None, help="OUT.json")
    a = p.parse_args(argv)
    options = replace_from_strings(cw.PlanOptions(), a.set)
    robot = cw.load_robot()
    record = {"cpus": os.cpu_count(), "set": a.set, "first_seed": a.first_seed, "tasks": {}}
    for task in a.tasks:
        scenes = cw.make_scenes(task, range(a.first_seed, a.first_seed + a.scenes), robot=robot)
        t0 = time.perf_counter()
        results = plan_guides(scenes, options)
        record["tasks"][task] = {"wall": time.perf_counter() - t0, **summary(results, options.guide_time_limit)}
        short = {k: v for k, v in record["tasks"][task].items() if not k.startswith("per_")}
        print(task, json.dumps(short), flush=True)
        if a.out:
            Path(a.out).with_suffix(".json").write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
