#!/usr/bin/env bash
# Runs ON a lent device machine (see benchmarks/device/README.md); prepared here by
# benchmarks/device/prepare.sh. Trains configs/sna_planning_gpu.yaml for its max_time and
# leaves under $OUT what comes back (at most 8 files of <= 16 MiB, 2 folders down):
#   device.txt (GPU, versions), fit.log, last.ckpt, tb.tar (TensorBoard),
#   snapshots.tar.part-* (weights-only snapshots every 1000 steps; cat them, then tar -x).
# Extra arguments go to `fit`, e.g. --trainer.max_time 00:00:05:00.
set -uo pipefail
: "${OUT:?run this on the device machine, where OUT is set}"
cd "$(dirname "$0")/../.."
mkdir -p "$OUT"
{
    date -u
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
    nproc
} > "$OUT/device.txt" 2>&1
python3 -m pip install --quiet --no-index --no-deps --target "$PWD/.pydeps" .whl/*.whl >> "$OUT/device.txt" 2>&1
export PYTHONPATH="$PWD/.pydeps:$PWD${PYTHONPATH:+:$PYTHONPATH}"
python3 -c "import sys, torch, lightning, jsonargparse, omegaconf, h5py; print(sys.version.split()[0], 'torch', torch.__version__, 'lightning', lightning.__version__, 'jsonargparse', jsonargparse.__version__, 'cuda', torch.cuda.is_available())" >> "$OUT/device.txt" 2>&1
start=$(date +%s)
python3 -m vf_lightning fit --config configs/sna.yaml --config configs/sna_planning.yaml \
    --config configs/sna_planning_gpu.yaml "$@" > "$OUT/fit.log" 2>&1
status=$?
echo "fit exit $status after $(( $(date +%s) - start )) s" >> "$OUT/device.txt"
cd "$OUT"
[ -d tb ] && tar -cf tb.tar tb && rm -rf tb
if [ -d snapshots ]; then
    ls -la snapshots >> device.txt
    tar -cf - snapshots | split -b 15m - snapshots.tar.part- && rm -rf snapshots
fi
[ -f checkpoints/last.ckpt ] && mv checkpoints/last.ckpt last.ckpt
rm -rf checkpoints
if [ "$(stat -c %s fit.log)" -gt 15000000 ]; then tail -c 15000000 fit.log > fit.tail && mv fit.tail fit.log; fi
ls -la >> device.txt
exit $status
