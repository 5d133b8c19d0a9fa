"""What a plan will need, estimated from the robot and the options before any work starts, and refused when it cannot
fit: the message names the options that drive the largest need, the estimate and the memory available.

The estimates count the arrays each stage allocates at their largest (the hand search's node pools full, every
candidate kept), so they are upper bounds of what the stages hold at once, not of what a plan usually touches; a
plan is refused only where even one stage's arrays exceed what the device has. ``CAMP_WARP_MEMORY`` (bytes, e.g.
``8e9``) sets the memory a plan may use in place of what the device reports.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass

from camp_warp.errors import InputError
from camp_warp.types import PlanOptions, Robot, Scene

F32, F64 = 4, 8
NODES_PER_LAYER = 160   # the hand search's node pool per guide and layer (camp.hand_rrt.MAX_NODES_PER_LAYER)


class BudgetError(InputError):
    """A plan whose arrays cannot fit in the memory of its device."""


@dataclass(frozen=True)
class Need:
    """The bytes one stage's arrays take, and how (the options and counts that make it up, for the message)."""

    stage: str
    bytes: int
    how: str


def available_memory(device: str) -> int:
    """Bytes a plan may use on ``device``: ``CAMP_WARP_MEMORY`` if set, else the CUDA device's free memory or, on
    the CPU, the memory the operating system reports available."""
    override = os.environ.get("CAMP_WARP_MEMORY")
    if override:
        try:
            return int(float(override))
        except ValueError:
            raise InputError(f"CAMP_WARP_MEMORY must be a number of bytes, e.g. 8e9; got {override!r}") from None
    if device.startswith("cuda"):
        import warp as wp

        return int(wp.get_device(device).free_memory)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 62   # unknown: nothing is refused


def _size(n: int) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} B"


def plan_needs(robot: Robot, options: PlanOptions, n_scenes: int, method: str, scene: Scene) -> list[Need]:
    """The largest arrays of each stage of a plan of ``n_scenes`` scenes like ``scene``."""
    n, na = robot.n, robot.n_arm
    nslot = robot.ncapsule + robot.npair
    # Per configuration measured on the device: its kinematics (body poses, capsule ends, joint frames) and the
    # distances of every capsule and self pair; the hand search's push also holds their gradient rows.
    per_config = F32 * (n + 7 * len(robot.body_names) + 6 * robot.ncapsule + 6 * n + 2 * nslot)
    per_sample = per_config + F32 * nslot * n
    searches = n_scenes * options.n_guides
    # Each search's job carries its scene to a worker: what the parent holds while the jobs are queued.
    try:
        job = len(pickle.dumps(scene)) + 256
    except (pickle.PicklingError, TypeError, AttributeError):   # a scene.info that cannot travel: the guides say so
        job = 256
    needs = [Need("arm guides", searches * job,
                  f"{n_scenes} scenes x n_guides={options.n_guides} searches x {_size(job)} a job (its scene)")]
    if method == "camp":
        layers = searches * options.n_layers
        needs += [
            Need("layering", layers * F64 * (na + n),
                 f"{n_scenes} scenes x n_guides={options.n_guides} x n_layers={options.n_layers} layers of "
                 f"{na + n} values"),
            # A layer step's samples: the two pushes kept (interior and end layers), three free tests' kinematics,
            # and the drawn, bounded and midpoint rows with the two configurations checked.
            Need("hand search", searches * (2 * options.n_layers * NODES_PER_LAYER * F64 * (n + 1)
                                            + options.hand_samples * (2 * per_sample + 3 * per_config + 6 * F64 * n)),
                 f"{n_scenes} scenes x n_guides={options.n_guides} guides, each with two trees of n_layers="
                 f"{options.n_layers} x {NODES_PER_LAYER} nodes and hand_samples={options.hand_samples} samples "
                 f"a sweep ({_size(per_sample)} a sample)"),
            Need("arm relaxation", searches * options.relaxation_samples * per_sample,
                 f"{n_scenes} scenes x n_guides={options.n_guides} guides, each window's relaxation_samples="
                 f"{options.relaxation_samples} samples in one stage ({_size(per_sample)} a sample)"),
            Need("optimisation", n_scenes * options.max_candidates * options.n_waypoints
                 * (per_config + F32 * (3 * n + 14 * nslot)),
                 f"{n_scenes} scenes x max_candidates={options.max_candidates} x n_waypoints={options.n_waypoints} "
                 f"waypoints ({_size(per_config + F32 * (3 * n + 14 * nslot))} a waypoint)"),
        ]
    else:
        needs.append(Need("trajectories", n_scenes * options.n_guides * options.n_waypoints * (per_config + F64 * n),
                          f"{n_scenes} scenes x n_guides={options.n_guides} x n_waypoints={options.n_waypoints} "
                          f"waypoints ({_size(per_config + F64 * n)} a waypoint)"))
    return needs


def check_plan(scenes: list[Scene], options: PlanOptions, method: str, device: str, share: int = 1) -> None:
    """Refuses a plan whose largest stage cannot fit in ``device``'s memory, before any work starts; ``share``:
    the plans that run on the device at once (shards of one call), which share its memory."""
    if not scenes:   # the planner's own checks name an empty batch
        return
    needs = plan_needs(scenes[0].robot, options, len(scenes), method, scenes[0])
    worst = max(needs, key=lambda nd: nd.bytes)
    have = available_memory(device) // share
    if worst.bytes > have:
        where = f"{device} (shared by {share} shards)" if share > 1 else device
        raise BudgetError(f"this plan cannot fit on {where}: its {worst.stage} would hold {_size(worst.bytes)} "
                          f"({worst.how}), and {where} has {_size(have)} available. Lower the options named, or plan "
                          f"fewer scenes per call")


def check_self_pairs(ncapsule: int, pairs: int, samples: int, device: str = "cpu", at_once: int | None = None
                     ) -> None:
    """Refuses a robot whose self-pair search (its ``pairs`` candidate capsule pairs in ``samples`` sampled
    configurations, ``at_once`` of them at a time (default all), in float64 on the host) cannot fit in memory."""
    # the segment-segment distance's temporaries, per pair and sample measured at once
    need = pairs * min(samples, at_once or samples) * F64 * 12
    have = available_memory(device)
    if need > have:
        raise BudgetError(f"the robot has {ncapsule} collision capsules: finding its self pairs measures {pairs} "
                          f"capsule pairs on different links in {samples} sampled configurations, {_size(need)}, and "
                          f"{_size(have)} are available. Merge or drop collision geoms (contype = conaffinity = 0 on "
                          f"visual ones)")
