# The action-map planning predictor trained from scratch on this 2-core CPU in one command
# (issue 7, session 16). Layer it last:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml
# configs/sna_action_maps.yaml is a fine-tune recipe: the step-3250 predictor of sessions 13-14
# came out of a chain of runs (sna_planning ~3500 steps, a gripper-track fine-tune, 3250
# action-map steps, and three loss weights changed on the command line on the way; about 4.5 h
# of this CPU). This file is that chain's end state as one from-scratch run, so that "a model
# trained by the default configs" means one command. Differences from sna_action_maps.yaml:
# * scheduled sampling k 300 (from scratch; the fine-tune's k 0 starts open loop), floor 0.25;
# * lr 1e-3 (sna.yaml's from-scratch rate) decaying to 1e-4 over steps 1800-2600;
# * the loss weights session 13 settled on: track_weight 0.003, track_still_weight 2.0
#   (still objects that drift in the prediction: the drag), gripper_track_weight 0.0002;
# * 2600 steps: about 1.5 h alone on the 2 cores (0.50 it/s measured).
# Measured (session 16, benchmarks/planning_results.md): 0.4-0.5 it/s; at step 2499 val PSNR
# 25.75 dB (copy-last 24.85), moving-object track 3.28 px (a still pixel 3.74), fingertip
# 4.45 px (still 10.1): close to the 4.5 h chain's step 3250 (25.9 dB, 3.0 px, 3.9 px).
trainer:
  max_steps: 2600
  max_time: "00:02:30:00"
model:
  init_args:
    schedule_sampling_k: 300.0
    schedule_sampling_floor: 0.25
    track_weight: 0.003
    track_still_weight: 2.0
    gripper_track_weight: 0.0002
    lr: 0.001
    lr_decay_steps: [1800, 2600]
    end_lr: 0.0001
