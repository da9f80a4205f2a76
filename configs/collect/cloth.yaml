# Cloth play data (paper appendix "Improved Action Sampling Distributions"): the grasp reflex
# plus lateral motion scaled down by lateral_scale while the fingertips are below
# near_table_height, so the cloth is lifted and folded rather than dragged into a tangle.
# python -m vf_lightning collect --config configs/collect/cloth.yaml
env:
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
compression: gzip
compression_level: 4
workers: 1
output_dir: data/cloth
