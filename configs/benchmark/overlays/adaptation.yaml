# Online adaptation (vf_lightning.planning.adaptation.AdaptivePredictor): before every replan
# the predictor takes 3 Adam steps (lr 1e-4) on the episode so far: open loop over the last 15
# real frames, trained to reproduce them (MSE) and the row's tracked designated pixel (squared
# px error, weight 0.01, as the push fine-tune's track loss). The trained weights come back at
# every task's start. Everything else as in the file it is layered on:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/adaptation.yaml --only '[ground_truth_registration]' ...
# Why: 17 of the first fine-tune's 50 ground-truth tasks end with the block never touched, 12
# of them tasks the simulator oracle solves; the plans that win there promise a push that the
# real block never makes (a phantom push). On the row's own replayed episodes, 3 steps at
# 1e-4 cut that phantom motion from 1.07 to 0.69 px (true 0) and leave the oracle's real pushes
# as predicted as before (benchmarks/bench_adaptation.py; benchmarks/planning_results.md,
# session 34). But closed loop, ground truth, tasks 0-31: 7 of 32 against the first fine-tune's
# 15 (paired -25 +- 10 points, p 0.04; 7 of the 10 lost tasks end short); lr 3e-5: 9 of 32.
# So it is not the default. 1.46 s more per replan on this CPU (one thread).
# Writes the same {steps, lr} as the session-34 runs' --predictor.adaptation, so their
# results resume with this file.
predictor:
  adaptation: {steps: 3, lr: 0.0001}
