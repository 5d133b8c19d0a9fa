"""The growth of a batch's cost with its size, as a figure: valid plans per second and seconds per stage against
the number of scenes, from the ``growth`` record of ``batch_targets.py --sizes ...``.

python benchmarks/plot_growth.py benchmarks/results/gpu_h100/batch_targets.json --out benchmarks/results/gpu_h100/growth.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

STAGES = (("guides", "arm guides"), ("hand_search", "hand search"), ("arm_relaxation", "arm relaxation"),
          (("encode", "coarse", "fine"), "optimiser"), ("validation", "exact check"))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("record", help="a batch_targets JSON with a growth record")
    p.add_argument("--out", default=None, help="the figure (PNG); default: beside the record, growth.png")
    a = p.parse_args(argv)
    record = json.loads(Path(a.record).read_text())
    growth = record.get("growth") or {}
    if not growth:
        raise SystemExit(f"{a.record} has no growth record: run batch_targets.py with --sizes")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = sorted(int(n) for n in growth)
    rows = [growth[str(n)] for n in sizes]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot(sizes, [r["valid_per_s"] for r in rows], "o-")
    left.set(xscale="log", xlabel="scenes in the batch", ylabel="valid plans / s (exact check included)",
             title="throughput")
    for key, label in STAGES:
        keys = key if isinstance(key, tuple) else (key,)
        right.plot(sizes, [sum(r["stages"].get(k, 0.0) for k in keys) for r in rows], "o-", label=label)
    right.plot(sizes, [r["wall"] for r in rows], "k--", label="wall")
    right.set(xscale="log", yscale="log", xlabel="scenes in the batch", ylabel="seconds",
              title="time per stage (summed over the batch's chunks)")
    right.legend(fontsize=8)
    fig.suptitle(f"mixed batches of the six tasks, {record['card']}, {record['cpus']} CPU cores", fontsize=10)
    fig.tight_layout()
    out = Path(a.out) if a.out else Path(a.record).with_name("growth.png")
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main()
