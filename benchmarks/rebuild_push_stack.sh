#!/usr/bin/env bash
# Rebuild, in dependency order, every checkpoint that configs/benchmark/push_cpu.yaml reads, on a
# machine that has none of them (a fresh checkout). Each stage resumes a partly finished fit
# (`--ckpt_path last`) and is skipped when its checkpoint has already reached its last step, so the
# script can be rerun after an interruption.
#   bash benchmarks/rebuild_push_stack.sh [STAGE ...]     # default: collect dna finetune registration
# Stages (times measured on the 2-core CPU, benchmarks/planning_results.md; session 37's fresh
# machine, the same AVX512 AMD EPYC with less steal, ran collect dna finetune registration in 91 min):
#   collect       data/push, 1000 play trajectories (30 s with 2 workers)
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

fit() {  # fit NAME CKPT STEPS ARGS...: one resumable fit stage
    local name=$1 ckpt=$2 steps=$3; shift 3
    if finished "$ckpt" "$steps"; then echo "[rebuild] $name: $ckpt has reached step $steps, skipped"; return; fi
    local resume=()
    [ -f "$ckpt" ] && resume=(--ckpt_path last)
    echo "[rebuild] $name: $(date -u +%H:%M:%S) fit $* ${resume[*]}"
    python -m vf_lightning fit "$@" "${resume[@]}"
    echo "[rebuild] $name: $(date -u +%H:%M:%S) done"
}

for stage in "${stages[@]}"; do
    case $stage in
        collect) python -m vf_lightning collect --config configs/collect/push.yaml --workers 2 ;;
        dna) fit dna outputs/dna_action_maps/checkpoints/last.ckpt 2600 "${stack[@]}" ;;
        finetune) fit finetune outputs/dna_finetune/checkpoints/last.ckpt 2500 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml ;;
        finetune2) fit finetune2 outputs/dna_finetune2/checkpoints/last.ckpt 2500 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune2.yaml ;;
        finetune_more_data) fit finetune_more_data outputs/dna_finetune_more_data/checkpoints/last.ckpt 2500 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_more_data.yaml ;;
        finetune_push_data) fit finetune_push_data outputs/dna_finetune_push_data/checkpoints/last.ckpt 1500 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_push_data.yaml ;;
        finetune_open_loop) fit finetune_open_loop outputs/dna_finetune_open_loop/checkpoints/last.ckpt 1250 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_open_loop.yaml ;;
        finetune_floor05) fit finetune_floor05 outputs/dna_finetune_tf50/checkpoints/last.ckpt 1250 "${stack[@]}" \
            --config configs/dna_action_maps_finetune.yaml --config configs/dna_action_maps_finetune_open_loop.yaml \
            --config configs/dna_action_maps_finetune_floor05.yaml ;;
        registration)
            # its logger numbers versions, and push_cpu.yaml reads version_0: never resumed into a new one
            if [ -f runs/registration/tensorboard/version_0/checkpoints/last.ckpt ]; then
                echo "[rebuild] registration: version_0 exists, skipped (delete runs/registration to retrain)"
            else
                echo "[rebuild] registration: $(date -u +%H:%M:%S) fit"
                python -m vf_lightning fit --config configs/registration.yaml
                echo "[rebuild] registration: $(date -u +%H:%M:%S) done"
            fi ;;
    esac
done
