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
    t0 = time.perf_counter()
    robot = cw.load_robot()
    print(f"{robot} on device {device} (loaded in {time.perf_counter() - t0:.2f} s)")
    print(f"joints: {', '.join(robot.joint_names)}")
    tasks = args.task or cw.TASKS
    print(f"\n| task | seed | obstacles | start clearance [mm] | goal clearance [mm] | witness clearance [mm] | "
          f"self min at goal [mm] | make time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for task in tasks:
        t = time.perf_counter()
        scene = cw.make_scene(task, args.seed)
        dt = time.perf_counter() - t
        q = np.stack([scene.q_start, scene.q_goal, scene.witness])
        env = cw.world_distance(scene, q, device=device).min(axis=1) * 1000
        own = cw.self_distance(robot, q, device=device).min(axis=1) * 1000
        print(f"| {task} | {args.seed} | {len(scene.obstacles)} | {env[0]:.1f} | {env[1]:.1f} | {env[2]:.1f} | "
              f"{own[1]:.1f} | {dt:.1f} |")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="camp-warp", description="Cooperative arm-hand motion planning.")
    sub = parser.add_subparsers(dest="command")
    demo = sub.add_parser("demo", help="load the default robot, make the task scenes, report clearances")
    demo.add_argument("--task", action="append", help="a task (repeatable); default: all six")
    demo.add_argument("--seed", type=int, default=0)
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
