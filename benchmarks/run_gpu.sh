#!/usr/bin/env bash
# On a machine with a CUDA GPU: the CUDA variants of the kernel and validation tests, then the benchmarks.
# Usage: bash benchmarks/run_gpu.sh [tests|bench|all]
set -uo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
status=0
if [[ $what == tests || $what == all ]]; then
  python3 -m pytest -q -rs tests/test_kernels.py tests/test_validation.py -k "cuda or warp" || status=1
fi
if [[ $what == bench || $what == all ]]; then
  python3 benchmarks/distance_throughput.py --repeats 20 || status=1
  python3 benchmarks/validation_throughput.py || status=1
fi
exit $status
