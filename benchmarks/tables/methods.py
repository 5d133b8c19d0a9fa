"""The rows and columns of the tables: the planners (``Method``, ``METHODS``) and the tasks' printed names."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    """A row of a table: a planner of ``camp_warp`` and the ``PlanOptions`` fields it changes."""

    name: str                                   # the key of the trial records
    label: str                                  # as the paper prints it
    method: str                                 # the ``method`` of ``camp_warp.plan_batch``
    overrides: tuple[tuple[str, object], ...] = ()


METHODS = {m.name: m for m in (
    Method("rrt_connect", "RRT-Connect", "rrt_connect"),
    Method("a_then_h", "A->H", "a_then_h"),
    Method("p_then_a_then_h", "P->A->H", "p_then_a_then_h"),
    Method("chomp", "CHOMP", "chomp"),
    Method("astar_chomp", "A*+CHOMP", "astar_chomp"),
    Method("camp", "CAMP", "camp"),
    Method("camp_fixed_arm", "CAMP, fixed arm (no relaxation)", "camp", (("arm_relaxation", False),)),
    Method("camp_joint", "CAMP, joint-space optimisation", "camp", (("representation", "joint"),)),
    Method("camp_fine_only", "CAMP, fine stage only", "camp", (("optimization", "fine_only"),)),
)}
# Methods whose P.T. has no GPU stage: OMPL searches on the host's CPU cores, then host-side resampling. A table
# may show their cells from a log of another machine (``--host-rows``), naming that machine.
HOST_ONLY = ("rrt_connect", "a_then_h", "p_then_a_then_h")

TASK_LABELS = {
    "wall_traversal": "Wall Traversal",
    "multi_sphere_avoidance": "Multi-Sphere Avoidance",
    "narrow_passage_traversal": "Narrow Passage Traversal",
    "ball_in_box_pregrasp": "Ball-in-Box Pregrasp",
    "display_button_press": "Display Button Press",
    "cabinet_cylinder_pregrasp": "Cabinet Cylinder Pregrasp",
}
