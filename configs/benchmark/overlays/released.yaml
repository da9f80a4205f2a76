# Plan with the released checkpoints in checkpoints/ (checkpoints/README.md) instead of the
# training outputs that push_cpu.yaml reads, so a fresh clone runs the suite without training:
#   python -m vf_lightning evaluate --config configs/benchmark/push_cpu.yaml \
#       --config configs/benchmark/overlays/released.yaml --tasks 0:10 --jobs 2
# The same weights as outputs/dna_finetune/checkpoints/last.ckpt of session 28's rebuild.
predictor:
  checkpoint: checkpoints/dna_finetune.ckpt
