"""How long ``load_robot`` takes, and how much memory, on a real arm + hand with mesh collisions: MuJoCo Menagerie's
Kinova Gen3 (7 joints, link meshes as collision geoms) with the LEAP right hand (16 joints) on its pinch site, both
with their visual geoms stripped. Each load runs in a fresh process: first with an empty cover cache on a copy
whose collision geom sizes (and mesh vertices) are scaled by a random factor within +-1 % (so no cover fitted
earlier helps), then the same copy again, now from the cache.

python benchmarks/robot_load.py --menagerie ../shared/robots/menagerie --out benchmarks/results/robot_load_cpu
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

LOAD = r"""
import json, resource, sys, time, warnings
import mujoco, numpy as np
warnings.simplefilter("ignore")
menagerie, seed = sys.argv[1], int(sys.argv[2])
rng = np.random.default_rng(seed)

from camp_warp.robot import strip_visual_geoms

def stripped(path):
    spec = strip_visual_geoms(mujoco.MjSpec.from_file(path))
    for g in spec.geoms:            # perturbed by up to 1 %: nothing fitted to the shipped sizes applies
        g.size = np.asarray(g.size) * rng.uniform(0.99, 1.01)
    for m in spec.meshes:
        m.scale = np.asarray(m.scale) * rng.uniform(0.99, 1.01)
    return spec

arm = stripped(f"{menagerie}/kinova_gen3/gen3.xml")
hand = stripped(f"{menagerie}/leap_hand/right_hand.xml")
arm.attach(hand, prefix="hand/", site=arm.site("pinch_site"))
names = [j.name for j in arm.joints]
import camp_warp as cw
t0 = time.perf_counter()
robot = cw.load_robot(arm, arm_joints=names[:7], hand_joints=names[7:])
took = time.perf_counter() - t0
print(json.dumps({"seconds": took, "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  "capsules": int(len(robot.capsule_body)), "self_pairs": int(len(robot.self_pairs)),
                  "joints": robot.n}))
"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--menagerie", default=str(Path(__file__).resolve().parents[1] / "tests" / "data" / "menagerie"),
                   help="where kinova_gen3/ and leap_hand/ are (default: the copy the tests ship)")
    p.add_argument("--seed", type=int, default=0, help="seed of the size perturbation")
    p.add_argument("--out", default="robot_load")
    a = p.parse_args(argv)
    if not (Path(a.menagerie) / "kinova_gen3" / "gen3.xml").is_file():
        print(f"robot_load.py: no Menagerie models under {a.menagerie} (give --menagerie)", file=sys.stderr)
        return 2
    runs = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CAMP_WARP_COVER_CACHE=cache)
        for name in ("empty cache", "from the cache"):
            out = subprocess.run([sys.executable, "-c", LOAD, a.menagerie, str(a.seed)], env=env, capture_output=True,
                                 text=True, timeout=3600)
            if out.returncode:
                print(out.stderr, file=sys.stderr)
                return 1
            runs[name] = json.loads(out.stdout.strip().splitlines()[-1])
            print(name, runs[name], flush=True)
    record = {"robot": "Menagerie Kinova Gen3 + LEAP right hand (visual geoms stripped, sizes +-1 %)",
              "cpus": os.cpu_count(), "seed": a.seed, "runs": runs}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(record, indent=1))
    lines = [f"# load_robot on {record['robot']} ({record['cpus']} CPU cores)", "",
             "| load | seconds | peak RSS [GB] | capsules | self pairs |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {k} | {v['seconds']:.2f} | {v['peak_rss_gb']:.2f} | {v['capsules']} | {v['self_pairs']} |"
              for k, v in runs.items()]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
