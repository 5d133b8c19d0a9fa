"""Configurations validated per second: MuJoCo-Warp (one batch) against plain MuJoCo on one CPU core.

100 trajectories x 200 waypoints through two scenes of each of the six tasks (start -> witness -> goal, with
noise), densified to 2 mm. Prints a markdown table and writes benchmarks/results/validation_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

import camp_warp as cw
from camp_warp.device import init_warp
from camp_warp.cli import run_script
from camp_warp.validation import densify


def trajectories(n, waypoints, scene_seeds=2, seed=0):
    """``n`` noisy start -> witness -> goal trajectories, round-robin over ``scene_seeds`` scenes of each task."""
    rng = np.random.default_rng(seed)
    items = []
    scenes = [cw.make_scene(t, s) for s in range(scene_seeds) for t in cw.TASKS]
    for i in range(n):
        sc = scenes[i % len(scenes)]
        knots = np.stack([sc.q_start, sc.witness + rng.normal(0, 0.03, sc.robot.n), sc.q_goal])
        s = np.linspace(0, 2, waypoints)
        q = np.array([np.interp(s, [0, 1, 2], knots[:, j]) for j in range(sc.robot.n)]).T
        items.append((sc, np.clip(q, sc.robot.lower, sc.robot.upper)))
    return items


_T0 = time.perf_counter()


def log(message: str) -> None:
    """A progress line on stderr with the seconds since start: a run cut off early still shows where it was."""
    print(f"[{time.perf_counter() - _T0:7.1f} s] {message}", file=sys.stderr, flush=True)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--trajectories", type=int, default=100)
    p.add_argument("--waypoints", type=int, default=200)
    p.add_argument("--scene-seeds", type=int, default=2, help="scenes per task that the trajectories go through")
    p.add_argument("--cpu-trajectories", type=int, default=12, help="plain MuJoCo is timed on this many")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "validation_throughput"),
                   help="writes OUT.json and OUT.md")
    a = p.parse_args()
    wp.init()
    items = trajectories(a.trajectories, a.waypoints, a.scene_seeds)
    log(f"{len(items)} trajectories through {len({id(sc) for sc, _ in items})} scenes")
    nconf = sum(len(densify(sc.robot, t, 0.002)[0]) for sc, t in items)
    rows = []
    cpu_items = items[: a.cpu_trajectories]
    cpu_conf = sum(len(densify(sc.robot, t, 0.002)[0]) for sc, t in cpu_items)
    cw.validate_batch(cpu_items[:1], device="cpu")
    t = time.perf_counter()
    cpu = cw.validate_batch(cpu_items, device="cpu")
    dt = time.perf_counter() - t
    rows.append({"backend": "mujoco, 1 CPU core", "configurations": cpu_conf, "seconds": dt, "per_s": cpu_conf / dt})
    log(f"plain MuJoCo: {cpu_conf} configurations in {dt:.2f} s")
    init_warp()   # Warp started without its no-driver notice
    if wp.is_cuda_available():
        cw.validate_batch(items, device="cuda:0")   # warm-up: model upload and kernel compilation
        log(f"MuJoCo-Warp warm-up done ({nconf} configurations)")
        times = []
        for _ in range(3):
            t = time.perf_counter()
            gpu = cw.validate_batch(items, device="cuda:0")
            times.append(time.perf_counter() - t)
            log(f"MuJoCo-Warp: {times[-1]:.3f} s")
        dt = float(np.median(times))
        rows.append({"backend": f"mujoco_warp, {wp.get_device('cuda:0').name}", "configurations": nconf,
                     "seconds": dt, "per_s": nconf / dt})
        agree = all(c.collision_free == g.collision_free for c, g in zip(cpu, gpu[: len(cpu)]))
        rows[-1]["verdicts_agree_with_cpu"] = agree
    lines = [f"{a.trajectories} trajectories x {a.waypoints} waypoints, densified to 2 mm: {nconf} configurations "
             f"(plain MuJoCo timed on the first {len(cpu_items)}, {cpu_conf} configurations)", "",
             "| backend | configurations | seconds | configurations / s | verdicts agree with MuJoCo |",
             "|---|---|---|---|---|"]
    for r in rows:
        agree = r.get("verdicts_agree_with_cpu", "-")
        lines.append(f"| {r['backend']} | {r['configurations']} | {r['seconds']:.3f} | {r['per_s']:,.0f} | {agree} |")
    print("\n" + "\n".join(lines))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(run_script(main))
