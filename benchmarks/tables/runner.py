"""The run loop: ``run`` plans what a log lacks; ``main`` is a table script's whole run, arguments to table."""

from __future__ import annotations

import itertools
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import camp_warp as cw
from camp_warp.device import resolve_device
from camp_warp.settings import replace_from_strings
from camp_warp.types import check_basis

from .args import batch_size, device_label, logged_config, method_batch_sizes, parser
from .hashes import SceneHashes, code_hash, settings_record, stale_records
from .log import TrialLog, trial_record
from .methods import METHODS
from .report import bar_plot, markdown


def run(args, log: TrialLog, options: cw.PlanOptions, baseline: cw.BaselineOptions, card: str,
        hashes: SceneHashes | None = None) -> None:
    """Plans every trial of the run that the log does not hold yet, batch by batch, with a progress bar; the
    scenes come from ``hashes`` where given (those its checks built already)."""
    from tqdm import tqdm

    hashes = hashes or SceneHashes(cw.load_robot())
    seeds = range(args.first_seed, args.first_seed + args.trials)
    todo = [(t, m, s) for t in args.tasks for m in args.methods for s in seeds if not log.done(t, m, s)]
    total = len(args.tasks) * len(args.methods) * args.trials
    code = code_hash()
    if todo:
        names = {m for _, m, _ in todo}
        # Kernels loaded and worker processes started before the first timed batch, so that no P.T. includes them.
        took = cw.warm_up(args.device, options, max(batch_size(log.config, m) for m in names),
                          baselines=any(METHODS[m].method != "camp" for m in names))
        if not args.quiet:
            print(f"Warp kernels compiled or loaded and worker processes started in {took:.1f} s (before timing)",
                  file=sys.stderr)
    with tqdm(total=total, initial=total - len(todo), unit="trial", file=sys.stderr, disable=args.quiet,
              dynamic_ncols=True) as bar:
        for (task, name), cell in itertools.groupby(todo, key=lambda x: x[:2]):
            m = METHODS[name]
            cell_seeds = [s for _, _, s in cell]
            size = batch_size(log.config, name)
            for i in range(0, len(cell_seeds), size):
                chunk = cell_seeds[i: i + size]
                bar.set_postfix_str(f"{task} {name} seeds {chunk[0]}-{chunk[-1]}")
                # Fresh copies of the checked scenes: nothing one method's planning or validation cached on a scene
                # (its validation model, its device arrays) carries over to the next method's times.
                scenes = [replace(hashes.scene(task, s)) for s in chunk]
                opts = replace(options, **dict(m.overrides))
                t0 = time.perf_counter()
                results = cw.plan_batch(scenes, opts, method=m.method, device=args.device, baseline=baseline)
                wall = time.perf_counter() - t0
                log.add([trial_record(task, name, s, r, wall, len(chunk), card, code)
                         for s, r in zip(scenes, results)])
                bar.update(len(chunk))


def main(name: str, doc: str, title: str, tasks, methods, paper: dict, notes: list[str] = (),
         low_initial: bool = False, argv=None) -> str:
    """Parses the arguments, runs what the log lacks, writes OUT.json, OUT.md and OUT.png; returns the table."""
    args = parser(name, doc, tasks, methods).parse_args(argv)
    args.tasks, args.methods = list(dict.fromkeys(args.tasks)), list(dict.fromkeys(args.methods))   # once each
    if args.trials < 1 or args.batch_size < 1 or args.group < 1:
        raise cw.InputError("--trials, --batch-size and --group must be at least 1")
    if args.host_rows and not args.report_only:
        raise cw.InputError("--host-rows composes the table of several logs: it goes with --report-only")
    options = replace_from_strings(cw.PlanOptions(), args.set)
    baseline = replace_from_strings(cw.BaselineOptions(), args.baseline_set, "--baseline-set")
    for m in args.methods:                     # refused before any other method plans, not at CAMP's first batch
        if METHODS[m].method == "camp":
            check_basis(replace(options, **dict(METHODS[m].overrides)))
    out = Path(args.out)
    if args.report_only:
        config = logged_config(out.with_suffix(".json"), name, args)
        card = config["device"]
    else:
        card = device_label(resolve_device(args.device))
        config = {"script": name, "set": sorted(args.set), "baseline_set": sorted(args.baseline_set),
                  "batch_size": args.batch_size, "device": card, "options": settings_record(options, baseline)}
        per_method = method_batch_sizes(args.method_batch_size, methods)
        if per_method:                         # absent otherwise, so that logs from before the option still match
            config["method_batch_size"] = per_method
    log = TrialLog(out.with_suffix(".json"), config, fresh=args.fresh)
    seeds = range(args.first_seed, args.first_seed + args.trials)
    hashes = SceneHashes(cw.load_robot())
    left_out: Counter[tuple[str, str]] = Counter()
    if args.report_only:                       # leaves the log as it is: stale trials only stay out of the table
        stale = stale_records(log.trials, args.tasks, hashes, seeds)
        left_out.update((t["task"], t["method"]) for t in stale if t["seed"] in seeds)   # of the table's trials
        ids = {id(t) for t in stale}
        log.trials = [t for t in log.trials if id(t) not in ids]
        if stale:
            print(f"{len(stale)} logged trials were planned on other versions of their scenes: left out",
                  file=sys.stderr)
    elif stale := log.drop_stale_scenes(args.tasks, hashes, seeds):
        print(f"{stale} logged trials were planned on other versions of their scenes: planning them again",
              file=sys.stderr)
    for path in args.reuse:
        n = log.reuse(path, itertools.product(args.tasks, args.methods, seeds), hashes)
        print(f"reused {n} trials from {path}", file=sys.stderr)
    for path in args.host_rows:
        n = log.borrow(path, itertools.product(args.tasks, args.methods), seeds, hashes)
        print(f"took {n} trials from {path}", file=sys.stderr)
    if not args.report_only:
        run(args, log, options, baseline, card, hashes)
    else:
        notes = [f"Written from the log as it stands (--report-only): a cell with fewer than {args.trials} trials is "
                 f"incomplete; 'stale' marks trials planned on other versions of their scenes, left out.", *notes]
    table = markdown(title, args, log, paper, card, list(notes), low_initial, left_out)
    out.with_suffix(".md").write_text(table)
    if not args.no_plot:
        bar_plot(out.with_suffix(".png"), title, args, log, paper)
    print(table)
    return table
