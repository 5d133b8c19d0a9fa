#!/usr/bin/env bash
# On a machine with a CUDA GPU: the CUDA variants of the kernel and validation tests, the kernel benchmarks, and
# the planner on every task.
# Usage: bash benchmarks/run_gpu.sh [tests|bench|plan|all|baselines|throughput|targets] [RESULTS_DIR]
#        BUDGET=SECONDS [RESULTS_DIR=DIR] bash benchmarks/run_gpu.sh cells CELL...
#   plan: CAMP with plan_batch on TRIALS seeds (default 20) of each of the six tasks in batches of BATCH (default
#         20), Table II's CAMP rows, summarised per task by camp_tasks.py; then Tables III and I, which take their
#         CAMP rows from that log; every script resumes from RESULTS_DIR (default benchmarks/results/gpu_CARD,
#         CARD from nvidia-smi, e.g. gpu_h200: the logs record the card, and a log resumes only on its own).
#   baselines: Table II's other planners on the same trials; RRT-Connect one scene per call, so that a trial's
#         16 instances have the 16 cores to themselves and a failure takes its 50 s time limit, as in the paper
#         (in a batch of 20 they would share the cores and the batch would take 20 x 50 s).
#   throughput: plan_batch on 1, 10 and 100 scenes of each task (plans per second, stage times).
#   targets: benchmarks/batch_targets.py (single-plan latency, one-at-a-time plans, the mixed batch and a batch of
#         SCENES (default 100) per task, valid plans/s with the exact check; TIME_LIMIT per call, default 120 s).
#   cells CELL...: single cells, in order, for a run with a wall-time window of BUDGET seconds (default 3600):
#         a cell starts only if its first batch (start-up included) fits what is left of the window, and is
#         stopped (SIGINT) at its end; every script saves after each batch, so a later call resumes where this one
#         stopped, planning the stopped batch again whole. CELL is one of
#           table1:TASKS:METHODS  table2:TASKS:METHODS  camp:TASKS  retimed:TASKS  table3:METHODS
#           throughput:SIZES:TASKS
#         (TASKS, METHODS and SIZES comma separated: one process plans them all, so its start-up is paid once;
#         RRT-Connect's first batch is one scene, of at most its 50 s; retimed plans CAMP again into
#         table2_camp_retimed, beside the recorded rows; throughput runs with time_limit=1200 so that a batch of
#         100 is not cut by the default 300 s).
set -uo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
card=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1 | grep -oiE 'h100|h200|a100|l40s?' \
  | head -1 | tr '[:upper:]' '[:lower:]')
if [[ $what == cells ]]; then                # cells take the results folder from RESULTS_DIR
  shift
  results=${RESULTS_DIR:-benchmarks/results/gpu_${card:-other}}
else
  results=${2:-benchmarks/results/gpu_${card:-other}}
fi
mkdir -p "$results"
status=0
if [[ $what == tests || $what == all ]]; then
  python3 -m pytest -q -rs tests/test_kernels.py tests/test_validation.py tests/test_optimize.py tests/test_checkers.py \
    tests/test_hand_rrt.py -k "cuda or warp" \
    || status=1
fi
if [[ $what == bench || $what == all ]]; then
  python3 benchmarks/distance_throughput.py --repeats 20 || status=1
  python3 benchmarks/validation_throughput.py --out "$results/validation_throughput" || status=1
fi
all_tasks="wall_traversal multi_sphere_avoidance narrow_passage_traversal ball_in_box_pregrasp display_button_press
  cabinet_cylinder_pregrasp"
common=(--device "${DEVICE:-cuda:0}" --trials "${TRIALS:-20}" --batch-size "${BATCH:-20}" --group 10)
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
  python3 benchmarks/throughput.py --device cuda:0 --set time_limit=1200 --sizes ${SIZES:-1 10 100} \
    --out "$results/throughput" || status=1
fi
if [[ $what == targets ]]; then
  python3 benchmarks/batch_targets.py --device cuda:0 --scenes ${SCENES:-100} --time-limit ${TIME_LIMIT:-120} \
    --out "$results/batch_targets" || status=1
fi
if [[ $what == cells ]]; then
  t0=$SECONDS
  budget=${BUDGET:-3600}
  b=benchmarks
  for cell in "$@"; do
    IFS=: read -r kind a1 a2 <<<"$cell"
    reuse=()                                # CAMP's rows of Tables I and II, where this card has them (by now)
    [[ -f $results/table2_camp.json ]] && reuse=(--reuse "$results/table2_camp.json")
    case $kind in
      table1) est=$([[ ,$a2, == *,p_then_a_then_h,* ]] && echo 240 || echo 60)
              cmd=($b/table1_cooperation.py "${common[@]}" --tasks ${a1//,/ } --methods ${a2//,/ } "${reuse[@]}"
                   --out "$results/table1") ;;
      table2) est=$([[ ${a2%%,*} == rrt_connect ]] && echo 120 || echo 150)   # the first method's first batch
              cmd=($b/table2_planners.py "${common[@]}" --tasks ${a1//,/ } --methods ${a2//,/ } --method-batch-size
                   rrt_connect=1 "${reuse[@]}" --out "$results/table2") ;;
      camp|retimed) est=120; log=table2_camp$([[ $kind == retimed ]] && echo _retimed)
                    cmd=($b/table2_planners.py "${common[@]}" --tasks ${a1//,/ } --methods camp
                         --out "$results/$log") ;;
      table3) est=150; cmd=($b/table3_ablation.py "${common[@]}" --methods ${a1//,/ } "${reuse[@]}"
                            --out "$results/table3") ;;
      throughput) est=$([[ ,$a1, == *,100,* ]] && echo 300 || echo 90)
                  cmd=($b/throughput.py --device "${DEVICE:-cuda:0}" --set time_limit=1200 --sizes ${a1//,/ } --tasks ${a2//,/ }
                       --out "$results/throughput") ;;
      *) echo "run_gpu.sh cells: unknown cell $cell" >&2; status=1; continue ;;
    esac
    used=$(( SECONDS - t0 )); left=$(( budget - used ))
    if (( est > left )); then
      echo "== $cell: not started (${used} s used, about ${est} s needed, ${left} s left)"; continue
    fi
    echo "== $cell (${used} s used)"
    [[ $kind == throughput ]] || cmd+=(--no-plot)
    timeout -s INT "$left" python3 "${cmd[@]}" --quiet 2>&1 | grep -vE '^$|leaked|nanobind|skipped remainder' | tail -"${TAIL:-20}"
    rc=${PIPESTATUS[0]}
    echo "== $cell: exit $rc after $(( SECONDS - t0 - used )) s"
    (( rc == 0 )) || status=1
  done
fi
exit $status
