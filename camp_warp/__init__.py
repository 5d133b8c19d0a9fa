"""camp-warp: cooperative arm-hand motion planning (CAMP) as a GPU-parallel batched planner on NVIDIA Warp."""

from camp_warp.errors import CampError, DeviceError, InputError, JointNameError, RobotModelError, TaskError
from camp_warp.robot import load_robot
from camp_warp.types import Obstacle, Robot, Scene

__all__ = [
    "CampError",
    "DeviceError",
    "InputError",
    "JointNameError",
    "Obstacle",
    "Robot",
    "RobotModelError",
    "Scene",
    "TaskError",
    "load_robot",
]
