"""The baselines' own settings, and what every baseline shares: input checks, the exact check of its
trajectories and the reason of a failure.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from camp_warp import checks
from camp_warp.errors import InputError
from camp_warp.scenes.tasks import POSTURES
from camp_warp.inputs import check_inputs
from camp_warp.types import PlanOptions, PlanResult, Scene, ValidationOptions
from camp_warp.validation import validate_batch


# Task -> POSTURES name of the P->A->H preshape. The paper's choices for the four constrained tasks are an open hand
# for the narrow passage and the display button and a compact hand for the ball in the box and the cabinet. This
# project's display bezel admits only the pointing hand: at the goal arm the "open" posture sits 27-30 mm inside the
# bezel (seeds 0-2), so the button task holds "point". The slot of the narrow passage is sized to the flat hand, the
# open hand with its fingers straight: in the slot it leaves 8-9.5 mm (seeds 0-2), where the grasp-open posture
# "open" (thumb spread) leaves 4-5 mm, so the passage holds "flat". The two unconstrained tasks take the posture
# with the most room at their witness over seeds 0-2: "flat" for the wall opening (33 mm; "compact" collides
# there), "compact" between the spheres (16 mm; "flat" collides).
PRESHAPES = (
    ("wall_traversal", "flat"),
    ("multi_sphere_avoidance", "compact"),
    ("narrow_passage_traversal", "flat"),
    ("ball_in_box_pregrasp", "compact"),
    ("display_button_press", "point"),
    ("cabinet_cylinder_pregrasp", "compact"),
)


@checks.named_fields
@dataclass(frozen=True)
class BaselineOptions:
    """Settings of the baselines that ``PlanOptions`` does not hold.

    From ``PlanOptions`` the baselines take ``n_guides`` (parallel RRT-Connect instances per search),
    ``guide_processes`` (worker processes; 1 plans in this process), ``guide_iterations`` (when set, every search
    stops after that many planner iterations instead of its time limit: reproducible runs), ``guide_time_limit``
    and ``guide_range`` (the arm searches of A->H and P->A->H, as CAMP's guides), ``n_waypoints`` (T),
    ``duration``, ``clearance``, ``time_limit`` and ``seed``.
    """

    # RRT-Connect.
    rrt_time_limit: float = 50.0       # [s] per full-space instance (the paper's failures end near 50 s)
    rrt_range: float = 1.0             # [rad] full-space RRT-Connect step (Euclidean over all joints)
    arm_time_limit: float | None = None  # [s] per arm instance of A->H and P->A->H; None: guide_time_limit
    arm_range: float | None = None     # [rad] arm RRT-Connect step; None: guide_range
    edge_step: float = 0.004           # [m] no robot point moves more than this between checked configurations
    check_margin: float = 0.002        # [m] capsule clearance of every checked configuration, beyond ``clearance``
    simplify: bool = True              # OMPL vertex reduction (fixed step counts, so repeatable) of found paths
    preshapes: tuple[tuple[str, str], ...] = PRESHAPES   # task -> POSTURES name, for P->A->H
    default_preshape: str = "compact"  # tasks not in ``preshapes``: the smallest hand envelope
    # CHOMP (Zucker et al. 2013), on the waypoints of the full joint trajectory. Step, smoothness and trust region
    # were measured on seeds 0-2 of the six tasks (T = 100, the straight line alone): (2, 0.02, 0.05) solved 10 of
    # 18, (10, 0.005, 0.1) and (10, 0, 0.1) 12 each; the default keeps the small pull towards the smoothest path.
    chomp_candidates: int = 8          # trajectories per scene: the initialisation and perturbations of it
    chomp_iterations: int = 300        # largest number of covariant steps
    chomp_step: float = 10.0           # 1/eta: covariant step on the obstacle gradient
    chomp_smoothness: float = 0.005    # lambda/eta: share of the deviation from the smoothest path removed per step
    chomp_max_step: float = 0.1        # [rad] largest joint change of one step (a trust region)
    chomp_epsilon: float = 0.03        # [m] epsilon: the obstacle cost is zero beyond this capsule distance
    chomp_self_epsilon: float = 0.001  # [m] the same band for self pairs (adjacent fingers sit 1 mm apart)
    chomp_self_weight: float = 1.0     # weight of the self-pair cost (a time integral) against the obstacle cost
    chomp_perturbation: float = 0.15   # [rad] standard deviation at the middle waypoint of the smooth perturbations
    chomp_clear_margin: float = 0.003  # [m] a candidate is done when waypoints and midpoints keep this clearance
    chomp_check_every: int = 5         # steps between the done checks
    # A* over palm positions.
    astar_cell: float = 0.025          # [m] grid cell
    astar_radius: float = 0.05         # [m] a cell is blocked where this sphere around the palm meets an obstacle
    astar_padding: float = 0.25        # [m] the grid spans the start and goal palm positions plus this
    astar_anchors: int = 12            # IK waypoints along the A* path
    ik_iterations: int = 100
    ik_tolerance: float = 0.01         # [m] largest palm position error of an anchor that is kept
    ik_orientation_weight: float = 0.3  # weight of the two palm frame points against the palm position
    ik_damping: float = 0.05           # Levenberg damping: keeps each anchor near the previous one's joints

    def __post_init__(self):
        positive = partial(checks.real, strict=True)
        checks.fields(self, {
            **dict.fromkeys(("rrt_time_limit", "rrt_range", "edge_step", "chomp_step", "chomp_max_step",
                             "chomp_epsilon", "chomp_self_epsilon", "astar_cell", "ik_tolerance", "ik_damping"),
                            positive),
            **dict.fromkeys(("arm_time_limit", "arm_range"), partial(checks.real, strict=True, none_ok=True)),
            **dict.fromkeys(("chomp_candidates", "chomp_check_every"), partial(checks.integer, low=1)),
            **dict.fromkeys(("chomp_iterations", "astar_anchors", "ik_iterations"), checks.integer),
            **dict.fromkeys(("check_margin", "chomp_clear_margin", "chomp_perturbation", "chomp_self_weight",
                             "astar_radius", "astar_padding", "ik_orientation_weight", "chomp_smoothness"),
                            checks.real),
            "simplify": checks.flag})
        if not self.chomp_smoothness < 1:
            raise InputError(f"BaselineOptions.chomp_smoothness must be in [0, 1), got {self.chomp_smoothness!r}")
        pairs = self.preshapes.items() if isinstance(self.preshapes, dict) else self.preshapes
        try:
            pairs = tuple((task, posture) for task, posture in pairs)
        except (TypeError, ValueError):
            pairs = None
        if pairs is None or not all(isinstance(x, str) for pair in pairs for x in pair):
            raise InputError(f"BaselineOptions.preshapes maps task names to posture names, as a dict or (task, "
                             f"posture) pairs; got {self.preshapes!r}")
        object.__setattr__(self, "preshapes", pairs)
        unknown = sorted(({p for _, p in self.preshapes} | {self.default_preshape}) - set(POSTURES))
        if unknown:
            raise InputError(f"unknown preshape postures {unknown}; the postures are {sorted(POSTURES)}")

    def preshape(self, task: str) -> str:
        return dict(self.preshapes).get(task, self.default_preshape)


def prepare(scenes: Sequence[Scene], options: PlanOptions | None, baseline: BaselineOptions | None):
    """The scenes as a list and the settings, checked as CAMP checks them."""
    options = checks.settings("options", options, PlanOptions)
    baseline = checks.settings("baseline", baseline, BaselineOptions)
    scenes = list(scenes)
    check_inputs(scenes, options)
    return scenes, options, baseline


def validate_paths(items: list[tuple[Scene, np.ndarray]], options: PlanOptions, device: str):
    for s, q in items:
        q[0], q[-1] = s.q_start, s.q_goal
    vopts = ValidationOptions(clearance=options.clearance, duration=options.duration)
    return validate_batch(items, vopts, device=device) if items else []


def failure_reason(report, phases: Callable[[int], str] | None = None) -> str:
    if report.collision_free is not False and not report.within_limits:
        return f"limits violated ({report.limit_violation})"
    where = f" at waypoint {report.first_bad_waypoint}"
    if phases is not None and report.first_bad_waypoint is not None:
        where += f" ({phases(report.first_bad_waypoint)})"
    return f"collision {report.first_bad_geoms}{where}"


def out_of_time(scenes, options: PlanOptions, t_start: float, stage: str, untimed: float = 0.0
                 ) -> list[PlanResult] | None:
    """Failures for every scene once ``options.time_limit`` has passed since ``t_start``, as CAMP's; ``untimed``
    seconds (path simplification) are left out of their P.T."""
    wall = time.perf_counter() - t_start
    if wall <= options.time_limit:
        return None
    why = f"time limit: {options.time_limit:g} s passed during {stage} ({wall:.1f} s)"
    return [PlanResult(False, None, wall - untimed, {}, why, {}) for _ in scenes]
