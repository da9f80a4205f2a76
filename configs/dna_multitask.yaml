# The multitask predictor (paper §7.5, "a single model"): DNA with the push planning stack's
# training recipe (configs/dna_action_maps_scratch.yaml and the overlays it follows), trained
# on grasp AND cloth play data at once (PlayDataModule with a list of data_dir, each split
# into train/val on its own). The action maps follow the commanded height too
# (action_map_z_limits), since these actions move the gripper in z.
#   OMP_NUM_THREADS=1 python -m vf_lightning fit --config configs/dna_multitask.yaml
# Collects data/grasp and data/cloth first when missing (the collections of
# configs/collect/grasp.yaml and cloth.yaml, embedded below; about 1 min each with 2 workers);
# checkpoints under outputs/dna_multitask/checkpoints, read by
# configs/benchmark/multitask_cpu.yaml. Not done: the paper's rigid/soft token in the state
# (its model used the state; this one does not, use_state false).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  precision: bf16-mixed
  max_steps: 2000
  max_time: "00:01:20:00"          # safety net on a slower/busier machine (last.ckpt is kept)
  check_val_every_n_epoch: null
  val_check_interval: 500
  limit_val_batches: 10
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  default_root_dir: outputs/dna_multitask
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tensorboard
      default_hp_metric: false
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
  class_path: vf_lightning.models.video_prediction.VideoPredictionModule
  init_args:
    net:
      class_path: vf_lightning.models.sna.SNAPredictor
      init_args:
        variant: dna
        action_dim: 5                 # (dx, dy, dz, dyaw, grasp)
        action_scale: [20.0, 20.0, 20.0, 2.546, 1.0]   # 1 / max delta: +-5 cm, +-pi/8 rad, grasp +-1 -> +-1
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
        action_film: true
        action_map_sigma: 1.5
        action_map_workspace: [[-0.25, -0.25], [0.25, 0.25]]   # = env workspace x, y
        action_map_z_limits: [0.002, 0.2]                       # = env workspace z
    loss: l1
    tv_weight: 0.001
    schedule_sampling_k: 300.0
    schedule_sampling_floor: 0.25
    track_weight: 0.003
    track_loss: squared
    track_moving_px: 1.0
    track_still_weight: 2.0
    gripper_track_weight: 0.0002
    lr: 0.001
    lr_decay_steps: [1400, 2000]      # the push stack's [1800, 2600] scaled to 2000 steps
    end_lr: 0.0001
data:
  class_path: vf_lightning.data.datamodule.PlayDataModule
  init_args:
    data_dir: [data/grasp, data/cloth]
    context_frames: 2
    horizon: 13
    views: null                       # both cameras (front, side)
    batch_size: 4
    num_workers: 1
    val_fraction: 0.1
    seed: 0
    windows_per_trajectory: 1
    motion_weight: 4.0                # windows where a block moves (cloth windows weigh 1)
    object_tracks: true               # padded to 4 objects for the cloth windows (none visible)
    gripper_track: true
    camera_matrices: true
    collection:
      - env:                          # = configs/collect/grasp.yaml
          num_objects: 4
          num_distractors: 0
          image_height: 48
          image_width: 64
          cameras: [front, side]
          action_space: xyz_yaw_grasp
        sampler:
          name: grasp_reflex
          std: [0.05, 0.05, 0.15, 0.17453292519943295]
          action_repeat: 3
          low: [-0.05, -0.05, -0.05, -0.39269908169872414]
          high: [0.05, 0.05, 0.05, 0.39269908169872414]
          z_threshold: 0.03
          release_probability: 0.05
          closed_opening_below: 0.08
          z_limits: [0.005, 0.2]
        num_trajectories: 1000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 0
        workers: 2
      - env:                          # = configs/collect/cloth.yaml
          num_objects: 0
          cloth: true
          image_height: 48
          image_width: 64
          cameras: [front, side]
          action_space: xyz_yaw_grasp
        sampler:
          name: cloth
          std: [0.05, 0.05, 0.15, 0.17453292519943295]
          action_repeat: 3
          low: [-0.05, -0.05, -0.05, -0.39269908169872414]
          high: [0.05, 0.05, 0.05, 0.39269908169872414]
          z_threshold: 0.02
          release_probability: 0.05
          near_table_height: 0.05
          lateral_scale: 0.25
          closed_opening_below: 0.08
          z_limits: [0.005, 0.2]
        num_trajectories: 1000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 0
        workers: 2
