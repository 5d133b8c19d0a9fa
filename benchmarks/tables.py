"""What the table scripts share: their arguments, the resumable trial log, the run loop, markdown and bar plots.

A table script names its tasks, its methods and the paper's numbers, then calls ``main``. Every (task, method,
scene seed) trial goes through ``camp_warp.plan_batch`` and is logged as one JSON record; the log is rewritten
atomically after every batch, so an interrupted run resumes where it stopped when started again with the same
settings.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

import camp_warp as cw
from camp_warp.device import resolve_device
from camp_warp.settings import replace_from_strings
from camp_warp.types import check_basis

RESULTS = Path(__file__).resolve().parent / "results"


@dataclass(frozen=True)
class Method:
    """A row of a table: a planner of ``camp_warp`` and the ``PlanOptions`` fields it changes."""

    name: str                                   # the key of the trial records
    label: str                                  # as the paper prints it
    method: str                                 # the ``method`` of ``camp_warp.plan_batch``
    overrides: tuple[tuple[str, object], ...] = ()


METHODS = {m.name: m for m in (
    Method("rrt_connect", "RRT-Connect", "rrt_connect"),
    Method("a_then_h", "A->H", "a_then_h"),
    Method("p_then_a_then_h", "P->A->H", "p_then_a_then_h"),
    Method("chomp", "CHOMP", "chomp"),
    Method("astar_chomp", "A*+CHOMP", "astar_chomp"),
    Method("camp", "CAMP", "camp"),
    Method("camp_fixed_arm", "CAMP, fixed arm (no relaxation)", "camp", (("arm_relaxation", False),)),
    Method("camp_joint", "CAMP, joint-space optimisation", "camp", (("representation", "joint"),)),
    Method("camp_fine_only", "CAMP, fine stage only", "camp", (("optimization", "fine_only"),)),
)}
# Methods whose P.T. has no GPU stage: OMPL searches on the host's CPU cores, then host-side resampling. A table
# may show their cells from a log of another machine (``--host-rows``), naming that machine.
HOST_ONLY = ("rrt_connect", "a_then_h", "p_then_a_then_h")

TASK_LABELS = {
    "wall_traversal": "Wall Traversal",
    "multi_sphere_avoidance": "Multi-Sphere Avoidance",
    "narrow_passage_traversal": "Narrow Passage Traversal",
    "ball_in_box_pregrasp": "Ball-in-Box Pregrasp",
    "display_button_press": "Display Button Press",
    "cabinet_cylinder_pregrasp": "Cabinet Cylinder Pregrasp",
}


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


PACKAGES = ("camp_warp", "camp_warp.kernels", "camp_warp.robots", "camp_warp.scenes")
CODE_FILES = (".py", ".xml")


def code_hash(root: Path | None = None) -> str:
    """The first 12 hex digits of a sha256 over the planner's source files (every ``*.py`` and ``*.xml``, with their
    paths): which code planned a trial, on machines that have the package but no git history. By default the files
    of ``camp_warp`` and its subpackages, each named by its package, so that an editable install (where the
    kernels, robots and scenes lie beside the package) and an installed copy give the same hash; else those under
    ``root``."""
    import hashlib
    import importlib

    if root is not None:
        trees = {"": Path(root)}
    else:
        trees = {name: Path(importlib.import_module(name).__file__).parent.resolve() for name in PACKAGES}
    h = hashlib.sha256()
    for name, tree in trees.items():
        inner = [t for t in trees.values() if t != tree and t.is_relative_to(tree)]   # another package's files
        for f in sorted(tree.rglob("*")):
            if (f.suffix in CODE_FILES and f.is_file() and "__pycache__" not in f.parts
                    and not any(f.resolve().is_relative_to(t) for t in inner)):
                h.update(f"{name}/{f.relative_to(tree).as_posix()}".encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def setup_hash(scene) -> str:
    """sha256 (hex) of a scene's start, goal and witness, rounded to 1e-9 rad: what ``obstacle_hash`` leaves out. The
    goal comes from IK, which a change far below a millimetre in its targets can move by milliradians."""
    import hashlib

    q = np.concatenate([scene.q_start, scene.q_goal] + ([] if scene.witness is None else [scene.witness]))
    return hashlib.sha256(np.round(q.astype(float), 9).tobytes()).hexdigest()


def scenes_digest(scenes) -> str:
    """sha256 (hex) over the ``obstacle_hash`` and ``setup_hash`` of a batch's scenes, in order: the scenes a
    throughput record was planned on."""
    import hashlib

    h = hashlib.sha256()
    for scene in scenes:
        h.update(f"{scene.obstacle_hash()} {setup_hash(scene)}\n".encode())
    return h.hexdigest()


class SceneHashes:
    """``Scene.obstacle_hash()`` (calling it) and ``setup_hash`` (``setup``) of the scenes ``make_scene`` builds now,
    and the scenes themselves (``scene``, which a run then plans): each built once per (task, seed)."""

    def __init__(self, robot):
        self.robot = robot
        self._scenes: dict[tuple[str, int], object] = {}
        self._hashes: dict[tuple[str, int], tuple[str, str]] = {}

    def scene(self, task: str, seed: int):
        if (task, seed) not in self._scenes:
            self._scenes[(task, seed)] = cw.make_scene(task, seed, robot=self.robot)
        return self._scenes[(task, seed)]

    def _both(self, task: str, seed: int) -> tuple[str, str]:
        if (task, seed) not in self._hashes:
            scene = self.scene(task, seed)
            self._hashes[(task, seed)] = scene.obstacle_hash(), setup_hash(scene)
        return self._hashes[(task, seed)]

    def __call__(self, task: str, seed: int) -> str:
        return self._both(task, seed)[0]

    def setup(self, task: str, seed: int) -> str:
        return self._both(task, seed)[1]


def stale_records(records: list[dict], tasks, hashes: SceneHashes, seeds=None) -> list[dict]:
    """The records of ``tasks`` planned on scenes other than those ``make_scene`` builds now.

    Every record keeps its scene's ``obstacle_hash`` under "scene", and newer ones its ``setup_hash`` under "setup"
    (compared where present). The scene of every seed (of ``seeds`` where given: the table's) is built again and
    compared, since a generator that rejects and redraws can move some seeds and keep others; one mismatch makes
    all of that method's records of the task stale, since a method's trials are planned, or taken from another log,
    together. Records with no hash (logged before hashes were kept) cannot be checked and count as stale too.
    """
    checked = None if seeds is None else set(seeds)
    stale = [t for t in records if t["task"] in tasks and "scene" not in t]
    for task in tasks:
        for method in sorted({t["method"] for t in records if t["task"] == task}):
            mine = [t for t in records if t["task"] == task and t["method"] == method and "scene" in t]
            if any(t["scene"] != hashes(task, t["seed"])
                   or ("setup" in t and t["setup"] != hashes.setup(task, t["seed"]))
                   for t in mine if checked is None or t["seed"] in checked):
                stale += mine
    return stale


def settings_record(*settings) -> dict:
    """Every field of these settings dataclasses, as JSON gives it back: a log's ``options``, so that a changed
    default is a change of settings too, not only a changed ``--set``."""
    return json.loads(json.dumps({type(x).__name__: asdict(x) for x in settings}))


def differing(theirs: dict, mine: dict) -> list[str]:
    """The settings in which two logs' configs differ; ``options`` only where both record them (logs written
    before the key hold only the changed fields, ``set``). A difference in ``options`` is named by its fields."""
    keys = set(theirs) | set(mine)
    if "options" not in theirs or "options" not in mine:
        keys.discard("options")
    out = sorted(k for k in keys - {"options"} if theirs.get(k) != mine.get(k))
    if "options" in keys:
        a, b = theirs["options"], mine["options"]
        out += [f"{kind}.{field}" for kind in sorted(set(a) | set(b))
                for field in sorted(set(a.get(kind, {})) | set(b.get(kind, {})))
                if a.get(kind, {}).get(field) != b.get(kind, {}).get(field)]
    return out


class TrialLog:
    """The JSON record of every trial of a run, rewritten atomically (a temporary file, then a rename)."""

    def __init__(self, path: Path, config: dict, fresh: bool = False):
        self.path = Path(path)
        self.config = config
        self.trials: list[dict] = []
        if self.path.exists() and not fresh:
            data = json.loads(self.path.read_text())
            if diff := differing(data.get("config", {}), config):
                raise cw.InputError(f"{self.path} holds trials run with other settings (differing: {', '.join(diff)});"
                                 f" pass --fresh to discard them or --out to write elsewhere")
            if "options" not in data.get("config", {}):
                self.config = data.get("config", {})   # a log from before: its fields stay unknown
            self.trials = data["trials"]
        self._keys = {self.key(t) for t in self.trials}

    @staticmethod
    def key(t: dict) -> tuple:
        return t["task"], t["method"], t["seed"]

    def done(self, task: str, method: str, seed: int) -> bool:
        return (task, method, seed) in self._keys

    def add(self, records: list[dict]) -> None:
        self.trials.extend(records)
        self._keys.update(self.key(t) for t in records)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps({"config": self.config, "trials": self.trials}, indent=1))
        os.replace(tmp, self.path)

    def reuse(self, path: Path, wanted, hashes: SceneHashes | None = None) -> int:
        """Adds the records of another log that this run wants (``wanted``: (task, method, seed) keys it lacks),
        when that log was run with the same settings (its script aside), leaving out those planned on other
        versions of their scenes when ``hashes`` is given, and those of a method that the other log planned with
        another batch size; returns how many were added."""
        data = self._same_settings(path, "--reuse", ("script", "batch_size", "method_batch_size"))
        wanted = set(wanted) - self._keys
        records = [t for t in data["trials"] if self.key(t) in wanted]
        other = {m for m in {t["method"] for t in records}
                 if batch_size(data["config"], m) != batch_size(self.config, m)}
        if other:
            skipped = sum(t["method"] in other for t in records)
            records = [t for t in records if t["method"] not in other]
            print(f"--reuse {path}: {skipped} trials of {', '.join(sorted(other))} not taken, planned there with "
                  f"another batch size", file=sys.stderr)
        if hashes is not None:
            stale = {id(t) for t in stale_records(records, {t["task"] for t in records}, hashes)}
            records = [t for t in records if id(t) not in stale]
        if records and "options" in self.config and "options" not in data.get("config", {}):
            # That log is from before every field was recorded: its trials' other fields are unknown, and so,
            # once they are here, are this log's.
            self.config = {k: v for k, v in self.config.items() if k != "options"}
        if records:
            self.add(records)
        return len(records)

    def borrow(self, path: Path, cells, seeds, hashes: SceneHashes) -> int:
        """For a table composed of several machines' logs (``--host-rows``): adds, in memory only, the trials of
        ``cells`` ((task, method) pairs of ``HOST_ONLY`` methods that this log holds no trial of) and ``seeds`` that
        the log at ``path`` holds, when that log was run with the same settings apart from its device (and planned
        the method with the same batch size), leaving out those planned on other versions of their scenes; returns
        how many were added."""
        data = self._same_settings(path, "--host-rows", ("script", "device", "batch_size", "method_batch_size"))
        cells = {c for c in cells if c[1] in HOST_ONLY and not self.cell(*c, seeds)}
        other = {m for _, m in cells if batch_size(data["config"], m) != batch_size(self.config, m)}
        if other:                              # the table's header gives this log's batch sizes
            print(f"--host-rows {path}: {', '.join(sorted(other))} not taken, planned there with another batch size",
                  file=sys.stderr)
        cells = {c for c in cells if c[1] not in other}
        seeds = set(seeds)
        records = [t for t in data["trials"] if (t["task"], t["method"]) in cells and t["seed"] in seeds]
        stale = {id(t) for t in stale_records(records, {t["task"] for t in records}, hashes)}
        records = [t for t in records if id(t) not in stale]
        self.trials.extend(records)
        self._keys.update(self.key(t) for t in records)
        return len(records)

    def _same_settings(self, path: Path, option: str, ignored: tuple[str, ...]) -> dict:
        """The log at ``path``, when its settings equal this log's (the ``ignored`` keys aside)."""
        data = json.loads(Path(path).read_text())
        theirs, mine = dict(data.get("config", {})), dict(self.config)
        for key in ignored:
            theirs.pop(key, None)
            mine.pop(key, None)
        if diff := differing(theirs, mine):
            raise cw.InputError(f"{option} {path}: its trials were run with other settings (differing: {', '.join(diff)})")
        return data

    def drop(self, stale: list[dict]) -> None:
        """Removes these records (so that the run plans their trials again) and rewrites the log."""
        ids = {id(t) for t in stale}
        self.trials = [t for t in self.trials if id(t) not in ids]
        self._keys = {self.key(t) for t in self.trials}
        self.add([])

    def drop_stale_scenes(self, tasks, hashes: SceneHashes, seeds=None) -> int:
        """Drops the records of ``tasks`` planned on scenes other than those ``make_scene`` builds now (see
        ``stale_records``); returns how many."""
        stale = stale_records(self.trials, tasks, hashes, seeds)
        if stale:
            self.drop(stale)
        return len(stale)

    def cell(self, task: str, method: str, seeds) -> list[dict]:
        seeds = set(seeds)
        return sorted((t for t in self.trials if t["task"] == task and t["method"] == method and t["seed"] in seeds),
                      key=lambda t: t["seed"])


def _record(task, method, scene, result, batch_time, batch_size, card, code) -> dict:
    failure = result.failure
    return {
        "task": task, "method": method, "seed": scene.seed, "scene": scene.obstacle_hash(),
        "setup": setup_hash(scene),
        "success": bool(result.success),
        "failure": failure, "failure_stage": None if failure is None else failure.split(":")[0],
        "planning_time": float(result.planning_time), "batch_time": batch_time, "batch_size": batch_size,
        "stage_times": {k: float(v) for k, v in result.stage_times.items()},
        "counts": {k: int(v) for k, v in result.counts.items()},
        "ntl": cw.normalized_trajectory_length(result.trajectory) if result.success else None,
        "card": card, "code": code,
    }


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
                log.add([_record(task, name, s, r, wall, len(chunk), card, code) for s, r in zip(scenes, results)])
                bar.update(len(chunk))


@dataclass
class Cell:
    """A task-method cell's summary: S.R. [%] and P.T. [s] as mean and std over groups (std None for one group).

    The trials of one ``plan_batch`` call share its P.T., so where a cell holds fewer batches than groups, P.T.'s std
    is taken over the batches instead (None for one batch): a std over groups cut from one batch would read 0."""

    n: int
    sr: float
    sr_std: float | None
    pt: float
    pt_std: float | None
    per_scene: float          # batch wall time per scene
    ntl: float | None         # over the successful trials
    low_initial: int          # trials with at most two valid initial candidates (CAMP only) ...
    low_counted: int          # ... of these trials: those whose count the time limit did not cut short
    failures: dict[str, int]  # failure stage -> trials


def cut_before_candidates(trial: dict) -> bool:
    """Whether the time limit stopped a trial's plan before its valid initial candidates were all counted (during
    the arm guides or the hand search, which the relaxation ends)."""
    failure = trial.get("failure") or ""
    return failure.startswith("time limit") and ("during the arm guides" in failure
                                                 or "during the hand search" in failure)


def summarise(trials: list[dict], group: int) -> Cell | None:
    if not trials:
        return None
    groups = [trials[i: i + group] for i in range(0, len(trials), group)]
    sr = [100.0 * np.mean([t["success"] for t in g]) for g in groups]
    pt = [float(np.mean([t["planning_time"] for t in g])) for g in groups]
    batch_pt = list({(t["batch_time"], t["planning_time"]): t["planning_time"] for t in trials}.values())
    if len(batch_pt) < len(groups):
        pt = batch_pt
    ok = [t["ntl"] for t in trials if t["success"]]
    # A plan stopped by the time limit before the hand search ended leaves its count of valid initial candidates
    # unfinished (or unset); one stopped later (in the optimisation) has its count final, and counts.
    counted = [t for t in trials if not cut_before_candidates(t)]
    stages: dict[str, int] = {}
    for t in trials:
        if not t["success"]:
            stages[t["failure_stage"]] = stages.get(t["failure_stage"], 0) + 1
    return Cell(
        n=len(trials),
        sr=100.0 * float(np.mean([t["success"] for t in trials])),
        sr_std=float(np.std(sr)) if len(groups) > 1 else None,
        pt=float(np.mean([t["planning_time"] for t in trials])),
        pt_std=float(np.std(pt)) if len(pt) > 1 else None,
        per_scene=float(np.mean([t["batch_time"] / t["batch_size"] for t in trials])),
        ntl=float(np.mean(ok)) if ok else None,
        low_initial=sum(t["counts"].get("n_valid_initial", 0) <= 2 for t in counted),
        low_counted=len(counted),
        failures=stages,
    )


def _pm(mean, std, digits) -> str:
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


# Stage -> the stage time that says its path simplification is left out of the trial's P.T. (the paper's definition).
# Trials planned before it was left out lack the second key; their P.T. includes the simplification.
SIMPLIFICATION = {"guides": "guides_simplify", "rrt": "rrt_simplify_wall", "arm_rrt": "arm_simplify_wall"}


def simplification_timed(trial: dict) -> bool:
    """Whether a logged trial's P.T. includes the simplification of its searches' paths (planned before it was
    left out)."""
    st = trial.get("stage_times", {})
    return any(stage in st and mark not in st for stage, mark in SIMPLIFICATION.items())


def markdown(title: str, args, log: TrialLog, paper: dict, card: str, notes: list[str],
             low_initial: bool = False, left_out: dict | None = None) -> str:
    """The table: our numbers beside the paper's (``paper[(task, method)]``: keys sr, sr_std, pt, pt_std, ntl,
    low_initial; a missing key prints as a dash). ``left_out[(task, method)]``: stale trials not shown."""
    left_out = left_out or {}
    seeds = range(args.first_seed, args.first_seed + args.trials)
    own = [f"{METHODS[m].label}: {n}" for m, n in log.config.get("method_batch_size", {}).items() if m in args.methods]
    sizes = f" ({'; '.join(own)})" if own else ""
    head = ["task", "method", "trials", "S.R. [%]", "paper S.R. [%]", "P.T. [s]", "paper P.T. [s]",
            "per scene in batch [s]", "N.T.L.", "paper N.T.L."]
    if low_initial:
        head += ["≤ 2 valid initial", "paper ≤ 2 valid initial"]
    head.append("failures by stage")
    lines = [f"### {title}", "",
             f"Ours: {args.trials} trials per cell (scene seeds {seeds[0]}-{seeds[-1]}), device {card}, "
             f"plan_batch of {args.batch_size} scene(s) per call{sizes}, "
             f"mean ± std over groups of {args.group} trials (P.T.: over batches where a cell has fewer batches "
             f"than groups; no std for one batch)"
             + (f"; the paper's ± is over 10 batches of 100, so for the same spread of outcomes a std over groups of "
                f"{args.group} reads about {np.sqrt(100 / args.group):.1f} times larger"
                if args.group < 100 and any("sr_std" in ref for ref in paper.values()) else "")
             + f". PlanOptions changes: {', '.join(args.set) or 'none'}; BaselineOptions changes: "
             f"{', '.join(args.baseline_set) or 'none'}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    elsewhere: dict[str, set[str]] = {}          # method label -> the other machines its marked cells ran on
    timed = [0, 0]                                # trials of ‡ cells whose P.T. includes path simplification, all
    for task in args.tasks:
        for name in args.methods:
            trials = log.cell(task, name, seeds)
            c = summarise(trials, args.group)
            ref = paper.get((task, name), {})
            label = METHODS[name].label
            if cards := {t.get("card", card) for t in trials} - {card}:
                elsewhere.setdefault(label, set()).update(cards)
                label += " †"
            if c is None:                      # a cell the log lacks (only with --report-only)
                gone = left_out.get((task, name), 0)
                n, sr = "0", f"stale ({gone} left out)" if gone else "not planned"
                pt = per_scene = ntl = low = failures = "–"
            else:
                n, sr, pt = str(c.n), _pm(c.sr, c.sr_std, 1), _pm(c.pt, c.pt_std, 2)
                if old := sum(map(simplification_timed, trials)):
                    pt += " ‡"
                    timed[0] += old
                    timed[1] += len(trials)
                per_scene, ntl, low = f"{c.per_scene:.2f}", _pm(c.ntl, None, 3), f"{c.low_initial} / {c.low_counted}"
                failures = ", ".join(f"{k} {v}" for k, v in sorted(c.failures.items())) or "–"
            paper_sr = _pm(ref.get("sr"), ref.get("sr_std"), 1 if ref.get("sr_std") is None else 2)
            row = [TASK_LABELS[task], label, n, sr, paper_sr, pt,
                   _pm(ref.get("pt"), ref.get("pt_std"), 2), per_scene, ntl, _pm(ref.get("ntl"), None, 3)]
            if low_initial:
                row += [low, str(ref["low_initial"]) if "low_initial" in ref else "–"]
            lines.append("| " + " | ".join(row + [failures]) + " |")
    for label, cards in elsewhere.items():
        notes = [*notes, f"† {label}: planned on another machine, {', '.join(sorted(cards))}; its P.T. has no GPU "
                         f"stage (OMPL searches on the host's CPU cores)."]
    if timed[0]:
        notes = [*notes, f"‡ P.T. includes the simplification of the searches' paths in {timed[0]} of the "
                         f"{timed[1]} trials of these cells, planned before it was left out (the paper's definition)."]
    shown = [t for task in args.tasks for name in args.methods for t in log.cell(task, name, seeds)]
    notes = [*notes, *provenance_notes(shown, log.config)]
    lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def provenance_notes(trials: list[dict], config: dict) -> list[str]:
    """What the table's header does not say of its trials: which versions of the planner's code planned them, and
    how many were planned in calls of another number of scenes than the header names (a cell's last call where its
    trials do not fill it; a resumed run plans what is left of a batch; ``--reuse`` and ``--host-rows`` take trials
    from other logs)."""
    from collections import Counter

    if not trials:
        return []
    codes = Counter(t.get("code", "no hash recorded") for t in trials)
    if set(codes) == {"no hash recorded"}:
        out = ["The log records no version of the planner's code for its trials (logged before code hashes were "
               "kept)."]
    elif len(codes) == 1:
        out = [f"Every trial shown was planned by the same version of the planner's code ({next(iter(codes))})."]
    else:
        out = [f"The trials shown were planned by {len(codes)} versions of the planner's code (code hash: trials): "
               + ", ".join(f"{c}: {n}" for c, n in sorted(codes.items(), key=lambda kv: (-kv[1], kv[0]))) + "."]
    other = Counter(t["batch_size"] for t in trials
                    if t.get("batch_size") is not None and t["batch_size"] != batch_size(config, t["method"]))
    if other:
        out.append(f"{sum(other.values())} of the {len(trials)} trials shown were planned in calls of another number "
                   f"of scenes than the header names (a cell's last call where its trials do not fill one, a resumed "
                   f"run, or trials of another log; scenes per call: trials): "
                   + ", ".join(f"{k}: {n}" for k, n in sorted(other.items())) + ".")
    return out


def bar_plot(path: Path, title: str, args, log: TrialLog, paper: dict) -> None:
    """S.R. per task and method, ours beside the paper's, one panel per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = range(args.first_seed, args.first_seed + args.trials)
    fig, axes = plt.subplots(1, len(args.tasks), figsize=(2.2 + 2.0 * len(args.methods) * len(args.tasks) / 2, 3.6),
                             squeeze=False, sharey=True)
    x = np.arange(len(args.methods))
    for ax, task in zip(axes[0], args.tasks):
        cells = [summarise(log.cell(task, m, seeds), args.group) for m in args.methods]
        ours = [c.sr if c else 0.0 for c in cells]
        err = [c.sr_std or 0.0 if c else 0.0 for c in cells]
        ref = [paper.get((task, m), {}).get("sr", np.nan) for m in args.methods]
        bars = ax.bar(x - 0.2, ours, 0.4, yerr=err, label="ours", color="tab:blue")
        ax.bar_label(bars, labels=[f"{v:.0f}" if c else "" for v, c in zip(ours, cells)], fontsize=7, padding=1)
        ax.bar(x + 0.2, ref, 0.4, label="paper", color="tab:gray", alpha=0.6, hatch="//")
        ax.set_xticks(x, [METHODS[m].label.split(",")[0] if len(args.methods) > 1 and not m.startswith("camp_")
                          else METHODS[m].label.replace("CAMP, ", "") for m in args.methods],
                      rotation=35, ha="right", fontsize=8)
        ax.set_title(TASK_LABELS[task], fontsize=9)
        ax.set_ylim(0, 128)                    # room above full bars for their labels and the legend
        ax.set_yticks([0, 25, 50, 75, 100])
    axes[0][0].set_ylabel("success rate [%]")
    axes[0][-1].legend(fontsize=8, loc="upper left", ncol=2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
