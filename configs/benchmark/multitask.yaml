# One model, several skills (paper §7.5): pushing, grasp-and-place in 3D (both views) and
# cloth folding, against the calibrated-camera scripted baseline. The model must be trained on
# data with the grasp reflex (configs/collect/grasp.yaml + cloth.yaml).
#   python -m vf_lightning evaluate --config configs/benchmark/multitask.yaml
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
  max_steps: 60
env:
  num_objects: 1
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xyz_yaw_grasp
predictor:
  checkpoint: outputs/sna_grasp/checkpoints/last.ckpt   # python -m vf_lightning fit --config configs/sna_grasp.yaml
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
    initial_std: [0.05, 0.05, 0.15, 0.17453292519943295, 1.0]
    action_low: [-0.05, -0.05, -0.05, -0.3927, -1.0]
    action_high: [0.05, 0.05, 0.05, 0.3927, 1.0]
  reflex: true                # the grasp reflex for every candidate (the original's autograsp)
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
  - name: calibrated_camera
    mode: scripted
  - name: visual_mpc
    tracker: registration
    cost: {name: registration}
output_dir: outputs/benchmark/multitask
num_gifs: 3
num_threads: 1
