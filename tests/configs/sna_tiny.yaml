# Tiny SNA fit for tests/test_fit_cli.py (run with cwd = a temporary directory: the relative
# paths data/ and outputs/ land there). The DataModule collects 4 trajectories at 32x32.
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  precision: bf16-mixed             # the product configs' settings
  max_steps: 2
  check_val_every_n_epoch: 1
  limit_val_batches: 1
  num_sanity_val_steps: 0
  log_every_n_steps: 1
  enable_model_summary: false
  default_root_dir: outputs
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs
      name: csv
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # the best val/psnr
      init_args:
        dirpath: outputs/checkpoints
        filename: best-{step}
        monitor: val/psnr
        mode: max
        save_top_k: 1
    # The latest weights every 1 steps, and last.ckpt for `--ckpt_path last` (Lightning
    # 2.6 refreshes last.ckpt only when its callback saves, so the best one cannot do it).
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: outputs/checkpoints
        filename: latest-{step}
        save_top_k: 1
        save_last: true
        every_n_train_steps: 1
    - class_path: vf_lightning.logging.video.PredictionVideoLogger
      init_args:
        num_sequences: 2
model:
  class_path: vf_lightning.models.video_prediction.VideoPredictionModule
  init_args:
    net:
      class_path: vf_lightning.models.sna.SNAPredictor
      init_args:
        variant: sna
        action_dim: 2
        action_scale: 20.0
        ngf: 4
        channels_last: true
    schedule_sampling_k: 10.0
data:
  class_path: vf_lightning.data.datamodule.PlayDataModule
  init_args:
    data_dir: data/tiny
    context_frames: 2
    horizon: 3
    batch_size: 2
    num_workers: 0
    val_fraction: 0.25
    collection:
      env:
        num_objects: 1
        image_height: 32
        image_width: 32
        cameras: [front, side]
        action_space: xy
      sampler:
        name: gaussian
        std: [0.05, 0.05]
        low: [-0.05, -0.05]
        high: [0.05, 0.05]
      num_trajectories: 4
      trajectory_length: 8
      trajectories_per_shard: 4
      workers: 1
