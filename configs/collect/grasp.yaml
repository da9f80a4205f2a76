# Push-and-grasp play data with the grasp reflex (paper §5): the gripper closes whenever the
# fingertips drop below z_threshold, carries what it caught, and lets go at random
# (release_probability per step). With 4 L-blocks 12-14% of trajectories grasp and lift
# one (measured; paper: ~20%); measure with benchmarks/bench_collect.py.
# python -m vf_lightning collect --config configs/collect/grasp.yaml
env:
  num_objects: 4
  num_distractors: 0
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xyz_yaw_grasp
sampler:
  name: grasp_reflex
  std: [0.05, 0.05, 0.15, 0.17453292519943295]   # dx, dy, dz (m), dyaw (rad = pi/18): orig
  action_repeat: 3
  low: [-0.05, -0.05, -0.05, -0.39269908169872414]  # = env max_delta_xy/z/yaw
  high: [0.05, 0.05, 0.05, 0.39269908169872414]
  z_threshold: 0.03          # fingertip height (m) below which the gripper closes
  release_probability: 0.05  # per step, closed and above the threshold
  closed_opening_below: 0.08 # planning start: opening (m) below this = gripper closed
  z_limits: [0.005, 0.2]     # clamp of the cumulative predicted height (env workspace z: 0.002-0.2; both below z_threshold)
num_trajectories: 1000
trajectory_length: 30
trajectories_per_shard: 50
seed: 0
compression: gzip
compression_level: 4
workers: 1
output_dir: data/grasp
