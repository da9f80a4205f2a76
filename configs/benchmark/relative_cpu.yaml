# Relative arrangements (paper §VII-C, "push A to the <direction> of B", any absolute position
# counts) sized for a 2-core CPU: the suite of relative.yaml with push_cpu.yaml's planner
# (max_steps 45, replan every 3 steps, iCEM with M = 50 decaying to 12) and the planning DNA
# (before push_cpu.yaml's fine-tune), which was trained on two-object play data
# (configs/collect/push.yaml) and plans here with the front camera only. Every row gets the same goal specification: the task's five
# rendered examples of success (TaskSpec.goal_examples: the task's own pair in the task's
# direction at random absolute positions, yaws and arm poses), as in the paper.
#   python -m vf_lightning evaluate --config configs/benchmark/relative_cpu.yaml --tasks 0:24 --jobs 2
# Checkpoints: the predictor of configs/dna_action_maps_scratch.yaml (see push_cpu.yaml),
# fit --config configs/caml.yaml (classifier) and fit --config configs/dsae.yaml (DSAE).
# Results: benchmarks/planning_results.md.
suite:
  name: relative
  families:
    - name: relative
      num_tasks: 24
      options:
        num_goal_examples: 5      # paper: five positive examples
  seed: 3000
  max_steps: 45
env:
  num_objects: 2
  image_height: 48
  image_width: 64
  cameras: [front]
  action_space: xy
predictor:
  checkpoint: outputs/dna_action_maps/checkpoints/last.ckpt
  device: cpu
  precision: auto
  conv_backend: auto
  chunk_size: null
planner:
  horizon: 13
  replan_every: 3
  warm_start: true
  pixel_sigma: 0.0
  optimizer:
    name: icem
    num_samples: 50
    num_iterations: 3
    num_elites: 5
    population_decay: 2.0
    action_repeat: 3
    initial_std: [0.05, 0.05]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
    inadmissible: resample
  sampler:
    name: gaussian
    std: [0.05, 0.05]
    action_repeat: 3
    low: [-0.05, -0.05]
    high: [0.05, 0.05]
rows:
  - name: random
    mode: random
  # The paper's classifier cost: 1 - p where the adapted classifier's p >= 0.5, else 1.
  - name: classifier
    cost: {name: classifier, checkpoint: outputs/caml/checkpoints/last.ckpt, num_steps: 1}   # adapt as in meta-training
  # The same classifier, cost -log p: a preference among samples the classifier doubts
  # (the thresholded cost is flat, 1, wherever every sample's p < 0.5).
  - name: classifier_neg_log
    cost: {name: classifier, checkpoint: outputs/caml/checkpoints/last.ckpt, num_steps: 1, mode: neg_log}
  - name: dsae_latent_distance
    cost:
      class_path: vf_lightning.planning.latent_cost.LatentDistanceCost
      init_args: {checkpoint: outputs/dsae/checkpoints/last.ckpt}
  # Pixel error to the nearest of the same five examples (the paper's "same assumptions").
  - name: pixel_error
    cost: {name: image_mse, reference: nearest_example}
  # The simulator as the model with the classifier cost: what the classifier alone costs
  # (the paper's split of failures into prediction/planning and classifier errors).
  - name: simulator_classifier
    model: simulator
    cost: {name: classifier, checkpoint: outputs/caml/checkpoints/last.ckpt, num_steps: 1}   # adapt as in meta-training
  # The planner's upper bound: the simulator as the model pushing A to the task's own goal
  # pose (the designated pixels of A and B with their goal pixels, ground-truth tracking).
  - name: simulator_oracle
    model: simulator
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
output_dir: outputs/benchmark/relative_cpu
num_gifs: 1
num_threads: 1
loggers:
  - class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args: {save_dir: outputs/benchmark/relative_cpu, name: tensorboard}
