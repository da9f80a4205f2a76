# Self-supervised registration network (paper §4.2, DESIGN.md §6), trained on the same push
# play data as the video predictor; the data set is collected first if data/push is missing.
#   python -m vf_lightning fit --config configs/registration.yaml
# The paper ran 60k steps with h ramping 1 -> 8 over the first 20k. This default is sized for
# the 2-core CPU: 2000 steps at batch 8 (16 pairs) took 35 min at about 1 it/s on one core beside
# a second job; 0.78 s/step on one idle core since the features of each image are computed once
# (benchmarks/registration_results.md, session 6). The curriculum scales with max_steps.
#
# The network uses the correlation head (a search over displacements, DESIGN.md "Models").
# head: flow is the paper's regression network; with it set match_weight 0.
seed_everything: 0
model:
  class_path: vf_lightning.models.registration_module.RegistrationModule
  init_args:
    network:
      class_path: vf_lightning.models.registration.RegistrationNetwork
      init_args:
        in_channels: 3
        # conv3x3 + bilinear x0.5 three times, conv3x3 + bilinear x2 three times. The original
        # widths are [32, 64, 128] / [64, 32, 16]; half of them keeps this CPU default short.
        down_channels: [16, 32, 64]
        up_channels: [32, 16, 16]
        kernel_size: 3
        flow_kernel_size: 5            # final 5x5 conv (orig; -> the 2-channel flow with head: flow)
        norm: instance
        skip_connections: true
        head: correlation              # flow: the paper's stacked-pair flow regression
        max_displacement: 12           # px: the largest motion the search covers
        correlation_stride: 2          # features pooled x2, candidates 2 px apart (13x13 of them)
        feature_channels: 16
        initial_scale: 10.0            # starting inverse temperature of the softmax (learned)
    loss:
      class_path: vf_lightning.models.registration.UnFlowLoss
      init_args:
        photometric_weight: 1.0        # Charbonnier, alpha 0.45, epsilon 1e-3 (UnFlow)
        census_weight: 1.0             # ternary census (window: census_radius below)
        smoothness_weight: 1.0         # second order, x, y and both diagonals
        alpha: 0.45
        epsilon: 0.001
        census_radius: 2               # 5x5 (UnFlow 7x7: radius 3), half the cost here
        occlusion_masking: false       # forward-backward check (UnFlow alpha1 0.01, alpha2 0.5)
        fb_weight: 0.2
        mask_out_of_bounds: true
        scales: [1.0, 0.5, 0.25]       # full, 1/2 and 1/4 resolution terms
        change_weight: 10.0            # >0: data terms weigh pixels where |I_t - I_t+h| > threshold 1 + w times
        change_threshold: 0.05
        change_radius: 2               # dilation of the changed mask (px)
        match_weight: 1.0              # expected data cost over the correlation head's candidates
        match_pixels: 128              # pixels per pair it is evaluated on, drawn by the change weights
        warp_weight: 1.0               # UnFlow's warped-image data terms (0: matching and smoothness only)
    learning_rate: 0.001
    h_min: 1
    h_max: 8                           # orig
    curriculum_fraction: 0.3333333333  # orig 20k of 60k steps
    gap_sampling: uniform
    panel_every_n_steps: 300
    panel_examples: 4
    rotation_deg: 0.0                  # turned pairs: the largest in-plane turn of a pair's second frame
    rotation_probability: 0.0          # share of training pairs turned (0: the paper's training;
                                       # configs/registration_turned.yaml turns half of them)
data:
  class_path: vf_lightning.data.datamodule.PlayDataModule
  init_args:
    data_dir: data/push
    context_frames: 1                  # windows of h_max + 1 = 9 frames: pairs (t, t + h) inside
    horizon: 8
    batch_size: 8                      # x 2 views = 16 pairs, registered both ways
    num_workers: 0                     # reading 9-frame windows is cheap next to the step
    val_fraction: 0.1
    seed: 0
    collection:                        # = configs/collect/push.yaml: collected when data/push is missing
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
      workers: 1
trainer:
  accelerator: auto
  max_steps: 2000
  log_every_n_steps: 25
  val_check_interval: 500
  check_val_every_n_epoch: null
  limit_val_batches: 4
  default_root_dir: runs/registration
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tensorboard
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 250          # divides max_steps: the final weights are saved (Lightning refreshes
                                          # last.ckpt only on a save, not when max_steps ends the run)
        save_top_k: -1
