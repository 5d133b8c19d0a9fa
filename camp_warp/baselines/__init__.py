"""The baselines of the paper's comparison (section V), on the same scenes, starts, goals and exact check as CAMP.

- ``rrt_connect``: OMPL RRT-Connect directly in the full joint space (all arm and hand joints), every robot capsule
  checked against the obstacles and the self pairs.
- ``a_then_h`` (A->H): RRT-Connect in the arm space with the start hand held fixed (the whole robot checked), then
  the hand interpolated linearly from the start hand to the goal hand along the arm path, by its arc length.
- ``p_then_a_then_h`` (P->A->H): the hand moves to a task preshape at the start arm, the arm is planned holding the
  preshape, then the hand moves to the goal hand at the goal arm.
- ``chomp``: CHOMP on the full waypoint trajectory from the straight joint-space line and a few smooth random
  perturbations of it, all scenes' candidates in the same kernel launches.
- ``astar_chomp``: A* over palm positions on a workspace grid, IK of waypoints along its path to arm anchors,
  the hand interpolated linearly, then CHOMP from that initialisation (and perturbations of it).

Every method returns one ``PlanResult`` per scene: a (T, n) float64 trajectory (T = ``PlanOptions.n_waypoints``)
whose first and last rows are the scene's start and goal; success only when ``validate_batch`` (one call for every
scene's trajectories) passes it; ``planning_time`` the solver's wall time up to that check, less the simplification
of the paths found (the paper's P.T.). A search's time limit is wall time from its start, and once
``PlanOptions.time_limit`` has passed every scene of the call fails with a "time limit" failure, as in CAMP. Random
streams depend on ``PlanOptions.seed`` and ``scene_key(scene)`` only, so a scene plans the same alone or in a batch,
and RRT-Connect searches repeat exactly when ``PlanOptions.guide_iterations`` replaces their time limits. OMPL types
stay here.
"""

from __future__ import annotations

from collections.abc import Callable

from camp_warp.baselines.astar import astar, astar_initialisation, obstacle_sdf, palm_path, plan_batch_astar_chomp
from camp_warp.baselines.chomp import (chomp_cost_slope, plan_batch_chomp, smooth_perturbations,
                                       smoothness_metric)
from camp_warp.baselines.decoupled import hand_along, plan_batch_a_then_h, plan_batch_p_then_a_then_h
from camp_warp.baselines.options import PRESHAPES, BaselineOptions
from camp_warp.baselines.rrt import plan_batch_rrt_connect, resample_polyline
from camp_warp.types import PlanResult

__all__ = ["BASELINES", "PRESHAPES", "BaselineOptions", "astar", "astar_initialisation", "chomp_cost_slope",
           "hand_along", "obstacle_sdf", "palm_path", "plan_batch_a_then_h", "plan_batch_astar_chomp",
           "plan_batch_chomp", "plan_batch_p_then_a_then_h", "plan_batch_rrt_connect", "resample_polyline",
           "smooth_perturbations", "smoothness_metric"]

BASELINES: dict[str, Callable[..., list[PlanResult]]] = {
    "rrt_connect": plan_batch_rrt_connect,
    "a_then_h": plan_batch_a_then_h,
    "p_then_a_then_h": plan_batch_p_then_a_then_h,
    "chomp": plan_batch_chomp,
    "astar_chomp": plan_batch_astar_chomp,
}
