"""Table II of the paper: CAMP against other motion planners on the six tasks.

Full-space RRT-Connect (parallel instances, first solution wins), CHOMP (several initialisations in one batch),
A*+CHOMP and CAMP; S.R. and P.T. beside the paper's (10 batches of 100 trials there).

python benchmarks/table2_planners.py --trials 20 --device cuda:0
"""

import sys

import camp_warp as cw
from camp_warp.cli import run_script

import tables


def _paper():
    rows = {  # method -> per task in TASKS order: (S.R. mean, std, P.T. mean, std); P.T. None where no success
        "rrt_connect": [(94.0, 2.0, 2.41, 0.28), (66.3, 5.57, 8.09, 0.42), (3.0, 2.24, 36.82, 0.63),
                        (0.0, 0.0, None, None), (1.5, 1.2, 49.37, 0.18), (0.0, 0.0, None, None)],
        "chomp": [(63.0, 1.83, 13.5, 1.47), (72.0, 1.41, 22.6, 3.68), (38.2, 2.06, 41.6, 3.88),
                  (39.5, 1.0, 73.6, 5.17), (23.5, 0.58, 83.7, 1.11), (18.3, 2.87, 79.9, 3.63)],
        "astar_chomp": [(84.5, 3.03, 13.4, 1.36), (71.5, 3.7, 22.3, 3.65), (71.5, 3.7, 53.8, 5.32),
                        (50.4, 0.5, 60.55, 18.91), (45.7, 1.71, 79.23, 13.77), (18.8, 2.06, 98.4, 8.43)],
        "camp": [(98.5, 1.33, 3.4, 1.13), (91.3, 1.51, 4.7, 1.47), (92.5, 2.11, 30.1, 1.2),
                 (92.0, 2.09, 32.4, 1.2), (94.4, 2.49, 35.6, 1.47), (84.2, 1.3, 42.6, 2.08)],
    }
    out = {}
    for method, values in rows.items():
        for task, (sr, sr_std, pt, pt_std) in zip(cw.TASKS, values):
            out[(task, method)] = {"sr": sr, "sr_std": sr_std, **({} if pt is None else {"pt": pt, "pt_std": pt_std})}
    return out


PAPER = _paper()

NOTES = [
    "QRRT* (the paper's second row: 96.7, 70.4, 14.6, 12.1, 23.0 and 8.1 % S.R.) is not run: OMPL's Python "
    "bindings do not expose it, and a stand-in would not be the planner the paper measured.",
    "P.T. is the solver's wall time (no setup, path simplification, validation or I/O), mean over all trials, "
    "failures included.",
]


def main(argv=None):
    return tables.main("table2_planners", __doc__, "Table II: comparison of motion planners", cw.TASKS,
                       ("rrt_connect", "chomp", "astar_chomp", "camp"), PAPER, NOTES, argv=argv)


if __name__ == "__main__":
    sys.exit(run_script(main))
