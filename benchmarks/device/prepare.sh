#!/usr/bin/env bash
# Prepare, on this machine, what benchmarks/device/train_sna_gpu.sh needs on a lent device
# machine (docs: benchmarks/device/README.md). Idempotent; run from anywhere:
#   bash benchmarks/device/prepare.sh
# * .whl/: the pure-Python wheels the device image lacks (the LightningCLI's parser stack);
#   the image has Python 3.12 with torch, lightning, h5py and tensorboard.
# * data/push_device: the first 18 of the 20 shards of data/push (subset_dataset), since the
#   tree that travels is capped at 64 MiB and all 20 shards weigh 65.7 MB.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p .git/info .whl
grep -qxF '.whl/' .git/info/exclude 2>/dev/null || echo '.whl/' >> .git/info/exclude
pip download --quiet --no-deps --python-version 3.12 --platform manylinux2014_x86_64 --only-binary=:all: -d .whl \
    jsonargparse==4.54.0 omegaconf==2.4.0 docstring_parser==0.18.0 typeshed_client==2.15.0
if [ ! -f data/push_device/manifest.json ]; then
    if [ ! -f data/push/manifest.json ]; then
        MUJOCO_GL=egl python -m vf_lightning collect --config configs/collect/push.yaml --workers 2
    fi
    python -c "from vf_lightning.data.store import subset_dataset; print(subset_dataset('data/push', 'data/push_device', 18)['counts'])"
fi
python - <<'PY'
import pathlib, subprocess
tracked = sum(pathlib.Path(p).stat().st_size for p in subprocess.run(["git", "ls-files"], capture_output=True, text=True, check=True).stdout.split() if pathlib.Path(p).is_file())
carried = sum(p.stat().st_size for d in (".whl", "data/push_device") for p in pathlib.Path(d).rglob("*") if p.is_file())
total = tracked + carried
print(f"travels: tree {tracked / 2**20:.1f} MiB + carried {carried / 2**20:.1f} MiB = {total / 2**20:.1f} MiB of 64")
if total > 64 * 2**20:
    raise SystemExit("over the 64 MiB the device run takes: subset fewer shards")
PY
echo 'ready: run(command="bash benchmarks/device/train_sna_gpu.sh", carry=[".whl", "data/push_device"], timeout_s=600)'
