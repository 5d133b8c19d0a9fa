"""The one worker pool (camp_warp/workers.py): its size rules, its warm start, and the rules every worker keeps: it
never imports the caller's __main__, it dies with its parent, and an interrupt stops everything with one line."""

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import cached_scene

import camp_warp as cw
from camp_warp import workers
from camp_warp.camp.guides import plan_guides

ROOT = Path(__file__).resolve().parents[1]
SMALL = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=2, hand_rounds=10, coarse_iterations=40,
                       fine_iterations=60, n_waypoints=100)
# Guides of two scenes in the pool of two workers, then a whole plan: what each way of running a script must do.
PLAN = textwrap.dedent("""
    import os
    import camp_warp as cw
    from camp_warp.camp.guides import plan_guides

    options = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=2, hand_rounds=10,
                             coarse_iterations=40, fine_iterations=60, n_waypoints=100)
    scenes = [cw.make_scene("wall_traversal", s) for s in (10, 11)]
    pids = {g.worker for gs in plan_guides(scenes, options) for g in gs}
    print("in workers", bool(pids) and os.getpid() not in pids)   # (quick searches may all land on one worker)
    print("success", cw.plan(scenes[0], options, device="cpu").success)
""")


def test_worker_count_reuses_a_warm_pool_of_enough_workers(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 128)
    assert workers.worker_count(16, None) == 16 and workers.worker_count(1000, None) == 128
    for running, jobs, processes, want in ((128, 16, None, 128),   # a warm pool of more workers runs 16 as well
                                           (16, 160, None, 128),   # too few: a pool of the size needed
                                           (128, 1, None, 1),      # one search runs in the caller's process
                                           (128, 16, 3, 3)):       # a count the caller gave is kept
        monkeypatch.setattr(workers, "pool_sizes", lambda: (running,))
        assert workers.worker_count(jobs, processes) == want


def test_worker_warp_start_up_keeps_stderr_and_its_descriptors():
    before = sorted(os.listdir("/proc/self/fd")) if os.path.isdir("/proc/self/fd") else None
    workers.init_warp_quietly()
    if before is not None:
        assert sorted(os.listdir("/proc/self/fd")) == before
    print("still here", file=sys.stderr)   # stderr is back (pytest captures it; a closed fd 2 would raise)
    # With stderr closed (a daemon's worker) the start-up gives up silencing it instead of breaking the pool.
    out = subprocess.run([sys.executable, "-c", "from camp_warp.workers import init_warp_quietly; "
                          "init_warp_quietly(); print('ok')"], stderr=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         text=True, timeout=300, preexec_fn=lambda: os.close(2))
    assert out.returncode == 0 and out.stdout.strip() == "ok"


def test_warm_up_starts_every_worker_that_the_plan_then_uses(capfd):
    assert cw.warm_up("cpu", SMALL, n_scenes=1, baselines=True) > 0
    pool = workers.pool(2)
    started = set(pool.executor._processes)
    assert len(started) == 2 and workers.pool_sizes() == (2,)
    assert workers.start(2) == started                       # each worker takes one warm-up job
    plan_guides([cached_scene("multi_sphere_avoidance", 0)], SMALL)
    assert set(pool.executor._processes) == started          # the plan ran on the warmed workers, none new
    with pytest.raises(cw.InputError, match="n_scenes"):
        cw.warm_up("cpu", SMALL, n_scenes=0)
    # A pool of another size replaces the one there was: idle pools would otherwise keep their processes for good.
    old = list(pool.executor._processes.values())
    workers.pool(3)
    assert workers.pool_sizes() == (3,) and not any(w.is_alive() for w in old)
    workers.shutdown()
    assert workers.pool_sizes() == ()
    # Workers start Warp without repeating its start-up messages (on a machine without a GPU, a CUDA warning each).
    assert "Warp CUDA warning" not in capfd.readouterr().err


def test_the_baselines_and_the_guides_share_the_one_pool():
    scene = cached_scene("wall_traversal", 10)
    plan_guides([scene], SMALL)
    pool = workers.pool(2)
    before = set(pool.executor._processes)
    cw.plan(scene, dataclasses.replace(SMALL, n_waypoints=60), method="a_then_h", device="cpu")
    assert workers.pool(2) is pool and set(pool.executor._processes) == before


@pytest.mark.parametrize("how", ["piped", "-c", "unguarded"])
def test_scripts_however_run_plan_with_several_guide_processes(tmp_path, how):
    """Workers never import the caller's __main__: a script piped to Python (whose __main__ has no file to
    import), `python -c` and a script without the `if __name__ == "__main__":` guard (which a worker importing it
    would run again) all plan, with the guides in two worker processes."""
    script = tmp_path / "plan.py"
    script.write_text(PLAN)
    if how == "piped":
        args, stdin = [sys.executable, "-"], script.open()
    elif how == "-c":
        args, stdin = [sys.executable, "-c", PLAN], None
    else:
        args, stdin = [sys.executable, str(script)], None
    out = subprocess.run(args, stdin=stdin, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split("\n")[:2] == ["in workers True", "success True"], out.stdout


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    parent = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parent[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _alive(pids) -> set[int]:
    alive = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":   # a zombie has ended; its parent (init) reaps it
            alive.add(p)
    return alive


def _wait_for(pid: int, count: int, seconds: float = 120.0) -> set[int]:
    deadline = time.time() + seconds
    while time.time() < deadline:
        found = _descendants(pid)
        if len(found) >= count:
            return found
        time.sleep(0.2)
    raise AssertionError(f"fewer than {count} processes below {pid} after {seconds} s: {_descendants(pid)}")


def _gone_within(pids: set[int], seconds: float) -> set[int]:
    deadline = time.time() + seconds
    while _alive(pids) and time.time() < deadline:
        time.sleep(0.1)
    return _alive(pids)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process tree from /proc")
def test_workers_die_with_their_parent_whatever_killed_it(tmp_path):
    script = tmp_path / "hold.py"
    script.write_text("import time\nfrom camp_warp import workers\nworkers.start(2)\nprint('up', flush=True)\n"
                      "time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "up"
    below = _descendants(proc.pid)
    assert len(below) >= 2                                 # the two workers (and the resource tracker)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not _gone_within(below, 5.0)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process tree from /proc")
def test_a_killed_bench_wrapper_leaves_nothing_behind(tmp_path):
    """`camp-warp bench` runs the script in a child that dies with it, and the script's workers die with it."""
    proc = subprocess.Popen([sys.executable, "-m", "camp_warp", "bench", "camp_tasks", "--tasks", "wall_traversal",
                             "--seeds", "0", "4", "--device", "cpu", "--quiet", "--set", "n_guides=4",
                             "--set", "guide_processes=2", "--out", str(tmp_path / "ct")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    below = _wait_for(proc.pid, 3)                          # the script and its two workers
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not _gone_within(below | _descendants(min(below)), 5.0)


def _interruptible() -> None:
    """SIGINT as a terminal's shell starts a command with it: a run in the background of a script (`cmd &`)
    inherits it ignored, and Python then keeps ignoring it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _workers_below(pid: int) -> set[int]:
    out = set()
    for p in _descendants(pid):
        try:
            if b"multiprocessing.spawn" in Path(f"/proc/{p}/cmdline").read_bytes():
                out.add(p)
        except OSError:
            continue
    return out


def test_an_interrupt_stops_with_one_line_and_exit_code_130(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "camp_warp", "plan", "--task", "wall_traversal", "--device", "cpu",
                             "--set", "n_guides=4", "--set", "guide_processes=2", "--set", "guide_time_limit=300",
                             "--out", str(tmp_path / "t.npz")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_interruptible)
    deadline = time.time() + 120
    # The guides are under way once both workers run: counted by their command line, since other processes come
    # and go below the plan too (the resource tracker; GLFW's library probe when mujoco is imported).
    while time.time() < deadline and len(_workers_below(proc.pid)) < 2:
        time.sleep(0.2)
    assert proc.poll() is None, "the plan ended before its workers were seen"
    time.sleep(1.0)
    below = _descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)                      # as the terminal does: the whole process group
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.rstrip().split("\n")[-1] == "camp-warp: interrupted"
    assert "Traceback" not in err and "leaked" not in err, err
    assert not _gone_within(below, 5.0)
