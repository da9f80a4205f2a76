# Diagnostic rows: the ground-truth row with other planner random streams on the same tasks
# (planner.seed_offset: each task's planner is seeded with the task's seed plus the offset;
# the scene and the goal stay the task's). Compared task by task with the ground-truth row
# (benchmarks/compare_rows.py) they measure how many outcomes change from the planner's
# sampling alone: the noise floor of every paired comparison of two rows. This file replaces
# the rows:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/planner_seed.yaml --only '[ground_truth_seed1]' ...
# Any row takes the same override; `--planner.seed_offset N` shifts every row of a run.
rows:
  - name: ground_truth_registration   # offset 0: the suite's own row
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: ground_truth_seed1
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
    planner: {seed_offset: 1}
  - name: ground_truth_seed2
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
    planner: {seed_offset: 2}
