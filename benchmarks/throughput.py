"""CAMP batch throughput: plan_batch on 1, 10 and 100 scenes of each task, plans per second and stage times.

Every stage after the arm guides runs all scenes of a batch in the same kernel launches, so the GPU stages should
grow far slower than the batch; the guides (OMPL on the host's CPU cores) grow with it. The JSON record is
rewritten atomically after every batch and an interrupted run resumes.

python benchmarks/throughput.py --sizes 1 10 100 --device cuda:0
python benchmarks/throughput.py --sizes 100 --devices 1 2 4          # plans/s against the number of GPUs
python benchmarks/throughput.py --sizes 4 --devices 1 2 --device-pool cpu cpu   # a dry run of the sharding
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path


import camp_warp as cw
from camp_warp.cli import run_script
from camp_warp.device import resolve_device
from camp_warp.settings import replace_from_strings
from camp_warp.types import check_basis

import tables

STAGES = ("guides", "guides_simplify", "layering", "hand_search", "arm_relaxation", "shortcut", "encode", "coarse",
          "fine", "validation")                # the planner's order; a stage it adds later gets a column after these


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", type=int, default=None,
                   help="scenes per batch (default 1 10 100; with --report-only, those the log holds)")
    p.add_argument("--tasks", nargs="+", default=list(cw.TASKS), choices=cw.TASKS, metavar="TASK")
    p.add_argument("--first-seed", type=int, default=0, help="a batch of N holds the scenes of seeds FIRST..FIRST+N-1")
    p.add_argument("--device", default=None, help="the one device (without --devices)")
    p.add_argument("--devices", nargs="+", type=int, default=None, metavar="K",
                   help="also spread each batch over the first K devices of --device-pool, for each K given")
    p.add_argument("--device-pool", nargs="+", default=None, metavar="DEVICE",
                   help="devices for --devices (default: every visible GPU)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--out", default=str(tables.RESULTS / "throughput"), help="writes OUT.json and OUT.md")
    p.add_argument("--fresh", action="store_true", help="discard an existing OUT.json instead of resuming it")
    p.add_argument("--check-scenes", action="store_true",
                   help="build the scenes of every logged batch of the run's tasks, sizes and device counts and "
                        "plan again those whose scenes changed (by default a batch is compared where the run builds "
                        "its scenes anyway)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true",
                   help="plan nothing: write the table of the batches OUT.json holds, with its settings (--device, "
                        "--devices and --set are the log's)")
    a = p.parse_args(argv)
    a.tasks = list(dict.fromkeys(a.tasks))                   # each planned once
    if a.sizes is not None:
        a.sizes = list(dict.fromkeys(a.sizes))
    if a.sizes is not None and min(a.sizes) < 1:
        raise cw.InputError("--sizes must be at least 1")
    if a.devices is not None and min(a.devices) < 1:
        raise cw.InputError("--devices must be at least 1")
    if a.device_pool and not a.devices:
        raise cw.InputError("--device-pool names the devices for --devices: pass --devices too, or --device for one")
    if a.device and a.devices:
        raise cw.InputError("--device is for a run on one device; with --devices, name the devices with --device-pool")
    from tqdm import tqdm

    path = Path(a.out).with_suffix(".json")
    if a.report_only:
        config = tables.logged_config(path, "throughput", a)
        card, pool = config["device"], config.get("pool", [])
        a.first_seed = config.get("first_seed", 0)
        log = tables.TrialLog(path, config)
        a.devices = sorted({t["devices"] for t in log.trials}) if pool else None
        a.sizes = a.sizes or sorted({t["scenes"] for t in log.trials})
    else:
        from camp_warp.multi_device import resolve_devices

        pool = resolve_devices(a.device_pool or "all") if a.devices else []
        if a.devices and max(a.devices) > len(pool):
            raise cw.InputError(f"--devices {max(a.devices)}: the pool holds {len(pool)} device(s): {pool}")
        card = tables.device_label(pool[0] if pool else resolve_device(a.device))
        config = {"script": "throughput", "set": sorted(a.set), "device": card, "pool": pool,
                  "options": tables.settings_record(replace_from_strings(cw.PlanOptions(), a.set))}
        if a.first_seed:                       # absent for seed 0, so that logs from before the key still match
            config["first_seed"] = a.first_seed
        # One record per batch; the trial log's key (task, method, seed) holds (task, "camp", batch size).
        log = tables.TrialLog(path, config, fresh=a.fresh)
        a.sizes = a.sizes or [1, 10, 100]
    options = replace_from_strings(cw.PlanOptions(), a.set)
    check_basis(options)                       # before the scenes are built and the kernels loaded
    counts = a.devices or [1]
    robot = cw.load_robot()
    def key(k):
        return "camp" if not a.devices else f"camp@{k}"

    hashes = tables.SceneHashes(robot)          # each scene built once per run

    def scenes_of(task: str, n: int) -> list:
        """The scenes of seeds first_seed..first_seed+n-1."""
        return [hashes.scene(task, s) for s in range(a.first_seed, a.first_seed + n)]

    def left_to_plan():
        return [] if a.report_only else \
            [(t, n, k) for t in a.tasks for n in a.sizes for k in counts if not log.done(t, key(k), n)]

    compared: set[int] = set()                # ids of the logged records whose digest this run compared
    planned: set[int] = set()                 # ids of the records this run planned
    if not a.report_only:
        # A batch logged before the digest was kept is planned again. One whose digest differs from the scenes the
        # generator builds now is planned again too: compared where the run builds those scenes anyway (a task it
        # plans a batch of that size or larger of), for every batch of a task where one differs, and everywhere
        # with --check-scenes (which builds them all).
        mine = [t for t in log.trials if t["task"] in a.tasks and t["scenes"] in a.sizes
                and t["method"] in {key(k) for k in counts}]
        missing = [t for t in mine if "scenes_digest" not in t]
        again = [(t, n) for t, n, _ in left_to_plan()] + [(t["task"], t["scenes"]) for t in missing]
        largest = {task: max([n for t, n in again if t == task], default=0) for task in a.tasks}

        def differs(t) -> bool:
            compared.add(id(t))
            return t["scenes_digest"] != tables.scenes_digest(scenes_of(t["task"], t["scenes"]))

        digested = [t for t in mine if "scenes_digest" in t]
        differ = [t for t in digested if (a.check_scenes or t["scenes"] <= largest[t["task"]]) and differs(t)]
        changed = {t["task"] for t in differ}
        differ += [t for t in digested if t["task"] in changed and id(t) not in compared and differs(t)]
        if missing or differ:
            print(f"{len(differ)} batch(es) of the log were planned on other versions of their scenes and "
                  f"{len(missing)} logged before their digest was kept: planning them again", file=sys.stderr)
            log.drop(missing + differ)
    code = tables.code_hash()
    todo = left_to_plan()
    total = len(a.tasks) * len(a.sizes) * len(counts)
    if todo:
        for device in pool[:max(counts)] if a.devices else [a.device]:
            cw.warm_up(device, options, max(a.sizes))
    with tqdm(total=total, initial=total - len(todo), unit="batch", file=sys.stderr, disable=a.quiet or a.report_only,
              dynamic_ncols=True) as bar:
        for task, n, k in todo:
            bar.set_postfix_str(f"{task}, {n} scenes" + (f", {k} device(s)" if a.devices else ""))
            # Fresh copies: nothing that planning or validation cached on a scene in an earlier batch carries over.
            scenes = [replace(s) for s in scenes_of(task, n)]
            t0 = time.perf_counter()
            if a.devices:
                results = cw.plan_batch(scenes, options, devices=pool[:k])
            else:
                results = cw.plan_batch(scenes, options, device=a.device)
            wall = time.perf_counter() - t0
            # Over several devices the shards plan at once: the batch's P.T. is its slowest shard's (worker start-up
            # and kernel loading excluded, as setup is from the paper's P.T.; the wall time includes them).
            pt = max(r.planning_time for r in results)
            record = {"task": task, "method": key(k), "seed": n, "scenes": n, "devices": k, "wall": wall,
                      "planning_time": pt, "successes": sum(r.success for r in results),
                      "stage_times": {k: float(v) for k, v in results[0].stage_times.items()},
                      "launches": dict(results[0].launches), "card": card, "code": code,
                      "scenes_digest": tables.scenes_digest(scenes)}
            log.add([record])
            planned.add(id(record))
            bar.update()
    logged = dict.fromkeys(k for r in log.trials for k in r["stage_times"])
    stages = [s for s in STAGES if s in logged] + [s for s in logged if s not in STAGES]
    head = ["task", "scenes", "devices", "successes", "P.T. of the batch [s]", "plans / s", "successful plans / s",
            *[f"{s} [s]" for s in stages]]
    lines = ["### CAMP batch throughput", "",
             f"plan_batch on the scenes of seeds {a.first_seed} onwards, device {card}. PlanOptions changes: "
             f"{', '.join(a.set) or 'none'}. Plans per second count every scene of the batch over its P.T. "
             f"(the solver's time, path simplification and validation excluded; over several devices, the slowest "
             f"shard's); stage columns are the batch's wall time per stage (the first shard's over several devices)."
             + (" Written from the log as it stands (--report-only): sizes without a row are not planned."
                if a.report_only else ""), "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    timed = unchecked = 0
    for task in a.tasks:
        for n in a.sizes:
            for k in counts:
                r = next((t for t in log.trials if t["task"] == task and t["seed"] == n and t["method"] == key(k)),
                         None)
                if r is None:
                    continue
                pt = r["planning_time"]
                old = tables.simplification_timed(r)
                timed += old
                # Planned by this run, or logged and compared by it: the row is of the scenes built now.
                fresh = "scenes_digest" in r and (id(r) in compared or id(r) in planned)
                unchecked += not fresh
                lines.append("| " + " | ".join([
                    tables.TASK_LABELS[task] + " §" * (not fresh), str(n), str(k),
                    f"{r['successes']} / {n}", f"{pt:.2f}" + " ‡" * old,
                    f"{n / pt:.3f}", f"{r['successes'] / pt:.3f}",
                    *[f"{r['stage_times'][s]:.2f}" if s in r["stage_times"] else "–" for s in stages]]) + " |")
    for n in a.sizes:
        for k in counts:
            rows = [t for t in log.trials if t["seed"] == n and t["task"] in a.tasks and t["method"] == key(k)]
            if rows:
                total = sum(t["planning_time"] for t in rows)
                ok = sum(t["successes"] for t in rows)
                lines.append(f"| all tasks | {n} each | {k} | {ok} / {n * len(rows)} | {total:.2f} | "
                             f"{n * len(rows) / total:.3f} | {ok / total:.3f} |" + " |" * len(stages))
    if timed:
        lines += ["", f"‡ Planned before path simplification was left out of P.T. (the paper's definition): this "
                      f"P.T. includes the arm guides' simplification."]
    shown = [t for t in log.trials if t["task"] in a.tasks and t["seed"] in a.sizes and t["method"] in map(key, counts)]
    lines += [""] + [f"- {n}" for n in tables.provenance_notes(shown, config)]
    if unchecked:
        lines += ["", "§ The run that wrote this table did not compare the batch with the scenes the generator builds "
                      "now: it was logged before batches kept their scenes' digest (a planning run plans it again), "
                      "or that run planned nothing of its task (--check-scenes compares every batch, --report-only "
                      "none)."]
    table = "\n".join(lines) + "\n"
    Path(a.out).with_suffix(".md").write_text(table)
    print(table)
    return table


if __name__ == "__main__":
    sys.exit(run_script(main))
