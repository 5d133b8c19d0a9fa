#!/usr/bin/env bash
# On a machine with a CUDA GPU: the CUDA variants of the kernel and validation tests, the kernel benchmarks, and
# the planner on every task.
# Usage: bash benchmarks/run_gpu.sh [tests|bench|plan|all] [RESULTS_DIR]
#   plan: CAMP with plan_batch on TRIALS seeds (default 20) of each of the six tasks in batches of BATCH (default
#         20), Table II's CAMP rows, summarised per task by camp_tasks.py; then Tables III and I, which take their
#         CAMP rows from that log; every script resumes from RESULTS_DIR (default benchmarks/results/gpu_CARD,
#         CARD from nvidia-smi, e.g. gpu_h200: the logs record the card, and a log resumes only on its own).
#   baselines: Table II's other planners on the same trials; RRT-Connect one scene per call, so that a trial's
#         16 instances have the 16 cores to themselves and a failure takes its 50 s time limit, as in the paper
#         (in a batch of 20 they would share the cores and the batch would take 20 x 50 s).
#   throughput: plan_batch on 1, 10 and 100 scenes of each task (plans per second, stage times).
set -uo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
card=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1 | grep -oiE 'h100|h200|a100|l40s?' \
  | head -1 | tr '[:upper:]' '[:lower:]')
results=${2:-benchmarks/results/gpu_${card:-other}}
mkdir -p "$results"
status=0
if [[ $what == tests || $what == all ]]; then
  python3 -m pytest -q -rs tests/test_kernels.py tests/test_validation.py tests/test_optimize.py -k "cuda or warp" \
    || status=1
fi
if [[ $what == bench || $what == all ]]; then
  python3 benchmarks/distance_throughput.py --repeats 20 || status=1
  python3 benchmarks/validation_throughput.py --out "$results/validation_throughput" || status=1
fi
all_tasks="wall_traversal multi_sphere_avoidance narrow_passage_traversal ball_in_box_pregrasp display_button_press
  cabinet_cylinder_pregrasp"
common=(--device cuda:0 --trials "${TRIALS:-20}" --batch-size "${BATCH:-20}" --group 10)
if [[ $what == plan || $what == all ]]; then
  python3 benchmarks/table2_planners.py --methods camp --tasks ${TASKS:-$all_tasks} "${common[@]}" \
    --out "$results/table2_camp" || status=1
  python3 benchmarks/camp_tasks.py --from-log "$results/table2_camp.json" --out "$results/camp_tasks" || status=1
  python3 benchmarks/table3_ablation.py "${common[@]}" --reuse "$results/table2_camp.json" --out "$results/table3" \
    || status=1
  python3 benchmarks/table1_cooperation.py "${common[@]}" --reuse "$results/table2_camp.json" \
    --out "$results/table1" || status=1
fi
if [[ $what == baselines ]]; then
  python3 benchmarks/table2_planners.py "${common[@]}" --method-batch-size rrt_connect=1 \
    --reuse "$results/table2_camp.json" --out "$results/table2" || status=1
fi
if [[ $what == throughput ]]; then
  python3 benchmarks/throughput.py --device cuda:0 --sizes ${SIZES:-1 10 100} --out "$results/throughput" || status=1
fi
exit $status
