"""CAMP on seeded scenes of each task, with plan_batch: success rate, planning time per batch and per scene, and
the time split by stage.

python benchmarks/camp_tasks.py --tasks wall_traversal ball_in_box_pregrasp --seeds 10 20 --device cpu
    plans, prints a markdown table and writes benchmarks/results/camp_tasks.json (every trial, saved atomically
    after every batch; a run stopped midway resumes) and .md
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


def logged_trials(path: str) -> tuple[list[dict], str]:
    """The trials of a log and its PlanOptions changes: a table script's log, or this script's (whose first
    version wrote a bare list of trials with default PlanOptions)."""
    data = json.loads(Path(path).read_text())
    if isinstance(data, list):
        return data, "none"
    return data["trials"], ", ".join(data.get("config", {}).get("set", [])) or "none"


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help="default: all six (with --from-log: those the logs hold)")
    p.add_argument("--seeds", nargs=2, type=int, default=None, help="first and one-past-last seed (default 0 20; "
                   "with --from-log: those the logs hold)")
    p.add_argument("--device", default=None)
    p.add_argument("--batch-size", type=int, default=None, help="scenes per plan_batch call (default: all seeds)")
    p.add_argument("--per-scene", action="store_true", help="plan scenes one at a time (--batch-size 1)")
    p.add_argument("--guide-time", type=float, default=None,
                   help="override the 10 s RRT-Connect limit (--set guide_time_limit=SECONDS)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--fresh", action="store_true", help="discard an existing OUT.json instead of resuming it")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--from-log", nargs="+", default=None, metavar="LOG.json",
                   help="summarise the CAMP trials of table logs (or of this script's) instead of planning")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "camp_tasks"),
                   help="writes OUT.json (every trial; with --from-log, OUT.md only) and OUT.md (the table)")
    a = p.parse_args()
    for task in a.tasks or ():
        if task not in cw.TASKS:
            raise cw.TaskError(f"unknown task {task!r}; the tasks are {cw.TASKS}")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.from_log:
        planning = [name for name, given in (("--device", a.device), ("--batch-size", a.batch_size),
                                             ("--per-scene", a.per_scene), ("--guide-time", a.guide_time),
                                             ("--set", a.set), ("--fresh", a.fresh)) if given]
        if planning:
            raise cw.InputError(f"{', '.join(planning)}: for planning, not with --from-log (which plans nothing)")
        trials, hashes, left_out, changes = [], tables.SceneHashes(cw.load_robot()), 0, {}
        for path in a.from_log:                # each log checked on its own: a stale cell leaves that log only
            logged, changes[path] = logged_trials(path)
            mine = [t for t in logged if t["method"] == "camp" and (a.tasks is None or t["task"] in a.tasks)
                    and (a.seeds is None or a.seeds[0] <= t["seed"] < a.seeds[1])]
            stale = {id(t) for t in tables.stale_records(mine, {t["task"] for t in mine}, hashes)}
            left_out += len(stale)
            trials += [t for t in mine if id(t) not in stale]
        if len(set(changes.values())) > 1:
            raise cw.InputError("the logs were planned with different PlanOptions changes: "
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
            raise cw.InputError("no CAMP trials on the current scenes (of the tasks and seeds asked for) in "
                             + ", ".join(a.from_log))
        cards = sorted({t["card"] for t in trials})
        seeds = sorted({t["seed"] for t in trials})
        title = (f"CAMP, plan_batch, PlanOptions changes: {next(iter(changes.values()))}, scene seeds "
                 f"{seeds[0]}-{seeds[-1]}, device {', '.join(cards)}; from "
                 f"{', '.join(Path(x).name for x in a.from_log)}")
    else:
        trials, title = plan(a, out)
    md = table(trials, title)
    print("\n" + md)
    out.with_suffix(".md").write_text(md)


def plan(a, out: Path) -> tuple[list[dict], str]:
    """Plans the trials that the log at OUT.json lacks, saving it after every batch; returns its trials and the
    table's title."""
    from tqdm import tqdm

    from camp_warp.device import resolve_device
    from camp_warp.settings import replace_from_strings
    from camp_warp.types import check_basis

    tasks = a.tasks or list(cw.TASKS)
    first, last = a.seeds or (0, 20)
    if last <= first:
        raise cw.InputError(f"--seeds {first} {last}: the second (one past the last seed) must exceed the first")
    changes = sorted(a.set + ([] if a.guide_time is None else [f"guide_time_limit={a.guide_time:g}"]))
    options = replace_from_strings(cw.PlanOptions(), changes)
    check_basis(options)
    size = 1 if a.per_scene else a.batch_size or last - first
    if size < 1:
        raise cw.InputError("--batch-size must be at least 1")
    device = resolve_device(a.device)
    card = tables.device_label(device)
    config = {"script": "camp_tasks", "set": changes, "device": card, "batch_size": size,
              "options": tables.settings_record(options)}
    log = tables.TrialLog(out.with_suffix(".json"), config, fresh=a.fresh)
    robot = cw.load_robot()
    batches = [(task, seeds) for task in tasks for i in range(first, last, size)
               if (seeds := [s for s in range(i, min(i + size, last)) if not log.done(task, "camp", s)])]
    if batches:
        cw.warm_up(device, options, size)      # kernels and guide workers, before the first timed batch
    total, todo = len(tasks) * (last - first), sum(len(seeds) for _, seeds in batches)
    with tqdm(total=total, initial=total - todo, unit="trial", file=sys.stderr, disable=a.quiet,
              dynamic_ncols=True) as bar:
        for task, seeds in batches:
            bar.set_postfix_str(task)
            scenes = [cw.make_scene(task, s, robot=robot) for s in seeds]
            t0 = time.perf_counter()
            results = cw.plan_batch(scenes, options, device=device)
            batch_time = time.perf_counter() - t0
            log.add([{"task": task, "method": "camp", "seed": s.seed, "scene": s.obstacle_hash(),
                      "setup": tables.setup_hash(s), "success": r.success, "failure": r.failure,
                      "planning_time": r.planning_time, "batch_time": batch_time, "batch_size": len(scenes),
                      "stage_times": r.stage_times, "counts": r.counts,
                      "ntl": cw.normalized_trajectory_length(r.trajectory) if r.success else None, "card": card}
                     for s, r in zip(scenes, results)])
            bar.update(len(seeds))
    trials = [t for t in log.trials if t["task"] in tasks and first <= t["seed"] < last]
    title = (f"CAMP, plan_batch of {size} scene(s), PlanOptions changes: {', '.join(changes) or 'none'}, seeds "
             f"{first}-{last - 1}, device {card}")
    return trials, title


if __name__ == "__main__":
    sys.exit(run_script(main))
