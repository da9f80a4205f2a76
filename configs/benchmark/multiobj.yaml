# Multi-objective pushing through occlusion (paper Table 1): move one object to its goal
# while a second one must stay where it is (designated pixel with goal = its start); the
# gripper may occlude the stationary object. SNA (skip connections) vs DNA.
#   python -m vf_lightning evaluate --config configs/benchmark/multiobj.yaml
suite:
  name: multiobj
  families:
    - name: multiobj
      num_tasks: 20
  seed: 2000
  max_steps: 60
env:
  num_objects: 2
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
predictor:
  checkpoint: outputs/sna/checkpoints/last.ckpt
  device: cpu
  precision: auto            # bf16 autocast where native (~1.7x on AMX CPUs), else fp32 ("32", "bf16")
  conv_backend: auto         # fp32 on CPU: oneDNN off (1.2x on AVX2); bf16: oneDNN ("onednn", "native")
registration:
  checkpoint: runs/registration/tensorboard/version_0/checkpoints/last.ckpt
planner:
  horizon: 13
  replan_every: 1
  warm_start: true
  optimizer:
    name: cem
    num_samples: 200
    num_iterations: 3
    num_elites: 10
    action_repeat: 3
    initial_std: [0.05, 0.05]
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
  sampler:
    name: gaussian
    std: [0.05, 0.05]
    action_repeat: 3
    low: [-0.05, -0.05]
    high: [0.05, 0.05]
rows:
  - name: dna
    checkpoint: outputs/dna/checkpoints/last.ckpt   # fit --config configs/dna.yaml
    tracker: predictor
    cost: {name: pixel_distance}
  - name: sna
    tracker: predictor
    cost: {name: pixel_distance}
output_dir: outputs/benchmark/multiobj
num_gifs: 3
num_threads: 1
