# DNA baseline (paper §IV, Finn & Levine 2017): like configs/sna.yaml in every knob except
# `variant: dna` -- the prediction composites the 8 transformed images only, without the
# untransformed previous frame and the first-frame skip connection -- and the output folder.
#   python -m vf_lightning fit --config configs/dna.yaml
# To log DNA next to SNA on the same windows, give its checkpoint to the SNA run:
#   python -m vf_lightning fit --config configs/sna.yaml \
#     --model.init_args.comparison_checkpoint outputs/dna/checkpoints/last.ckpt
# (benchmarks/train_sna.py --dna trains both and prints the per-step table.)
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  precision: bf16-mixed
  max_steps: 1200
  max_time: "00:00:50:00"          # safety net on a slower/busier machine (last.ckpt is kept)
  check_val_every_n_epoch: null
  val_check_interval: 200
  limit_val_batches: 1.0
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  default_root_dir: outputs/dna
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tensorboard
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # the best val/psnr
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: best-{step}
        monitor: val/psnr
        mode: max
        save_top_k: 1
    # The latest weights every 50 steps, and last.ckpt for `--ckpt_path last` (Lightning
    # 2.6 refreshes last.ckpt only when its callback saves, so the best one cannot do it).
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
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
  class_path: vf_lightning.models.video_prediction.VideoPredictionModule
  init_args:
    net:
      class_path: vf_lightning.models.sna.SNAPredictor
      init_args:
        variant: dna                  # transformed images only: no previous/first-frame skip
        action_dim: 2                 # push data: (dx, dy)
        action_scale: 20.0            # 1 / max_delta_xy: +-5 cm -> +-1
        state_dim: 5
        use_state: false
        image_channels: 3
        ngf: 8
        context_frames: 2
        last_frames: 2
        num_transformed_images: 4
        encoder_multipliers: [1, 2, 4]
        decoder_multipliers: [2, 1, 1]
        encoder_lstm: [true, true, true]
        decoder_lstm: [true, true, false]
        lstm_kernel_size: 5
        dependent_mask: true
        channels_last: true
    loss: l1
    tv_weight: 0.001
    schedule_sampling_k: 100.0
    lr: 0.001
    lr_decay_steps: [800, 1200]
    end_lr: 0.0001
data:
  class_path: vf_lightning.data.datamodule.PlayDataModule
  init_args:
    data_dir: data/push
    context_frames: 2
    horizon: 13
    views: null                       # both cameras (front, side)
    batch_size: 4
    num_workers: 1
    val_fraction: 0.1
    seed: 0
    windows_per_trajectory: 1
    collection:
      env:
        num_objects: 2
        num_distractors: 0
        image_height: 48
        image_width: 64
        cameras: [front, side]
        action_space: xy
      sampler:
        name: gaussian
        std: [0.05, 0.05]
        action_repeat: 3
        low: [-0.05, -0.05]
        high: [0.05, 0.05]
      num_trajectories: 1000
      trajectory_length: 30
      trajectories_per_shard: 50
      seed: 0
      workers: 2
