"""camp-warp: cooperative arm-hand motion planning (CAMP) as a GPU-parallel batched planner on NVIDIA Warp."""

from camp_warp.errors import CampError, DeviceError, InputError, JointNameError, RobotModelError, TaskError
from camp_warp.collision import forward_kinematics, self_distance, site_positions, world_distance
from camp_warp.robot import load_robot
from camp_warp.scenes.tasks import TASKS, make_scene
from camp_warp.planner import normalized_trajectory_length, plan, plan_batch
from camp_warp.types import Obstacle, PlanOptions, PlanResult, Robot, Scene, ValidationOptions, ValidationReport
from camp_warp.validation import validate, validate_batch

__all__ = [
    "CampError",
    "DeviceError",
    "InputError",
    "JointNameError",
    "Obstacle",
    "PlanOptions",
    "PlanResult",
    "Robot",
    "RobotModelError",
    "Scene",
    "TASKS",
    "TaskError",
    "ValidationOptions",
    "ValidationReport",
    "forward_kinematics",
    "load_robot",
    "make_scene",
    "normalized_trajectory_length",
    "plan",
    "plan_batch",
    "self_distance",
    "site_positions",
    "validate",
    "validate_batch",
    "world_distance",
]
