# The first fine-tune continued fully open loop: no ground-truth frame is fed in training
# (schedule_sampling_floor 0), as in planning, where every predicted frame is fed back.
# Layer it after configs/dna_action_maps_finetune.yaml:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml \
#       --config configs/dna_action_maps_finetune_open_loop.yaml
# or `bash benchmarks/rebuild_push_stack.sh finetune_open_loop`.
# Why (benchmarks/planning_results.md, session 33): every predictor of the push stack trained
# with a ground-truth floor of 0.25 (one of the batch's 4 sequences sees the real frame at
# each step), a guard from session 4, when open-loop training erased the gripper; the action
# maps have drawn the commanded gripper since session 21. Planning rolls out 13 frames open
# loop, and the model predicts 56-60 % of a real push's progress there; training in that
# regime is the cheapest model-side change not yet tried (heavier track loss, 5x data and an
# ensemble have not moved the ground-truth row).
# Measured (session 33, 26 min on 2 cores): held-out object track error 2.90 -> 2.54 px on
# data/push (2.60 -> 2.45 on data/push_seed1), PSNR 26.27 -> 26.37 dB, gripper track 5.06 ->
# 5.64 px; but the replay probe's predicted progress of the oracle's pushes fell (+3.40 ->
# +3.04 of +5.52 px, tasks 0-11), and the ground-truth row on push_cpu.yaml tasks 0-31 fell
# from 15 to 9 (paired -18.8 +- 9.5 points, p 0.11; 6 of the lost tasks end short). The same
# continuation with the floor at 0.5 lost as much probe progress (+3.08 px), so the drop is
# not clearly the floor's (configs/dna_action_maps_finetune_floor05.yaml); its ground-truth row
# solved 13 of the 32. push_cpu.yaml keeps the first fine-tune, trained with the floor.
trainer:
  max_steps: 1250
  max_time: "00:01:00:00"
  default_root_dir: outputs/dna_finetune_open_loop
  # logger and callbacks: the earlier configs', all writing under default_root_dir
model:
  init_args:
    init_checkpoint: outputs/dna_finetune/checkpoints/last.ckpt
    schedule_sampling_k: 0.0          # no schedule: the floor throughout
    schedule_sampling_floor: 0.0      # fully open loop (the stack: 0.25)
    lr: 0.0002
    lr_decay_steps: [500, 1250]
    end_lr: 0.00002
