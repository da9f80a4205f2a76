# The DNA baseline of the multiobj suite (paper Table 1: SNA vs DNA), trained exactly like the
# planning SNA predictor except for `variant: dna`. Layer it last, after the SNA stack:
#   python -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
#       --config configs/sna_action_maps.yaml --config configs/sna_action_maps_scratch.yaml \
#       --config configs/dna_action_maps_scratch.yaml
# Same data, schedule, loss weights, action maps and 2600 steps (about 1.5 h on 2 CPU cores) as
# outputs/sna_s16_2600.ckpt, so the two rows of configs/benchmark/multiobj_cpu.yaml differ in
# the one thing the paper compares: DNA composites the transformed images only, without the
# untransformed previous frame and the first-frame skip connection (so an occluded object must
# be carried by the flows). The output folder is outputs/dna_action_maps; the logger and the
# checkpoints follow it (they write under ${trainer.default_root_dir}, docs/DESIGN.md "CLI").
trainer:
  default_root_dir: outputs/dna_action_maps
  # logger and callbacks: the earlier configs', all writing under default_root_dir
model:
  init_args:
    net:
      init_args:
        variant: dna
