# The first fine-tune (configs/dna_action_maps_finetune.yaml) trained on 5x the play data:
# data/push (1000 trajectories) plus data/push_seed1 (4000, the same sampler with seed 1),
# continued from the first fine-tune's weights at a lower learning rate. Layer it last:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml --config configs/dna_action_maps_finetune.yaml \
#       --config configs/dna_action_maps_finetune_more_data.yaml
# or `bash benchmarks/rebuild_push_stack.sh finetune_more_data` (collects data/push_seed1 first).
# Why (benchmarks/planning_results.md, sessions 30-31): with exact tracking the learned model
# solves 38-47 % of the push suite where the simulator as the model solves 80-84 %, a 3x
# heavier track loss did not move it, and 13-15 of 32 outcomes flip between two fine-tunes of
# the same data: the model's pushes are under-determined by 1000 trajectories, in which an
# object moves in about 13 % of the steps. data/push keeps its own validation split (each
# data_dir is split by itself with the same seed), so val/* mixes 100 of data/push's held-out
# trajectories with 400 of data/push_seed1's; the like-for-like number is a `validate` run on
# data/push alone (the command is in planning_results).
# Measured (session 31, 56 min on 2 cores): held-out object track error 2.90 -> 2.88 px on
# data/push and 2.60 -> 2.52 px on data/push_seed1 (PSNR 26.27 -> 26.35, 26.09 -> 26.15 dB);
# closed loop, push_cpu.yaml tasks 0-31: ground truth 13 against the first fine-tune's 15,
# registration 9 against 11 (paired -6 +- 10 and -6 +- 11 points), so push_cpu.yaml keeps the
# first fine-tune. The first fine-tune already generalised to unseen play (2.60 px on the new
# data against 2.90 on its own held-out split): 1000 trajectories were not the limit.
trainer:
  max_steps: 2500
  max_time: "00:01:30:00"
  default_root_dir: outputs/dna_finetune_more_data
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
    lr: 0.0002                        # the first fine-tune: 3e-4 -> 3e-5; this one starts lower
    lr_decay_steps: [1000, 2500]
    end_lr: 0.00002
data:
  init_args:
    data_dir: [data/push, data/push_seed1]
    collection:                       # one spec per data_dir, collected when missing
      - env: {num_objects: 2, num_distractors: 0, image_height: 48, image_width: 64, cameras: [front, side], action_space: xy}
        sampler: {name: gaussian, std: [0.05, 0.05], action_repeat: 3, low: [-0.05, -0.05], high: [0.05, 0.05]}
        num_trajectories: 1000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 0
        workers: 2
      - env: {num_objects: 2, num_distractors: 0, image_height: 48, image_width: 64, cameras: [front, side], action_space: xy}
        sampler: {name: gaussian, std: [0.05, 0.05], action_repeat: 3, low: [-0.05, -0.05], high: [0.05, 0.05]}
        num_trajectories: 4000
        trajectory_length: 30
        trajectories_per_shard: 50
        seed: 1
        workers: 2
