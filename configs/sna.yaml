# SNA video predictor on the push play data, sized for a 2-core CPU in <= 60 min (issue 5).
#   python -m vf_lightning fit --config configs/sna.yaml
# Collects data/push first when it is missing (the push collection of configs/collect/push.yaml,
# embedded below), trains with a progress bar, writes last.ckpt + the best val/psnr checkpoint
# under outputs/sna/checkpoints. Resume: add `--ckpt_path last`. Other loggers:
# `--trainer.logger configs/logger/wandb.yaml`. DDP: `--trainer.strategy ddp --trainer.devices N`.
# Paper-scale GPU schedule: configs/sna_paper.yaml; the DNA baseline: configs/dna.yaml.
# Full run + final SNA vs copy-last PSNR: `bash benchmarks/train_sna.sh`.
#
# CPU sizing (measured, see the issue-5 report and benchmarks/bench_sna.py):
# * ngf 8 (the original uses 16-32): 165 MFLOP per predicted frame forward, 493 fwd+bwd;
#   ngf 16: 546 MFLOP (3.3x), ngf 32: 2016 MFLOP (12x).
# * bf16-mixed autocast + channels_last weights: training step 1.8x and M=200 rollouts 2.0x
#   faster than fp32 NCHW on this CPU (AMX; CPU time, 1 thread; bf16 alone 1.2x / 1.6x,
#   channels_last alone 1.3x / 1.2x); a short bf16 run evaluated in fp32 gave the same PSNR.
# * both cameras at 48x64: views share the weights, so they are extra training images.
# * ~1.5 CPU-s per step measured in a real fit of this config at 1 thread (batch 4 x 2 views
#   x 14 frames; ~2.0 without channels_last): 1200 steps ~30 min on one core (less on both),
#   + collection of 1000 trajectories (~2.5 CPU-min) + 6 validations of 100 windows (~50 CPU-s
#   each) = ~38 min; max_time caps training at 50 min on a busier machine.
# * scheduled sampling k=100 (orig 900 over 300k steps): p(ground truth) = 1/2 at step
#   k ln k = 460, ~0.01 at 900, so the last quarter of training is open loop.
# * short runs on 200 trajectories (20 val windows): val PSNR over the 13 predicted frames
#   27.09 dB vs copy-last 25.34 dB (+1.75) after 45 steps; 27.14 dB (+1.80) after 69 steps
#   (this config, 4 min at 1 thread); DNA after 40 steps: 27.05 dB (+1.71).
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
  default_root_dir: outputs/sna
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
        variant: sna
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
        # FiLM from the action after every instance norm (the norm cancels most of the tiled
        # action; docs/DESIGN.md). Measured with benchmarks/bench_sna_propagation.py: action
        # effect 0.058 vs 0.016 at step 800. false = the paper's network.
        action_film: false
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
    motion_weight: 1.0                # >1 draws windows in which an object moves more often (4: 28% -> 61%)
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
