"""How far each robot's capsule covers reach beyond their geoms (``camp_warp.tightness.cover_tightness``, MuJoCo's
``mj_geomDistance`` from samples of each cover's surface to its geom), per geom, against the bound max(3 mm, 10 % of
the geom's smallest extent): the default robot, and MuJoCo Menagerie's Kinova Gen3 + LEAP hand (mesh collision
geoms, assembled by ``camp_warp.assemble`` on the bracelet link).

python benchmarks/cover_tightness.py --out benchmarks/results/cover_tightness_cpu
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import camp_warp as cw
from camp_warp.assemble import assemble
from camp_warp.tightness import cover_tightness


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--menagerie", default=str(Path(__file__).resolve().parents[1] / "tests" / "data" / "menagerie"),
                   help="where kinova_gen3/ and leap_hand/ are (default: the copy the tests ship)")
    p.add_argument("--samples", type=int, default=4000, help="surface samples per cover")
    p.add_argument("--out", default="cover_tightness")
    a = p.parse_args(argv)
    robots = {"default": cw.load_robot()}
    menagerie = Path(a.menagerie)
    if (menagerie / "kinova_gen3" / "gen3.xml").is_file():
        spec = assemble(menagerie / "kinova_gen3" / "gen3.xml", menagerie / "leap_hand" / "right_hand.xml",
                        mount="bracelet_link", pos=(0.0, 0.0, -0.06))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # its assumed limits do not touch the covers
            robots["menagerie_gen3_leap"] = cw.load_robot(spec)
    record, lines = {}, []
    for name, robot in robots.items():
        rows = cover_tightness(robot, samples=a.samples)
        record[name] = [{"geom": r.geom, "capsules": r.capsules, "overshoot_m": r.overshoot, "bound_m": r.bound,
                         "within": r.within} for r in rows]
        within = sum(r.within for r in rows)
        lines += [f"## {name}: {within} of {len(rows)} covered geoms within the bound", "",
                  "| geom | capsules | overshoot [mm] | bound [mm] | within |", "| --- | --- | --- | --- | --- |"]
        lines += [f"| {r.geom} | {r.capsules} | {1000 * r.overshoot:.1f} | {1000 * r.bound:.1f} | "
                  f"{'yes' if r.within else 'no'} |" for r in sorted(rows, key=lambda r: r.bound - r.overshoot)]
        lines.append("")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"samples": a.samples, "robots": record}, indent=1))
    out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(line for line in lines if line.startswith("##")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
