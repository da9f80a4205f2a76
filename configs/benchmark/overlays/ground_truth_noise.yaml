# Diagnostic rows: the ground-truth tracker with independent Gaussian noise added to each
# estimate (GroundTruthTracker(noise_px), std per coordinate), everything else as in the
# ground_truth_registration row. They measure how much a tracker error of the registration
# network's size costs the planner, apart from the registration cost's several sources and
# lambda weights. 1 px per coordinate is a mean radial error of about 1.25 px (the
# registration row: 0.9-1.5 px, benchmarks/replay_trackers.py). This file replaces the rows:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/ground_truth_noise.yaml --only '[ground_truth_noise_1px]' ...
rows:
  - name: ground_truth_noise_1px
    tracker: ground_truth
    tracker_options: {noise_px: 1.0}
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: ground_truth_noise_2px
    tracker: ground_truth
    tracker_options: {noise_px: 2.0}
    cost: {name: pixel_distance, final_step_weight: 10.0}
