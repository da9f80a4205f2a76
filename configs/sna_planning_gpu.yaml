# The planning SNA (configs/sna_planning.yaml) trained on one GPU (issue 7), layered on top:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_planning_gpu.yaml
# On a lent device machine: benchmarks/device/train_sna_gpu.sh (prepared here by
# benchmarks/device/prepare.sh). Outputs go under $OUT when it is set (the device's folder
# whose files come back), else under outputs/sna_gpu.
# What differs from the CPU runs, and why (benchmarks/planning_results.md, sessions 9-11):
# * the CPU does ~2000 steps of batch 4 an hour; every CPU lineage stopped at a predictor that
#   predicts the mean push, open loop no better than a static pixel on its own training
#   trajectories (ratio 0.99, session 11): it underfits, so the GPU buys steps and batch.
# * batch 32 (8x the CPU's windows per step); the network stays at ngf 8, so the planner's
#   rollouts on the CPU keep their cost.
# * the track-loss recipe of session 9's best lineage: track_weight 0.005, track_still_weight 0.5.
# * the gripper-track loss of session 11 (the CPU predictors erase the gripper open loop; 500
#   CPU steps at 0.002 raised the fingertip's displacement correlation from +0.10 to +0.64 but
#   the term was ~10x the image loss and cost 0.7 dB of val PSNR), so 0.0005 here.
# * max_time bounds the run inside one 10-minute device command; snapshots are weights only
#   (~1.5 MB) so that they come back.
trainer:
  accelerator: gpu
  devices: 1
  precision: bf16-mixed
  max_steps: 40000
  max_time: "00:00:07:30"
  val_check_interval: 1000
  limit_val_batches: 8
  log_every_n_steps: 50
  enable_progress_bar: false    # the log is a file that comes back (<= 16 MiB)
  default_root_dir: ${oc.env:OUT,outputs/sna_gpu}
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tb
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # snapshots for picking
      init_args:
        dirpath: ${trainer.default_root_dir}/snapshots
        filename: step-{step}
        save_top_k: -1
        every_n_train_steps: 1000
        save_weights_only: true
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # last.ckpt for --ckpt_path last
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: latest-{step}
        save_top_k: 1
        save_last: true
        every_n_train_steps: 200
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
model:
  init_args:
    track_weight: 0.005
    track_still_weight: 0.5
    gripper_track_weight: 0.0005
    lr_decay_steps: [8000, 10000]
data:
  init_args:
    data_dir: data/push_device
    gripper_track: true
    batch_size: 32
    num_workers: 8
