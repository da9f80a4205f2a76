# One model, several skills (paper §7.5) sized for a 2-core CPU: the 30 tasks of
# multitask.yaml (10 pushes, 10 grasp-and-lift to a 3D goal seen in both views, 10 cloth
# folds) with push_cpu.yaml's planner (iCEM 50/25/12 samples, 3 iterations, replan every 3
# steps, 45 steps). The model: DNA trained on grasp and cloth play data together
# (configs/dna_multitask.yaml, about 70 min on one thread).
# The paper's comparison ran visual MPC open loop, "no registration or tracking": here the
# designated pixels follow the model's own prediction (tracker: predictor); the
# ground-truth-tracked and simulator rows bound what tracking and the model cost.
#   python -m vf_lightning evaluate --config configs/benchmark/multitask_cpu.yaml \
#       --only '[visual_mpc]' --jobs 2
suite:
  name: multitask
  families:
    - name: push
      num_tasks: 10
    - name: lift
      num_tasks: 10
    - name: cloth_fold
      num_tasks: 10
      env: {cloth: true, num_objects: 0}
  seed: 4000
  max_steps: 45
env:
  num_objects: 1
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xyz_yaw_grasp
predictor:
  checkpoint: outputs/dna_multitask/checkpoints/last.ckpt   # python -m vf_lightning fit --config configs/dna_multitask.yaml
  device: cpu
  precision: auto
  conv_backend: auto
planner:
  horizon: 13
  replan_every: 3
  warm_start: true
  optimizer:
    name: icem
    num_samples: 50
    num_iterations: 3
    num_elites: 5
    population_decay: 2.0
    action_repeat: 3
    initial_std: [0.05, 0.05, 0.15, 0.17453292519943295, 1.0]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05, -0.05, -0.3927, -1.0]
    action_high: [0.05, 0.05, 0.05, 0.3927, 1.0]
    inadmissible: resample
  # The reflex as the robot's gripper controller for every candidate, not only the sampler's
  # first iteration (the original's autograsp environments). Without it the simulator as the
  # model lifted 1 of 10 blocks: CEM's refit drops the close at the bottom of a descent.
  reflex: true
  sampler:                    # the grasp play-data distribution (configs/collect/grasp.yaml)
    name: grasp_reflex
    std: [0.05, 0.05, 0.15, 0.17453292519943295]
    action_repeat: 3
    low: [-0.05, -0.05, -0.05, -0.39269908169872414]
    high: [0.05, 0.05, 0.05, 0.39269908169872414]
    z_threshold: 0.03
    release_probability: 0.05
    closed_opening_below: 0.08
    z_limits: [0.005, 0.2]
rows:
  - name: random
    mode: random
  # The paper's hand-engineered baseline: grasp at the designated pixel, lift, carry to the
  # goal pixel, open loop through the exact camera matrices. Here it also knows the object's
  # yaw from the simulator; the _fixed_yaw row grasps at yaw 0 (what the pixels tell it).
  - name: calibrated_camera
    mode: scripted
  - name: calibrated_camera_fixed_yaw
    mode: scripted
    tracker_options: {orientation: fixed}
  # The paper's visual MPC row: the designated pixels are propagated by the model.
  - name: visual_mpc
    tracker: predictor
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: visual_mpc_ground_truth
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
  # The planner's upper bound: the simulator as the model, ground-truth tracking.
  - name: simulator_oracle
    model: simulator
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
  # The same with the paper's sample count (M = 200, 10 elites; iCEM 200/100/50): how much of
  # the oracle's lift failures is search. About 2.8 s per replan on lift tasks; run on the lift
  # family (--tasks 10:20): cloth replans take 4x the M = 50 oracle's 5-8 s.
  - name: simulator_oracle_m200
    model: simulator
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
    optimizer: {num_samples: 200, num_elites: 10}
output_dir: outputs/benchmark/multitask_cpu
num_gifs: 3
num_threads: 1
loggers:
  - class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args: {save_dir: outputs/benchmark/multitask_cpu, name: tensorboard}
