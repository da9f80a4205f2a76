"""PlayDataModule batch throughput against the SNA training step (issue 4 measurement).

1. Collects (or reuses, with ``--data_dir``) a push data set: ``configs/collect/push.yaml``
   with ``--num_trajectories`` trajectories (2 cameras, 48x64, T=30).
2. Loader: iterates ``--batches`` training batches (``context 2 + horizon 13`` windows, both
   views, ``--batch_size``) for ``num_workers`` in 0, 1, 2 and reports batches/s and
   windows/s (after one warm-up batch, so worker start-up is excluded and reported apart).
3. Training step: the model of ``configs/sna.yaml`` (SNA, its ngf) on one batch held in
   memory: forward + backward + Adam step, seconds per step (``--steps`` timed).

The ratio ``loader time per batch / training step time`` says whether data loading can keep
up (< 1) with the given workers. torch is limited to one thread (2 shared cores).

    python benchmarks/bench_datamodule.py --num_trajectories 40
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch
import yaml
from jsonargparse import ArgumentParser
from lightning.pytorch import LightningModule

from vf_lightning.data.collect import CollectionConfig, build_parser, collect
from vf_lightning.data.datamodule import PlayDataModule

ROOT = Path(__file__).resolve().parents[1]


def push_config(num_trajectories: int) -> CollectionConfig:
    parser = build_parser()
    cfg = parser.instantiate(parser.parse_args(["--config", str(ROOT / "configs/collect/push.yaml")]))
    fields = {k: cfg[k] for k in CollectionConfig.__dataclass_fields__}
    return replace(CollectionConfig(**fields), num_trajectories=num_trajectories, trajectories_per_shard=10)


def loader_throughput(data_dir: Path, batch_size: int, num_workers: int, batches: int) -> dict[str, float]:
    dm = PlayDataModule(data_dir=str(data_dir), batch_size=batch_size, num_workers=num_workers, val_fraction=0.1)
    dm.setup("fit")
    loader = dm.train_dataloader()
    start = time.perf_counter()
    iterator = iter(loader)
    batch = next(iterator)
    first = time.perf_counter() - start
    count, start = 0, time.perf_counter()
    while count < batches:
        try:
            batch = next(iterator)
        except StopIteration:  # a new epoch (persistent workers keep running)
            iterator = iter(loader)
            continue
        count += 1
    elapsed = time.perf_counter() - start
    del iterator, loader  # shut this loader's workers down before the next one forks
    dm.teardown()
    assert batch["images"].shape[1:3] == (15, 2)
    return {"first_batch_s": round(first, 3), "batches_per_s": round(count / elapsed, 2), "windows_per_s": round(count * batch_size / elapsed, 1), "s_per_batch": round(elapsed / count, 4)}


def sna_step_seconds(data_dir: Path, batch_size: int, steps: int) -> tuple[float, str]:
    raw = yaml.safe_load((ROOT / "configs/sna.yaml").read_text())
    parser = ArgumentParser()
    parser.add_subclass_arguments(LightningModule, "model")
    module = parser.instantiate(parser.parse_object({"model": raw["model"]})).model
    dm = PlayDataModule(data_dir=str(data_dir), batch_size=batch_size, num_workers=0, val_fraction=0.1)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3)
    module.train()

    def step() -> None:
        optimizer.zero_grad()
        loss = module.training_step(batch, 0)
        loss = loss["loss"] if isinstance(loss, dict) else loss
        loss.backward()
        optimizer.step()

    step()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        step()
    net = raw["model"]["init_args"]["net"]["init_args"]
    return (time.perf_counter() - start) / steps, f"{raw['model']['class_path']} (ngf={net.get('ngf')}, variant={net.get('variant')})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data_dir", type=Path, default=None, help="existing data set (default: collect one in a temp dir)")
    parser.add_argument("--num_trajectories", type=int, default=40)
    parser.add_argument("--batch_size", type=int, default=16)
    parser.add_argument("--batches", type=int, default=30)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    tmp = None
    data_dir = args.data_dir
    if data_dir is None:
        tmp = Path(tempfile.mkdtemp(prefix="bench_dm_"))
        data_dir = tmp / "push"
        collect(push_config(args.num_trajectories), data_dir, progress=False)
    results: dict[str, object] = {"data_dir": str(data_dir), "batch_size": args.batch_size, "window": "2 + 13 frames, 2 views, 48x64", "cpu_count": os.cpu_count(), "load_average_at_start": os.getloadavg()[0], "torch_threads": 1}
    for workers in (0, 1, 2):
        for key, value in loader_throughput(data_dir, args.batch_size, workers, args.batches).items():
            results[f"loader_{workers}_workers_{key}"] = value
    seconds, model = sna_step_seconds(data_dir, args.batch_size, args.steps)
    results["train_step_model"] = model
    results["train_step_s"] = round(seconds, 3)
    for workers in (0, 1, 2):
        results[f"loader_{workers}_workers_time_over_step"] = round(results[f"loader_{workers}_workers_s_per_batch"] / seconds, 3)
    results["load_average_at_end"] = os.getloadavg()[0]
    width = max(len(k) for k in results)
    for key, value in results.items():
        print(f"{key:<{width}}  {value}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
