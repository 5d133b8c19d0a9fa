"""CAMP on seeded scenes of each task, with plan_batch: success rate, planning time per batch and per scene, and
the time split by stage.

python benchmarks/camp_tasks.py --tasks wall_traversal ball_in_box_pregrasp --seeds 10 20 --device cpu
    plans, prints a markdown table and writes benchmarks/results/camp_tasks.json (every trial) and .md
python benchmarks/camp_tasks.py --from-log benchmarks/results/gpu/table2_camp.json --out ...
    the same table from the CAMP trials of a table script's log (no planning)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import camp_warp as cw
from camp_warp.cli import run_script

import tables


def _batches(trials: list[dict]) -> list[list[dict]]:
    """The trials of one task grouped by the plan_batch call that planned them (its records share the call's
    wall time and planning time)."""
    calls: dict[tuple, list[dict]] = {}
    for t in trials:
        calls.setdefault((t["batch_time"], t["planning_time"], t["batch_size"]), []).append(t)
    return list(calls.values())


def table(trials: list[dict], title: str) -> str:
    """Per task: S.R., median P.T. per batch and per scene, N.T.L., mean stage split of a batch, failures."""
    lines = [title, "",
             "| task | success | median P.T. per batch [s] | median P.T. per scene [s] | batches x scenes | N.T.L. | "
             "mean stage split of a batch [s] | failures by stage |",
             "|---|---|---|---|---|---|---|---|"]
    for task in dict.fromkeys(t["task"] for t in trials):
        mine = [t for t in trials if t["task"] == task]
        ok = [t for t in mine if t["success"]]
        calls = _batches(mine)
        pt = [c[0]["planning_time"] for c in calls]
        per_scene = [c[0]["planning_time"] / c[0]["batch_size"] for c in calls]
        keys = dict.fromkeys(k for c in calls for k in c[0]["stage_times"])
        split = ", ".join(f"{k} {np.mean([c[0]['stage_times'].get(k, 0.0) for c in calls]):.1f}" for k in keys)
        fails: dict[str, int] = {}
        for t in mine:
            if not t["success"]:
                stage = (t["failure"] or "?").split(":")[0]
                fails[stage] = fails.get(stage, 0) + 1
        sizes = sorted({c[0]["batch_size"] for c in calls})
        ntl = f"{np.mean([t['ntl'] for t in ok]):.3f}" if ok else "-"
        lines.append(f"| {task} | {len(ok)}/{len(mine)} ({100 * len(ok) / len(mine):.0f} %) | {np.median(pt):.2f} | "
                     f"{np.median(per_scene):.2f} | {len(calls)} x {'/'.join(map(str, sizes))} | "
                     f"{ntl} | {split} | "
                     f"{', '.join(f'{k} {v}' for k, v in sorted(fails.items())) or '-'} |")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tasks", nargs="*", default=list(cw.TASKS))
    p.add_argument("--seeds", nargs=2, type=int, default=[0, 20], help="first and one-past-last seed")
    p.add_argument("--device", default=None)
    p.add_argument("--batch-size", type=int, default=None, help="scenes per plan_batch call (default: all seeds)")
    p.add_argument("--per-scene", action="store_true", help="plan scenes one at a time (--batch-size 1)")
    p.add_argument("--guide-time", type=float, default=None, help="override the 10 s RRT-Connect limit")
    p.add_argument("--from-log", nargs="+", default=None, metavar="LOG.json",
                   help="summarise the CAMP trials of table logs instead of planning")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "camp_tasks"),
                   help="writes OUT.json (every trial) and OUT.md (the table)")
    a = p.parse_args()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.from_log:
        trials, hashes, left_out, changes = [], tables.SceneHashes(cw.load_robot()), 0, {}
        for path in a.from_log:                # each log checked on its own: a stale cell leaves that log only
            data = json.loads(Path(path).read_text())
            changes[path] = ", ".join(data.get("config", {}).get("set", [])) or "none"
            mine = [t for t in data["trials"] if t["method"] == "camp"]
            stale = {id(t) for t in tables.stale_records(mine, {t["task"] for t in mine}, hashes)}
            left_out += len(stale)
            trials += [t for t in mine if id(t) not in stale]
        if len(set(changes.values())) > 1:
            raise SystemExit("the logs were planned with different PlanOptions changes: "
                             + "; ".join(f"{p}: {c}" for p, c in changes.items()))
        # A trial that --reuse copied into several logs counts once; a scene planned again in another log (another
        # record) counts with the trial of the first log given, and the run says how many were set aside.
        unique, copies, replanned = {}, 0, 0
        for t in trials:
            first = unique.setdefault((t["task"], t["seed"]), t)
            if first is not t:
                same = json.dumps(first, sort_keys=True) == json.dumps(t, sort_keys=True)
                copies += same
                replanned += not same
        if copies:
            print(f"{copies} trials held by more than one log (copies) counted once", file=sys.stderr)
        if replanned:
            print(f"{replanned} scenes were planned in more than one log: each counts with its trial in the first log "
                  f"given, the later logs' trials of it are not counted", file=sys.stderr)
        trials = list(unique.values())
        if left_out:
            print(f"{left_out} trials planned on other versions of their scenes left out", file=sys.stderr)
        if not trials:
            raise SystemExit("no CAMP trials on the current scenes in " + ", ".join(a.from_log))
        cards = sorted({t["card"] for t in trials})
        seeds = sorted({t["seed"] for t in trials})
        title = (f"CAMP, plan_batch, PlanOptions changes: {next(iter(changes.values()))}, scene seeds "
                 f"{seeds[0]}-{seeds[-1]}, device {', '.join(cards)}; from "
                 f"{', '.join(Path(x).name for x in a.from_log)}")
    else:
        robot = cw.load_robot()
        options = cw.PlanOptions() if a.guide_time is None else cw.PlanOptions(guide_time_limit=a.guide_time)
        size = 1 if a.per_scene else a.batch_size or a.seeds[1] - a.seeds[0]
        from camp_warp.device import resolve_device
        import warp as wp

        device = resolve_device(a.device)
        card = f"{device} ({wp.get_device(device).name})"
        trials = []
        for task in a.tasks:
            seeds = list(range(*a.seeds))
            for i in range(0, len(seeds), size):
                scenes = [cw.make_scene(task, s, robot=robot) for s in seeds[i: i + size]]
                t0 = time.perf_counter()
                results = cw.plan_batch(scenes, options, device=device)
                batch_time = time.perf_counter() - t0
                for s, r in zip(scenes, results):
                    trials.append({"task": task, "method": "camp", "seed": s.seed, "scene": s.obstacle_hash(),
                                   "setup": tables.setup_hash(s),
                                   "success": r.success,
                                   "failure": r.failure, "planning_time": r.planning_time, "batch_time": batch_time,
                                   "batch_size": len(scenes), "stage_times": r.stage_times, "counts": r.counts,
                                   "ntl": cw.normalized_trajectory_length(r.trajectory) if r.success else None,
                                   "card": card})
            print(f"{task}: {sum(t['success'] for t in trials if t['task'] == task)}/{len(seeds)}", flush=True)
        title = (f"CAMP, plan_batch of {size} scene(s), default PlanOptions, seeds {a.seeds[0]}-{a.seeds[1] - 1}, "
                 f"device {card}")
        out.with_suffix(".json").write_text(json.dumps(trials, indent=2))
    md = table(trials, title)
    print("\n" + md)
    out.with_suffix(".md").write_text(md)


if __name__ == "__main__":
    sys.exit(run_script(main))
