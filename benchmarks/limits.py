"""Whether ``PlanOptions.time_limit`` binds inside every stage: a batch planned without a limit gives each stage's
start and length; the same batch is then planned again under a limit that falls halfway through each stage in turn
(after warm_up), and the run reports when each call returned against the bound limit x 1.1 + 1 s, the stage its
failure names, and how long after the return every worker of the pool took a new job (the pool is idle within 1 s
of a return when all of them take one within 1 s).

A stage shorter than --shortest (default 0.2 s) is not cut: halfway through it the clock reading that ends it may
come only in the next stage, which the report would then name. Scenes whose guide searches cannot connect (wall
traversal seeds 61 and 89 find no arm path) also cut the guides at their limit.

python benchmarks/limits.py --task wall_traversal --scenes 100 --first-seed 0 --device cuda:0 --out /tmp/limits
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import camp_warp as cw
from camp_warp.device import resolve_device
from camp_warp import workers
from camp_warp.settings import replace_from_strings

# The stages in the order a plan runs them, with the name a time-limit failure gives each.
# (The guides' path simplification is part of their wall time, not a stage after them.)
STAGES = (("guides", "the arm guides"), ("layering", None),
          ("hand_search", "the hand search"), ("arm_relaxation", "the arm relaxation"), ("shortcut", None),
          ("encode", None), ("coarse", "the coarse optimisation"), ("fine", "the fine optimisation"),
          ("validation", "the exact check"))


def idle_after(n: int) -> float:
    """Seconds until each of the pool's ``n`` workers has taken one job that holds it for a second, less that
    second: how long the last of them was still busy."""
    t0 = time.perf_counter()
    pids = workers.run(n, workers._ready, [time.time() + 1.0] * n)
    busy = time.perf_counter() - t0 - 1.0
    return busy if len(set(pids)) == n else float("inf")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="wall_traversal", choices=cw.TASKS)
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--shortest", type=float, default=0.2, help="stages shorter than this [s] are not cut")
    p.add_argument("--device", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--out", default="limits")
    a = p.parse_args(argv)
    import warp as wp

    options = replace_from_strings(cw.PlanOptions(), a.set)
    dev = resolve_device(a.device)   # starts Warp without its no-driver notice
    robot = cw.load_robot()
    scenes = cw.make_scenes(a.task, range(a.first_seed, a.first_seed + a.scenes), robot=robot)
    n_workers = options.guide_processes or os.cpu_count()
    cw.warm_up(dev, options, n_scenes=len(scenes))
    record = {"card": wp.get_device(dev).name, "device": dev, "cpus": os.cpu_count(), "task": a.task,
              "seeds": [a.first_seed, a.first_seed + a.scenes - 1], "set": a.set, "cuts": []}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        out.with_suffix(".json").write_text(json.dumps(record, indent=1))

    t0 = time.perf_counter()
    free = cw.plan_batch(scenes, options, device=dev)
    record["unlimited"] = {"wall": time.perf_counter() - t0, "valid": sum(r.success for r in free),
                           "stages": free[0].stage_times}
    print("unlimited", record["unlimited"], flush=True)
    save()
    start = 0.0
    for key, name in STAGES:
        length = free[0].stage_times.get(key, 0.0)
        if name is not None and length >= a.shortest:
            limit = round(start + 0.5 * length, 2)
            for s in scenes:
                s._cache.clear()
            t1 = time.perf_counter()
            results = cw.plan_batch(scenes, dataclasses.replace(options, time_limit=limit), device=dev)
            took = time.perf_counter() - t1
            busy = idle_after(n_workers)
            named = sorted({r.failure for r in results if r.failure and r.failure.startswith("time limit")})
            cut = {"stage": key, "limit": limit, "returned_after": took, "bound": limit * 1.1 + 1.0,
                   "within": took <= limit * 1.1 + 1.0, "workers_busy_after_return": busy,
                   "failures": named[:3], "names_the_stage": bool(named) and all(name in f for f in named),
                   "successes": sum(r.success for r in results)}
            record["cuts"].append(cut)
            print(cut, flush=True)
            save()
        start += length
    lines = [f"# Time limits inside each stage on {record['card']} ({record['cpus']} CPU cores)", "",
             f"{a.scenes} {a.task} scenes (seeds {a.first_seed}-{a.first_seed + a.scenes - 1}); unlimited: "
             f"{record['unlimited']['valid']} valid in {record['unlimited']['wall']:.2f} s.", "",
             "| cut in | limit [s] | returned after [s] | bound [s] | within | names the stage | "
             "workers busy after [s] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in record["cuts"]:
        lines.append(f"| {c['stage']} | {c['limit']:g} | {c['returned_after']:.2f} | {c['bound']:.2f} | "
                     f"{'yes' if c['within'] else 'NO'} | {'yes' if c['names_the_stage'] else 'no'} | "
                     f"{c['workers_busy_after_return']:.2f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
