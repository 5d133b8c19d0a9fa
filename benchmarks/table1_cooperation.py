"""Table I of the paper: the necessity of arm-hand cooperation.

A->H (the arm planned with the start hand, then the hand interpolated), P->A->H (a task preshape held during the
arm plan) and CAMP on the four constrained tasks, S.R. beside the paper's.

python benchmarks/table1_cooperation.py --trials 20 --device cuda:0
"""

import sys

from camp_warp.cli import run_script
from camp_warp.scenes.tasks import CONSTRAINED_TASKS

import tables

PAPER = {
    ("narrow_passage_traversal", "a_then_h"): {"sr": 37}, ("narrow_passage_traversal", "p_then_a_then_h"): {"sr": 85},
    ("narrow_passage_traversal", "camp"): {"sr": 93},
    ("ball_in_box_pregrasp", "a_then_h"): {"sr": 4}, ("ball_in_box_pregrasp", "p_then_a_then_h"): {"sr": 89},
    ("ball_in_box_pregrasp", "camp"): {"sr": 92},
    ("display_button_press", "a_then_h"): {"sr": 16}, ("display_button_press", "p_then_a_then_h"): {"sr": 59},
    ("display_button_press", "camp"): {"sr": 94},
    ("cabinet_cylinder_pregrasp", "a_then_h"): {"sr": 1}, ("cabinet_cylinder_pregrasp", "p_then_a_then_h"): {"sr": 6},
    ("cabinet_cylinder_pregrasp", "camp"): {"sr": 84},
}

NOTES = [
    "The paper gives only S.R. for this table (100 trials per cell).",
    "A->H holds the start hand during the arm search and P->A->H the task's preshape "
    "(camp_warp.baselines.PRESHAPES); both then move the hand linearly to the goal hand along the arm path.",
    "P->A->H's preshape for the display button is the pointing hand, which is also that task's goal hand, where the "
    "paper holds an open hand: at the goal arm the open hand sits 27-30 mm inside our bezel (seeds 0-2), so with it "
    "P->A->H would fail by construction.",
]


def main(argv=None):
    return tables.main("table1_cooperation", __doc__, "Table I: necessity of arm-hand cooperation",
                       CONSTRAINED_TASKS, ("a_then_h", "p_then_a_then_h", "camp"), PAPER, NOTES, argv=argv)


if __name__ == "__main__":
    sys.exit(run_script(main))
