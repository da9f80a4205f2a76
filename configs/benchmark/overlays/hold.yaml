# Hold still at the goal: while the row's own tracker puts every designated pixel within 2 px
# of its goal, the controller executes the rest action (zeros) instead of replanning, and
# plans afresh once the pixel leaves. Everything else as in the file it is layered on:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/hold.yaml --only '[registration]' ...
# 2 px: the push tasks' success radius (5 cm) is 3.1-4.9 px at 64-px width, and the
# registration tracker's median error is 1.3 px (session 26). Not the default: paper Alg. 1
# plans to the end of the episode, and the counterfactual replay of session 26's rows
# (benchmarks/hold_counterfactual.py) gives -1 to +1 task with ground truth and +2 with
# registration at 2 px; the real held runs on those tasks confirmed +1 (registration 11 of
# 50; benchmarks/planning_results.md, session 26). A hold ends beyond hold_release_ratio
# (default 2) times the tolerance.
planner:
  hold_within_px: 2.0
