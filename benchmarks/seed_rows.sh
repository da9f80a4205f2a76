#!/usr/bin/env bash
# The learned rows of one training of the recipe (rebuild_push_stack.sh --seed N) on the push_cpu
# suite, as issue 7's seed rows were run: planner stream 2, tasks in chunks, the rows of a chunk
# one after the other, so that at any stop the finished rows cover the same tasks and pair task
# by task. Resumable: evaluate skips finished tasks, so rerun the same command after a stop.
#   bash benchmarks/seed_rows.sh --seed N [--tasks A:B] [--chunk K] [--jobs J] [--archive FILE.json]
#                                [--dry_run] [SET ...]        # default sets: main yaw
# Sets:
#   main  ground_truth_registration, registration, predictor_propagation with the registration
#         search of overlays/search_both.yaml  -> outputs/benchmark/push_cpu_seedN
#   yaw   registration with search_both + search_both_yaw + search_both_yaw_window
#                                              -> outputs/benchmark/push_cpu_seedN_yaw
# The predictor is outputs/seedN/dna_finetune/checkpoints/last.ckpt (seed 0: the configs' own
# outputs/dna_finetune); the registration network is push_cpu.yaml's (shared by the seeds).
# --archive FILE.json: once every chunk is done, keep the rows in git with archive_rows.py, labelled
# gt_seedN, registration_seedN, propagation_seedN and registration_yaw_seedN.
# Times on the 2-core CPU (benchmarks/planning_results.md, sessions 39-44): a 50-task row takes
# 35-60 min with --jobs 2, the yaw row about 112 min. Nothing else should run beside it.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}" WANDB_MODE="${WANDB_MODE:-offline}"
seed="" tasks=0:50 chunk=5 jobs=2 archive="" dry_run=0
need() { if [ $# -lt 2 ] || [[ $2 == --* ]]; then echo "$1 needs a value" >&2; exit 2; fi; }
while [ $# -gt 0 ]; do
    case $1 in
        --seed) need "$@"; seed=$2; shift 2 ;;
        --tasks) need "$@"; tasks=$2; shift 2 ;;
        --chunk) need "$@"; chunk=$2; shift 2 ;;
        --jobs) need "$@"; jobs=$2; shift 2 ;;
        --archive) need "$@"; archive=$2; shift 2 ;;
        --dry_run) dry_run=1; shift ;;
        --*) echo "unknown option '$1'; expected --seed, --tasks, --chunk, --jobs, --archive or --dry_run" >&2; exit 2 ;;
        *) break ;;
    esac
done
if ! [[ $seed =~ ^[0-9]+$ ]]; then echo "--seed needs a non-negative integer (the training to evaluate), got '$seed'" >&2; exit 2; fi
seed=$((10#$seed))  # as rebuild_push_stack.sh names its folders: --seed 03 is outputs/seed3
if ! [[ $tasks =~ ^([0-9]+):([0-9]+)$ ]] || [ "${BASH_REMATCH[1]}" -ge "${BASH_REMATCH[2]}" ]; then
    echo "--tasks needs A:B with A < B (task indices), got '$tasks'" >&2; exit 2
fi
first=$((10#${BASH_REMATCH[1]})) end=$((10#${BASH_REMATCH[2]}))
if ! [[ $chunk =~ ^[1-9][0-9]*$ ]]; then echo "--chunk needs a whole number of tasks >= 1, got '$chunk'" >&2; exit 2; fi
if ! [[ $jobs =~ ^[1-9][0-9]*$ ]]; then echo "--jobs needs a whole number of workers >= 1, got '$jobs'" >&2; exit 2; fi
if [ -n "$archive" ]; then
    if [[ $archive != *.json ]]; then echo "--archive needs a .json file, got '$archive'" >&2; exit 2; fi
    # archive_rows.py keeps an existing archive: say so now, not after hours of rows
    if [ -e "$archive" ]; then echo "--archive $archive exists (archives are not replaced): name another file" >&2; exit 2; fi
fi
sets=("$@")
[ ${#sets[@]} -eq 0 ] && sets=(main yaw)
seen=" "
for s in "${sets[@]}"; do
    case $s in main|yaw) ;; *) echo "unknown set '$s'; expected main or yaw" >&2; exit 2 ;; esac
    if [[ $seen == *" $s "* ]]; then echo "set '$s' is given twice" >&2; exit 2; fi
    seen+="$s "
done
suite=$(python -c 'import sys
from vf_lightning.evaluation import benchmark as bm
print(bm.num_tasks(bm.parse_config(["--config", sys.argv[1]])[0].suite))' configs/benchmark/push_cpu.yaml 2>/dev/null)
if [ "$end" -gt "$suite" ]; then echo "--tasks $tasks reaches past push_cpu.yaml's $suite tasks" >&2; exit 2; fi

if [ "$seed" -eq 0 ]; then ckpt=outputs/dna_finetune/checkpoints/last.ckpt; else ckpt=outputs/seed$seed/dna_finetune/checkpoints/last.ckpt; fi
if [ "$dry_run" -eq 0 ] && [ ! -f "$ckpt" ]; then
    echo "no predictor at $ckpt: train it first (bash benchmarks/rebuild_push_stack.sh --seed $seed dna finetune)" >&2; exit 2
fi
overlays=(--config configs/benchmark/overlays/search_both.yaml)
yaw_overlays=("${overlays[@]}" --config configs/benchmark/overlays/search_both_yaw.yaml
              --config configs/benchmark/overlays/search_both_yaw_window.yaml)
out_main=outputs/benchmark/push_cpu_seed$seed out_yaw=outputs/benchmark/push_cpu_seed${seed}_yaw

run() { if [ "$dry_run" -eq 1 ]; then echo "[dry_run] $*"; else "$@"; fi; }

evaluate() {  # evaluate OUT ROWS RANGE OVERLAYS...
    local out=$1 rows=$2 range=$3; shift 3
    run python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml "$@" --planner.seed_offset 2 \
        --predictor.checkpoint "$ckpt" --only "[$rows]" --tasks "$range" --output_dir "$out" \
        --num_gifs 0 --num_threads 1 --jobs "$jobs"
}

for ((a = first; a < end; a += chunk)); do
    b=$((a + chunk < end ? a + chunk : end))
    [ "$dry_run" -eq 1 ] || echo "[seed_rows] seed $seed tasks $a:$b: $(date -u +%H:%M:%S)"
    for s in "${sets[@]}"; do
        case $s in
            main) evaluate "$out_main" ground_truth_registration,registration,predictor_propagation "$a:$b" "${overlays[@]}" ;;
            yaw) evaluate "$out_yaw" registration "$a:$b" "${yaw_overlays[@]}" ;;
        esac
    done
done

if [ -n "$archive" ]; then
    rows=()
    for s in "${sets[@]}"; do
        case $s in
            main) rows+=(--row "gt_seed$seed=$out_main:ground_truth_registration" --row "registration_seed$seed=$out_main:registration"
                         --row "propagation_seed$seed=$out_main:predictor_propagation") ;;
            yaw) rows+=(--row "registration_yaw_seed$seed=$out_yaw:registration") ;;
        esac
    done
    run python benchmarks/archive_rows.py "${rows[@]}" --output "$archive" \
        --command "bash benchmarks/seed_rows.sh --seed $seed --tasks $tasks --chunk $chunk --jobs $jobs ${sets[*]}" \
        --note "predictor $ckpt, planner stream 2 (--planner.seed_offset 2), push_cpu.yaml's registration network"
fi
