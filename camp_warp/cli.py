"""The ``camp-warp`` command line."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _demo(args) -> int:
    import camp_warp as cw
    from camp_warp.device import resolve_device

    device = resolve_device(args.device)
    if device == "cpu":
        print("No CUDA GPU visible to Warp: running on the CPU (slower, same results).")
    t0 = time.perf_counter()
    robot = cw.load_robot()
    print(f"{robot} on device {device} (loaded in {time.perf_counter() - t0:.2f} s)")
    print("\n| task | seed | obstacles | start clearance [mm] | goal clearance [mm] | witness clearance [mm] |")
    print("|---|---|---|---|---|---|")
    for task in cw.TASKS:
        scene = cw.make_scene(task, args.seed, robot=robot)
        q = np.stack([scene.q_start, scene.q_goal, scene.witness])
        env = cw.world_distance(scene, q, device=device).min(axis=1) * 1000
        print(f"| {task} | {args.seed} | {len(scene.obstacles)} | {env[0]:.1f} | {env[1]:.1f} | {env[2]:.1f} |")

    scene = cw.make_scene(args.task, args.seed, robot=robot)
    options = cw.PlanOptions(seed=args.seed)
    print(f"\nPlanning {args.task} seed {args.seed} with CAMP (paper settings) on {device} ...")
    t0 = time.perf_counter()
    result = cw.plan(scene, options, device=device)
    wall = time.perf_counter() - t0
    print(f"success: {result.success}" + ("" if result.success else f"  ({result.failure})"))
    print(f"planning time {result.planning_time:.2f} s (wall {wall:.2f} s); stages: "
          + ", ".join(f"{k} {v:.2f} s" for k, v in result.stage_times.items()))
    print("counts: " + ", ".join(f"{k} {v}" for k, v in result.counts.items()))
    if result.success:
        rep = result.report
        print(f"exact check ({rep.backend}): {rep.n_checked} configurations, min distance to the environment "
              f"{rep.min_env_distance * 1000:.1f} mm, self {rep.min_self_distance * 1000:.1f} mm; normalised "
              f"trajectory length {cw.normalized_trajectory_length(result.trajectory):.3f}")
        np.save(args.out, result.trajectory)
        print(f"trajectory ({result.trajectory.shape[0]} x {result.trajectory.shape[1]}) saved to {args.out}")
    return 0 if result.success else 1


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="camp-warp", description="Cooperative arm-hand motion planning.")
    sub = parser.add_subparsers(dest="command")
    demo = sub.add_parser("demo", help="the six task scenes, then a CAMP plan of one of them")
    demo.add_argument("--task", default="wall_traversal", help="the task to plan (default: wall_traversal)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="camp_warp_demo_trajectory.npy", help="where to save the trajectory")
    demo.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: GPU if present)")
    args = parser.parse_args(argv)
    if args.command in (None, "demo"):
        if args.command is None:
            args = demo.parse_args([])
        try:
            return _demo(args)
        except Exception as e:  # a CampError's message is meant for the user
            from camp_warp.errors import CampError

            if isinstance(e, CampError):
                print(f"camp-warp: {e}", file=sys.stderr)
                return 2
            raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
