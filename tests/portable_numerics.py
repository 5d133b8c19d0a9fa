"""The same arithmetic on every x86-64 machine with AVX2, for bit-for-bit comparisons (test_behaviour and its
recorder): NumPy's AVX-512 code paths and OpenBLAS's per-processor kernels are set to the AVX2 ones. It must run
before NumPy loads (worker processes inherit the environment); Warp compiles CPU kernels for x86-64-v3 on its own
(camp_warp.device)."""

import os
import sys


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx2 " in f" {line.split(':', 1)[1]} " for line in f)
    except OSError:
        return False


def apply() -> bool:
    """Sets the environment; False where NumPy is already loaded (too late) or the processor lacks AVX2."""
    if "numpy" in sys.modules or not _has_avx2():
        return False
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR")
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")
    return True
