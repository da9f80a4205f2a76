# Session 33's control for the open-loop continuation: the same 1250 steps from the first
# fine-tune, with the ground-truth floor raised to 0.5 (two of a batch's 4 sequences see the
# real frame at each step) instead of lowered to 0. Layer it after the open-loop config:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml \
#       --config configs/dna_action_maps_finetune_open_loop.yaml \
#       --config configs/dna_action_maps_finetune_floor05.yaml
# or `bash benchmarks/rebuild_push_stack.sh finetune_floor05` (about 30 min on 2 cores).
# Measured (benchmarks/planning_results.md, session 33; trained then from a scratch copy of the
# open-loop config with these two changes): replay-probe progress +3.08 of +5.52 px (fine-tune
# 1: +3.40, open loop: +3.04); ground-truth row on push_cpu.yaml tasks 0-31: 13 of 32 (fine-tune
# 1: 15, open loop: 9), within the noise of fine-tune 1's. push_cpu.yaml keeps fine-tune 1.
trainer:
  default_root_dir: outputs/dna_finetune_tf50
model:
  init_args:
    schedule_sampling_floor: 0.5      # open loop: 0; the stack: 0.25
