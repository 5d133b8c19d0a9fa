"""camp-warp: cooperative arm-hand motion planning (CAMP) as a GPU-parallel batched planner on NVIDIA Warp."""

from camp_warp.errors import (AssumedLimitWarning, CampError, DeviceError, InputError, JointNameError, RobotModelError,
                              TaskError)
from camp_warp.collision import forward_kinematics, self_distance, site_positions, world_distance
from camp_warp.robot import load_robot
from camp_warp.scenes.tasks import TASKS, make_scene, make_scenes
from camp_warp.api import normalized_trajectory_length, plan, plan_batch, warm_up
from camp_warp.baselines import BaselineOptions
from camp_warp.types import Obstacle, PlanOptions, PlanResult, Robot, Scene, ValidationOptions, ValidationReport
from camp_warp.validation import validate, validate_batch
from camp_warp.export import Trajectory, load_trajectory, save_trajectory
from camp_warp.timing import TimedTrajectory, load_joint_trajectory, save_joint_trajectory, time_parameterize
from camp_warp.obstacles import convex_parts
from camp_warp.scene_file import load_scene, save_scene
from camp_warp.render import gl_backend, plot_traces, render_animation, render_frames

__all__ = [
    "AssumedLimitWarning",
    "BaselineOptions",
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
    "TimedTrajectory",
    "Trajectory",
    "ValidationOptions",
    "ValidationReport",
    "convex_parts",
    "forward_kinematics",
    "gl_backend",
    "load_joint_trajectory",
    "load_robot",
    "load_scene",
    "load_trajectory",
    "make_scene",
    "make_scenes",
    "normalized_trajectory_length",
    "plan",
    "plan_batch",
    "plot_traces",
    "render_animation",
    "render_frames",
    "save_joint_trajectory",
    "save_scene",
    "save_trajectory",
    "self_distance",
    "site_positions",
    "time_parameterize",
    "validate",
    "validate_batch",
    "warm_up",
    "world_distance",
]
