"""Time of one world_distance + gradient launch over scenes x candidates x waypoints (default 100 x 8 x 200).

Prints a markdown table per device and writes benchmarks/results/distance_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

import camp_warp as cw
from camp_warp.device import init_warp
from camp_warp.cli import run_script
from camp_warp.collision import forward_kinematics_device, world_distance_device, self_distance_device
from camp_warp.io import put_obstacles, put_robot


def bench(device, scenes, candidates, waypoints, repeats):
    robot = cw.load_robot()
    tasks = [cw.make_scene(t, s) for s in range(2) for t in cw.TASKS]
    obs_sets = [tasks[i % len(tasks)].obstacles for i in range(scenes)]
    rng = np.random.default_rng(0)
    per = candidates * waypoints
    q = rng.uniform(np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi), (scenes * per, robot.n))
    ra = put_robot(robot, device)
    obs = put_obstacles(obs_sets, device)
    qd = wp.array(q.astype(np.float32), dtype=float, device=device)
    item_scene = wp.array(np.repeat(np.arange(scenes, dtype=np.int32), per), dtype=int, device=device)

    def full():
        kin = forward_kinematics_device(ra, qd, robot.ncapsule)
        world_distance_device(ra, obs, item_scene, kin, robot.ncapsule, True)
        self_distance_device(ra, kin, robot.npair, True)

    kin = forward_kinematics_device(ra, qd, robot.ncapsule)

    def world_only():
        world_distance_device(ra, obs, item_scene, kin, robot.ncapsule, True)

    def timed(fn):
        fn()
        wp.synchronize_device(device)
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            wp.synchronize_device(device)
            out.append(time.perf_counter() - t)
        return out

    times = timed(full)
    world_times = timed(world_only)
    n_obs = sum(len(o) for o in obs_sets) / scenes
    return {"device": device, "name": wp.get_device(device).name, "configs": scenes * per,
            "capsules": robot.ncapsule, "pairs": robot.npair, "mean_obstacles": n_obs,
            "median_s": float(np.median(times)), "min_s": float(np.min(times)),
            "world_grad_median_s": float(np.median(world_times)), "repeats": repeats}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--candidates", type=int, default=8)
    p.add_argument("--waypoints", type=int, default=200)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--devices", nargs="*", default=None)
    a = p.parse_args()
    wp.init()
    init_warp()   # Warp started without its no-driver notice
    devices = a.devices or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    rows = [bench(d, a.scenes, a.candidates, a.waypoints, a.repeats if d != "cpu" else max(1, a.repeats // 5))
            for d in devices]
    print(f"\n{a.scenes} scenes x {a.candidates} candidates x {a.waypoints} waypoints; FK + world distance + self "
          "distance, all with gradients")
    print("| device | name | configurations | capsules | self pairs | obstacles/scene | FK+world+self [ms] | "
          "world_distance + gradient launch [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['device']} | {r['name']} | {r['configs']} | {r['capsules']} | {r['pairs']} | "
              f"{r['mean_obstacles']:.1f} | {r['median_s'] * 1e3:.2f} | {r['world_grad_median_s'] * 1e3:.2f} |")
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "distance_throughput.json").write_text(json.dumps({"host": platform.node(), "rows": rows}, indent=2))


if __name__ == "__main__":
    sys.exit(run_script(main))
