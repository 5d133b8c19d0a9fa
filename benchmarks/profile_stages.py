"""Where a batch's time goes: ``plan_batch`` of N scenes of one task under cProfile, after a warm-up batch.

Prints the stage times, the functions with the most own time and the most cumulative time, and the exact check's
configuration count; with --out, writes them to OUT.txt.

python benchmarks/profile_stages.py --task ball_in_box_pregrasp --scenes 100 --device cuda:0 --out /tmp/prof
"""

from __future__ import annotations

import argparse
import cProfile
import io
import logging
import pstats
import time

import numpy as np

import camp_warp as cw
from camp_warp.settings import replace_from_strings


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="ball_in_box_pregrasp", choices=cw.TASKS)
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=1000)
    p.add_argument("--device", default=None)
    p.add_argument("--top", type=int, default=45)
    p.add_argument("--time-limit", type=float, default=1200.0, help="PlanOptions.time_limit [s]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a PlanOptions field")
    p.add_argument("--log", action="store_true", help="the planner's log on stderr, with time stamps")
    p.add_argument("--kernels", action="store_true",
                   help="on CUDA: the device's own time per kernel and per copy (Warp's timing API), summed by name")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    options = replace_from_strings(cw.PlanOptions(time_limit=a.time_limit), a.set)
    if a.log:
        logging.basicConfig(format="%(relativeCreated)9.0f ms %(message)s")
        logging.getLogger("camp_warp").setLevel(logging.DEBUG)
    robot = cw.load_robot()
    cw.warm_up(a.device, options, n_scenes=a.scenes)
    warm = [cw.make_scene(a.task, seed=a.first_seed + 10_000 + i, robot=robot) for i in range(2)]
    cw.plan_batch(warm, options, device=a.device)            # compiles what the first plan compiles
    scenes = cw.make_scenes(a.task, range(a.first_seed, a.first_seed + a.scenes), robot=robot)
    import warp as wp

    timing = a.kernels and wp.get_device(a.device).is_cuda
    if timing:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    results = cw.plan_batch(scenes, options, device=a.device)
    prof.disable()
    wall = time.perf_counter() - t0
    activity = wp.timing_end() if timing else []
    failures = sorted({r.failure for r in results if not r.success})
    lines = [f"{a.task}: {a.scenes} scenes, {sum(r.success for r in results)} valid, wall {wall:.2f} s "
             f"({sum(r.success for r in results) / wall:.2f} valid plans/s)",
             "stages: " + ", ".join(f"{k} {v:.2f}" for k, v in results[0].stage_times.items()),
             *(f"failure: {f}" for f in failures[:10])]
    # The exact check's work: configurations per trajectory, and plain MuJoCo's rate on one core.
    from camp_warp.robot import qpos_from_q
    from camp_warp.validation import _contacts_cpu, densify, validation_model

    vopts = cw.ValidationOptions()
    done = [(sc, r) for sc, r in zip(scenes, results) if r.success][:10]
    if done:
        counts, t_cpu = [], 0.0
        for sc, r in done:
            configs, _ = densify(sc.robot, r.trajectory, vopts.max_step)
            vm = validation_model(sc, vopts.margin)
            t = time.perf_counter()
            _contacts_cpu(vm, qpos_from_q(sc.robot, configs))
            t_cpu += time.perf_counter() - t
            counts.append(len(configs))
        lines.append(f"exact check: {np.mean(counts):.0f} configurations per trajectory (min {min(counts)}, max "
                     f"{max(counts)}); plain MuJoCo {sum(counts) / t_cpu:.0f} configurations/s on one core")
    if activity:
        total: dict[str, list] = {}
        for r in activity:
            entry = total.setdefault(r.name, [0, 0.0])
            entry[0] += 1
            entry[1] += r.elapsed
        busy = sum(v[1] for v in total.values())
        lines.append(f"device activity: {len(activity)} items, {busy:.0f} ms busy of {1000 * wall:.0f} ms wall")
        lines += [f"  {ms:9.1f} ms {n:7d} x  {name}" for name, (n, ms) in
                  sorted(total.items(), key=lambda kv: -kv[1][1])[:30]]
    for key in ("tottime", "cumulative"):
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats(key).print_stats(a.top)
        lines.append(s.getvalue())
    text = "\n".join(lines)
    print(text)
    if a.out:
        with open(a.out + ".txt", "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
