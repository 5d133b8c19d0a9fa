"""The same scenes planned under several settings of the guides' early stop, in one process: per setting and task,
the valid plans (S.R.), the mean N.T.L. over the scenes every setting solved, the wall time of the batch and its
guide stage, and which scenes each setting lost or gained against the first (the defaults unless given).

python benchmarks/early_stop.py --scenes 100 --first-seed 0 --variant paper:guide_budget=None --variant default: \\
    --tasks wall_traversal cabinet_cylinder_pregrasp --device cuda:0 --out /tmp/early_stop
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

import camp_warp as cw
from camp_warp.device import resolve_device
from camp_warp.settings import replace_from_strings


def _span(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return " ".join(map(str, seeds))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--tasks", nargs="+", default=list(cw.TASKS), choices=cw.TASKS, metavar="TASK")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="these seeds instead of --scenes from --first-seed (the same for every task)")
    p.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[,KEY=VALUE]",
                   help="a setting (the first is the reference); default: paper:guide_budget=None and default:")
    p.add_argument("--time-limit", type=float, default=120.0)
    p.add_argument("--device", default=None)
    p.add_argument("--out", default="early_stop")
    a = p.parse_args(argv)
    variants = {}
    for v in a.variant or ["paper:guide_budget=None", "default:"]:
        name, _, sets = v.partition(":")
        variants[name] = replace_from_strings(cw.PlanOptions(time_limit=a.time_limit),
                                              [s for s in sets.split(",") if s])
    import warp as wp

    dev = resolve_device(a.device)   # starts Warp without its no-driver notice
    robot = cw.load_robot()
    seeds = list(a.seeds) if a.seeds is not None else list(range(a.first_seed, a.first_seed + a.scenes))
    record = {"card": wp.get_device(dev).name, "cpus": os.cpu_count(), "seeds": seeds,
              "variants": {k: dataclasses.asdict(o) for k, o in variants.items()}, "tasks": {}}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    first = next(iter(variants.values()))
    cw.warm_up(a.device, first, n_scenes=len(seeds))
    cw.plan_batch([cw.make_scene(t, seed=10**6 + k, robot=robot) for k, t in enumerate(cw.TASKS)], first,
                  device=a.device)
    lines = [f"# Early stop of the guides on {record['card']} ({record['cpus']} CPU cores)", "",
             f"{len(seeds)} scenes per task (seeds {_span(seeds)}), every setting on the same scenes.", "",
             "| task | setting | valid | lost | gained | N.T.L. (common) | wall [s] | guides [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for task in a.tasks:
        scenes = cw.make_scenes(task, seeds, robot=robot)
        runs = {}
        for name, options in variants.items():
            for s in scenes:      # what an earlier setting cached of a scene (its validation model) is built again
                s._cache.clear()
            t0 = time.perf_counter()
            results = cw.plan_batch(scenes, options, device=a.device)
            wall = time.perf_counter() - t0
            runs[name] = {"wall": wall, "guides": results[0].stage_times.get("guides", 0.0),
                          "success": [bool(r.success) for r in results],
                          "ntl": [cw.normalized_trajectory_length(r.trajectory) if r.success else None
                                  for r in results],
                          "failures": [r.failure for r in results]}
            print(task, name, sum(runs[name]["success"]), f"{wall:.2f} s", flush=True)
        ref = next(iter(runs.values()))
        common = [i for i in range(len(scenes)) if all(r["success"][i] for r in runs.values())]
        for name, r in runs.items():
            r["lost"] = [scenes[i].seed for i in range(len(scenes)) if ref["success"][i] and not r["success"][i]]
            r["gained"] = [scenes[i].seed for i in range(len(scenes)) if r["success"][i] and not ref["success"][i]]
            r["ntl_common"] = statistics.fmean(r["ntl"][i] for i in common) if common else None
            lines.append(f"| {task} | {name} | {sum(r['success'])}/{len(scenes)} | {len(r['lost'])} | "
                         f"{len(r['gained'])} | {r['ntl_common'] or float('nan'):.4f} | {r['wall']:.2f} | "
                         f"{r['guides']:.2f} |")
        record["tasks"][task] = runs
        out.with_suffix(".json").write_text(json.dumps(record, indent=1))
        out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
