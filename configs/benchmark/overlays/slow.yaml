# Plan slower pushes: the planner's actions bounded to 0.03 m per control step (0.6 m/s)
# instead of the play data's 0.05 (1 m/s). Why (benchmarks/push_slide.py, session 49, 4 pushes a
# setting): pushed at 1 m/s a block goes on 7.4 cm on average (up to 10.2) after the last push
# action, more than the tasks' 5 cm success radius (the gripper's position controller itself runs
# on 3.6 cm); at 0.6 m/s 3.0 cm (up to 3.8), at 0.4 m/s 1.3. More friction does not cure it
# (1.5: 6.8 cm at 1 m/s). The approach rows failed by overshooting the goal. Everything else as in the
# file it is layered on; a later --config replaces the whole optimizer and sampler mappings,
# so both are restated here with the bound and the stds at 0.03:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/search_both.yaml --config configs/benchmark/overlays/approach.yaml \
#       --config configs/benchmark/overlays/slow.yaml --planner.seed_offset 2 --only '[ground_truth_approach]' ...
# The learned model was trained on play data drawn with std 0.05, so 0.03-bounded plans stay
# inside what it has seen. Not the paper's setting; no default row uses it.
planner:
  optimizer:
    name: icem
    num_samples: 50
    num_iterations: 3
    num_elites: 5
    population_decay: 2.0
    action_repeat: 3
    initial_std: [0.03, 0.03]
    warm_start_std_factor: 0.5
    action_low: [-0.03, -0.03]
    action_high: [0.03, 0.03]
    inadmissible: resample
    tie_tolerance: 0.0
  sampler:
    name: gaussian
    std: [0.03, 0.03]
    action_repeat: 3
    low: [-0.03, -0.03]
    high: [0.03, 0.03]
