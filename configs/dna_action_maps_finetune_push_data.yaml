# The first fine-tune (configs/dna_action_maps_finetune.yaml) continued on play data with more
# contact: data/push (1000 Gaussian trajectories) plus data/push_directed (2000 trajectories of
# the object_push sampler, configs/collect/push_directed.yaml: Gaussian play with straight pokes
# at the blocks). Layer it last:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml \
#       --config configs/dna_action_maps_finetune_push_data.yaml
# or `bash benchmarks/rebuild_push_stack.sh finetune_push_data` (collects data/push_directed first).
# Why (benchmarks/planning_results.md, session 35): most lost push tasks are a push the model gets
# wrong (it promises the block moves and it does not, or moves it the other way). In Gaussian play
# an object moves in 6.8 % of the (step, object) pairs (data/push; data/push_directed: 18.7 %).
# The stack's motion_weight 4 already draws mostly windows with motion, but inside them a block
# moves in 36 % of the steps (data/push_directed: 48 %), so with this mix about 1.5x as many of the
# steps a batch trains on are pushes, and they are aimed ones: central, off-centre (the block
# turns) and near misses. Five times the Gaussian data (session 31) added scenes, not contact.
# Measured (session 35, 35 min on 2 cores): push_cpu.yaml's ground-truth row, all 50 tasks, 16
# against the first fine-tune's 21 (paired -10 +- 6.5 points, p 0.23). Wrong-way pushes 8 -> 2,
# untouched tasks 17 -> 24: in 55 % of the replans no sample is predicted to move the block
# (first fine-tune 37 %). The replay probe's predicted progress of the oracle's pushes fell
# (+3.40 -> +2.52 of +5.52 px). push_cpu.yaml keeps the first fine-tune.
trainer:
  max_steps: 1500
  max_time: "00:01:00:00"
  default_root_dir: outputs/dna_finetune_push_data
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
    init_checkpoint: outputs/dna_finetune/checkpoints/last.ckpt
    track_weight: 0.01                # the first fine-tune's (0.03 did not help, session 30)
    lr: 0.0002                        # as the more-data and open-loop continuations
    lr_decay_steps: [500, 1500]
    end_lr: 0.00002
data:
  init_args:
    data_dir: [data/push, data/push_directed]
    collection:                       # one spec per data_dir, collected when missing
      - env: {num_objects: 2, num_distractors: 0, image_height: 48, image_width: 64, cameras: [front, side], action_space: xy}
        sampler: {name: gaussian, std: [0.05, 0.05], action_repeat: 3, low: [-0.05, -0.05], high: [0.05, 0.05]}
        num_trajectories: 1000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 0
        workers: 2
      - env: {num_objects: 2, num_distractors: 0, image_height: 48, image_width: 64, cameras: [front, side], action_space: xy}
        sampler: {name: object_push, std: [0.05, 0.05], action_repeat: 3, low: [-0.05, -0.05], high: [0.05, 0.05],
                  push_probability: 0.5, speed: [0.02, 0.05], max_angle: 0.5, overshoot: [0.02, 0.08]}
        num_trajectories: 2000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 2
        workers: 2
