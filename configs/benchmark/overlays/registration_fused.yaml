# Diagnostic rows: the registration tracker gives the planner one pixel per designated pixel,
# the lambda-weighted mean of its sources (RegistrationTracker(fuse=True)), scored by the
# pixel_distance cost as in the ground-truth row. The paper's row (registration cost) plans
# from every source and weighs their costs by lambda instead. Against the registration row
# it isolates the weighted multi-source cost; against ground_truth_noise_1px (similar error
# size) an error correlated with what the robot did. This file replaces the rows:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/registration_fused.yaml --only '[registration_fused]' ...
# Layer overlays/search_both.yaml after it for the search that follows the block.
rows:
  - name: registration_fused
    tracker: registration
    tracker_options: {fuse: true}
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: simulator_registration_fused
    model: simulator
    tracker: registration
    tracker_options: {fuse: true}
    cost: {name: pixel_distance, final_step_weight: 10.0}
