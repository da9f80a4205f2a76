# Four times more push play data: configs/collect/push.yaml's sampler and scene with seed 1,
# so no trajectory repeats data/push's (trajectory i's seeds derive from (seed, i)). A separate
# data set rather than a bigger data/push: PlayDataModule splits each data_dir by itself, so
# with data_dir [data/push, data/push_seed1] data/push keeps its validation trajectories.
# For the more-data fine-tune, configs/dna_action_maps_finetune_more_data.yaml (2.4 min, 2 workers).
#   python -m vf_lightning collect --config configs/collect/push_seed1.yaml --workers 2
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
num_trajectories: 4000
trajectory_length: 30
trajectories_per_shard: 50
seed: 1
compression: gzip
compression_level: 4
workers: 1
output_dir: data/push_seed1
