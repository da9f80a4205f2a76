# The registration tracker searches around its previous estimate as well as around the
# reference pixels (RegistrationTracker(search_centre="both"), docs/DESIGN.md "Planning").
# Everything else as in the file it is layered on:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/search_both.yaml --only '[registration]' ...
# Why: the correlation head searches +-12 px around each reference's pixel, and a block pushed
# farther than that from both its start and its goal is lost. Replayed on session 26's
# registration row (benchmarks/replay_trackers.py), "both" cut the replans above 3 px of error
# from 9.7 % to 4.3 % and had no episode above 6 px (5 with the paper's search).
# Not the default: paper §4.2 registers around the references. Closed-loop result:
# benchmarks/planning_results.md, session 27.
registration:
  search_centre: both
  centre_step: 8             # translations in multiples of the network's coarsest grid
