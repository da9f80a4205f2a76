# The planning predictor with spatial action maps (issue 7, session 12), layered on
# configs/sna.yaml and configs/sna_planning.yaml:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml [--model.init_args.init_checkpoint CKPT]
# What differs from sna_planning.yaml, and why (benchmarks/planning_results.md, sessions 11-12):
# * action_map_sigma 1.5: two more input channels per step, Gaussian blobs at the commanded
#   fingertip pixel before and after the action (last context state + running sum of the
#   actions, through each view's calibration: vf_lightning/models/action_maps.py). The
#   CPU-trained predictors with the tiled action only erased the gripper (predicted-gripper
#   motion uncorrelated with the real one), so they could not tell which sample reaches the
#   block. The robot knows where its fingertip is and where it sends it; this puts that where
#   the convolutions see it. Needs data.camera_matrices.
# * gripper_track_weight 0.001: the fingertip is advected with the image flows (session 11).
# * scheduled sampling: k = 0, the probability of a real input frame is the floor (0.25)
#   from step 0, so a fine-tune from init_checkpoint starts mostly open loop, as its source
#   ended; a from-scratch run should set schedule_sampling_k 300 (sna_planning.yaml's 400
#   works too).
# * lr 3e-4 decaying to 1e-4 over steps 1500-2500, for a fine-tune of a trained network whose
#   new input weights start at zero.
# Measured (session 12, benchmarks/planning_results.md): from session 11's gripper-track
# checkpoint, 1000 steps took the probe's contact AUC from 0.54 to 0.86 and the fingertip
# error to 0.30 of a still pixel, but the predictions drag the block along with the gripper
# and closed-loop plans pushed it 10-18 cm the wrong way (0 of 4). Resumed at step 1350 with
#   --model.init_args.gripper_track_weight 0.0002 --model.init_args.track_weight 0.003
#   --model.init_args.track_still_weight 2.0
# to step 1750 (but that resume kept the checkpoint's weights, a LightningCLI behaviour that
# `vf_lightning fit` now overrides), every probe number improved a little (AUC 0.89, direction
# cosine 0.38 -> 0.46). Session 13 resumed from step 1750 with those three overrides, honoured
# now, to step 3250: the drag fell from 4.9 to 1.2 px of predicted motion for samples that never
# move the block (the gripper on the goal side, `bench_cost_ranking.py --walk reverse`), the
# direction cosine rose to +0.63, and the first learned closed-loop success followed
# (benchmarks/planning_results.md, session 13). Session 14 went on with the same overrides to
# step 5250: PSNR 26.16 dB, the probe's numbers rose a little (contact AUC 0.88 -> 0.92, direction
# cosine 0.63 -> 0.69), the moving objects' track error did not fall (3.0-3.2 px), and closed loop
# gave 0 of 4 against step 3250's 1 of 4 (one task, within the noise). What fails in both is the
# far start: from 24 cm or more the gripper never reached the block in 45 steps.
trainer:
  max_steps: 2500
  max_time: "00:03:00:00"
  default_root_dir: outputs/sna_action_maps
  # logger: the earlier configs', writing under default_root_dir
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # snapshots for picking
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: step-{step}
        save_top_k: -1
        every_n_train_steps: 250
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # last.ckpt for --ckpt_path last
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: latest-{step}
        save_top_k: 1
        save_last: true
        every_n_train_steps: 50
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
    - class_path: vf_lightning.logging.video.PredictionVideoLogger
      init_args:
        every_n_epochs: 2
        num_sequences: 4
        fps: 4
model:
  init_args:
    net:
      init_args:
        action_map_sigma: 1.5
    schedule_sampling_k: 0.0
    schedule_sampling_floor: 0.25
    track_weight: 0.001
    track_still_weight: 0.5
    gripper_track_weight: 0.001
    lr: 0.0003
    lr_decay_steps: [1500, 2500]
    end_lr: 0.0001
data:
  init_args:
    gripper_track: true
    camera_matrices: true
