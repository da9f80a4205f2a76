#!/usr/bin/env bash
# Full SNA fit on this CPU, then final SNA vs copy-last-frame validation PSNR (see train_sna.py).
#   bash benchmarks/train_sna.sh [--dna] [-- extra fit args]
set -euo pipefail
cd "$(dirname "$0")/.."
export WANDB_MODE="${WANDB_MODE:-offline}"
exec python benchmarks/train_sna.py "$@"
