# search_both_yaw.yaml registering only the yaw hypotheses within 20 degrees of the previous pick
# (RegistrationTracker(yaw_window_deg=...)): at most 5 of the 13 hypotheses per step, so 40
# registrations instead of 104 with 2 views, 2 references and both searches. Layer it last:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/search_both.yaml \
#       --config configs/benchmark/overlays/search_both_yaw.yaml \
#       --config configs/benchmark/overlays/search_both_yaw_window.yaml --only '[registration]' ...
# The prior (yaw_prior_px per 10 degrees) already makes a jump of more than 20 degrees between two
# updates rare; a block that turns faster is followed 20 degrees per update.
# Replayed on the frames of 100 archived episodes (session 43, benchmarks/planning_results.md) it
# matches all 13 hypotheses (-0.02 +- 0.02 px per episode) and keeps their gain over search_both
# (-0.125 +- 0.029 px per episode). No closed-loop row yet.
registration:
  yaw_window_deg: 20
