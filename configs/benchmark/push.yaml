# Long-distance pushing: paper Table 2 and its simulated 50-task benchmark (appendix).
# One L-block, goal 0.2-0.25 arena widths away in a random direction, 120 steps.
#   python -m vf_lightning evaluate --config configs/benchmark/push.yaml [--tasks 0:10]
#   [--only [registration]] [--shard_index i --num_shards n]; then `--merge true` (+ --merge_from DIR ...)
# Checkpoints: train with `fit --config configs/sna.yaml` and `fit --config configs/registration.yaml`
# and point the paths below at their last.ckpt.
suite:
  name: push
  families:
    - name: push
      num_tasks: 50
  seed: 1000
  max_steps: 120
env:
  num_objects: 1
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
predictor:
  checkpoint: outputs/sna/checkpoints/last.ckpt
  device: cpu
  precision: auto            # bf16 autocast where native (~1.7x on AMX CPUs), else fp32 ("32", "bf16")
  conv_backend: auto         # fp32 on CPU: oneDNN off (1.2x on AVX2); bf16: oneDNN ("onednn", "native")
  chunk_size: null
registration:
  checkpoint: runs/registration/tensorboard/version_0/checkpoints/last.ckpt
  window: 2
  use_start: true
  use_goal: true
planner:
  horizon: 13                 # 15-frame sequences, 2 context frames (orig)
  replan_every: 1             # paper Alg. 1
  warm_start: true            # paper appendix
  pixel_sigma: 0.0
  optimizer:
    name: cem
    num_samples: 200          # M (orig)
    num_iterations: 3
    num_elites: 10
    action_repeat: 3          # 5 actions x repeat 3 (orig)
    initial_std: [0.05, 0.05]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
    inadmissible: resample
  sampler:                    # the push play-data distribution (configs/collect/push.yaml)
    name: gaussian
    std: [0.05, 0.05]
    action_repeat: 3
    low: [-0.05, -0.05]
    high: [0.05, 0.05]
rows:
  - name: random
    mode: random
  - name: calibrated_camera
    mode: scripted
  - name: predictor_propagation
    tracker: predictor
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: registration
    tracker: registration
    cost: {name: registration, final_step_weight: 10.0}
  - name: opencv
    tracker: opencv
    tracker_options: {box_size: 10, upscale: 4}
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: ground_truth_registration
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: simulator_oracle
    model: simulator
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
    optimizer: {num_samples: 50}   # MuJoCo executes every sample: ~0.5 ms per step here
  # The trackers with the simulator as the model: the model is exact, so these rows isolate
  # what each tracker's error costs in closed loop (compare simulator_oracle, ground truth).
  - name: simulator_registration
    model: simulator
    tracker: registration
    cost: {name: registration, final_step_weight: 10.0}
    optimizer: {num_samples: 50}
  - name: simulator_opencv
    model: simulator
    tracker: opencv
    tracker_options: {box_size: 10, upscale: 4}
    cost: {name: pixel_distance, final_step_weight: 10.0}
    optimizer: {num_samples: 50}
output_dir: outputs/benchmark/push
num_gifs: 3
num_threads: 1                # 2 shared cores: one intra-op thread is faster than two
loggers:
  - class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args: {save_dir: outputs/benchmark/push, name: tensorboard}
