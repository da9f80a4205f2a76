# Paper-scale SNA schedule for one or more GPUs (SAVP / visual_foresight numbers):
# batch 16, 300k steps, Adam 1e-3 decayed linearly to 1e-8 between 200k and 300k steps,
# ngf 32, scheduled sampling k=900, both cameras at 48x64, 20k push trajectories.
#   python -m vf_lightning fit --config configs/sna_paper.yaml [--trainer.devices 4 --trainer.strategy ddp]
# With N devices the global batch is N x 16; multi-node: add --trainer.num_nodes.
seed_everything: 0
trainer:
  accelerator: gpu
  devices: 1
  precision: bf16-mixed
  max_steps: 300000
  check_val_every_n_epoch: null
  val_check_interval: 5000
  limit_val_batches: 50
  log_every_n_steps: 100
  default_root_dir: outputs/sna_paper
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
    # The latest weights every 5000 steps, and last.ckpt for `--ckpt_path last` (Lightning
    # 2.6 refreshes last.ckpt only when its callback saves, so the best one cannot do it).
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        filename: latest-{step}
        save_top_k: 1
        save_last: true
        every_n_train_steps: 5000
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
    - class_path: vf_lightning.logging.video.PredictionVideoLogger
      init_args:
        every_n_epochs: 1
        num_sequences: 8
model:
  class_path: vf_lightning.models.video_prediction.VideoPredictionModule
  init_args:
    net:
      class_path: vf_lightning.models.sna.SNAPredictor
      init_args:
        variant: sna
        action_dim: 2
        action_scale: 20.0
        state_dim: 5
        use_state: false
        ngf: 32
        context_frames: 2
        last_frames: 2
        num_transformed_images: 4
        encoder_multipliers: [1, 2, 4]
        decoder_multipliers: [2, 1, 1]
        encoder_lstm: [true, true, true]
        decoder_lstm: [true, true, false]
        lstm_kernel_size: 5
    loss: l1
    tv_weight: 0.001
    schedule_sampling_k: 900.0
    lr: 0.001
    lr_decay_steps: [200000, 300000]
    end_lr: 1.0e-08
data:
  class_path: vf_lightning.data.datamodule.PlayDataModule
  init_args:
    data_dir: data/push_paper
    context_frames: 2
    horizon: 13
    views: null
    batch_size: 16
    num_workers: 8
    pin_memory: true
    val_fraction: 0.05
    windows_per_trajectory: 4
    collection:
      env:
        num_objects: 2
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
      num_trajectories: 20000
      trajectory_length: 30
      trajectories_per_shard: 100
      seed: 0
      workers: 8
