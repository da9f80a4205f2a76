# A second fine-tune of the push planning DNA: from the first fine-tune's weights, the
# object-track loss 3x heavier again (0.01 -> 0.03), the same 2500-step schedule. Layer it
# after configs/dna_action_maps_finetune.yaml:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml \
#       --config configs/dna_action_maps_finetune2.yaml
# Measured reason (benchmarks/planning_results.md, sessions 25-26): the first step
# (0.003 -> 0.01) raised the predicted progress of the oracle's pushes from +1.76 to +2.47 of
# the real +5.89 px and the ground-truth row from 5 to 15 of 31 tasks; the model still
# under-predicts pushes by more than half. Gate before a closed-loop row: the replay probe's
# reference_push progress (bench_cost_ranking.py --replay outputs/benchmark/push_cpu_s25:simulator_oracle).
# Closed loop (session 30, push_cpu.yaml tasks 0-31, same CPU as the first fine-tune's rows):
# ground truth 12 against 15, registration 12 against 11 (paired -9 +- 11, +3 +- 12 points), so
# push_cpu.yaml keeps the first fine-tune. Object track error on validation 2.74 against 2.90 px.
trainer:
  default_root_dir: outputs/dna_finetune2
  # logger and callbacks: the earlier configs', all writing under default_root_dir
model:
  init_args:
    init_checkpoint: outputs/dna_finetune/checkpoints/last.ckpt
    track_weight: 0.03                # first fine-tune: 0.01; DNA stack: 0.003
