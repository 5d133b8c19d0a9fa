"""Records the planner's behaviour files: ``behaviour.npz`` and ``behaviour.json`` beside this script, which
``tests/test_behaviour.py`` compares the current code against, bit for bit. Run it in the commit that changes
results, from a checkout whose tracked files are committed, with the project installed from it (``pip install -e
.``)::

    python tests/data/record_behaviour.py

It refuses to run when ``camp_warp`` (or any of its modules, in this process or in a guide worker) is imported
from elsewhere than that checkout, or when the checkout has changed tracked files; the JSON names the commit. The
arithmetic is set up as the tests set it (``tests/portable_numerics.py``), before NumPy loads.

What it records (every search iteration-limited, so nothing depends on wall-clock limits; each is computed twice
and must repeat bit for bit before anything is written):

1. ``camp_warp.camp.guides.plan_guides`` on four task scenes (seed 0, default robot), four guides each, in two worker
   processes: every guide's path (None or a float64 array).
2. ``plan_batch(method="rrt_connect")``, the 22-D RRT-Connect baseline, on two task scenes in one batch, in this
   process (``guide_processes=1``: with several processes an instance may stop early once a lower-numbered one has
   found a path, so the ``n_found`` count would depend on timing): success, trajectory, counts.
3. ``plan`` (CAMP) on the CPU, one call per scene: success, trajectory, counts.

Layout of the npz (plain arrays, no pickles; a None is an absent array beside a False flag)::

    scene/<task>/<seed>/q_start, q_goal              float64 (n,)
    guides/<task>/found                              bool (n_guides,)
    guides/<task>/<g>/path                           float64 (M, n_arm), only where found[g]
    rrt_connect/<task>/success, camp/<task>/success  bool ()
    .../has_trajectory                               bool ()
    .../trajectory                                   float64 (T, n), only where has_trajectory
    .../counts/names, .../counts/values              str (k,), int64 (k,): the counts dict, sorted by name
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import portable_numerics  # noqa: E402

portable_numerics.apply()

import numpy as np  # noqa: E402

NPZ = HERE / "behaviour.npz"
JSON = HERE / "behaviour.json"

SETTINGS = {
    "guides": {
        "tasks": ["wall_traversal", "multi_sphere_avoidance", "ball_in_box_pregrasp", "display_button_press"],
        "scene_seed": 0,
        "call": "camp_warp.camp.guides.plan_guides(scenes, PlanOptions(**options)) on all four scenes at once",
        "options": {"n_guides": 4, "guide_iterations": 3000, "guide_processes": 2, "seed": 0},
    },
    "rrt_connect": {
        "tasks": ["wall_traversal", "multi_sphere_avoidance"],
        "scene_seed": 0,
        "device": "cpu",
        "call": "camp_warp.plan_batch(scenes, PlanOptions(**options), method='rrt_connect', device=device, "
                "baseline=BaselineOptions(**baseline)) on both scenes at once",
        "options": {"n_guides": 2, "guide_iterations": 2000, "guide_processes": 1, "n_waypoints": 100, "seed": 0},
        "baseline": {},
    },
    "camp": {
        "tasks": ["wall_traversal", "ball_in_box_pregrasp"],
        "scene_seed": 0,
        "device": "cpu",
        "call": "camp_warp.plan(scene, PlanOptions(**options), device=device), one call per scene",
        "options": {"n_guides": 2, "guide_processes": 1, "guide_iterations": 3000, "hand_rounds": 10,
                    "coarse_iterations": 40, "fine_iterations": 60, "n_waypoints": 100, "seed": 0},
    },
}


# --- the three recordings (the test recomputes the same with the current code) -------------------------------------


def guide_arrays(results, tasks) -> dict[str, np.ndarray]:
    out = {}
    for task, guides in zip(tasks, results):
        out[f"guides/{task}/found"] = np.array([g.path is not None for g in guides])
        for g, r in enumerate(guides):
            if r.path is not None:
                out[f"guides/{task}/{g}/path"] = np.asarray(r.path)
    return out


def result_arrays(prefix: str, task: str, r) -> dict[str, np.ndarray]:
    names = sorted(r.counts)
    out = {f"{prefix}/{task}/success": np.array(bool(r.success)),
           f"{prefix}/{task}/has_trajectory": np.array(r.trajectory is not None),
           f"{prefix}/{task}/counts/names": np.array(names, dtype=str),
           f"{prefix}/{task}/counts/values": np.array([int(r.counts[k]) for k in names], dtype=np.int64)}
    if r.trajectory is not None:
        out[f"{prefix}/{task}/trajectory"] = np.asarray(r.trajectory)
    return out


def record(scene) -> dict[str, np.ndarray]:
    import camp_warp as cw
    from camp_warp.camp.guides import plan_guides

    out = {}
    s = SETTINGS["guides"]
    scenes = [scene(t, s["scene_seed"]) for t in s["tasks"]]
    out.update(guide_arrays(plan_guides(scenes, cw.PlanOptions(**s["options"])), s["tasks"]))

    s = SETTINGS["rrt_connect"]
    scenes = [scene(t, s["scene_seed"]) for t in s["tasks"]]
    results = cw.plan_batch(scenes, cw.PlanOptions(**s["options"]), method="rrt_connect", device=s["device"],
                            baseline=cw.BaselineOptions(**s["baseline"]))
    for t, r in zip(s["tasks"], results):
        out.update(result_arrays("rrt_connect", t, r))

    s = SETTINGS["camp"]
    for t in s["tasks"]:
        out.update(result_arrays("camp", t, cw.plan(scene(t, s["scene_seed"]), cw.PlanOptions(**s["options"]),
                                                    device=s["device"])))
    return out


# --- checks of what is imported -------------------------------------------------------------------------------------


def module_files() -> dict[str, str]:
    return {name: getattr(m, "__file__", None) or "" for name, m in sys.modules.items()
            if name == "camp_warp" or name.startswith("camp_warp.")}


WORKER_MODULES = ("camp_warp", "camp_warp.collision", "camp_warp.camp.guides", "camp_warp.kernels")


def check_imports(root: Path, workers: bool) -> None:
    files = module_files()
    if workers:   # the guide workers (spawned) import the same code
        import importlib.util

        from camp_warp import workers

        # (the jobs must be importable by name: the workers never import this script)
        specs = workers.run(SETTINGS["guides"]["options"]["guide_processes"], importlib.util.find_spec,
                            list(WORKER_MODULES))
        files.update({f"worker:{name}": spec.origin or "" for name, spec in zip(WORKER_MODULES, specs)})
    stray = {k: v for k, v in files.items() if v and not Path(v).resolve().is_relative_to(root)}
    if stray or not files:
        sys.exit(f"camp_warp modules from outside {root}: {stray}")
    for name in ("camp_warp", "camp_warp.kernels", "camp_warp.robots", "camp_warp.scenes"):
        print(f"  {name}: {files[name]}")
    if workers:
        print(f"  and {sum(k.startswith('worker:') for k in files)} camp_warp modules of the guide workers")


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return "unknown"


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True).stdout.strip()


def main() -> None:
    import camp_warp as cw
    import camp_warp.kernels
    import camp_warp.robots
    import camp_warp.scenes  # noqa: F401

    root = Path(cw.__file__).resolve().parent.parent
    commit = git(root, "rev-parse", "HEAD")
    dirty = git(root, "status", "--porcelain", "--untracked-files=no")
    if dirty:
        sys.exit(f"{root} has changed tracked files:\n{dirty}")
    check_imports(root, workers=False)

    cache = {}

    def scene(task, seed):
        if (task, seed) not in cache:
            cache[task, seed] = cw.make_scene(task, seed)
        return cache[task, seed]

    t0 = time.perf_counter()
    runs = []
    for k in range(2):
        t = time.perf_counter()
        runs.append(record(scene))
        print(f"run {k + 1}: {time.perf_counter() - t:.1f} s")
    a, b = runs
    if a.keys() != b.keys():
        sys.exit(f"the two runs recorded different arrays: {sorted(a.keys() ^ b.keys())}")
    differ = [k for k in a if a[k].dtype != b[k].dtype or a[k].shape != b[k].shape or a[k].tobytes() != b[k].tobytes()]
    if differ:
        sys.exit(f"the two runs differ in {differ}")
    check_imports(root, workers=True)
    arrays = dict(a)
    for (task, seed), sc in sorted(cache.items()):
        arrays[f"scene/{task}/{seed}/q_start"] = np.asarray(sc.q_start, np.float64)
        arrays[f"scene/{task}/{seed}/q_goal"] = np.asarray(sc.q_goal, np.float64)
    for k, v in arrays.items():
        assert v.dtype != object, k

    from importlib.metadata import version

    resolved = {name: {"options": dataclasses.asdict(cw.PlanOptions(**s["options"]))} for name, s in SETTINGS.items()}
    resolved["rrt_connect"]["baseline"] = dataclasses.asdict(cw.BaselineOptions(**SETTINGS["rrt_connect"]["baseline"]))
    meta = {
        "commit": commit,
        "commit_subject": git(root, "log", "-1", "--format=%s", commit),
        "npz": NPZ.name,
        "settings": SETTINGS,
        # The full options these settings gave at the commit (defaults included), for the test to check.
        "resolved": json.loads(json.dumps(resolved)),
        "environment": {"python": sys.version.split()[0], "platform": sys.platform, "cpu": _cpu_name(),
                        "numpy_cpu_features_off": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
                        **{p: version(p) for p in ("numpy", "warp-lang", "ompl", "mujoco", "mujoco-warp", "scipy")}},
        "recorded": {"runs": 2, "identical": True, "seconds": round(time.perf_counter() - t0, 1)},
    }
    np.savez_compressed(NPZ, **arrays)
    JSON.write_text(json.dumps(meta, indent=2) + "\n")
    with np.load(NPZ, allow_pickle=False) as z:   # plain arrays only
        assert sorted(z.files) == sorted(arrays)
    print(f"wrote {NPZ} ({NPZ.stat().st_size} bytes, {len(arrays)} arrays) and {JSON}")


if __name__ == "__main__":
    main()
