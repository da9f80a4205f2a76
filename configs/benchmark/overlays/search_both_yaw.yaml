# The registration tracker of search_both.yaml, plus yaw hypotheses for its references
# (RegistrationTracker(yaw_hypotheses=...), docs/DESIGN.md "Planning"). Layer it after that file:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/search_both.yaml \
#       --config configs/benchmark/overlays/search_both_yaw.yaml --only '[registration]' ...
# Why: both references show the block at its start yaw and the network searches translations,
# so a push that turns the block makes the start registration drift (benchmarks/planning_results.md,
# sessions 41-42). Each reference (start, goal) is warped, per hypothesis, by the homography of the table plane
# turned about its designated point; the hypothesis whose two views agree best on one point of
# that plane (reprojection error, px) wins, with yaw_prior_px per 10 degrees of change from the
# previous pick. Costs 13 times the registrations (104 per step with 2 views, 2 references, both searches);
# search_both_yaw_window.yaml, layered after this file, registers only the hypotheses near the last pick.
# Closed loop with the simulator as the model (session 42): 80 % against 86-94 % for search_both alone.
# Not the default: the paper registers to the start image as it is.
registration:
  yaw_hypotheses: [-60, -50, -40, -30, -20, -10, 0, 10, 20, 30, 40, 50, 60]
  yaw_prior_px: 0.2
