# The push_cpu registration row with every predicted step weighted alike (final_step_weight 1)
# in place of the original code's 10 on the last step; a later --config replaces the rows list:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/uniform_step_weights.yaml --only '[registration]' ...
# Why (session 19, benchmarks/planning_results.md): the learned row's wrong-way pushes follow
# replans whose best plan the model scored 30-60 % below the median sample, with the block
# predicted to come back with the gripper by the end of the horizon; a heavy last step lets
# that end state decide. On the reverse-walk probe (bench_cost_ranking.py --walk reverse,
# tasks 0:3) uniform weights ranked the samples closer to the simulator (Spearman +0.52
# against +0.47; elites better than the median sample 29 % against 19 %). Closed loop it did
# not help: 3 of 25 tasks against the paper weight's 5 of the same 25 (2 won, 4 lost), so the
# rows keep 10 and this file stays for reruns.
rows:
  - name: registration
    tracker: registration
    cost: {name: registration, final_step_weight: 1.0}
