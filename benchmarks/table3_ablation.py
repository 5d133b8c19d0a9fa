"""Table III of the paper: the ablation of CAMP on ball-in-box pregrasp.

CAMP without arm relaxation (fixed arm guides), with joint-space instead of VMP optimisation, with the fine stage
only, and in full; S.R., P.T., N.T.L. and the trials with at most two valid initial candidates (complete
arm-hand candidates from the 16 guides, before the cut to PlanOptions.max_candidates; the paper's trials made
eight initialisation attempts).

python benchmarks/table3_ablation.py --trials 20 --device cuda:0
"""

import sys

from camp_warp.cli import run_script

import tables

TASK = "ball_in_box_pregrasp"
PAPER = {
    (TASK, "camp_fixed_arm"): {"sr": 74, "pt": 32.68, "ntl": 1.614, "low_initial": "12 / 100"},
    (TASK, "camp_joint"): {"sr": 79, "pt": 84.97, "ntl": 2.260},
    (TASK, "camp_fine_only"): {"sr": 81, "pt": 25.15, "ntl": 1.679},
    (TASK, "camp"): {"sr": 92, "pt": 32.45, "ntl": 1.598, "low_initial": "≥ 2 in all"},
}

NOTES = [
    "The paper reports the count of trials with at most two valid initial candidates only for the fixed-arm "
    "variant (12 of 100, one of which succeeded); of CAMP it says that every trial produced at least two, which "
    "leaves open how many produced exactly two. Trials stopped by the time limit during the arm guides or the "
    "hand search are not counted: their count was cut short (one stopped later, in the optimisation, counts).",
    "Each variant changes one PlanOptions field: arm_relaxation=False, representation='joint', "
    "optimization='fine_only'.",
]


def main(argv=None):
    return tables.main("table3_ablation", __doc__, "Table III: ablation of CAMP", (TASK,),
                       ("camp_fixed_arm", "camp_joint", "camp_fine_only", "camp"), PAPER, NOTES,
                       low_initial=True, argv=argv)


if __name__ == "__main__":
    sys.exit(run_script(main))
