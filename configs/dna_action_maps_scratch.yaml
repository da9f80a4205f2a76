# The DNA baseline of the multiobj suite (paper Table 1: SNA vs DNA), trained exactly like the
# planning SNA predictor except for `variant: dna`. Layer it last, after the SNA stack:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml
# Same data, schedule, loss weights, action maps and 2600 steps (about 1.5 h on 2 CPU cores) as
# outputs/sna_s16_2600.ckpt, so the two rows of configs/benchmark/multiobj_cpu.yaml differ in
# the one thing the paper compares: DNA composites the transformed images only, without the
# untransformed previous frame and the first-frame skip connection (so an occluded object must
# be carried by the flows). The output folder is outputs/dna_action_maps; the callbacks are
# restated because a YAML list replaces the earlier one whole.
trainer:
  default_root_dir: outputs/dna_action_maps
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: outputs/dna_action_maps
      name: tensorboard
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # snapshots for picking
      init_args:
        dirpath: outputs/dna_action_maps/checkpoints
        filename: step-{step}
        save_top_k: -1
        every_n_train_steps: 250
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # last.ckpt for --ckpt_path last
      init_args:
        dirpath: outputs/dna_action_maps/checkpoints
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
        variant: dna
