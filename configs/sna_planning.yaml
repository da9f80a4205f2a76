# The SNA predictor the planning benchmark uses (issue 7), layered on configs/sna.yaml:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml
# What differs from sna.yaml, and why (measured with benchmarks/bench_sna_propagation.py,
# benchmarks/planning_results.md, session 3):
# * action_film: instance norm cancels the tiled action; FiLM after every norm restores it
#   (action effect 0.058 vs 0.016 at step 800).
# * motion_weight 4: windows in which a block moves are drawn 4x as often (28% -> 61%).
# * scheduled sampling k=400: p(ground truth) = 1/2 at step k ln k = 2400 and, without a floor,
#   ~0 by 4000 (schedule_sampling_floor below keeps it at 0.25 or more). With
#   k=100 the model went open loop at step ~900, before it had learned the gripper, and then
#   learned to erase it; k=300 kept it (action effect 0.33 at step 1300).
# * a snapshot every 500 steps, so the checkpoint for planning can be picked by the
#   designated-pixel error of benchmarks/bench_sna_propagation.py rather than by val PSNR.
# Measured (session 4, before the floor existed; benchmarks/planning_results.md): step 3000 was the best snapshot
# (designated pixel 7% closer than a static one on held-out pushes, action effect 0.31). Once
# p(ground truth) < 0.1 (step ~3500 on), the action effect collapsed (0.046 at step 4000).
# Resuming with --ckpt_path: Lightning's Timer restores the time already trained, so a resumed
# run past 3 h in total stops at once, cleanly (exit 0). Raise trainer.max_time when resuming.
# * object-track loss (session 7, docs/DESIGN.md "Models"): the squared pixel error of the
#   advected pixels of the objects that move (> 1 px) in a window, on the simulator's object
#   pixels (data.object_tracks), with a floor of 0.25 on teacher forcing (session 5).
#   Measured: with every object scored the flows died by step 500; with track_weight 0.005
#   the images fell below copy-last (val PSNR 23.7 vs 24.85 at step 1500), so the run was
#   resumed at step 1600 with 0.001, to step 3000 (LR decayed over 2500-3000).
trainer:
  max_steps: 3000
  max_time: "00:03:00:00"
  val_check_interval: 500
  limit_val_batches: 10
  default_root_dir: outputs/sna_planning
  # logger: the earlier configs', writing under default_root_dir
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # snapshots for picking
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: step-{step}
        save_top_k: -1
        every_n_train_steps: 500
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
        action_film: true
    schedule_sampling_k: 400.0
    schedule_sampling_floor: 0.25
    track_weight: 0.001
    track_loss: squared
    track_moving_px: 1.0
    lr_decay_steps: [2500, 3000]
data:
  init_args:
    motion_weight: 4.0
    object_tracks: true
