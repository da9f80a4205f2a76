"""Full CPU training run of the SNA predictor, then its validation PSNR/SSIM vs copy-last-frame.

Runs ``python -m vf_lightning fit --config configs/sna.yaml`` (collecting ``data/push`` first
when it is missing), then evaluates the newest checkpoint open loop on the validation split and prints
per-step and overall PSNR/SSIM of SNA, of the copy-last-frame baseline and (``--dna``) of the
DNA baseline trained with ``configs/dna.yaml`` on the same data and budget. The issue-5 target:
the fit finishes in <= 60 min on the 2-core CPU and SNA beats copy-last by >= 2 dB over the 13
predicted frames.

    python benchmarks/train_sna.py                 # fit + evaluate SNA
    python benchmarks/train_sna.py --dna           # also fit + evaluate DNA
    python benchmarks/train_sna.py --skip-fit      # only evaluate existing checkpoints
    python benchmarks/train_sna.py -- --trainer.max_steps 100   # extra fit arguments after --
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import torch
import yaml

from vf_lightning.models.video_prediction import SequenceImageMetrics, load_predictor

REPO = Path(__file__).resolve().parents[1]


def fit(config: Path, extra: list[str]) -> float:
    """Run the fit command; returns its wall time in seconds."""
    cmd = [sys.executable, "-m", "vf_lightning", "fit", "--config", str(config), *extra]
    print("$", " ".join(cmd), flush=True)
    start = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=True)
    return time.perf_counter() - start


def checkpoint_of(config: Path) -> Path:
    """The most recently written checkpoint of ``config``'s run (last, latest or best).

    After a ``max_time`` stop the newest weights can be in the best-val checkpoint rather
    than in last.ckpt (written every ``every_n_train_steps``), so take the newest file.
    """
    cfg = yaml.safe_load(config.read_text())
    dirs = {
        REPO / cb["init_args"]["dirpath"]
        for cb in cfg["trainer"].get("callbacks") or []
        if cb["class_path"].endswith("ModelCheckpoint") and cb.get("init_args", {}).get("dirpath")
    }
    ckpts = [p for d in dirs for p in d.glob("*.ckpt")]
    if not ckpts:
        raise FileNotFoundError(
            f"no checkpoint in {sorted(map(str, dirs))} (from {config}); run the fit first"
        )
    newest = max(ckpts, key=lambda p: p.stat().st_mtime)
    print(
        f"evaluating {newest} (global step {torch.load(newest, map_location='cpu', weights_only=True)['global_step']})"
    )
    return newest


def val_loader(config: Path):
    from vf_lightning.data.datamodule import PlayDataModule

    args = dict(yaml.safe_load(config.read_text())["data"]["init_args"])
    args["collection"] = None  # the fit collected it already
    args["data_dir"] = str(REPO / args["data_dir"])
    dm = PlayDataModule(**args)
    dm.setup("validate")
    return dm.val_dataloader()


@torch.no_grad()
def evaluate(nets: dict[str, torch.nn.Module], loader) -> dict[str, dict[str, torch.Tensor]]:
    metrics = {name: SequenceImageMetrics() for name in [*nets, "copy_last"]}
    for batch in loader:
        images, actions, states = batch["images"], batch["actions"], batch.get("states")
        context = next(iter(nets.values())).context_frames
        target = images[:, context:]
        metrics["copy_last"].update(images[:, context - 1 : context].expand_as(target), target)
        for name, net in nets.items():
            out = net(images, actions, states, keep_internals=False)
            metrics[name].update(out.images[:, context - 1 :], target)
    return {name: m.compute() for name, m in metrics.items()}


def main() -> int:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "sna.yaml")
    parser.add_argument("--dna-config", type=Path, default=REPO / "configs" / "dna.yaml")
    parser.add_argument(
        "--dna", action="store_true", help="also train and evaluate the DNA baseline"
    )
    parser.add_argument(
        "--skip-fit", action="store_true", help="evaluate existing last.ckpt files only"
    )
    parser.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 2)))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    runs = {"sna": args.config} | ({"dna": args.dna_config} if args.dna else {})
    wall = {}
    if not args.skip_fit:
        for name, config in runs.items():
            wall[name] = fit(config, extra)
            print(f"[{name}] fit wall time: {wall[name] / 60:.1f} min", flush=True)
    nets = {name: load_predictor(checkpoint_of(config)) for name, config in runs.items()}
    results = evaluate(nets, val_loader(args.config))
    names = list(results)
    steps = results["copy_last"]["psnr"].shape[0]
    print(f"\nvalidation, open loop, {steps} predicted frames (PSNR dB / SSIM)")
    print("step " + " ".join(f"{n + ' psnr':>15} {n + ' ssim':>15}" for n in names))
    for i in range(steps):
        print(
            f"{i + 1:>4} "
            + " ".join(
                f"{float(results[n]['psnr'][i]):>15.2f} {float(results[n]['ssim'][i]):>15.4f}"
                for n in names
            )
        )
    print(
        " all "
        + " ".join(
            f"{float(results[n]['psnr_all']):>15.2f} {float(results[n]['ssim_all']):>15.4f}"
            for n in names
        )
    )
    gain = float(results["sna"]["psnr_all"] - results["copy_last"]["psnr_all"])
    print(
        f"\nSNA PSNR {float(results['sna']['psnr_all']):.2f} dB vs copy-last "
        f"{float(results['copy_last']['psnr_all']):.2f} dB: gain {gain:+.2f} dB (target >= +2 dB)"
    )
    if "sna" in wall:
        print(f"SNA fit wall time {wall['sna'] / 60:.1f} min (target <= 60 min)")
    ok = gain >= 2.0 and wall.get("sna", 0) <= 3600
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
