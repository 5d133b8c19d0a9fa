"""A table's summaries (``Cell``, ``summarise``), its markdown with provenance notes, and its bar plot."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .args import batch_size
from .log import TrialLog
from .methods import METHODS, TASK_LABELS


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
    the arm guides, the hand search or the arm relaxation, which ends with that count)."""
    failure = trial.get("failure") or ""
    return failure.startswith("time limit") and any(f"during the {stage}" in failure
                                                    for stage in ("arm guides", "hand search", "arm relaxation"))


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
