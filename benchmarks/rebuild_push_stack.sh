#!/usr/bin/env bash
# Rebuild, in dependency order, every checkpoint that configs/benchmark/push_cpu.yaml reads, on a
# machine that has none of them (a fresh checkout). Each stage resumes a partly finished fit
# (`--ckpt_path last`) and is skipped when its checkpoint has already reached its last step, so the
# script can be rerun after an interruption.
#   bash benchmarks/rebuild_push_stack.sh [--seed N] [--dry_run] [STAGE ...]
#                                                         # default: collect dna finetune registration
# --seed N (N > 0) retrains the recipe with seed_everything N into outputs/seedN/<folder> (and
# runs/seedN/registration), each fine-tune starting from its parent in the same seed's folder, so
# several trainings of one recipe sit side by side (session 37: two trainings of the default
# configs plan 10 % and 30 %). The play data is shared: the seed draws the weights' initial values
# and the batch order, not the data or its train/validation split. Without --seed (or --seed 0)
# every command is the configs' own. Plan with a seed's stack:
#   evaluate ... --predictor.checkpoint outputs/seedN/dna_finetune/checkpoints/last.ckpt \
#       --registration.checkpoint runs/seedN/registration/tensorboard/version_0/checkpoints/last.ckpt
# --dry_run prints each stage's command instead of running it.
# Stages (times measured on the 2-core CPU, benchmarks/planning_results.md; session 37's fresh
# machine, the same AVX512 AMD EPYC with less steal, ran collect dna finetune registration in 91 min):
#   collect       data/push, 1000 play trajectories (30 s with 2 workers); a complete data/push is kept
#   dna           the planning DNA from scratch, 2600 steps (63 min)  -> outputs/dna_action_maps
#   finetune      heavier object-track loss, 2500 steps (56 min)      -> outputs/dna_finetune (push_cpu's predictor)
#   finetune2     track weight 0.03, 2500 steps (53 min)              -> outputs/dna_finetune2
#   finetune_more_data  from finetune, on data/push + data/push_seed1 (5000 trajectories; collected
#                 first when missing, 2.4 min), 2500 steps             -> outputs/dna_finetune_more_data
#   finetune_push_data  from finetune, on data/push + data/push_directed (2000 trajectories of the
#                 object_push sampler; collected first when missing, 1 min), 1500 steps
#                                                                      -> outputs/dna_finetune_push_data
#   finetune_open_loop  from finetune, no ground-truth frame fed in training, 1250 steps
#                                                                      -> outputs/dna_finetune_open_loop
#   finetune_floor05  the same continuation with the ground-truth floor at 0.5, 1250 steps
#                                                                      -> outputs/dna_finetune_tf50
#   registration  the registration network, 2000 steps (19-29 min)    -> runs/registration/... (push_cpu's tracker)
# Nothing else should run beside a stage: a 2-thread fit beside another process slows ~5x.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}" WANDB_MODE="${WANDB_MODE:-offline}"
seed=0 dry_run=0
while [ $# -gt 0 ]; do
    case $1 in
        --seed)
            if [ $# -lt 2 ] || ! [[ $2 =~ ^[0-9]+$ ]]; then
                echo "--seed needs a non-negative integer, got '${2-}'" >&2; exit 2
            fi
            seed=$((10#$2)); shift 2 ;;
        --dry_run) dry_run=1; shift ;;
        --*) echo "unknown option '$1'; expected --seed N or --dry_run" >&2; exit 2 ;;
        *) break ;;
    esac
done
stages=("$@")
[ ${#stages[@]} -eq 0 ] && stages=(collect dna finetune registration)
for stage in "${stages[@]}"; do  # every name checked before anything runs
    case $stage in
        collect|dna|finetune|finetune2|finetune_more_data|finetune_push_data|finetune_open_loop|finetune_floor05|registration) ;;
        *) echo "unknown stage '$stage'; expected collect, dna, finetune, finetune2, finetune_more_data, finetune_push_data, finetune_open_loop, finetune_floor05 or registration" >&2; exit 2 ;;
    esac
done

stack=(--config configs/sna.yaml --config configs/sna_planning.yaml --config configs/sna_action_maps.yaml
       --config configs/sna_action_maps_scratch.yaml --config configs/dna_action_maps_scratch.yaml)

finished() {  # finished CKPT STEPS: the checkpoint exists and has reached STEPS optimizer steps
    [ -f "$1" ] && python - "$1" "$2" <<'EOF'
import sys, torch
ckpt = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
sys.exit(0 if int(ckpt.get("global_step", 0)) >= int(sys.argv[2]) else 1)
EOF
}

step_of() {  # step_of CKPT: the optimizer steps a checkpoint has reached (none: 0)
    [ -f "$1" ] || { echo 0; return; }
    python -c 'import sys, torch; print(int(torch.load(sys.argv[1], map_location="cpu", weights_only=False).get("global_step", 0)))' "$1"
}

seeded() {  # seeded PATH: where PATH (outputs/X or runs/X) lives for this seed
    if [ "$seed" -eq 0 ]; then echo "$1"; else echo "${1%%/*}/seed$seed/${1#*/}"; fi
}

run() {  # run ARGS...: the command, or its line with --dry_run
    if [ "$dry_run" -eq 1 ]; then echo "[dry_run] $*"; else "$@"; fi
}

say() {  # say LINE: a progress line of a real run (a dry run prints only the commands)
    [ "$dry_run" -eq 1 ] || echo "$@"
}

fit() {  # fit NAME CKPT STEPS PARENT ARGS...: one resumable fit stage (PARENT: the config's init_checkpoint, or -)
    local name=$1 ckpt parent=$4 steps=$3 seed_args=()
    ckpt=$(seeded "$2"); shift 4
    if [ "$seed" -ne 0 ]; then  # the folder, and the parent, of this seed's stack
        seed_args=(--seed_everything "$seed" --trainer.default_root_dir "$(dirname "$(dirname "$ckpt")")")
        [ "$parent" != - ] && seed_args+=(--model.init_args.init_checkpoint "$(seeded "$parent")")
    fi
    if finished "$ckpt" "$steps"; then echo "[rebuild] $name: $ckpt has reached step $steps, skipped"; return; fi
    if [ "$parent" != - ] && [ "$dry_run" -eq 0 ] && [ ! -f "$(seeded "$parent")" ]; then
        echo "[rebuild] $name starts from $(seeded "$parent"), which does not exist: run its stage first" >&2; exit 2
    fi
    local resume=()
    # A resume lifts the configs' max_time safety net: Lightning's timer resumes with the time
    # already spent, suspended time included, so a stage resumed after a long stop would end
    # again at once, short of its steps.
    [ -f "$ckpt" ] && resume=(--ckpt_path last --trainer.max_time null)
    say "[rebuild] $name: $(date -u +%H:%M:%S) fit $* ${seed_args[*]} ${resume[*]}"
    run python -m vf_lightning fit "$@" "${seed_args[@]}" "${resume[@]}"
    if [ "$dry_run" -eq 0 ] && ! finished "$ckpt" "$steps"; then
        # a fit that stops early (trainer.max_time) exits 0: the next stage must not start from it
        echo "[rebuild] $name stopped before step $steps (step $(step_of "$ckpt") in $ckpt; trainer.max_time?):" \
             "rerun the same command to resume it" >&2
        exit 3
    fi
    say "[rebuild] $name: $(date -u +%H:%M:%S) done"
}

for stage in "${stages[@]}"; do
    case $stage in
        collect)
            # A complete data/push is kept even where its spec is older than the configs' (session 46's
            # placement_gap): every training of the recipe so far used it, and fit warns of the spec.
            if python -c 'import sys; from vf_lightning.data.store import load_manifest
m = load_manifest("data/push"); sys.exit(0 if m and m["counts"]["complete"] else 1)' 2>/dev/null; then
                echo "[rebuild] collect: data/push holds a complete data set, skipped (delete it to collect anew)"
            else
                run python -m vf_lightning collect --config configs/collect/push.yaml --workers 2
            fi ;;
        dna) fit dna outputs/dna_action_maps/checkpoints/last.ckpt 2600 - "${stack[@]}" ;;
        finetune) fit finetune outputs/dna_finetune/checkpoints/last.ckpt 2500 outputs/dna_action_maps/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml ;;
        finetune2) fit finetune2 outputs/dna_finetune2/checkpoints/last.ckpt 2500 outputs/dna_finetune/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune2.yaml ;;
        finetune_more_data) fit finetune_more_data outputs/dna_finetune_more_data/checkpoints/last.ckpt 2500 outputs/dna_finetune/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_more_data.yaml ;;
        finetune_push_data) fit finetune_push_data outputs/dna_finetune_push_data/checkpoints/last.ckpt 1500 outputs/dna_finetune/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_push_data.yaml ;;
        finetune_open_loop) fit finetune_open_loop outputs/dna_finetune_open_loop/checkpoints/last.ckpt 1250 outputs/dna_finetune/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_open_loop.yaml ;;
        finetune_floor05) fit finetune_floor05 outputs/dna_finetune_tf50/checkpoints/last.ckpt 1250 outputs/dna_finetune/checkpoints/last.ckpt "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_open_loop.yaml \
            --config configs/dna_action_maps_finetune_floor05.yaml ;;
        registration)
            # its logger numbers versions, and push_cpu.yaml reads version_0: never resumed into a new one
            reg=$(seeded runs/registration) reg_args=()
            [ "$seed" -ne 0 ] && reg_args=(--seed_everything "$seed" --trainer.default_root_dir "$reg")
            if [ -f "$reg/tensorboard/version_0/checkpoints/last.ckpt" ]; then
                echo "[rebuild] registration: $reg/tensorboard/version_0 exists, skipped (delete $reg to retrain)"
            else
                say "[rebuild] registration: $(date -u +%H:%M:%S) fit ${reg_args[*]}"
                run python -m vf_lightning fit --config configs/registration.yaml "${reg_args[@]}"
                say "[rebuild] registration: $(date -u +%H:%M:%S) done"
            fi ;;
    esac
done
