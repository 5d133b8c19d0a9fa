"""A table script's command line (``parser``) and the settings it reads from it or from a log: batch sizes, the device's
label."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import camp_warp as cw

from .methods import HOST_ONLY, METHODS

RESULTS = Path(__file__).resolve().parents[1] / "results"      # benchmarks/results


def parser(name: str, doc: str, tasks, methods) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=100, help="trials per task-method cell (default 100, the paper's "
                   "batch); the scene seeds are --first-seed onwards")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--tasks", nargs="+", default=list(tasks), choices=cw.TASKS, metavar="TASK",
                   help=f"default: {' '.join(tasks)}")
    p.add_argument("--methods", nargs="+", default=list(methods), choices=list(methods), metavar="METHOD",
                   help=f"default: {' '.join(methods)}")
    p.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: GPU if present)")
    p.add_argument("--batch-size", type=int, default=1,
                   help="scenes per plan_batch call (default 1: each trial solved alone, as in the paper; in a "
                        "batch, a trial's P.T. is its batch's). PlanOptions.time_limit bounds a whole call: on the "
                        "CPU, where a batch takes about as long as its scenes one after another, raise it with "
                        "--set time_limit=... for batches")
    p.add_argument("--method-batch-size", action="append", default=[], metavar="METHOD=N",
                   help="scenes per plan_batch call for one method, overriding --batch-size (rrt_connect=1: the "
                        "searches of a batch share the CPU cores, so a batch of N scenes that fail takes N times "
                        "their time limit)")
    p.add_argument("--group", type=int, default=10,
                   help="trials per group for the mean +- std of S.R. and P.T. (the paper: 10 groups of 100)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--baseline-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a BaselineOptions field")
    p.add_argument("--out", default=str(RESULTS / name),
                   help="writes OUT.json (every trial, resumable), OUT.md (the table) and OUT.png (bar plot)")
    p.add_argument("--fresh", action="store_true", help="discard an existing OUT.json instead of resuming it")
    p.add_argument("--reuse", nargs="+", default=[], metavar="LOG.json",
                   help="take the trials this run needs from other tables' logs run with the same settings (CAMP "
                        "is a row of all three tables: plan it once)")
    p.add_argument("--no-plot", action="store_true", help="skip the bar plot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true",
                   help="plan nothing: write the table of the trials OUT.json holds, with its settings (missing cells: "
                        "'not planned'; --device, --batch-size, --set are the log's)")
    p.add_argument("--host-rows", nargs="+", default=[], metavar="LOG.json",
                   help="with --report-only: the cells of " + ", ".join(METHODS[m].label for m in HOST_ONLY) +
                        " (no GPU stage in their P.T.) that OUT.json lacks, from logs of other machines run with the "
                        "same settings; the table marks them and names their machine. OUT.json is not rewritten")
    return p


def logged_config(path: Path, name: str, args) -> dict:
    """For --report-only: the settings of the log at ``path``, which the table's header then shows."""
    if args.fresh or getattr(args, "reuse", None):
        raise cw.InputError("--report-only writes the table of the log as it is: it takes no --fresh or --reuse")
    if not path.exists():
        raise cw.InputError(f"--report-only: {path} does not exist")
    data = json.loads(path.read_text())
    config = data.get("config") if isinstance(data, dict) else None
    if not isinstance(config, dict) or config.get("script") != name or "trials" not in data:
        raise cw.InputError(f"--report-only: {path} is not a trial log of {name}.py")
    args.set = config.get("set", [])
    if hasattr(args, "baseline_set"):
        args.baseline_set = config.get("baseline_set", [])
    if hasattr(args, "batch_size"):
        args.batch_size = config.get("batch_size", args.batch_size)
    return config


def method_batch_sizes(items: list[str], methods) -> dict[str, int]:
    """``--method-batch-size`` items ``METHOD=N`` as a dict, checked."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in methods or not value.isdigit() or int(value) < 1:
            raise cw.InputError(f"--method-batch-size {item!r}: expected METHOD=N with N >= 1 and METHOD one of "
                             f"{', '.join(methods)}")
        out[name] = int(value)
    return dict(sorted(out.items()))


def batch_size(config: dict, method: str) -> int:
    """The scenes per plan_batch call with which a log of ``config`` plans ``method``."""
    return config.get("method_batch_size", {}).get(method, config.get("batch_size"))


def device_label(device: str) -> str:
    import platform

    import warp as wp

    if device.startswith("cuda"):
        return f"{device} ({wp.get_device(device).name})"
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"
