# Long-distance pushing sized for a 2-core CPU (issue 7): the push suite of push.yaml with the
# planner cut to what one core runs in minutes per task. Differences from push.yaml (the paper's
# settings), each measured or taken from the original code:
#   * max_steps 45 (orig benchmark agents: T = 50 commands per episode; push.yaml keeps 120);
#   * replan_every 3 = one repeated action (the original registration benchmark's
#     replan_interval 3; Alg. 1 replans every step);
#   * M = 50 samples, 5 elites (orig M = 200, 10 elites: selection fraction 0.05 -> 0.1).
# One replan (3 CEM iterations x 50 samples x 2 views x 15 frames, bf16, 1 thread) took
# 17-50 s wall with two jobs on this VM's steal-heavy cores (~17 s idle: 3 rollouts of ~5.5 s);
# 15 replans per task: 4-13 min per task and learned-model row; the oracle row 2.6 s per
# replan. Session 16 (fewer copies in the SNA step): 25.4 s alone, 27.6-29.5 s with two jobs
# (13.9-14.8 s of throughput), 7.2-7.5 min per task. Results: benchmarks/planning_results.md.
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml --tasks 0:10 \
#       --only '[predictor_propagation]' [--shard_index i --num_shards n]
suite:
  name: push
  families:
    - name: push
      num_tasks: 50
  seed: 1000
  max_steps: 45
env:
  num_objects: 1
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
predictor:
  # The push planning predictor (session 25): the DNA of the SNA planning stack (fit --config
  # configs/sna.yaml --config configs/sna_planning.yaml --config configs/sna_action_maps.yaml
  # --config configs/sna_action_maps_scratch.yaml --config configs/dna_action_maps_scratch.yaml;
  # 63 min on 2 cores), fine-tuned with a 3.3x heavier track loss (the same command with
  # --config configs/dna_action_maps_finetune.yaml last; 56 min). Ground-truth row: 40 % of
  # the 50 tasks; on the 31 that the DNA before the fine-tune also ran on the same machine,
  # 15 against 5 (paired +32 +- 11 points, sign test p 0.013; benchmarks/planning_results.md,
  # session 25). Session 22's DNA
  # without the fine-tune: --predictor.checkpoint outputs/dna_action_maps/checkpoints/last.ckpt;
  # the SNA predictor: outputs/sna_action_maps/checkpoints/last.ckpt.
  checkpoint: outputs/dna_finetune/checkpoints/last.ckpt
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
  replan_every: 3             # orig registration benchmark (Alg. 1: every step)
  warm_start: true            # paper appendix
  pixel_sigma: 0.0
  # iCEM (Pinneri et al. 2020) with population decay 2: 50, 25, 12 samples in the 3 iterations
  # (+ 2 reused elites each, + the mean in the last), 0.61 of CEM's 150 rollouts per replan.
  # Session 17: 12.7 s per replan with two jobs (a 50-task row about 1.4 h); success on tasks
  # 0:10 within the noise of plain CEM's (benchmarks/planning_results.md). The paper's CEM:
  # add --config configs/benchmark/overlays/cem.yaml after this file.
  optimizer:
    name: icem
    num_samples: 50           # M in the first iteration (orig 200)
    num_iterations: 3
    num_elites: 5             # orig 10 of 200
    population_decay: 2.0     # iteration i draws M / 2**i samples (at least 2 K)
    # iCEM's defaults, not restated so that session 17's results keep their fingerprint:
    # noise_beta 2.0 (coloured noise ~1/f**2 over the 5 repeated decisions; 0 = white, as CEM),
    # elite_fraction_kept 0.3 (elites carried into the next iteration, re-evaluated),
    # momentum 0.1 (refit = 0.1 old + 0.9 elite statistics), add_mean_last_iteration true.
    action_repeat: 3          # 5 actions x repeat 3 (orig)
    initial_std: [0.05, 0.05]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
    inadmissible: resample
    tie_tolerance: 0.0        # costs within this share of the median cost of the best are ties, elites drawn
                              # among them (0 = plain ranking; session 14, benchmarks/planning_results.md)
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
  # The trackers with the simulator as the model: the model is exact, so these rows isolate
  # what each tracker's error costs in closed loop (compare simulator_oracle, ground truth).
  - name: simulator_registration
    model: simulator
    tracker: registration
    cost: {name: registration, final_step_weight: 10.0}
  - name: simulator_opencv
    model: simulator
    tracker: opencv
    tracker_options: {box_size: 10, upscale: 4}
    cost: {name: pixel_distance, final_step_weight: 10.0}
output_dir: outputs/benchmark/push_cpu
num_gifs: 3
num_threads: 1                # 2 shared cores: one intra-op thread is faster than two
loggers:
  - class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args: {save_dir: outputs/benchmark/push_cpu, name: tensorboard}
