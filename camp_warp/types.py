"""The data camp-warp passes around. Every array field gives its shape."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any

import mujoco
import numpy as np

from camp_warp import checks
from camp_warp.errors import InputError
from camp_warp.obstacles import OBSTACLE_TYPES, Obstacle, spec_with_obstacles  # noqa: F401

GEOM_CAPSULE_SOURCES = ("capsule", "sphere", "cylinder", "box", "mesh")


@dataclass(frozen=True, eq=False)
class Robot:
    """An arm + hand: joint groups, limits, its MuJoCo model and its capsule collision model.

    The configuration vector ``q`` holds the ``n_arm`` arm joints followed by the ``n_hand`` hand joints, in the
    order of ``joint_names``. Joints of the model that are in neither group are held at their reference position.
    """

    model: mujoco.MjModel = field(repr=False)
    joint_names: tuple[str, ...]
    n_arm: int
    n_hand: int
    lower: np.ndarray            # (n,) joint lower limits [rad or m]
    upper: np.ndarray            # (n,) joint upper limits
    velocity_limit: np.ndarray   # (n,) [rad/s or m/s]
    joint_ids: np.ndarray        # (n,) MuJoCo joint id of each q entry
    qpos_adr: np.ndarray         # (n,) address of each q entry in MuJoCo's qpos
    # Kinematic tree of the robot's bodies (MuJoCo body ids; body 0 is the world).
    body_names: tuple[str, ...]  # (nbody,) names of all model bodies
    body_dofs: np.ndarray        # (nbody, n) bool: q entry k moves body b
    # Capsule collision model, in body frames.
    capsule_body: np.ndarray     # (ncapsule,) body id
    capsule_geom: np.ndarray     # (ncapsule,) MuJoCo geom id the capsule covers
    capsule_p0: np.ndarray       # (ncapsule, 3) first endpoint in the body frame
    capsule_p1: np.ndarray       # (ncapsule, 3) second endpoint
    capsule_radius: np.ndarray   # (ncapsule,)
    geom_volume_ratio: dict[str, float]   # covered geom name -> volume(capsule union) / volume(geom)
    self_pairs: np.ndarray       # (npair, 2) capsule indices checked for self-collision
    sites: dict[str, tuple[int, np.ndarray]]  # name -> (body id, position (3,) in the body frame)
    fingertip_sites: tuple[str, ...]
    palm_site: str
    # Moving links without collision geoms, accepted through load_robot(unchecked_links=...): nothing checks them.
    unchecked_links: tuple[str, ...] = ()
    # Limits the model does not give and load_robot assumed, one line each ("joint 'j1': range -2pi..2pi ...").
    assumed_limits: tuple[str, ...] = ()
    # (n,) [rad/s^2 or m/s^2] for time_parameterize: load_robot's acceleration_limit= or the model's
    # camp_acceleration_limit numeric; None where neither gives them (nothing is assumed).
    acceleration_limit: np.ndarray | None = None
    # Link pairs load_robot(exclude_pairs=...) took out of the self pairs: neither the planner nor the exact check
    # tests them.
    excluded_pairs: tuple[tuple[str, str], ...] = ()
    padding: float = 0.0          # [m] load_robot(padding=...): added to every capsule's radius
    source: str = "default"
    mjcf: str = field(default="", repr=False)   # the robot's MJCF, for writing scenes
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.n_arm + self.n_hand

    @property
    def ncapsule(self) -> int:
        return len(self.capsule_radius)

    @property
    def npair(self) -> int:
        return len(self.self_pairs)

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        return self.joint_names[: self.n_arm]

    @property
    def hand_joint_names(self) -> tuple[str, ...]:
        return self.joint_names[self.n_arm:]

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_cache"] = {}   # device arrays do not travel to other processes
        return state

    def capsule_name(self, i: int) -> str:
        return f"{self.model.geom(int(self.capsule_geom[i])).name or 'geom%d' % self.capsule_geom[i]}[{i}]"

    def __repr__(self) -> str:
        bare = f", links not checked: {list(self.unchecked_links)}" if self.unchecked_links else ""
        return (f"Robot({self.source}: {self.n_arm} arm + {self.n_hand} hand joints, {self.ncapsule} capsules, "
                f"{self.npair} self pairs{bare})")


@dataclass(frozen=True, eq=False)
class Scene:
    """A planning problem: a robot, obstacles, a start and a goal for all joints, and the task's witness."""

    task: str
    seed: int
    robot: Robot = field(repr=False)
    obstacles: tuple[Obstacle, ...]
    q_start: np.ndarray   # (n,)
    q_goal: np.ndarray    # (n,)
    witness: np.ndarray   # (n,) a collision-free configuration at the task's key place
    info: dict[str, Any] = field(default_factory=dict)
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_cache"] = {}
        return state

    def spec(self) -> mujoco.MjSpec:
        """Robot + obstacles as one ``mujoco.MjSpec``: the robot's MJCF with every obstacle a static collidable geom
        of the world body (what validation and rendering load)."""
        if not self.robot.mjcf:
            raise InputError("this robot was loaded from an MjModel, which keeps no MJCF; load it from a file or "
                             "MjSpec")
        return spec_with_obstacles(self.robot.mjcf, self.obstacles)

    def to_mjcf(self) -> str:
        """Robot + obstacles as one MJCF string (joint names exactly ``robot.joint_names``)."""
        return self.spec().to_xml()

    def obstacle_hash(self) -> str:
        """sha256 (hex) of every obstacle's type, name, pose and size, rounded to 1e-9 m: equal hashes, equal
        obstacles. Benchmark logs keep it per trial, so a trial planned on an older version of a scene is told
        apart from one planned on the current one."""
        import hashlib

        h = hashlib.sha256()
        for o in self.obstacles:
            h.update(f"{o.type}|{o.name}|".encode())
            for a in (o.pos, o.quat, o.size):
                h.update(np.round(np.asarray(a, float), 9).tobytes())
            if o.vertices is not None:
                h.update(np.round(o.vertices, 9).tobytes() + np.asarray(o.faces, np.int64).tobytes())
        return h.hexdigest()

    def __repr__(self) -> str:
        return f"Scene({self.task!r}, seed={self.seed}, {len(self.obstacles)} obstacles)"


@checks.named_fields
@dataclass(frozen=True)
class ValidationOptions:
    """How ``validate`` checks a trajectory."""

    max_step: float = 0.002        # [m] no robot point moves more than this between checked configurations
    clearance: float = 0.0         # [m] required distance; a distance <= clearance is a collision
    margin: float = 0.02           # [m] geom margin: distances up to this are measured exactly
    # [s] trajectory duration for the velocity check, over uniformly spaced waypoints; None: a Trajectory's own time
    # stamps (as load_trajectory returns it), and no velocity check for a plain array
    duration: float | None = None
    goal_tolerance: float = 1e-3   # [rad or m] start and end must equal the scene's within this
    max_configurations: int = 2_000_000  # densification refuses to produce more than this per call
    # "mujoco": plain MuJoCo, over the worker processes when their pool is running (every plan_batch starts it);
    # "mujoco_warp": MuJoCo-Warp on the device (on "cpu", on Warp's CPU device); "auto": the faster of the two on
    # the device, as measured (benchmarks/NOTES.md)
    backend: str = "auto"

    def __post_init__(self):
        checks.fields(self, {
            "backend": partial(checks.choice, choices=VALIDATION_BACKENDS),
            "max_step": partial(checks.real, strict=True), "clearance": checks.real,
            "margin": partial(checks.real, strict=True), "duration": partial(checks.real, strict=True, none_ok=True),
            "goal_tolerance": checks.real, "max_configurations": partial(checks.integer, low=1)})
        if self.margin <= self.clearance:
            raise InputError(f"ValidationOptions: margin ({self.margin}) must exceed the required clearance "
                             f"({self.clearance})")


VALIDATION_BACKENDS = ("auto", "mujoco", "mujoco_warp")


@dataclass(frozen=True)
class ValidationReport:
    """The exact check of one trajectory (MuJoCo collision on every densified configuration).

    A trajectory with a step longer than its joint's whole range, or faster than its velocity limit, is invalid
    whatever it touches: it is not densified, its collision fields are None and ``collision_unchecked`` says why.
    """

    env_collision_free: bool | None   # None: not checked (see collision_unchecked)
    self_collision_free: bool | None
    collision_free: bool | None
    min_distance: float            # [m] smallest of min_env_distance and min_self_distance (NaN: not checked)
    min_env_distance: float        # [m] robot to environment; equals ``margin`` when nothing came that close
    min_self_distance: float       # [m] over the robot's self pairs; likewise bounded by ``margin``
    first_bad_index: int | None    # index of the first colliding configuration in the densified sequence
    first_bad_waypoint: int | None  # the waypoint that starts the segment holding it
    first_bad_geoms: tuple[str, str] | None
    within_limits: bool            # joint limits, and velocity limits when a duration or time stamps are given
    joint_limits_ok: bool
    velocity_ok: bool | None       # None when neither a duration nor time stamps were given
    reaches_goal: bool             # starts at q_start and ends at q_goal
    n_checked: int                 # configurations checked
    backend: str                   # "mujoco" (CPU) or "mujoco_warp"
    limit_violation: str | None = None      # the first joint or velocity limit broken, in words
    collision_unchecked: str | None = None  # why the collision check did not run (None: it ran)
    # Links of the robot that nothing checks (accepted with load_robot(unchecked_links=...)): a verdict of
    # collision_free says nothing of them.
    unchecked_links: tuple[str, ...] = ()

    @property
    def success(self) -> bool:
        return bool(self.collision_free and self.within_limits and self.reaches_goal)


@checks.named_fields
@dataclass(frozen=True)
class PlanOptions:
    """CAMP's settings; defaults are the paper's (section V) where it gives them.

    Cost weights are ours (the paper gives no values); their rationale is in ``docs`` of each field below.
    """

    # Arm guides (OMPL RRT-Connect in the arm space, fingers removed).
    n_guides: int = 16                 # parallel RRT-Connect instances
    guide_time_limit: float = 10.0     # [s] per instance
    guide_iterations: int | None = None  # if set, stop each search after this many planner iterations (tests)
    guide_range: float = 0.3           # [rad] RRT-Connect step
    guide_resolution: float = 0.02     # [rad] edge-check resolution
    # [m] arm-and-palm clearance the widest guide keeps. Instance g of n keeps guide_margin * (n-1-g) / (n-1)
    # (and never more than 0.8 x the start's or goal's own clearance): wide guides leave the hand room where there
    # is room, the tightest ones still thread a passage narrower than the margin (narrow passage: 4-8 mm of play).
    guide_margin: float = 0.005
    guide_processes: int | None = None  # worker processes (None: min(n_guides, CPU count))
    # Stop a scene's remaining searches once this many of its n_guides have found a path (None: each runs to its
    # own limit). A batch-level rule: one hopeless search no longer holds the batch for guide_time_limit. Which
    # searches finish first depends on timing, so results then do too (off in the reproducibility tests).
    guide_enough: int | None = None
    # [planner iterations] per search besides guide_time_limit, whichever ends first (None: the time limit alone,
    # as in the paper). Counted, not timed, so a search ends at the same point on any machine and under any load: a
    # scene's result stays its own, and a hopeless search costs the iterations, not the seconds (10,000 are 1.4 s on
    # a 2-core CPU, 1.6-2.2 s a worker on the H100's host, where 10 s are 45,000-62,000). Not in the paper; chosen by
    # measurement (benchmarks/NOTES.md, "the guides' budget"): on seeds 0-99 of every task the searches that need
    # more than 10,000 iterations are 0-18 of 1,600, no scene loses all its guides, and planning the only scenes
    # that can change under both settings gave the same successes and mean N.T.L. +0.8 % on cabinet (0 elsewhere).
    # Ignored with guide_iterations.
    guide_budget: int | None = 10_000
    # A search first checks the straight edge between its two ends (the far ends of the straight retreats) at its
    # margin; where that edge is free it is the guide, and OMPL does not run. Not in the paper. Where the edge is
    # free, RRT-Connect's path simplifies to that same edge in almost every search (benchmarks/NOTES.md, "straight
    # guides"), so the guides are the same at a fraction of the checks.
    guide_direct: bool = True
    # Scouts: a scene's guide_scouts searches of the smallest margins (the widest free space) run first, and its
    # other searches only where one of them found a path, so that a scene without an arm path costs guide_scouts
    # searches, not n_guides (0: every search runs). Not in the paper. With the 10,000-iteration budget, no scene of
    # seeds 0-99 of any task has both scouts fail and another search succeed (one cabinet scene has that with one
    # scout; benchmarks/NOTES.md, "scouts"), so the guides are the same.
    guide_scouts: int = 2
    # Layered Hand-RRT.
    n_layers: int = 20                 # L
    hand_step: float = 0.3             # [rad] largest hand-joint change between adjacent layers
    hand_samples: int = 64             # samples per guide, per layer and per growth sweep
    hand_rounds: int = 20              # growth sweeps (each tree, every layer) before giving up on a guide
    # Straighten the hand along each complete candidate where that stays free (hand_search.shortcut_hands); not
    # in the paper, whose optimisation starts from the search's path as it is.
    hand_shortcut: bool = True
    # Local arm relaxation.
    arm_relaxation: bool = True
    arm_offset_bound: float = 0.1      # b_a [rad]
    relaxation_samples: int = 256      # joint (hand, arm offset) samples per blocked window
    # VMP.
    representation: str = "vmp"       # "vmp" | "joint"
    n_waypoints: int = 200             # T
    arm_basis: int = 30                # K_a
    hand_basis: int = 20               # K_h
    encode_weight_reg: float = 1e-6    # lambda_w in eq. (9)
    encode_smooth_reg: float = 1e-3    # lambda_c in eq. (9)
    # Optimisation.
    optimization: str = "coarse_to_fine"  # "coarse_to_fine" | "fine_only"
    max_candidates: int = 8            # candidates per scene into the coarse stage
    coarse_iterations: int = 100       # K_c
    fine_candidates: int = 3           # N_f
    fine_iterations: int = 200         # K_f
    learning_rate: float = 0.01        # Adam step on the weights [rad]
    collision_margin: float = 0.01     # [m] soft collision penalty starts below this distance
    collision_weight: float = 1000.0   # lambda_col: dominates so that collisions are removed first
    quality_weight_coarse: float = 1.0  # lambda_qual, coarse
    quality_weight_fine: float = 3.0   # lambda_qual, fine (more quality weight, as in the paper)
    arm_anchor_coarse: float = 10.0    # J_dev arm weight, coarse: strong, hand-dominant corrections
    arm_anchor_fine: float = 1.0       # J_dev arm weight, fine: weaker
    hand_anchor: float = 0.5           # J_dev hand weight, both stages
    limit_weight: float = 1000.0       # penalty on joint and velocity limit violations
    # Whole plan.
    duration: float = 10.0             # [s] trajectory duration, for the velocity limits
    clearance: float = 0.0             # [m] required clearance in the exact check
    time_limit: float = 300.0          # [s] for the whole plan_batch call (all its scenes): every arm-guide
    #                                    search ends at it, the hand search and the arm relaxation (between
    #                                    rounds), the optimiser (every 25 iterations) and the exact check (every
    #                                    2048 configurations) stop, and it is checked between stages; once it has
    #                                    passed, every scene of the call fails with a "time limit" failure
    seed: int = 0
    # Scenes per chunk of a batch (None: chunks of at most CHUNK_SCENES = 32, as equal as can be; a batch of up to 32
    # scenes is one chunk). While the device runs one chunk's later stages, the worker processes search the next
    # chunk's arm guides. Speed only: a scene's result does not depend on its chunk (nor on its batch-mates).
    chunk_scenes: int | None = None

    def __post_init__(self):
        count, positive = partial(checks.integer, low=1), partial(checks.real, strict=True)
        checks.fields(self, {
            **dict.fromkeys(("n_guides", "hand_samples", "hand_rounds", "relaxation_samples",
                             "arm_basis", "hand_basis", "max_candidates", "fine_candidates"), count),
            **dict.fromkeys(("n_waypoints", "n_layers"), partial(checks.integer, low=2)),
            **dict.fromkeys(("coarse_iterations", "fine_iterations", "seed"), checks.integer),
            "guide_scouts": partial(checks.integer, low=0),
            **dict.fromkeys(("guide_iterations", "guide_processes", "guide_enough", "guide_budget", "chunk_scenes"),
                            partial(checks.integer, low=1, none_ok=True)),
            **dict.fromkeys(("guide_time_limit", "guide_range", "guide_resolution", "hand_step", "learning_rate",
                             "duration"), positive),
            "time_limit": partial(checks.real, strict=True, infinite_ok=True),
            **dict.fromkeys(("guide_margin", "arm_offset_bound", "encode_weight_reg", "encode_smooth_reg",
                             "collision_margin", "collision_weight", "quality_weight_coarse", "quality_weight_fine",
                             "arm_anchor_coarse", "arm_anchor_fine", "hand_anchor", "limit_weight", "clearance"),
                            checks.real),
            **dict.fromkeys(("hand_shortcut", "arm_relaxation", "guide_direct"), checks.flag),
            "representation": partial(checks.choice, choices=("vmp", "joint")),
            "optimization": partial(checks.choice, choices=("coarse_to_fine", "fine_only"))})
        if self.fine_candidates > self.max_candidates:
            raise InputError(f"PlanOptions.fine_candidates ({self.fine_candidates}) is the number of the "
                             f"max_candidates ({self.max_candidates}) per scene kept for the fine stage, so it "
                             f"cannot exceed it")
        # The exact check that ends a plan measures distances up to ValidationOptions' margin.
        if self.clearance >= ValidationOptions.margin:
            raise InputError(f"PlanOptions.clearance must be below the exact check's margin "
                             f"({ValidationOptions.margin} m), got {self.clearance}")


def check_basis(options: "PlanOptions") -> None:
    """CAMP's VMP basis fits the interior waypoints: a basis function vanishes at both ends, so the T - 2 interior
    waypoints are all a weight can move. (The baselines fit no basis, so PlanOptions itself accepts any sizes.)"""
    if options.representation != "vmp":
        return
    for name in ("arm_basis", "hand_basis"):
        if getattr(options, name) > options.n_waypoints - 2:
            raise InputError(f"PlanOptions.{name} ({getattr(options, name)}) is more basis functions than the "
                             f"{options.n_waypoints - 2} interior waypoints of n_waypoints={options.n_waypoints} can "
                             f"tell apart: lower it or raise n_waypoints")


@dataclass(eq=False)   # holds arrays: == is identity (compare fields, e.g. the trajectories, to compare results)
class PlanResult:
    """The outcome of planning one scene."""

    success: bool
    trajectory: np.ndarray | None      # (T, n) float64, validated; None on failure
    planning_time: float               # [s] solver time, the paper's P.T. (no path simplification, validation or I/O)
    stage_times: dict[str, float]
    failure: str | None                # which stage failed, or None
    counts: dict[str, int] = field(default_factory=dict)
    report: ValidationReport | None = None
    launches: dict[str, int] = field(default_factory=dict)   # kernel launches per stage, for the whole batch
    device: str = ""                   # the Warp device that planned it
    # [s] the duration the trajectory was checked for (PlanOptions.duration): save_trajectory times it over this
    duration: float | None = None

    @property
    def n_valid_initial(self) -> int:
        return self.counts.get("n_valid_initial", 0)
