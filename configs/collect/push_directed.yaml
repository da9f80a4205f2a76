# Push play data with object-directed pokes (sampler object_push, vf_lightning/sampling/object_push.py):
# the Gaussian play of configs/collect/push.yaml, and at each decision (every 3 steps) of it a 0.5
# chance of a straight push at one of the two blocks, aimed within +-0.5 rad of the block,
# 2-5 cm per step, 2-8 cm past it. Same scene and image settings as data/push; seed 2, so no
# scene repeats data/push (seed 0) or data/push_seed1 (seed 1).
#   python -m vf_lightning collect --config configs/collect/push_directed.yaml --workers 2   # ~1.5 min
# Measured on 60 trajectories each (session 35, benchmarks/planning_results.md): an object moves
# (> 2 mm) in 16.8 % of the (step, object) pairs against 6.6 % with the Gaussian sampler, and
# 90 % of the trajectories move a block more than 1 cm against 47 %.
env:
  num_objects: 2
  num_distractors: 0
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
sampler:
  name: object_push
  std: [0.05, 0.05]          # the wander Gaussian = configs/collect/push.yaml's
  action_repeat: 3
  low: [-0.05, -0.05]
  high: [0.05, 0.05]
  push_probability: 0.5      # chance that a wander decision starts a push
  speed: [0.02, 0.05]        # m per step along the push line (0.05 = the action bound)
  max_angle: 0.5             # rad: the line is the bearing to the block turned by U(-0.5, 0.5)
  overshoot: [0.02, 0.08]    # m past the block's reference point
num_trajectories: 2000
trajectory_length: 30
trajectories_per_shard: 50
seed: 2
compression: gzip
compression_level: 4
workers: 1
output_dir: data/push_directed
