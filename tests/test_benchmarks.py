"""The benchmark scripts, end to end on tiny settings (2 trials, one task), as subprocesses; and their summaries."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import camp_warp as cw
import tables  # benchmarks/tables/: pyproject.toml's [tool.pytest.ini_options] puts benchmarks/ on the path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"

TINY = ["--set", "n_guides=2", "--set", "guide_processes=1", "--set", "guide_iterations=1500", "--set",
        "hand_rounds=8", "--set", "coarse_iterations=30", "--set", "fine_iterations=40", "--set", "n_waypoints=100",
        "--device", "cpu", "--quiet"]
TINY_BASELINE = ["--baseline-set", "rrt_time_limit=2", "--baseline-set", "chomp_iterations=30",
                 "--baseline-set", "chomp_candidates=2", "--baseline-set", "astar_anchors=6"]


def script(name, *args):
    return subprocess.run([sys.executable, str(BENCH / f"{name}.py"), *args], capture_output=True, text=True,
                          timeout=900)


def records(path):
    return json.loads(Path(path).read_text())["trials"]


@pytest.fixture(scope="module")
def table1(tmp_path_factory):
    out = tmp_path_factory.mktemp("t1") / "table1"
    args = ["--trials", "2", "--tasks", "narrow_passage_traversal", "--batch-size", "2", "--out", str(out), *TINY]
    return out, args, script("table1_cooperation", *args)


def test_table1_runs_and_prints_the_paper_beside_ours(table1):
    out, _, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    trials = records(out.with_suffix(".json"))
    assert sorted((t["method"], t["seed"]) for t in trials) == [(m, s) for m in ("a_then_h", "camp", "p_then_a_then_h")
                                                                for s in (0, 1)]
    scenes = {s: cw.make_scene("narrow_passage_traversal", s) for s in (0, 1)}
    for t in trials:
        assert t["scene"] == scenes[t["seed"]].obstacle_hash()
        assert t["setup"] == tables.setup_hash(scenes[t["seed"]])
        assert t["task"] == "narrow_passage_traversal" and t["batch_size"] == 2 and t["card"].startswith("cpu")
        assert t["code"] == tables.code_hash()
        assert t["planning_time"] >= 0 and isinstance(t["success"], bool)
        assert (t["failure"] is None) == t["success"] and (t["ntl"] is None) != t["success"]
    md = out.with_suffix(".md").read_text()
    assert md.strip() in run.stdout
    rows = [line for line in md.splitlines() if line.startswith("| Narrow Passage Traversal")]
    assert [r.split(" | ")[1] for r in rows] == ["A->H", "P->A->H", "CAMP"]
    assert [r.split(" | ")[4] for r in rows] == ["37.0", "85.0", "93.0"]     # the paper's S.R. column
    for r, m in zip(rows, ("a_then_h", "p_then_a_then_h", "camp")):
        mine = [t for t in trials if t["method"] == m]
        assert r.split(" | ")[3] == f"{100 * np.mean([t['success'] for t in mine]):.1f}"
    assert f"- Every trial shown was planned by the same version of the planner's code ({tables.code_hash()})." in md
    img = Image.open(out.with_suffix(".png"))
    assert img.size[0] > 200 and img.size[1] > 200
    assert len(set(np.asarray(img.convert("L")).ravel().tolist())) > 10   # not blank


def test_table1_resumes_and_refuses_other_settings(table1):
    out, args, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    log = out.with_suffix(".json")
    data = json.loads(log.read_text())
    before = data["trials"]
    dropped = next(t for t in before if t["method"] == "a_then_h" and t["seed"] == 1)
    data["trials"] = [t for t in before if t is not dropped]
    log.write_text(json.dumps(data))                       # as if the run stopped before that trial
    again = script("table1_cooperation", *args)
    assert again.returncode == 0, again.stderr[-3000:]
    after = records(log)
    assert len(after) == len(before)
    kept = {(t["method"], t["seed"]): t for t in after}
    for t in before:                                       # the others were not planned again: identical records
        if t is not dropped:
            assert kept[(t["method"], t["seed"])] == t
    redone = kept[("a_then_h", 1)]
    assert redone["success"] == dropped["success"] and redone["failure"] == dropped["failure"]
    assert redone["batch_size"] == 1
    other = script("table1_cooperation", *args, "--set", "hand_step=0.2")
    assert other.returncode != 0 and "other settings" in other.stderr
    assert records(log) == after
    # Every field is recorded: a default that changed since the log was written is another setting too.
    data = json.loads(log.read_text())
    assert data["config"]["options"]["PlanOptions"]["n_guides"] == 2
    assert data["config"]["options"]["BaselineOptions"]["rrt_time_limit"] == cw.BaselineOptions().rrt_time_limit
    data["config"]["options"]["PlanOptions"]["n_layers"] += 1
    log.write_text(json.dumps(data))
    moved = script("table1_cooperation", *args)
    assert moved.returncode != 0 and "differing: PlanOptions.n_layers)" in moved.stderr, moved.stderr[-2000:]
    # A log from before the fields were recorded resumes on its changed fields alone.
    del data["config"]["options"]
    log.write_text(json.dumps(data))
    old = script("table1_cooperation", *args)
    assert old.returncode == 0, old.stderr[-3000:]
    assert records(log) == after and "options" not in json.loads(log.read_text())["config"]


def test_trial_logs_leave_out_trials_planned_on_other_versions_of_their_scenes(robot, tmp_path):
    hashes = tables.SceneHashes(robot)
    current = {s: cw.make_scene("wall_traversal", s, robot=robot).obstacle_hash() for s in (0, 1)}
    assert hashes("wall_traversal", 1) == current[1]

    def rec(task, method, seed, scene, setup=None):
        out = {"task": task, "method": method, "seed": seed, "success": True}
        if scene is not None:
            out["scene"] = scene
        if setup is not None:
            out["setup"] = setup
        return out

    records = [rec("wall_traversal", "camp", 0, current[0]), rec("wall_traversal", "chomp", 1, current[1]),
               rec("multi_sphere_avoidance", "camp", 3, "0" * 64), rec("multi_sphere_avoidance", "chomp", 4, "1" * 64),
               rec("narrow_passage_traversal", "camp", 0, None), rec("wall_traversal", "rrt_connect", 2, "2" * 64),
               rec("wall_traversal", "a_then_h", 0, current[0], "3" * 64),
               rec("wall_traversal", "p_then_a_then_h", 0, current[0], hashes.setup("wall_traversal", 0)),
               # Seed 0 matches, seed 1 does not: the method's records of the task go together.
               rec("narrow_passage_traversal", "chomp", 0, hashes("narrow_passage_traversal", 0)),
               rec("narrow_passage_traversal", "chomp", 1, current[1])]
    log = tables.TrialLog(tmp_path / "log.json", {"script": "t"})
    log.add([dict(r) for r in records])
    tasks = ["wall_traversal", "multi_sphere_avoidance", "narrow_passage_traversal"]
    # Only the table's seeds are built and compared: narrow passage's seed 1 lies outside seeds 0-0.
    narrow = [r for r in records if r["task"] == "narrow_passage_traversal"]
    assert tables.stale_records(narrow, tasks, hashes, seeds=[0]) == [narrow[0]]      # the one without a hash
    assert ("narrow_passage_traversal", 1) not in hashes._scenes                       # not built either
    assert tables.stale_records(narrow, tasks, hashes) == narrow
    assert log.drop_stale_scenes(tasks, hashes) == 7
    # Wall traversal's CAMP, CHOMP and P->A->H hashes match the generator and stay; its RRT-Connect record, its A->H
    # record (same obstacles, another start, goal or witness), multi-sphere's records and narrow passage's CHOMP
    # records (its seed 1 holds another scene) do not, so those go; the record with no hash cannot be checked and goes.
    assert sorted(log.key(t) for t in log.trials) == [("wall_traversal", "camp", 0), ("wall_traversal", "chomp", 1),
                                                      ("wall_traversal", "p_then_a_then_h", 0)]
    assert not log.done("multi_sphere_avoidance", "camp", 3) and log.done("wall_traversal", "chomp", 1)
    assert json.loads((tmp_path / "log.json").read_text())["trials"] == log.trials
    # Taking trials over from another log leaves the stale ones out as well.
    other = tables.TrialLog(tmp_path / "other.json", {"script": "u"})
    other.add([dict(r) for r in records])
    fresh = tables.TrialLog(tmp_path / "fresh.json", {"script": "t"})
    wanted = [(t["task"], t["method"], t["seed"]) for t in records]
    assert fresh.reuse(tmp_path / "other.json", wanted, hashes) == 3
    assert sorted(fresh.key(t) for t in fresh.trials) == [("wall_traversal", "camp", 0), ("wall_traversal", "chomp", 1),
                                                          ("wall_traversal", "p_then_a_then_h", 0)]


def test_tables_reuse_the_trials_of_another_table(table1, tmp_path):
    out, args, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    camp = [t for t in records(out.with_suffix(".json")) if t["method"] == "camp"]
    t3 = tmp_path / "table3"
    common = [a for a in args if a != str(out) and a != "--out"]
    again = script("table3_ablation", *common, "--methods", "camp", "--no-plot", "--out", str(t3), "--reuse",
                   str(out.with_suffix(".json")))
    assert again.returncode == 0, again.stderr[-3000:]
    assert "reused 2 trials" in again.stderr
    assert records(t3.with_suffix(".json")) == camp            # taken over, not planned again
    other = script("table3_ablation", *common, "--methods", "camp", "--no-plot", "--set", "hand_step=0.2",
                   "--out", str(tmp_path / "other"), "--reuse", str(out.with_suffix(".json")))
    assert other.returncode != 0 and "other settings" in other.stderr


def test_report_only_writes_the_table_of_a_log_from_another_machine_and_plans_nothing(table1, tmp_path):
    out, args, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    data = json.loads(out.with_suffix(".json").read_text())
    data["config"]["device"] = "cuda:0 (NVIDIA H200)"                 # as if planned on a GPU machine
    data["trials"] = [t for t in data["trials"] if t["method"] != "p_then_a_then_h"
                      and not (t["method"] == "a_then_h" and t["seed"] == 1)]
    for t in data["trials"]:
        t["card"] = data["config"]["device"]
        if t["method"] == "camp":
            t["scene"] = "0" * 64                                      # planned on another version of the scenes
        if t["method"] == "a_then_h":                                  # planned before simplification left P.T.
            assert t["stage_times"].pop("arm_simplify_wall") >= 0 and tables.simplification_timed(t)
    # A CAMP trial outside the table's seeds goes with its stale cell but is not one of the table's left out.
    data["trials"].append(dict(next(t for t in data["trials"] if t["method"] == "camp"), seed=7))
    log = tmp_path / "t1.json"
    log.write_text(json.dumps(data))
    before = log.read_bytes()
    # Only the script and the output are named: device, batch size and settings are the log's.
    report = script("table1_cooperation", "--trials", "2", "--tasks", "narrow_passage_traversal", "--no-plot",
                    "--report-only", "--out", str(tmp_path / "t1"))
    assert report.returncode == 0, report.stderr[-3000:]
    assert log.read_bytes() == before                                 # nothing planned, nothing rewritten
    md = (tmp_path / "t1.md").read_text()
    assert "device cuda:0 (NVIDIA H200), plan_batch of 2 scene(s) per call" in md
    assert "hand_rounds=8" in md and "--report-only" in md
    rows = {r.split(" | ")[1]: r.split(" | ") for r in md.splitlines() if r.startswith("| Narrow Passage")}
    assert rows["P->A->H"][2:5] == ["0", "not planned", "85.0"]
    assert rows["CAMP"][2:5] == ["0", "stale (2 left out)", "93.0"]
    assert rows["A->H"][2] == "1" and len(rows["A->H"]) == len(rows["CAMP"])
    assert rows["A->H"][5].endswith(" ‡") and "simplification of the searches' paths in 1 of the 1 trials" in md
    # A task or method named twice is one row (and would be planned once).
    twice = script("table1_cooperation", "--trials", "2", "--tasks", "narrow_passage_traversal",
                   "narrow_passage_traversal", "--methods", "a_then_h", "a_then_h", "--no-plot", "--report-only",
                   "--out", str(tmp_path / "t1"))
    assert twice.returncode == 0, twice.stderr[-3000:]
    assert [r.split(" | ")[1] for r in (tmp_path / "t1.md").read_text().splitlines()
            if r.startswith("| Narrow Passage")] == ["A->H"]
    missing = script("table1_cooperation", "--report-only", "--out", str(tmp_path / "none"))
    assert missing.returncode != 0 and "does not exist" in missing.stderr
    other = script("table3_ablation", "--report-only", "--out", str(tmp_path / "t1"))
    assert other.returncode != 0 and "not a trial log of table3_ablation.py" in other.stderr
    reuse = script("table1_cooperation", "--report-only", "--out", str(tmp_path / "t1"), "--reuse", str(log))
    assert reuse.returncode != 0 and "--report-only" in reuse.stderr


def test_host_rows_show_cpu_only_cells_of_another_machine_and_name_it(table1, tmp_path):
    out, _, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    data = json.loads(out.with_suffix(".json").read_text())
    h200, h100 = "cuda:0 (NVIDIA H200)", "cuda:0 (NVIDIA H100 80GB HBM3)"

    def log_of(path, device, methods):
        trials = [dict(t, card=device) for t in data["trials"] if t["method"] in methods]
        path.write_text(json.dumps({"config": dict(data["config"], device=device), "trials": trials}))
        return trials

    mine = log_of(tmp_path / "t1.json", h200, {"camp"})
    other = tmp_path / "h100.json"
    theirs = log_of(other, h100, {"camp", "a_then_h", "p_then_a_then_h"})
    before = (tmp_path / "t1.json").read_bytes()
    args = ["--trials", "2", "--tasks", "narrow_passage_traversal", "--no-plot", "--report-only", "--out",
            str(tmp_path / "t1")]
    report = script("table1_cooperation", *args, "--host-rows", str(other))
    assert report.returncode == 0, report.stderr[-3000:]
    assert "took 4 trials" in report.stderr                            # A->H and P->A->H, not CAMP
    assert (tmp_path / "t1.json").read_bytes() == before
    md = (tmp_path / "t1.md").read_text()
    rows = {r.split(" | ")[1]: r.split(" | ") for r in md.splitlines() if r.startswith("| Narrow Passage")}
    assert set(rows) == {"A->H †", "P->A->H †", "CAMP"}
    for name, label in (("a_then_h", "A->H †"), ("p_then_a_then_h", "P->A->H †"), ("camp", "CAMP")):
        cell = tables.summarise([t for t in (theirs if name != "camp" else mine) if t["method"] == name], 10)
        assert rows[label][2:4] == [str(cell.n), f"{cell.sr:.1f}"]
    assert f"† A->H: planned on another machine, {h100}" in md and f"† P->A->H: planned on another machine, {h100}" in md
    # A GPU method is never taken from another machine, and a cell this log holds is not replaced.
    log_of(tmp_path / "t1.json", h200, {"a_then_h"})
    again = script("table1_cooperation", *args, "--host-rows", str(other))
    assert again.returncode == 0, again.stderr[-3000:]
    rows = {r.split(" | ")[1]: r.split(" | ") for r in (tmp_path / "t1.md").read_text().splitlines()
            if r.startswith("| Narrow Passage")}
    assert set(rows) == {"A->H", "P->A->H †", "CAMP"} and rows["CAMP"][3] == "not planned"
    # Other settings, or a run that would plan: refused.
    data["config"]["set"] = data["config"]["set"] + ["hand_step=0.2"]
    log_of(other, h100, {"a_then_h"})
    refused = script("table1_cooperation", *args, "--host-rows", str(other))
    assert refused.returncode != 0 and "other settings" in refused.stderr
    planning = script("table1_cooperation", "--trials", "2", "--tasks", "narrow_passage_traversal", "--out",
                      str(tmp_path / "t1"), "--host-rows", str(other), *TINY)
    assert planning.returncode != 0 and "--report-only" in planning.stderr


def test_camp_tasks_summarises_a_table_log_per_batch_and_per_scene(table1, tmp_path):
    out, _, run = table1
    assert run.returncode == 0, run.stderr[-3000:]
    camp = [t for t in records(out.with_suffix(".json")) if t["method"] == "camp"]
    summary = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), "--out", str(tmp_path / "ct"))
    assert summary.returncode == 0, summary.stderr[-3000:]
    row = next(line for line in (tmp_path / "ct.md").read_text().splitlines()
               if line.startswith("| narrow_passage_traversal"))
    cells = row.split(" | ")
    n_ok = sum(t["success"] for t in camp)
    assert cells[1] == f"{n_ok}/2 ({100 * n_ok / 2:.0f} %)"
    assert cells[2] == f"{camp[0]['planning_time']:.2f}"                      # one batch of 2
    assert cells[3] == f"{camp[0]['planning_time'] / 2:.2f}" and cells[4] == "1 x 2"
    head = (tmp_path / "ct.md").read_text().splitlines()[0]
    assert "PlanOptions changes: coarse_iterations=30, fine_iterations=40, guide_iterations=1500" in head
    # The same log twice (trials that --reuse copied into another log): each trial counts once.
    twice = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), str(out.with_suffix(".json")),
                   "--out", str(tmp_path / "twice"))
    assert twice.returncode == 0 and "counted once" in twice.stderr, twice.stderr[-3000:]
    assert (tmp_path / "twice.md").read_text().splitlines()[2:] == (tmp_path / "ct.md").read_text().splitlines()[2:]
    # A scene planned again in another log: the first log's trial counts, and the run says so.
    data = json.loads(out.with_suffix(".json").read_text())
    for t in data["trials"]:
        t["planning_time"] += 100.0
    (tmp_path / "again.json").write_text(json.dumps(data))
    again = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), str(tmp_path / "again.json"),
                   "--out", str(tmp_path / "again"))
    assert again.returncode == 0 and "2 scenes were planned in more than one log" in again.stderr
    assert "copies" not in again.stderr
    assert (tmp_path / "again.md").read_text().splitlines()[2:] == (tmp_path / "ct.md").read_text().splitlines()[2:]
    data = json.loads(out.with_suffix(".json").read_text())
    for t in data["trials"]:
        t["scene"] = "0" * 64                                # as if planned on another version of the scenes
    (tmp_path / "old.json").write_text(json.dumps(data))
    old = script("camp_tasks", "--from-log", str(tmp_path / "old.json"), "--out", str(tmp_path / "old"))
    assert old.returncode != 0 and "2 trials planned on other versions" in old.stderr
    assert "no CAMP trials on the current scenes" in old.stderr
    data["config"]["set"] = ["n_guides=4"]
    (tmp_path / "other.json").write_text(json.dumps(data))
    mixed = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), str(tmp_path / "other.json"),
                   "--out", str(tmp_path / "mixed"))
    assert mixed.returncode != 0 and "different PlanOptions changes" in mixed.stderr


def test_camp_tasks_plans_into_a_log_it_resumes_and_summarises(tmp_path):
    out = tmp_path / "ct"
    run = script("camp_tasks", "--tasks", "wall_traversal", "--seeds", "0", "2", "--batch-size", "1", "--out",
                 str(out), *TINY)
    assert run.returncode == 0, run.stderr[-3000:]
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["config"]["batch_size"] == 1 and "n_guides=2" in data["config"]["set"]
    assert [(t["task"], t["seed"], t["batch_size"]) for t in data["trials"]] == [("wall_traversal", 0, 1),
                                                                                  ("wall_traversal", 1, 1)]
    md = out.with_suffix(".md").read_text()
    assert "PlanOptions changes: coarse_iterations=30" in md.splitlines()[0]
    row = next(line for line in md.splitlines() if line.startswith("| wall_traversal"))
    n_ok = sum(t["success"] for t in data["trials"])
    assert row.split(" | ")[1] == f"{n_ok}/2 ({50 * n_ok:.0f} %)" and row.split(" | ")[4] == "2 x 1"
    # A second run finds every trial logged and plans nothing; one with other settings is refused.
    again = script("camp_tasks", "--tasks", "wall_traversal", "--seeds", "0", "2", "--batch-size", "1", "--out",
                   str(out), *TINY)
    assert again.returncode == 0 and json.loads(out.with_suffix(".json").read_text()) == data
    other = script("camp_tasks", "--tasks", "wall_traversal", "--seeds", "0", "2", "--batch-size", "1", "--out",
                   str(out), *TINY, "--set", "hand_step=0.2")
    assert other.returncode != 0 and "other settings" in other.stderr
    # Its log read back, filtered by task and seed; planning options are refused there; the first version's
    # logs (a bare list of trials) are read too.
    one = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), "--seeds", "1", "2", "--out",
                 str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr[-3000:]
    assert "| 1 x 1 |" in (tmp_path / "one.md").read_text() and "seeds 1-1" in (tmp_path / "one.md").read_text()
    none = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), "--tasks", "display_button_press",
                  "--out", str(tmp_path / "none"))
    assert none.returncode != 0 and "no CAMP trials" in none.stderr
    mixed = script("camp_tasks", "--from-log", str(out.with_suffix(".json")), "--device", "cpu", "--out",
                   str(tmp_path / "m"))
    assert mixed.returncode != 0 and "--device: for planning, not with --from-log" in mixed.stderr
    (tmp_path / "bare.json").write_text(json.dumps(data["trials"]))
    bare = script("camp_tasks", "--from-log", str(tmp_path / "bare.json"), "--out", str(tmp_path / "bare"))
    assert bare.returncode == 0 and "PlanOptions changes: none" in (tmp_path / "bare.md").read_text()


def test_table2_runs_every_planner(tmp_path):
    out = tmp_path / "table2"
    run = script("table2_planners", "--trials", "2", "--tasks", "wall_traversal", "--batch-size", "2",
                 "--method-batch-size", "rrt_connect=1", "--out", str(out), *TINY, *TINY_BASELINE)
    assert run.returncode == 0, run.stderr[-3000:]
    trials = records(out.with_suffix(".json"))
    assert sorted({t["method"] for t in trials}) == ["astar_chomp", "camp", "chomp", "rrt_connect"]
    assert len(trials) == 8
    # RRT-Connect planned scene by scene, the others in one batch of two.
    assert {(t["method"], t["batch_size"]) for t in trials} == {("rrt_connect", 1), ("chomp", 2), ("astar_chomp", 2),
                                                                 ("camp", 2)}
    md = out.with_suffix(".md").read_text()
    assert "plan_batch of 2 scene(s) per call (RRT-Connect: 1)" in md
    assert "98.50 ± 1.33" in md and "3.40 ± 1.13" in md     # the paper's CAMP wall-traversal cell, its digits
    assert "QRRT*" in md and "not run" in md
    assert out.with_suffix(".png").is_file()
    # A basis CAMP cannot fit is refused before the baselines of the table plan anything.
    wide = script("table2_planners", "--trials", "2", "--tasks", "wall_traversal", "--out", str(tmp_path / "wide"),
                  *TINY, "--set", "n_waypoints=20")
    assert wide.returncode == 2 and "arm_basis (30) is more basis functions" in wide.stderr
    assert not (tmp_path / "wide.json").exists()


def records_config(path):
    return json.loads(Path(path).read_text())["config"]


def test_reuse_takes_only_the_methods_planned_with_the_same_batch_size(tmp_path, capsys):
    def rec(method, seed):
        return {"task": "wall_traversal", "method": method, "seed": seed, "success": True}

    base = {"script": "table2_planners", "set": [], "baseline_set": [], "device": "cpu"}
    other = tables.TrialLog(tmp_path / "other.json", {**base, "batch_size": 20})
    other.add([rec(m, s) for m in ("camp", "rrt_connect", "chomp") for s in (0, 1)])
    mine = tables.TrialLog(tmp_path / "mine.json", {**base, "script": "table1_cooperation", "batch_size": 20,
                                                    "method_batch_size": {"rrt_connect": 1}})
    assert tables.batch_size(mine.config, "rrt_connect") == 1 and tables.batch_size(mine.config, "camp") == 20
    wanted = [("wall_traversal", m, s) for m in ("camp", "rrt_connect") for s in (0, 1)]
    assert mine.reuse(tmp_path / "other.json", wanted) == 2
    assert sorted(mine.key(t) for t in mine.trials) == [("wall_traversal", "camp", 0), ("wall_traversal", "camp", 1)]
    assert "2 trials of rrt_connect not taken" in capsys.readouterr().err
    settings = tables.TrialLog(tmp_path / "settings.json", {**base, "set": ["hand_step=0.2"], "batch_size": 20})
    with pytest.raises(cw.InputError, match="other settings"):
        settings.reuse(tmp_path / "other.json", wanted)
    # A log that records every field takes trials from one that records only the changed ones: its own record of
    # the fields goes, since the trials taken were not planned under it; a resume keeps it that way.
    full = {**base, "batch_size": 20, "options": {"PlanOptions": {"hand_step": 0.1}}}
    recorded = tables.TrialLog(tmp_path / "recorded.json", full)
    assert recorded.reuse(tmp_path / "other.json", wanted[:2]) == 2
    assert "options" not in records_config(tmp_path / "recorded.json")
    assert "options" not in tables.TrialLog(tmp_path / "recorded.json", full).config
    assert tables.method_batch_sizes(["rrt_connect=1", "chomp=4"], tables.METHODS) == {"chomp": 4, "rrt_connect": 1}
    for bad in ("rrt_connect", "rrt_connect=0", "nope=2", "chomp=x"):
        with pytest.raises(cw.InputError, match="METHOD=N"):
            tables.method_batch_sizes([bad], tables.METHODS)


def test_table3_counts_low_initial_candidates(tmp_path):
    out = tmp_path / "table3"
    run = script("table3_ablation", "--trials", "2", "--batch-size", "2", "--no-plot", "--out", str(out), *TINY)
    assert run.returncode == 0, run.stderr[-3000:]
    trials = records(out.with_suffix(".json"))
    assert sorted({t["method"] for t in trials}) == ["camp", "camp_fine_only", "camp_fixed_arm", "camp_joint"]
    md = out.with_suffix(".md").read_text()
    for m in ("camp_fixed_arm", "camp"):
        mine = [t for t in trials if t["method"] == m]
        low = sum(t["counts"]["n_valid_initial"] <= 2 for t in mine)
        label = tables.METHODS[m].label
        row = next(line for line in md.splitlines() if f"| {label} |" in line)
        assert f"| {low} / 2 |" in row
    assert "12 / 100" in md and not out.with_suffix(".png").exists()


def test_throughput_reports_each_batch_size(tmp_path):
    out = tmp_path / "throughput"
    run = script("throughput", "--sizes", "1", "2", "--tasks", "wall_traversal", "--out", str(out), *TINY)
    assert run.returncode == 0, run.stderr[-3000:]
    batches = records(out.with_suffix(".json"))
    assert [b["scenes"] for b in batches] == [1, 2]
    for b in batches:
        assert b["planning_time"] > 0 and 0 <= b["successes"] <= b["scenes"]
        assert {"guides", "coarse", "fine", "validation"} <= set(b["stage_times"])
    md = out.with_suffix(".md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| Wall Traversal | 2 | 1 |"))
    assert row.split(" | ")[5] == f"{2 / batches[1]['planning_time']:.3f}"      # plans per second
    assert all(b["code"] == tables.code_hash() for b in batches)
    assert f"- Every trial shown was planned by the same version of the planner's code ({tables.code_hash()})." in md
    # --report-only: the table of a log from another machine, with its device, planning nothing.
    data = json.loads(out.with_suffix(".json").read_text())
    data["config"]["device"] = "cuda:0 (NVIDIA H200)"
    data["trials"] = data["trials"][1:]
    log = tmp_path / "other.json"
    log.write_text(json.dumps(data))
    before = log.read_bytes()
    report = script("throughput", "--report-only", "--quiet", "--out", str(tmp_path / "other"))
    assert report.returncode == 0, report.stderr[-3000:]
    assert log.read_bytes() == before
    md = (tmp_path / "other.md").read_text()
    assert "device cuda:0 (NVIDIA H200)" in md and "--report-only" in md
    assert [line.split(" | ")[1] for line in md.splitlines() if line.startswith("| Wall Traversal")] == ["2"]
    other = script("throughput", "--report-only", "--out", str(tmp_path / "none"))
    assert other.returncode != 0 and "does not exist" in other.stderr
    # A batch logged on another version of its scenes is planned again, and so is one logged before the digest was
    # kept; a report that compares nothing marks every row.
    assert all(b["scenes_digest"] == tables.scenes_digest(
        [cw.make_scene("wall_traversal", s) for s in range(b["scenes"])]) for b in batches)
    data = json.loads(out.with_suffix(".json").read_text())
    data["trials"][0]["scenes_digest"] = "0" * 64
    del data["trials"][1]["scenes_digest"]
    out.with_suffix(".json").write_text(json.dumps(data))
    marked = script("throughput", "--report-only", "--quiet", "--out", str(out))
    assert marked.returncode == 0, marked.stderr[-3000:]
    rows = [line for line in out.with_suffix(".md").read_text().splitlines() if line.startswith("| Wall Traversal")]
    assert [r.split(" | ")[0] for r in rows] == ["| Wall Traversal §"] * 2                # --report-only compares none
    again = script("throughput", "--sizes", "1", "2", "--tasks", "wall_traversal", "--out", str(out), *TINY)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "1 batch(es) of the log were planned on other versions of their scenes and 1 logged before" in again.stderr
    replanned = records(out.with_suffix(".json"))
    assert [b["scenes"] for b in replanned] == [1, 2] and all("scenes_digest" in b for b in replanned)
    assert replanned[0]["scenes_digest"] == batches[0]["scenes_digest"]
    # Where the run plans nothing of a task, its batches are checked only with --check-scenes; batches of another
    # device count than the run's are left as they are.
    data = json.loads(out.with_suffix(".json").read_text())
    data["trials"][0]["scenes_digest"] = "0" * 64
    data["trials"].append(dict(data["trials"][1], method="camp@2", devices=2, scenes_digest="1" * 64))
    out.with_suffix(".json").write_text(json.dumps(data))
    kept = script("throughput", "--sizes", "1", "--tasks", "wall_traversal", "--out", str(out), *TINY)
    assert kept.returncode == 0 and "planning them again" not in kept.stderr, kept.stderr[-3000:]
    assert records(out.with_suffix(".json")) == data["trials"]
    assert "| Wall Traversal § | 1 |" in out.with_suffix(".md").read_text()              # not compared by that run
    checked = script("throughput", "--sizes", "1", "--tasks", "wall_traversal", "--check-scenes", "--out", str(out),
                     *TINY)
    assert checked.returncode == 0 and "1 batch(es) of the log were planned on other versions" in checked.stderr
    after = records(out.with_suffix(".json"))
    assert after[:2] == data["trials"][1:] and after[2]["scenes"] == 1
    assert after[2]["scenes_digest"] == batches[0]["scenes_digest"]
    assert "| Wall Traversal | 1 |" in out.with_suffix(".md").read_text()                # planned by that run
    # CAMP's basis is checked before anything is built or planned.
    wide = script("throughput", "--sizes", "1", "--tasks", "wall_traversal", "--out", str(tmp_path / "wide"), *TINY,
                  "--set", "n_waypoints=20")
    assert wide.returncode == 2 and "arm_basis (30) is more basis functions" in wide.stderr
    assert not (tmp_path / "wide.json").exists()
    # The batches hold the scenes of seeds 0 onwards: another first seed is another log, not a resume of this one.
    moved = script("throughput", "--sizes", "1", "--tasks", "wall_traversal", "--first-seed", "3", "--out", str(out),
                   *TINY)
    assert moved.returncode != 0 and "first_seed" in moved.stderr, moved.stderr[-2000:]


def _trial(seed, success, pt, ntl=None, n_valid_initial=8):
    # A batch of 4 that took 3 pt + 4 s: its time per scene (0.75 pt + 1 s) is not the trial's P.T.
    return {"task": "t", "method": "m", "seed": seed, "success": success, "planning_time": pt,
            "batch_time": 3 * pt + 4.0, "batch_size": 4, "ntl": ntl, "counts": {"n_valid_initial": n_valid_initial},
            "failure_stage": None if success else "arm guides"}


def test_summary_groups_trials_for_mean_and_std():
    trials = [_trial(0, True, 1.0, 1.2), _trial(1, False, 3.0, n_valid_initial=2), _trial(2, True, 2.0, 1.4),
              _trial(3, True, 2.0, 1.6)]
    c = tables.summarise(trials, group=2)
    assert c.n == 4 and c.sr == 75.0 and c.sr_std == pytest.approx(25.0)        # groups: 50 %, 100 %
    assert c.pt == 2.0 and c.pt_std == pytest.approx(0.0)                        # groups: 2.0, 2.0
    assert c.per_scene == pytest.approx(0.75 * 2.0 + 1.0) and c.ntl == pytest.approx(1.4)
    assert c.low_initial == 1 and c.low_counted == 4 and c.failures == {"arm guides": 1}
    late = dict(_trial(4, False, 9.0, n_valid_initial=0), failure="time limit: 1 s passed during the hand search",
                failure_stage="time limit")
    c = tables.summarise([*trials, late], group=2)      # its search was cut short: not counted
    assert c.low_initial == 1 and c.low_counted == 4 and c.n == 5 and c.failures["time limit"] == 1
    guides = dict(late, failure="time limit: 1 s passed during the arm guides (1.2 s)")
    coarse = dict(late, seed=5, counts={"n_valid_initial": 1},
                  failure="time limit: 1 s passed during the coarse optimisation (1.2 s)")
    c = tables.summarise([*trials, guides, coarse], group=2)    # stopped after the count was final: counted
    assert c.low_initial == 2 and c.low_counted == 5 and c.n == 6
    relaxed = dict(late, failure="time limit: 1 s passed during the arm relaxation (1.2 s)")
    assert tables.summarise([*trials, relaxed], group=2).low_counted == 4    # its count was cut short too
    one = tables.summarise(trials, group=10)
    assert one.sr_std is None and one.pt_std is None
    assert tables.summarise([], group=10) is None


def test_code_hash_names_the_source_files_and_their_text(tmp_path):
    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    (tmp_path / "pkg" / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "pkg" / "notes.txt").write_text("not code")
    first = tables.code_hash(tmp_path / "pkg")
    assert len(first) == 12 and int(first, 16) >= 0
    (tmp_path / "pkg" / "notes.txt").write_text("changed, still not code")
    assert tables.code_hash(tmp_path / "pkg") == first
    (tmp_path / "pkg" / "sub" / "b.py").write_text("y = 3\n")
    second = tables.code_hash(tmp_path / "pkg")
    assert second != first
    (tmp_path / "pkg" / "sub" / "b.py").rename(tmp_path / "pkg" / "b.py")   # the same text under another path
    assert tables.code_hash(tmp_path / "pkg") not in (first, second)


def test_code_hash_covers_the_subpackages_wherever_they_lie(tmp_path, monkeypatch):
    # An editable install keeps camp_warp.kernels (and robots, scenes) beside the package, an installed copy inside
    # it: the same files give the same hash either way, and a kernel's or a robot model's change shows.
    import types

    monkeypatch.setattr(tables.hashes, "PACKAGES", ("fakepkg", "fakepkg.kernels"))   # where code_hash reads it
    hashes = []
    for inside in (True, False):
        pkg = tmp_path / str(inside) / "pkg"
        sub = pkg / "kernels" if inside else pkg.parent / "kernels"
        for d in (pkg, sub):
            d.mkdir(parents=True)
            (d / "__init__.py").write_text("")
        (sub / "fk.py").write_text("k = 1\n")
        (sub / "robot.xml").write_text("<mujoco/>")
        monkeypatch.setitem(sys.modules, "fakepkg", types.SimpleNamespace(__file__=str(pkg / "__init__.py")))
        monkeypatch.setitem(sys.modules, "fakepkg.kernels", types.SimpleNamespace(__file__=str(sub / "__init__.py")))
        hashes.append(tables.code_hash())
        (sub / "fk.py").write_text("k = 2\n")
        hashes.append(tables.code_hash())
        (sub / "robot.xml").write_text("<mujoco model='x'/>")
        hashes.append(tables.code_hash())
    assert hashes[:3] == hashes[3:] and len(set(hashes)) == 3


def test_provenance_notes_name_code_versions_and_other_batch_sizes():
    config = {"batch_size": 20, "method_batch_size": {"rrt_connect": 1}}

    def trial(method, code, size):
        out = {"method": method, "batch_size": size}
        if code is not None:
            out["code"] = code
        return out

    assert tables.provenance_notes([], config) == []
    same = [trial("camp", "aaa", 20), trial("rrt_connect", "aaa", 1)]
    assert tables.provenance_notes(same, config) == [
        "Every trial shown was planned by the same version of the planner's code (aaa)."]
    assert tables.provenance_notes([trial("camp", None, 20)], config) == [
        "The log records no version of the planner's code for its trials (logged before code hashes were kept)."]
    mixed = [trial("camp", "bbb", 20), trial("camp", "aaa", 7), trial("camp", "bbb", 7), trial("chomp", None, 20),
             trial("rrt_connect", "bbb", 20)]
    assert tables.provenance_notes(mixed, config) == [
        "The trials shown were planned by 3 versions of the planner's code (code hash: trials): bbb: 3, aaa: 1, "
        "no hash recorded: 1.",
        "3 of the 5 trials shown were planned in calls of another number of scenes than the header names (a cell's "
        "last call where its trials do not fill one, a resumed run, or trials of another log; scenes per call: "
        "trials): 7: 2, 20: 1."]


def test_summary_takes_the_pt_spread_over_batches_when_groups_share_one():
    one_batch = [dict(_trial(s, True, 5.0, 1.1), batch_time=12.0, batch_size=4) for s in range(4)]
    c = tables.summarise(one_batch, group=2)
    assert c.sr_std == pytest.approx(0.0) and c.pt == 5.0 and c.pt_std is None   # one batch: no spread to show
    two = one_batch[:2] + [dict(t, planning_time=7.0, batch_time=15.0) for t in one_batch[2:]]
    c = tables.summarise(two, group=4)
    assert c.pt == 6.0 and c.pt_std is None                                      # one group
    c = tables.summarise(two, group=2)
    assert c.pt_std == pytest.approx(1.0)                                        # a batch per group: 5, 7


def test_throughput_over_devices_dry_run_on_cpu_workers(tmp_path):
    out = tmp_path / "devices"
    at = TINY.index("--device")
    pooled = TINY[:at] + TINY[at + 2:]                   # the devices come from the pool
    run = script("throughput", "--sizes", "2", "--devices", "1", "2", "--device-pool", "cpu", "cpu", "--tasks",
                 "wall_traversal", "--out", str(out), *pooled)
    assert run.returncode == 0, run.stderr[-3000:]
    one, two = records(out.with_suffix(".json"))
    assert (one["devices"], two["devices"]) == (1, 2) and one["scenes"] == two["scenes"] == 2
    assert one["successes"] == two["successes"]          # the same scenes, the same plans
    md = out.with_suffix(".md").read_text()
    assert "| Wall Traversal | 2 | 2 |" in md and "| Wall Traversal | 2 | 1 |" in md
    too_many = script("throughput", "--sizes", "1", "--devices", "3", "--device-pool", "cpu", "cpu", "--out",
                      str(tmp_path / "x"), *pooled)
    assert too_many.returncode != 0 and "the pool holds 2 device(s)" in too_many.stderr
    # Device arguments that the run would not use are refused, not ignored.
    for args, message in ((["--devices", "1", "--device-pool", "cpu", "--device", "cpu"], "--device is for a run"),
                          (["--device-pool", "cpu", "cpu"], "pass --devices too"),
                          (["--devices", "0", "--device-pool", "cpu"], "--devices must be at least 1")):
        refused = script("throughput", "--sizes", "1", *args, "--out", str(tmp_path / "y"), *pooled)
        assert refused.returncode != 0 and message in refused.stderr, refused.stderr[-2000:]
        assert not (tmp_path / "y.json").exists()


def test_validation_throughput_writes_its_rows_and_reports_progress(tmp_path):
    out = tmp_path / "vt"
    run = script("validation_throughput", "--trajectories", "2", "--waypoints", "20", "--cpu-trajectories", "1",
                 "--scene-seeds", "1",
                 "--out", str(out))
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads(out.with_suffix(".json").read_text())
    cpu = rows[0]
    assert cpu["backend"] == "mujoco, 1 CPU core" and cpu["configurations"] > 20   # densified beyond the waypoints
    assert cpu["per_s"] == pytest.approx(cpu["configurations"] / cpu["seconds"])
    md = out.with_suffix(".md").read_text()
    assert f"| {cpu['configurations']} |" in md and md.strip() in run.stdout
    assert "plain MuJoCo:" in run.stderr and "2 trajectories through 2 scenes" in run.stderr


def test_run_gpu_cells_reuse_the_camp_rows_a_cell_before_them_wrote(tmp_path):
    """A stand-in python3 records each command and writes its --out log: the Table I and III cells after the CAMP
    cell take CAMP's rows from it (not planned again), the one before it cannot; throughput keeps its 1200 s
    limit; a Table II cell whose first method is not RRT-Connect needs the larger first-batch estimate."""
    stub = tmp_path / "bin" / "python3"
    stub.parent.mkdir()
    calls = tmp_path / "calls.log"
    stub.write_text(f"""#!/usr/bin/env bash
echo "$*" >> {calls}
prev=""; for a in "$@"; do [[ $prev == --out ]] && echo '{{}}' > "$a.json"; prev=$a; done
""")
    stub.chmod(0o755)
    env = {**os.environ, "PATH": f"{stub.parent}:{os.environ['PATH']}", "RESULTS_DIR": str(tmp_path / "res"),
           "BUDGET": "400", "DEVICE": "cpu"}
    run = subprocess.run(["bash", str(BENCH / "run_gpu.sh"), "cells", "table1:wall_traversal:camp",
                          "camp:wall_traversal", "table1:wall_traversal:camp", "table3:camp",
                          "throughput:1:wall_traversal"], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    lines = calls.read_text().splitlines()
    assert [("--reuse" in line) for line in lines] == [False, False, True, True, False]
    assert "--set time_limit=1200" in lines[4]
    short = subprocess.run(["bash", str(BENCH / "run_gpu.sh"), "cells", "table2:wall_traversal:chomp,rrt_connect",
                            "table2:wall_traversal:rrt_connect,chomp"], capture_output=True, text=True, timeout=120,
                           env={**env, "BUDGET": "130"})
    assert "== table2:wall_traversal:chomp,rrt_connect: not started (0 s used, about 150 s needed" in short.stdout
    assert "== table2:wall_traversal:rrt_connect,chomp: exit 0" in short.stdout


def test_run_gpu_cells_start_only_what_fits_the_window(tmp_path):
    """``run_gpu.sh cells`` plans the cells whose first batch fits BUDGET, skips the rest and names unknown
    cells; a cell of several tasks plans them all in one process."""
    env = {**os.environ, "DEVICE": "cpu", "TRIALS": "1", "BATCH": "1", "BUDGET": "200",
           "RESULTS_DIR": str(tmp_path)}
    both = "narrow_passage_traversal,display_button_press"
    run = subprocess.run(["bash", str(BENCH / "run_gpu.sh"), "cells", f"table1:{both}:a_then_h,p_then_a_then_h",
                          f"table1:{both}:a_then_h", "bogus:cell"],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 1                                     # the unknown cell
    assert "unknown cell bogus:cell" in run.stderr
    assert f"== table1:{both}:a_then_h,p_then_a_then_h: not started" in run.stdout    # P->A->H: 240 s
    assert f"== table1:{both}:a_then_h: exit 0" in run.stdout
    trials = records(tmp_path / "table1.json")
    assert sorted((t["task"], t["method"], t["seed"]) for t in trials) == [
        ("display_button_press", "a_then_h", 0), ("narrow_passage_traversal", "a_then_h", 0)]


def test_batch_targets_records_growth_and_plots_it(tmp_path):
    """batch_targets.py --sizes: mixed batches of growing size (in chunks of one scene here), recorded with their
    stage times, and plot_growth.py draws them."""
    out = tmp_path / "targets"
    run = script("batch_targets", "--scenes", "1", "--latency", "0", "--sequential", "0", "--no-mixed", "--tasks",
                 "--sizes", "1", "2", "--first-seed", "20", "--set", "chunk_scenes=1", "--out", str(out), *TINY[:-1])
    assert run.returncode == 0, run.stderr[-3000:]
    record = json.loads(out.with_suffix(".json").read_text())
    assert list(record["growth"]) == ["1", "2"] and record["options"]["chunk_scenes"] == 1
    for n, b in record["growth"].items():
        assert b["scenes"] == int(n) and 0 <= b["valid"] <= b["scenes"] and b["wall"] > 0
        assert {"guides", "hand_search", "validation"} <= set(b["stages"])
    assert "| 2 | " in out.with_suffix(".md").read_text()
    plot = script("plot_growth", str(out.with_suffix(".json")), "--out", str(tmp_path / "growth.png"))
    assert plot.returncode == 0, plot.stderr[-3000:]
    with Image.open(tmp_path / "growth.png") as im:
        assert im.size[0] > 500 and im.size[1] > 200


def test_success_against_compares_two_versions_on_the_scenes_both_planned(tmp_path):
    """success_against.py --compare: S.R. over the seeds both runs hold, N.T.L. over the scenes both solved."""
    import success_against

    def record(label, rows):
        path = tmp_path / f"{label}.json"
        path.write_text(json.dumps({"label": label, "card": "cpu", "seeds": [0, 3], "options": {"time_limit": 60.0},
                                    "tasks": {"wall_traversal": {"wall_s": 1.0, "scenes": [
                                        {"seed": s, "success": ntl is not None, "failure": None, "ntl": ntl}
                                        for s, ntl in rows]}}}))
        return str(path)

    a = record("old", [(0, 1.2), (1, None), (2, 1.4), (3, 1.0)])
    b = record("new", [(0, 1.3), (1, 1.1), (2, 1.4)])          # seed 3 missing: left out of both
    success_against.compare([a, b], str(tmp_path / "c.md"))
    row = [line for line in (tmp_path / "c.md").read_text().splitlines() if line.startswith("| wall_traversal")]
    assert row == ["| wall_traversal | 67 % | 100 % | +33 | 1.300 | 1.350 | +3.8 % |"]
