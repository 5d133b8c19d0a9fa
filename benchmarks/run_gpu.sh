#!/usr/bin/env bash
# On a machine with a CUDA GPU: the CUDA variants of the kernel and validation tests, the kernel benchmarks, and
# the planner on every task.
# Usage: bash benchmarks/run_gpu.sh [tests|bench|plan|all] [RESULTS_DIR]
#   plan: CAMP with plan_batch on 8 seeds of each of the six tasks (Table II's CAMP rows), then Tables III and I
#         on 8 trials; every script resumes from RESULTS_DIR (default benchmarks/results/gpu) when run again.
set -uo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
results=${2:-benchmarks/results/gpu}
mkdir -p "$results"
status=0
if [[ $what == tests || $what == all ]]; then
  python3 -m pytest -q -rs tests/test_kernels.py tests/test_validation.py tests/test_optimize.py -k "cuda or warp" \
    || status=1
fi
if [[ $what == bench || $what == all ]]; then
  python3 benchmarks/distance_throughput.py --repeats 20 || status=1
  python3 benchmarks/validation_throughput.py || status=1
fi
if [[ $what == plan || $what == all ]]; then
  common=(--device cuda:0 --trials 8 --batch-size 8 --group 4)
  python3 benchmarks/table2_planners.py --methods camp "${common[@]}" --out "$results/table2_camp" || status=1
  python3 benchmarks/table3_ablation.py "${common[@]}" --out "$results/table3" || status=1
  python3 benchmarks/table1_cooperation.py "${common[@]}" --out "$results/table1" || status=1
fi
exit $status
