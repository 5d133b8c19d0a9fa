"""The camp-warp command line, run as a user would: subprocesses on tiny settings."""

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import camp_warp as cw
from conftest import cached_scene

TINY = ["--set", "n_guides=2", "--set", "guide_processes=1", "--set", "guide_iterations=3000", "--set",
        "hand_rounds=10", "--set", "coarse_iterations=40", "--set", "fine_iterations=60", "--set", "n_waypoints=100"]


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "camp_warp", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.mark.parametrize("command", ["demo", "plan", "validate", "retime", "render", "bench"])
def test_every_command_has_help(command):
    out = run(command, "--help")
    assert out.returncode == 0, out.stderr
    assert f"usage: camp-warp {command}" in out.stdout


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    out = run("plan", "--task", "wall_traversal", "--seed", "10", "--device", "cpu", "--out", str(d / "t.json"),
              *TINY)
    return d, out


def test_plan_saves_a_trajectory_that_validates(planned):
    d, out = planned
    assert out.returncode == 0, out.stdout + out.stderr
    assert "success: True" in out.stdout
    assert "[camp-warp] arm guides" in out.stderr          # progress on stderr
    traj = cw.load_trajectory(d / "t.json")
    scene = cached_scene("wall_traversal", 10)
    np.testing.assert_array_equal(traj.positions[0], scene.q_start)
    assert traj.task == "wall_traversal" and traj.seed == 10
    # Timed over the duration it was planned and checked for (PlanOptions.duration), not at the velocity limits.
    assert traj.timing == "planned" and traj.time[-1] == cw.PlanOptions().duration
    assert "time stamps: planned, 10.000 s" in out.stdout
    ok = run("validate", str(d / "t.json"), "--task", "wall_traversal", "--seed", "10", "--device", "cpu")
    assert ok.returncode == 0 and ok.stdout.startswith("VALID"), ok.stdout + ok.stderr
    # The same trajectory through another seed's obstacles and goal is rejected, with the reason.
    bad = run("validate", str(d / "t.json"), "--task", "wall_traversal", "--seed", "11", "--device", "cpu")
    assert bad.returncode == 1 and bad.stdout.startswith("INVALID")
    assert "reaches the goal: False" in bad.stdout
    assert "warning: " + str(d / "t.json") + " was planned for wall_traversal seed 10; using it with " \
        "wall_traversal seed 11 as asked" in bad.stderr
    # Without a scene named, the one the file records is checked; the margin of the exact check can be set.
    own = run("validate", str(d / "t.json"), "--margin", "0.03", "--device", "cpu")
    assert own.returncode == 0 and own.stdout.startswith("VALID"), own.stdout + own.stderr
    assert "Scene('wall_traversal', seed=10" in own.stdout and "camp-warp: warning" not in own.stderr


def test_validate_tells_a_copy_of_a_scene_from_the_scene(planned, tmp_path):
    """A trajectory planned on an edited copy of a task's scene is not checked against the task's own scene unless
    asked, and then with a warning; the scene file it was planned on is checked without one."""
    d, _ = planned
    scene = cached_scene("wall_traversal", 10)
    far = cw.Obstacle("sphere", np.array([-1.5, -1.5, 0.2]), np.array([1.0, 0, 0, 0]), np.array([0.05, 0, 0]), "far")
    edited = dataclasses.replace(scene, obstacles=scene.obstacles + (far,))
    cw.save_scene(edited, tmp_path / "edited.json")
    cw.save_trajectory(tmp_path / "e.json", cw.load_trajectory(d / "t.json").positions, scene.robot,
                       scene=cw.load_scene(tmp_path / "edited.json", robot=scene.robot))
    out = run("validate", str(tmp_path / "e.json"), "--device", "cpu")
    assert out.returncode == 2 and "was planned on another scene than wall_traversal seed 10" in out.stderr
    out = run("validate", str(tmp_path / "e.json"), "--scene", str(tmp_path / "edited.json"), "--device", "cpu")
    assert out.returncode == 0 and "5 obstacles" in out.stdout and "camp-warp: warning" not in out.stderr
    # --task without --seed takes the seed the file records; the obstacles still differ, so it warns.
    out = run("validate", str(tmp_path / "e.json"), "--task", "wall_traversal", "--device", "cpu")
    assert out.returncode == 0 and "Scene('wall_traversal', seed=10, 4 obstacles)" in out.stdout
    assert "warning: " + str(tmp_path / "e.json") + " was planned on another version of wall_traversal seed 10" \
        in out.stderr
    # A file of another robot's scene says that the scene must be named, whatever its joints.
    (tmp_path / "own.json").write_text(json.dumps({"joint_names": ["a", "b"], "time": [0, 1],
                                                   "positions": [[0, 0], [1, 1]], "task": "my_shelf", "seed": 0}))
    out = run("validate", str(tmp_path / "own.json"), "--device", "cpu")
    assert out.returncode == 2 and "'my_shelf', which is not a built-in task: name its scene file" in out.stderr


def test_render_writes_pictures(planned):
    d, _ = planned
    out = run("render", str(d / "t.json"), "--out", str(d / "pics"),   # the scene the file records
              "--frames", "2", "--width", "160", "--height", "120", *([] if cw.gl_backend() else ["--plot-only"]))
    assert out.returncode == 0, out.stderr
    assert (d / "pics" / "traces.png").stat().st_size > 10_000
    if cw.gl_backend():
        assert (d / "pics" / "frame_001.png").is_file()


def test_quiet_and_bad_input(tmp_path):
    out = run("plan", "--task", "no_such_task", "--quiet")
    assert out.returncode == 2 and "unknown task" in out.stderr and "[camp-warp]" not in out.stderr
    out = run("plan", "--task", "wall_traversal", "--set", "n_guides=two")
    assert out.returncode == 2 and "n_guides" in out.stderr
    out = run("validate", "missing.json", "--task", "wall_traversal")
    assert out.returncode == 2 and "missing.json" in out.stderr
    out = run("plan")
    assert out.returncode == 2 and "--task" in out.stderr
    out = run("plan", "--task", "wall_traversal", "--seed", "-1")
    assert out.returncode == 2 and "seed must be an integer >= 0" in out.stderr and "Traceback" not in out.stderr
    out = run("plan", "--task", "wall_traversal", "--set", "n_guides=0")
    assert out.returncode == 2 and "n_guides must be an integer >= 1" in out.stderr
    out = run("validate", "missing.npy", "--task", "wall_traversal", "--clearance", "-0.5")
    assert out.returncode == 2 and "clearance must be a finite number >= 0" in out.stderr
    # An --out that cannot be written is refused before planning, not after a plan that is then lost.
    (tmp_path / "file.txt").write_text("")
    out = run("plan", "--task", "wall_traversal", "--out", str(tmp_path / "file.txt" / "t.npz"))
    assert out.returncode == 2 and f"cannot write in {tmp_path / 'file.txt'}" in out.stderr
    assert "[camp-warp] arm guides" not in out.stderr
    out = run("plan", "--task", "wall_traversal", "--out", str(tmp_path))
    assert out.returncode == 2 and "unknown trajectory format" in out.stderr


def test_bad_input_is_rejected_before_anything_is_planned(tmp_path):
    """An output format, a task or a scene given twice is checked first: no search runs, no table is printed."""
    out = run("plan", "--task", "wall_traversal", "--device", "cpu", "--out", "t.txt")
    assert out.returncode == 2 and "unknown trajectory format '.txt'; use one of .npz, .csv, .json, .npy" in out.stderr
    assert "arm guides" not in out.stderr and "success" not in out.stdout
    out = run("demo", "--task", "bogus", "--device", "cpu")
    assert out.returncode == 2 and "unknown task 'bogus'" in out.stderr and "| task |" not in out.stdout
    cw.save_scene(cached_scene("wall_traversal", 0), tmp_path / "wall.json")
    out = run("validate", "line.npy", "--scene", str(tmp_path / "wall.json"), "--task", "multi_sphere_avoidance")
    assert out.returncode == 2 and "not both" in out.stderr
    np.save(tmp_path / "line.npy", np.zeros((2, 22)))   # an .npy file records no scene: one must be named
    out = run("validate", str(tmp_path / "line.npy"), "--device", "cpu")
    assert out.returncode == 2 and "line.npy records no scene: name one with --task" in out.stderr


def test_files_and_arguments_that_are_not_usable_end_with_a_message(tmp_path):
    """Bad input to any command, the benchmark scripts included, is a one-line message and exit code 2."""
    np.save(tmp_path / "objects.npy", np.array([object()]))
    for command in ("validate", "render"):
        out = run(command, str(tmp_path / "objects.npy"), "--task", "wall_traversal", "--device", "cpu")
        assert out.returncode == 2 and "objects.npy: not a NumPy array file" in out.stderr, out.stderr
        assert "Traceback" not in out.stderr
    out = run("plan", "--task", "wall_traversal", "--method", "magic")
    assert out.returncode == 2 and "unknown method 'magic'" in out.stderr and "planning" not in out.stderr
    out = run("render", str(tmp_path / "objects.npy"), "--task", "wall_traversal", "--plot-only", "--device", "tpu")
    assert out.returncode == 2 and "unknown device 'tpu'" in out.stderr
    out = run("bench", "camp_tasks", "--tasks", "nope", "--seeds", "0", "1")
    assert out.returncode == 2 and "camp_tasks.py: unknown task 'nope'" in out.stderr
    assert "Traceback" not in out.stderr


def test_validate_checks_the_time_stamps_of_the_file(tmp_path):
    """A file that moves a joint 0.3 rad in 1 ms breaks the 3.14 rad/s limit: INVALID, unless --duration retimes
    it; the same waypoints a second apart are VALID."""

    from camp_warp.scenes.tasks import HOME_ARM, POSTURES

    robot = cw.load_robot()
    qs = np.r_[HOME_ARM, POSTURES["relaxed"]]
    qg = qs.copy()
    qg[0] += 0.3
    (tmp_path / "free.json").write_text(json.dumps({"name": "free", "start": {"q": qs.tolist()},
                                                    "goal": {"q": qg.tolist()}}))
    for name, end in (("fast", 0.001), ("slow", 1.0)):
        doc = {"joint_names": list(robot.joint_names), "time": [0.0, end], "positions": [qs.tolist(), qg.tolist()]}
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))
    verdicts = {}
    for name, extra in (("fast", []), ("fast", ["--duration", "1"]), ("slow", [])):
        out = run("validate", str(tmp_path / f"{name}.json"), "--scene", str(tmp_path / "free.json"), "--device",
                  "cpu", *extra)
        verdicts[name, tuple(extra)] = (out.returncode, out.stdout)
    code, text = verdicts["fast", ()]
    assert code == 1 and text.startswith("INVALID") and "velocity limits exceeded" in text, text
    for key in (("fast", ("--duration", "1")), ("slow", ())):
        code, text = verdicts[key]
        assert code == 0 and text.startswith("VALID") and "velocity limits within" in text, text


def test_npy_output_is_written_as_named(tmp_path):
    """``--out`` names the file written, whatever the suffix's case, in folders made as needed."""
    from types import SimpleNamespace

    from camp_warp.cli import _save

    scene = cached_scene("wall_traversal", 0)
    q = np.linspace(scene.q_start, scene.q_goal, 5)
    for out in (tmp_path / "t.NPY", tmp_path / "new" / "t.npy"):
        _save(SimpleNamespace(out=str(out)), SimpleNamespace(trajectory=q), scene)
        np.testing.assert_array_equal(np.load(out), q)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "t.NPY"]


def test_a_plan_whose_start_is_its_goal_prints_no_length():
    """Eq. (14) is undefined there; the summary says so instead of failing after the plan succeeded."""
    import io
    from contextlib import redirect_stdout
    from types import SimpleNamespace

    from camp_warp.cli import _print_result

    sc = cached_scene("wall_traversal", 0)
    rep = cw.validate(sc, np.stack([sc.q_start] * 3), device="cpu")
    printed = {}
    for name, q in (("still", np.stack([sc.q_start] * 3)), ("moving", np.linspace(sc.q_start, sc.q_goal, 3))):
        result = SimpleNamespace(success=True, failure=None, planning_time=1.0, stage_times={}, counts={},
                                 report=rep, trajectory=q)
        with redirect_stdout(io.StringIO()) as buf:
            _print_result(result, 1.0)
        printed[name] = buf.getvalue()
    assert "normalised trajectory length undefined (start = goal)" in printed["still"]
    assert "normalised trajectory length 1.000" in printed["moving"]


def test_bench_runs_a_script():
    out = run("bench", "distance_throughput", "--help")
    assert out.returncode == 0 and "--scenes" in out.stdout


def test_plan_from_a_scene_file(tmp_path):
    scene = cached_scene("wall_traversal", 10)
    boxes = "\n".join(textwrap.dedent(f"""
        [[obstacles]]
        type = "box"
        name = "{o.name}"
        pos = {list(map(float, o.pos))}
        quat = {list(map(float, o.quat))}
        size = {list(map(float, o.size))}
        """) for o in scene.obstacles)
    (tmp_path / "wall.toml").write_text(textwrap.dedent(f"""
        name = "my_wall"
        [start]
        q = {list(map(float, scene.q_start))}
        [goal]
        q = {list(map(float, scene.q_goal))}
        """) + boxes)
    out = run("plan", "--scene", str(tmp_path / "wall.toml"), "--seed", "10", "--device", "cpu",
              "--out", str(tmp_path / "t.csv"), "--quiet", *TINY)
    assert out.returncode == 0, out.stdout + out.stderr
    assert cw.load_trajectory(tmp_path / "t.csv").task == "my_wall"


def test_set_reads_each_field_by_its_declared_type():
    """``--set`` parses by the field's type, not by its current value: optional integers take Python's integer
    forms and "none", and a field that holds a value can be set back to None."""
    from camp_warp.baselines import BaselineOptions
    from camp_warp.settings import replace_from_strings

    o = replace_from_strings(cw.PlanOptions(), ["guide_iterations=+3_000", "seed=7", "arm_relaxation=false",
                                                "time_limit=inf", "learning_rate=2e-2", "representation=joint"])
    assert (o.guide_iterations, o.seed, o.arm_relaxation, o.time_limit, o.learning_rate, o.representation) == \
        (3000, 7, False, float("inf"), 0.02, "joint")
    assert replace_from_strings(cw.PlanOptions(guide_iterations=3000), ["guide_iterations=None"]).guide_iterations \
        is None
    assert replace_from_strings(BaselineOptions(arm_time_limit=5.0), ["arm_time_limit=none"]).arm_time_limit is None
    assert replace_from_strings(BaselineOptions(), ["arm_time_limit=2"]).arm_time_limit == 2.0
    for item, message in [("guide_iterations=--5", r"'--5' is not a valid None or int"),
                          ("seed=1.5", "not a valid int"), ("arm_relaxation=maybe", "not a valid bool"),
                          ("n_guides=None", "not a valid int"), ("nope=1", "key one of")]:
        with pytest.raises(cw.InputError, match=message):
            replace_from_strings(cw.PlanOptions(), [item])
    with pytest.raises(cw.InputError, match="preshapes is a tuple.*cannot set"):
        replace_from_strings(BaselineOptions(), ["preshapes=open"])


def test_no_cuda_warning_without_a_gpu():
    """On a machine without a GPU driver, Warp's native start-up notice is not printed: not by --help, not by a
    command that starts Warp; asking for a CUDA device then names the missing driver."""
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("this machine has a GPU")
    for args in (["-m", "camp_warp", "--help"], ["-m", "camp_warp", "plan", "--help"],
                 ["-c", "import camp_warp as cw; cw.load_robot(); cw.world_distance(cw.make_scene('wall_traversal', "
                        "0), cw.make_scene('wall_traversal', 0).q_start, device='cpu'); print('ok')"]):
        run = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        assert "CUDA" not in run.stderr, (args, run.stderr[-2000:])
    run = subprocess.run([sys.executable, "-c", "import camp_warp as cw; cw.plan(cw.make_scene('wall_traversal', 0), "
                          "device='cuda:0')"], capture_output=True, text=True, timeout=300)
    assert "found no NVIDIA CUDA driver" in run.stderr and run.stderr.count("CUDA warning") == 0, run.stderr[-2000:]


def test_plan_on_a_terminal_shows_a_progress_bar_instead_of_log_lines(tmp_path, capsys, monkeypatch):
    from camp_warp.cli import main

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    args = ["plan", "--task", "wall_traversal", "--seed", "10", "--device", "cpu", "--out", str(tmp_path / "t.npz"),
            *TINY]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "CAMP, 1 scene" in err and "exact check" in err and "[camp-warp] arm guides" not in err
    assert main([*args, "--quiet"]) == 0
    assert "CAMP, 1 scene" not in capsys.readouterr().err
