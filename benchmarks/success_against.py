"""S.R. and N.T.L. of ``plan_batch`` on seeds 0-99 of every task, for comparing two versions of the planner on one
card in one run (the throughput issue's target 3).

Run it once with each version of the package on the path (a checkout of the reference commit, then this one); each
run writes one JSON of per-scene results, and ``--compare A.json B.json`` writes the table of both. The script uses
only what every version since the paper's pipeline has (``make_scene``, ``plan_batch``, ``warm_up``,
``normalized_trajectory_length``), so it runs unchanged on older commits; the scenes are drawn in worker processes
(spawned, one robot each) and rebuilt on the caller's robot.

    python benchmarks/success_against.py --label 89eed8e --out old.json        # with the old package on the path
    python benchmarks/success_against.py --label HEAD --out new.json
    python benchmarks/success_against.py --compare old.json new.json --out compare.md
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import statistics
import time
from pathlib import Path


def _draw(job):
    import camp_warp as cw

    task, seeds = job
    robot = cw.load_robot()
    out = []
    for s in seeds:
        sc = cw.make_scene(task, s, robot=robot)
        out.append((sc.task, sc.seed, sc.obstacles, sc.q_start, sc.q_goal, sc.witness, sc.info))
    return out


def scenes_of(task: str, seeds: list[int], robot, processes: int):
    import camp_warp as cw

    parts = [seeds[k::processes] for k in range(processes)]
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        drawn = [row for part in pool.map(_draw, [(task, p) for p in parts if p]) for row in part]
    drawn.sort(key=lambda row: row[1])
    return [cw.Scene(t, s, robot, obs, qs, qg, w, info) for t, s, obs, qs, qg, w, info in drawn]


def run(a) -> None:
    import camp_warp as cw
    import warp as wp

    robot = cw.load_robot()
    options = dataclasses.replace(cw.PlanOptions(), time_limit=a.time_limit)
    seeds = list(range(a.first_seed, a.first_seed + a.scenes))
    card = wp.get_device(a.device).name if a.device else wp.get_device().name
    record = {"label": a.label, "card": card, "cpus": os.cpu_count(), "seeds": [seeds[0], seeds[-1]],
              "options": json.loads(json.dumps(dataclasses.asdict(options), default=str)), "tasks": {}}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cw.warm_up(a.device, options, n_scenes=a.scenes)
    for task in a.tasks:
        scenes = scenes_of(task, seeds, robot, min(16, os.cpu_count() or 1))
        t0 = time.perf_counter()
        results = cw.plan_batch(scenes, options, device=a.device)
        wall = time.perf_counter() - t0
        rows = [{"seed": s.seed, "success": bool(r.success), "failure": r.failure,
                 "ntl": cw.normalized_trajectory_length(r.trajectory) if r.success else None}
                for s, r in zip(scenes, results)]
        record["tasks"][task] = {"wall_s": wall, "scenes": rows}
        ok = [r["ntl"] for r in rows if r["success"]]
        print(task, f"{len(ok)}/{len(rows)}", f"N.T.L. {statistics.mean(ok) if ok else float('nan'):.3f}",
              f"{wall:.1f} s", flush=True)
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=1))
        tmp.replace(out)


def compare(paths: list[str], out: str) -> None:
    a, b = (json.loads(Path(p).read_text()) for p in paths)
    lines = [f"# S.R. and N.T.L., {a['label']} against {b['label']} ({a['card']}; {b['card']})", "",
             f"Seeds {a['seeds'][0]}-{a['seeds'][1]} of every task, plan_batch of each task's scenes, "
             f"time_limit {a['options']['time_limit']} s and {b['options']['time_limit']} s; N.T.L. is the mean "
             "over the scenes both versions solved.", "",
             f"| task | S.R. {a['label']} | S.R. {b['label']} | change [points] | N.T.L. {a['label']} | "
             f"N.T.L. {b['label']} | change |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for task in a["tasks"]:
        if task not in b["tasks"]:
            continue
        ra = {r["seed"]: r for r in a["tasks"][task]["scenes"]}
        rb = {r["seed"]: r for r in b["tasks"][task]["scenes"]}
        seeds = sorted(set(ra) & set(rb))
        sa = 100.0 * sum(ra[s]["success"] for s in seeds) / len(seeds)
        sb = 100.0 * sum(rb[s]["success"] for s in seeds) / len(seeds)
        both = [s for s in seeds if ra[s]["success"] and rb[s]["success"]]
        na = statistics.mean(ra[s]["ntl"] for s in both) if both else float("nan")
        nb = statistics.mean(rb[s]["ntl"] for s in both) if both else float("nan")
        lines.append(f"| {task} | {sa:.0f} % | {sb:.0f} % | {sb - sa:+.0f} | {na:.3f} | {nb:.3f} | "
                     f"{100.0 * (nb / na - 1.0):+.1f} % |")
    Path(out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--label", default="this")
    p.add_argument("--tasks", nargs="*", default=None)
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=600.0)
    p.add_argument("--device", default=None)
    p.add_argument("--compare", nargs=2, metavar="JSON", default=None)
    p.add_argument("--out", default="success_against.json")
    a = p.parse_args(argv)
    if a.compare:
        compare(a.compare, a.out)
        return
    if a.tasks is None:
        import camp_warp as cw

        a.tasks = list(cw.TASKS)
    run(a)


if __name__ == "__main__":
    main()
