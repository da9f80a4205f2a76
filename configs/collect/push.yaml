# Push play data (paper §5, the "without grasping reflex" data set): the gripper stays at
# push height and moves by Gaussian x/y deltas (orig std 0.05), each held for 3 steps.
# python -m vf_lightning collect --config configs/collect/push.yaml [--workers 2]
env:
  num_objects: 2
  num_distractors: 0
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
sampler:
  name: gaussian
  std: [0.05, 0.05]          # dx, dy (m); orig xy std
  action_repeat: 3
  low: [-0.05, -0.05]        # = env max_delta_xy: stored actions are the executed ones
  high: [0.05, 0.05]
num_trajectories: 1000
trajectory_length: 30        # T (orig)
trajectories_per_shard: 50
seed: 0
compression: gzip
compression_level: 4
workers: 1
output_dir: data/push
