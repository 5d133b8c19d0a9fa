"""The throughput targets in one run, cheapest first: the median wall time of one warm ``plan()`` per task, ``plan()``
of scenes of the six tasks one at a time, then valid plans per second of ``plan_batch`` on N distinct scenes of the
six tasks in turn (the mixed batch; its speed-up over the one-at-a-time plans) and of each task (wall time, the exact
check included). Every scene is new to the process (seeds from --first-seed on, one block per measurement).
Writes OUT.json (every setting, the card, the stage times) and OUT.md; OUT.json is rewritten after each
measurement, so a run stopped by its time limit keeps what it measured.

python benchmarks/batch_targets.py --scenes 100 --device cuda:0 --out benchmarks/results/gpu_h100/batch_targets
python benchmarks/batch_targets.py --scenes 100 --set guide_enough=4 --tasks multi_sphere_avoidance
python benchmarks/batch_targets.py --latency 0 --sequential 0 --no-mixed --tasks --sizes 1 10 100 300   # growth
python benchmarks/batch_targets.py --lanes 4   # every batch from 4 lanes (plan_batch(..., lanes=4)); plan() alone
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
from camp_warp.lanes import auto_lanes
from camp_warp.settings import replace_from_strings


def _batch(scenes, options, device, lanes=None) -> dict:
    t0 = time.perf_counter()
    results = cw.plan_batch(scenes, options, device=device, lanes=lanes)
    wall = time.perf_counter() - t0
    valid = sum(r.success for r in results)
    lengths = [cw.normalized_trajectory_length(r.trajectory) for r in results if r.success]
    return {"scenes": len(scenes), "valid": valid, "wall": wall, "valid_per_s": valid / wall,
            "ntl_mean": statistics.fmean(lengths) if lengths else None,
            "stages": {k: round(v, 4) for k, v in results[0].stage_times.items()},
            "failures": sorted({r.failure.split(":")[0] for r in results if not r.success})}


def _table(label: str, batches: dict) -> list[str]:
    """Markdown rows of batches: valid plans/s, N.T.L. and the stage times (summed over a batch's chunks)."""
    lines = [f"| {label} | valid | wall [s] | valid plans/s | N.T.L. | guides | hand search | relaxation | shortcut "
             "| optimiser | validation |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, b in batches.items():
        st = b["stages"]
        opt = st.get("encode", 0) + st.get("coarse", 0) + st.get("fine", 0)
        lines.append(f"| {name} | {b['valid']}/{b['scenes']} | {b['wall']:.2f} | {b['valid_per_s']:.2f} | "
                     f"{b['ntl_mean'] or float('nan'):.3f} | {st.get('guides', 0):.2f} | {st.get('hand_search', 0):.2f} "
                     f"| {st.get('arm_relaxation', 0):.2f} | {st.get('shortcut', 0):.2f} | {opt:.2f} | "
                     f"{st.get('validation', 0):.2f} |")
    return lines


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=100, help="scenes per batch")
    p.add_argument("--tasks", nargs="*", default=list(cw.TASKS), choices=cw.TASKS, metavar="TASK")
    p.add_argument("--no-mixed", action="store_true", help="no mixed batch (all tasks in turn)")
    p.add_argument("--sequential", type=int, default=20, help="plan() calls one at a time, for the speed-up")
    p.add_argument("--latency", type=int, default=5, help="single plans per task, for the median latency")
    p.add_argument("--sizes", nargs="*", type=int, default=[], metavar="N",
                   help="mixed batches of these sizes too, for the growth of cost with the batch (last)")
    p.add_argument("--first-seed", type=int, default=5000)
    p.add_argument("--time-limit", type=float, default=600.0, help="PlanOptions.time_limit of every call [s]")
    p.add_argument("--device", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--lanes", type=int, default=None,
                   help="plan_batch's lanes: kept processes that plan a batch's shards at once (default: "
                        "plan_batch's, lanes.auto_lanes; 1: in this process; stage times: the first shard's)")
    p.add_argument("--out", default="batch_targets")
    a = p.parse_args(argv)
    options = replace_from_strings(cw.PlanOptions(time_limit=a.time_limit), a.set)
    device = a.device
    robot = cw.load_robot()
    import warp as wp

    dev = resolve_device(device)   # starts Warp without its no-driver notice
    record = {"card": wp.get_device(dev).name, "device": dev, "cpus": os.cpu_count(),
              "options": json.loads(json.dumps(dataclasses.asdict(options))), "scenes_per_batch": a.scenes,
              "lanes": a.lanes if a.lanes else auto_lanes(dev, a.scenes), "batches": {}, "sequential": None, "latency": {}, "growth": {}}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, indent=1))
        tmp.replace(out.with_suffix(".json"))

    seed = [a.first_seed]

    def fresh(task, n):      # drawn in the worker processes (make_scenes: the scenes of make_scene)
        s = cw.make_scenes(task, range(seed[0], seed[0] + n), robot=robot)
        seed[0] += n
        return s

    t0 = time.perf_counter()
    cw.warm_up(device, options, n_scenes=max([a.scenes, *a.sizes]), lanes=a.lanes)   # and the lanes, if any
    first = [cw.make_scene(t, seed=10**6 + k, robot=robot) for k, t in enumerate(cw.TASKS)]
    cw.plan_batch(first, options, device=device)                  # compiles what a first plan compiles
    if record["lanes"] > 1:
        cw.plan_batch(first, options, device=device, lanes=record["lanes"])   # and in every lane
    record["warm_up_s"] = time.perf_counter() - t0
    # Cheapest first, so that a slow batch (a task whose guide searches run to their limits) cuts nothing else.
    for task in a.tasks if a.latency else ():
        walls, valid, stages = [], 0, []
        for s in fresh(task, a.latency):
            t1 = time.perf_counter()
            r = cw.plan(s, options, device=device)
            walls.append(time.perf_counter() - t1)
            valid += r.success
            stages.append({k: round(v, 4) for k, v in r.stage_times.items()})
        record["latency"][task] = {"median": statistics.median(walls), "walls": walls, "valid": valid,
                                   "stages": stages}
        print("latency", task, record["latency"][task], flush=True)
        save()
    if a.sequential:
        # The same kind of scenes as the mixed batch below, one call at a time.
        scenes = cw.make_scenes([cw.TASKS[i % len(cw.TASKS)] for i in range(a.sequential)],
                                range(seed[0], seed[0] + a.sequential), robot=robot)
        seed[0] += a.sequential
        t1 = time.perf_counter()
        valid = sum(cw.plan(s, options, device=device).success for s in scenes)
        each = (time.perf_counter() - t1) / len(scenes)
        record["sequential"] = {"plans": len(scenes), "valid": valid, "seconds_per_plan": each}
        print("sequential", record["sequential"], flush=True)
        save()
    if not a.no_mixed:
        mixed = cw.make_scenes([cw.TASKS[i % len(cw.TASKS)] for i in range(a.scenes)],
                               range(seed[0], seed[0] + a.scenes), robot=robot)
        seed[0] += a.scenes
        record["batches"]["mixed"] = _batch(mixed, options, device, a.lanes)
        print("mixed", {k: v for k, v in record["batches"]["mixed"].items() if k != "stages"}, flush=True)
        save()
    for task in a.tasks:
        record["batches"][task] = _batch(fresh(task, a.scenes), options, device, a.lanes)
        print(task, {k: v for k, v in record["batches"][task].items() if k != "stages"}, flush=True)
        save()
    for n in a.sizes:
        growth = cw.make_scenes([cw.TASKS[i % len(cw.TASKS)] for i in range(n)], range(seed[0], seed[0] + n),
                                robot=robot)
        seed[0] += n
        record["growth"][str(n)] = _batch(growth, options, device, a.lanes)
        print("growth", n, {k: v for k, v in record["growth"][str(n)].items() if k != "stages"}, flush=True)
        save()
    lines = [f"# plan_batch targets on {record['card']} ({record['cpus']} CPU cores)", "",
             f"{a.scenes} distinct scenes per batch, wall time with the exact check; options differing from the "
             f"defaults: {', '.join(a.set) or 'none'} (time_limit={a.time_limit:g})"
             + (f"; plan_batch from {record['lanes']} lanes (stage times: the first lane's shard)."
                if record["lanes"] > 1 else "; plan_batch in one process."), "", *_table("batch", record["batches"])]
    if record["sequential"] and "mixed" in record["batches"]:
        sq, mixed = record["sequential"], record["batches"]["mixed"]
        sq["batch_seconds_per_plan"] = mixed["wall"] / mixed["scenes"]
        sq["speedup"] = sq["seconds_per_plan"] / sq["batch_seconds_per_plan"]
        save()
        lines += ["", f"Sequential plan() of {sq['plans']} scenes of the six tasks in turn: {sq['seconds_per_plan']:.3f} s a plan; the "
                  f"batch: {sq['batch_seconds_per_plan']:.3f} s a plan; speed-up {sq['speedup']:.1f}x."]
    if record["latency"]:
        lines += ["", "| task | median single plan [s] | valid |", "| --- | --- | --- |"]
        lines += [f"| {t} | {v['median']:.3f} | {v['valid']}/{len(v['walls'])} |" for t, v in record["latency"].items()]
    if record["growth"]:
        lines += ["", "Mixed batches of growing size (scenes of the six tasks in turn):", "",
                  *_table("scenes", record["growth"])]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
