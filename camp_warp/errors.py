"""Errors raised by camp-warp. Every one is a ``CampError``; messages say what was found and what is accepted."""


class CampError(Exception):
    """Base class of every error camp-warp raises on purpose."""


class RobotModelError(CampError):
    """The robot model cannot be used: missing file, an MJCF that MuJoCo rejects, an unsupported geom or joint."""


class JointNameError(RobotModelError):
    """A joint name that does not exist, or a joint given to both the arm and the hand group."""


class InputError(CampError, ValueError):
    """An array argument of the wrong shape, dtype, or with non-finite values."""


class TaskError(CampError):
    """An unknown task name, or a task that could not be generated."""


class DeviceError(CampError):
    """A device string that Warp does not know."""


class AssumedLimitWarning(UserWarning):
    """A limit the robot model does not give, which ``load_robot`` had to assume (``Robot.assumed_limits``)."""
