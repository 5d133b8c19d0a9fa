"""Device selection: ``None`` means CUDA when Warp sees a GPU, else the CPU; explicit names are honoured."""

from __future__ import annotations

import warp as wp

from camp_warp.errors import DeviceError

# Warp's start-up banner is noise in a library; users who want it can set wp.config.quiet back.
wp.config.quiet = True
if wp.config.log_level == wp.LOG_INFO:  # kernel-module load lines
    wp.config.log_level = wp.LOG_WARNING
_initialised = False


def _portable_cpu_flags() -> None:
    """Warp compiles CPU kernels for the host (``-march=native``): float results could then differ between two
    x86-64 machines (an AVX-512 one, an AVX2 one). Where the host has the x86-64-v3 features (AVX2, FMA), kernels
    are compiled for that level instead, so that the CPU device gives the same results on every such machine."""
    import platform

    flags = wp.config.cpu_compiler_flags
    if not flags or "-march=native" not in flags or platform.machine().lower() not in ("x86_64", "amd64"):
        return
    try:
        with open("/proc/cpuinfo") as f:
            have = set(next(line for line in f if line.startswith("flags")).split(":", 1)[1].split())
    except (OSError, StopIteration):
        return
    if {"avx2", "fma", "bmi1", "bmi2", "movbe", "f16c", "lzcnt" if "lzcnt" in have else "abm"} <= have:
        wp.config.cpu_compiler_flags = flags.replace("-march=native", "-target-cpu x86-64-v3")


_portable_cpu_flags()


NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"   # Warp's notice on a machine without a GPU driver
_no_driver = False


def init_warp() -> None:
    """Starts Warp once. On a machine without a GPU driver, Warp's native library prints a CUDA warning at start-up
    on every command; that one line is dropped (a device error names the missing driver instead) and anything else
    it prints is passed on."""
    global _initialised, _no_driver
    if _initialised:
        return
    import os
    import sys
    import tempfile

    try:
        if sys.stderr is not None:
            sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):        # no stderr to redirect: start Warp as it is
        wp.init()
        _initialised = True
        return
    with tempfile.TemporaryFile() as caught:
        try:
            os.dup2(caught.fileno(), 2)
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        text = caught.read().decode(errors="replace")
    _initialised = True
    kept = [line for line in text.splitlines(keepends=True) if NO_DRIVER not in line]
    _no_driver = len(kept) < len(text.splitlines())
    if kept and sys.stderr is not None:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()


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
        why = " (Warp found no NVIDIA CUDA driver on this machine)" if _no_driver and device.startswith("cuda") else ""
        raise DeviceError(f"unknown device {device!r}; this machine has {names}{why}")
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


class Replay:
    """A recorded launch (``wp.launch(..., record_cmd=True)``) replayed many times.

    On Warp's CPU device a replay through ``wp.Launch.launch`` rebuilds the kernel's argument structure from its
    parameters on every call, which costs more than a small kernel itself (measured: about 15 of a state check's
    30 us). Here the structure is built once and the compiled function called with it directly; the launch's
    bounds are read at each call, so ``set_dim`` still applies. Where this Warp keeps no such structure (another
    version, a CUDA device), replays go through ``Launch.launch``.
    """

    def __init__(self, cmd):
        self.cmd = cmd
        self._forward = self._args = None
        self._bounds: dict = {}
        if not cmd.device.is_cpu or cmd.block_dim > 1 or cmd.adjoint:
            return
        try:
            import ctypes

            fields = [(arg.label, type(p)) for arg, p in zip(cmd.kernel.adj.args, cmd.params[1:], strict=True)]
            args = type("ArgsStruct", (ctypes.Structure,), {"_fields_": fields})()
            for (name, _), p in zip(fields, cmd.params[1:]):
                setattr(args, name, p)
            self._args, self._byref = args, ctypes.byref
            self._forward = cmd.hooks.forward
        except (AttributeError, KeyError, TypeError, ValueError):   # internals of another Warp: the public path
            self._forward = self._args = None

    def set_dim(self, dim) -> None:
        """The launch's bounds for ``dim``; on the CPU path those of each dim seen are kept and put back (Warp's
        ``set_dim`` rebuilds and re-validates them, about 13 us, and the searches alternate one-state and
        one-edge checks)."""
        if self._forward is None:
            self.cmd.set_dim(dim)
            return
        bounds = self._bounds.get(dim)
        if bounds is None:
            self.cmd.set_dim(dim)
            self._bounds[dim] = self.cmd.bounds
        else:
            self.cmd.bounds = self.cmd.params[0] = bounds

    def __call__(self) -> None:
        if self._forward is None:
            self.cmd.launch()
        else:
            self._forward(self._byref(self.cmd.params[0]), self._byref(self._args))
