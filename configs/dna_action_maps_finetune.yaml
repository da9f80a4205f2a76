# Fine-tune the push planning DNA (configs/dna_action_maps_scratch.yaml's model) with a 3.3x
# heavier object-track loss. Layer it last, after the DNA stack:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml
# Measured reason (benchmarks/planning_results.md, session 25): walking the simulator oracle's
# own successful episodes (bench_cost_ranking.py --replay), the step-2600 DNA predicts +1.8 px
# of the +5.9 px that the oracle's next actions really move the block toward the goal, and in
# the tasks it leaves untouched it ranks the oracle's first push below 58 % of random samples.
# The track loss is the only term that scores the designated pixels the planner reads. A new
# run from the DNA checkpoint's weights (step 0): teacher forcing stays at the stack's floor
# (no new warm-up), the learning rate starts at the DNA run's middle and decays to a tenth.
trainer:
  max_steps: 2500
  max_time: "00:01:30:00"
  default_root_dir: outputs/dna_finetune
  # logger and callbacks: the earlier configs', all writing under default_root_dir
model:
  init_args:
    init_checkpoint: outputs/dna_action_maps/checkpoints/last.ckpt
    schedule_sampling_k: 0.0          # the floor (0.25) throughout: the DNA run ended there
    track_weight: 0.01                # DNA stack: 0.003
    lr: 0.0003                        # DNA stack: 0.001 decaying to 0.0001 by step 2600
    lr_decay_steps: [1000, 2500]
    end_lr: 0.00003
