# The paper's CEM in place of push_cpu.yaml's iCEM, everything else the same (a later --config
# replaces the whole planner.optimizer mapping):
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/cem.yaml --only '[registration]' ...
# Session 16 ran the push_cpu rows with exactly this block (28.6-29.9 s per replan, two jobs).
planner:
  optimizer:
    name: cem
    num_samples: 50           # M (orig 200)
    num_iterations: 3
    num_elites: 5             # orig 10 of 200
    action_repeat: 3          # 5 actions x repeat 3 (orig)
    initial_std: [0.05, 0.05]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
    inadmissible: resample
    tie_tolerance: 0.0
