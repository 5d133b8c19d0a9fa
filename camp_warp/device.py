"""Device selection: ``None`` means CUDA when Warp sees a GPU, else the CPU; explicit names are honoured."""

from __future__ import annotations

import warp as wp

from camp_warp.errors import DeviceError

# Warp's start-up banner is noise in a library; users who want it can set wp.config.quiet back.
wp.config.quiet = True
if wp.config.log_level == wp.LOG_INFO:  # kernel-module load lines
    wp.config.log_level = wp.LOG_WARNING
_initialised = False


def init_warp() -> None:
    global _initialised
    if not _initialised:
        wp.init()
        _initialised = True


def resolve_device(device: str | None = None) -> str:
    """Returns the Warp device name to use.

    Args:
        device: ``None`` for the default (``"cuda:0"`` when a GPU is visible, else ``"cpu"``), or any name Warp
            accepts, such as ``"cpu"`` or ``"cuda:1"``.
    """
    init_warp()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    names = [str(d) for d in wp.get_devices()]
    if device == "cuda" and wp.is_cuda_available():
        return "cuda:0"
    if device not in names:
        raise DeviceError(f"unknown device {device!r}; this machine has {names}")
    return device


class LaunchCounter:
    """Counts kernel launches by stage name (the planner sets the stage), to show that launches do not grow
    with the batch."""

    def __init__(self):
        self.stage = "other"
        self.counts: dict[str, int] = {}

    def add(self, n: int = 1) -> None:
        self.counts[self.stage] = self.counts.get(self.stage, 0) + n


LAUNCHES = LaunchCounter()


def launch(kernel, record: bool = False, **kwargs):
    """``wp.launch`` that is counted in ``LAUNCHES``; with ``record``, returns the recorded ``wp.Launch`` instead
    of launching (its replays are counted by whoever replays it)."""
    if record:
        return wp.launch(kernel, record_cmd=True, **kwargs)
    LAUNCHES.add()
    wp.launch(kernel, **kwargs)
    return None
