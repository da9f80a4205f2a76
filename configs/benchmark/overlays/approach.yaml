# Rows whose pixel cost adds a pull of the commanded fingertip toward each block's push point,
# the side away from its goal (vf_lightning/planning/approach_cost.py): it breaks the ties of
# the replans in which the learned model predicts no sample to move the block (37-55 % of them,
# benchmarks/planning_results.md sessions 18 and 35). Not the paper's cost; the same tasks,
# trackers and planner as push_cpu.yaml's rows of the same tracker, to pair with them:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/search_both.yaml --config configs/benchmark/overlays/approach.yaml \
#       --planner.seed_offset 2 --predictor.checkpoint CKPT --only '[ground_truth_approach]' ...
#   python benchmarks/compare_rows.py --a OUT:ground_truth_registration --b OUT_APPROACH:ground_truth_approach
# The *_stop rows also charge the fingertip for going past the stop line, offset_px short of
# the goal (overshoot_weight: cost per px; session 49: every ground-truth approach failure was
# an overshoot). 4 per px: a fingertip 5 px past outweighs a predicted progress of about 1 px
# (about 22 cost units per px at H = 13, final-step weight 10).
# The *_fade rows let each pixel's pull fade out linearly within fade_px of its goal (4 px, about
# the tasks' 5 cm success radius at 64-px width, 3.1-4.9 px): session 49's replays found blocks
# that had reached the goal pushed off it again, the fingertip drawn to a push point whose
# direction is noise there.
# registration_approach_half: the registration row with weight 0.5. The registration cost
# normalises its lambdas to sum to 1 over views, sources and pixels, while pixel_distance (the
# ground-truth rows' base) sums over the views with weight 1 each, so with two views the same
# weight pulls twice as hard against the registration base as against the ground-truth one
# (session 50). Half the weight gives the registration row the ground-truth row's balance.
# propagation_approach: predictor propagation (push_cpu.yaml's predictor_propagation row, whose
# pixel_distance base has the ground-truth row's scale) with the same pull, so issue 7's
# registration - propagation target can be read with the approach cost on both sides.
# ground_truth_approach_noise_1px: ground_truth_approach with 1 px of Gaussian noise per
# coordinate on every estimate (GroundTruthTracker noise_px; mean error about 1.25 px, the
# registration tracker's size on these rows): how much of the registration row's gap to the
# ground-truth row an error of that size explains, with this cost (session 27 did it for the
# plain pixel distance: about half).
# registration_approach_half_plane: registration_approach_half with the tracker's views fused
# on the block's plane (RegistrationTracker plane_fusion, session 50: offline on that row's
# frames, -0.20 +- 0.07 px per episode).
# The *_front rows charge the fingertip for cutting into the block from its goal side or its
# sides on the way to the push point (front_weight per px inside front_radius_px of the
# designated pixel; approach_cost.front_incursion). Session 51 (benchmarks/push_sides.py): in
# seed 3's registration rows most windows that moved a block away from its goal began with the
# gripper on the block's goal side. The radius is the block's reach, not the push point's
# offset: the designated point is the middle of an L-block's long arm, and the block (arms of
# 9-13.5 and 4.5-9 cm at object_scale 1.5) reaches up to 5-11 cm (about as many px) from it
# along its long arm, a median 3.2 cm toward its goal; in task 0 the gripper pushed the block the
# wrong way from 8-11 cm off the point, on the long arm's side, and with a 4-px radius the term
# left that plan unchanged. 4 per px on the pixel-distance base (a cut 4 px deep straight
# ahead costs 16, less than a predicted progress of 1 px, about 22), half that on the
# registration base (whose scale is half, session 50).
# The *_delay rows add delay_px (1 px per action) to the closest pass for each action before it
# (approach_cost.push_point_distance): session 52's replays of seed 3's rows (tasks 0-19) found
# the block still in 61-72 % of the replanning windows that began away from its goal, with the
# gripper on average 18 cm from the push point, travelling 9 cm per window and gaining 3.4 cm
# on it (ground truth; 3.0 registration, 1.6 propagation). The closest pass counts a pass at the
# horizon's end as one at its start, so each replan can put the approach off. 1 px per action
# is a quarter of the fingertip's top speed (0.05 m per action, about 4 px).
# The *_approach_mean rows score each predicted designated-pixel map by its mean's distance to
# the goal (PixelDistanceCost / RegistrationCost of_mean) instead of the expected distance
# (eq. 2), which grows as a map spreads out. Session 52's trace of the ground-truth approach
# row (seed 3, task 0) found the samples that come nearer the push point predicted to cost
# more (the pull's rank correlation with the total cost -0.27 and -0.47 in the first two
# replans); a model unsure of contact spreads the map, and the expected distance charges that.
# This file replaces the rows. Results: benchmarks/planning_results.md, sessions 48 and 49.
rows:
  - name: ground_truth_approach
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0}
  - name: registration_approach
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0}
  - name: ground_truth_approach_stop
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, overshoot_weight: 4.0}
  - name: registration_approach_stop
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, overshoot_weight: 4.0}
  - name: ground_truth_approach_fade
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, fade_px: 4.0}
  - name: registration_approach_fade
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, fade_px: 4.0}
  - name: registration_approach_half
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 0.5, offset_px: 4.0}
  - name: propagation_approach
    tracker: predictor
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0}
  - name: ground_truth_approach_noise_1px
    tracker: ground_truth
    tracker_options: {noise_px: 1.0}
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0}
  - name: registration_approach_half_plane
    tracker: registration
    tracker_options: {plane_fusion: true}
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 0.5, offset_px: 4.0}
  - name: ground_truth_approach_front
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, front_weight: 4.0, front_radius_px: 10.0}
  - name: registration_approach_half_front
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 0.5, offset_px: 4.0, front_weight: 2.0, front_radius_px: 10.0}
  - name: ground_truth_approach_delay
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0}, weight: 1.0, offset_px: 4.0, delay_px: 1.0}
  - name: registration_approach_half_delay
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0}, weight: 0.5, offset_px: 4.0, delay_px: 1.0}
  - name: ground_truth_approach_mean
    tracker: ground_truth
    cost: {name: approach, base: {name: pixel_distance, final_step_weight: 10.0, of_mean: true}, weight: 1.0, offset_px: 4.0}
  - name: registration_approach_half_mean
    tracker: registration
    cost: {name: approach, base: {name: registration, final_step_weight: 10.0, of_mean: true}, weight: 0.5, offset_px: 4.0}
