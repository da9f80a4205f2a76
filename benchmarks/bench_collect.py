"""Collection throughput, data set size and grasp fraction (issue 4 measurements).

Measures, for one collection config (default ``configs/collect/grasp.yaml``: 2 cameras,
48x64, rigid L-blocks, grasp reflex):

1. the bare environment loop (``env.reset(seed)`` + ``T-1`` ``env.step`` with uniform random
   actions, nothing stored): frames/s;
2. ``collect`` with 1 worker (in-process) and with 2 worker processes: frames/s over the wall
   time of the whole call (environment construction, sampler, ground truth, HDF5 writing,
   compression, checksums and, for 2 workers, process start-up included);
3. the size on disk of the collected shards, extrapolated to 1,000 trajectories;
4. the fraction of trajectories in which the gripper grasped and lifted a task object
   (see :func:`grasp_fraction`; the paper reports about 20% with rigid objects).

Run (2 shared CPU cores; torch is limited to one thread)::

    python benchmarks/bench_collect.py --num_trajectories 60
    python benchmarks/bench_collect.py --config configs/collect/push.yaml --num_trajectories 60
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

import h5py
import numpy as np
import torch

from vf_lightning.data import store
from vf_lightning.data.collect import CollectionConfig, build_parser, collect, make_env

ROOT = Path(__file__).resolve().parents[1]


def load_config(path: Path, num_trajectories: int, workers: int) -> CollectionConfig:
    """The config exactly as ``collect --config path`` reads it, with N and workers replaced."""
    parser = build_parser()
    cfg = parser.instantiate(parser.parse_args(["--config", str(path)]))
    fields = {k: cfg[k] for k in CollectionConfig.__dataclass_fields__}
    # >= 4 shards so that 2 workers have work to share
    per_shard = min(fields["trajectories_per_shard"], max(1, num_trajectories // 4))
    return replace(CollectionConfig(**fields), num_trajectories=num_trajectories, workers=workers, trajectories_per_shard=per_shard)


def bare_env_fps(config: CollectionConfig, num_trajectories: int) -> float:
    env = make_env(config.env)
    high = env.action_spec().maximum
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    frames = 0
    for i in range(num_trajectories):
        timestep = env.reset(seed=i)
        frames += 1
        for _ in range(config.trajectory_length - 1):
            timestep = env.step(rng.uniform(-high, high))
            frames += 1
    assert timestep.observation["images"].shape[0] == config.env.num_cameras
    elapsed = time.perf_counter() - start
    env.close()
    return frames / elapsed


def grasp_fraction(directory: Path, lift_threshold: float, max_distance: float) -> tuple[float, int]:
    """Fraction of trajectories with a grasp: at some frame a task object is lifted while held.

    Held and lifted at frame t: the object's reference point is more than ``lift_threshold``
    above its frame-0 height, the fingers are blocked part-way (opening in (0.005, 0.09) m:
    neither fully closed on nothing nor open), and the object is within ``max_distance`` of
    the gripper in x/y. Height alone is not enough: pushed L-blocks climb onto each other
    (about 20% of push trajectories raise a block by ~2 cm with no grasp at all).
    """
    grasped, total = 0, 0
    for path in store.list_shards(directory):
        with h5py.File(path, "r") as fh:
            for key in fh:
                truth = fh[key]["ground_truth"]
                num_objects = int((~truth["is_distractor"][0]).sum())
                positions = truth["object_positions"][:, :num_objects]
                gripper = truth["gripper"][()]
                rise = positions[:, :, 2] - positions[0, :, 2]
                distance = np.linalg.norm(positions[:, :, :2] - gripper[:, None, :2], axis=-1)
                holding = (gripper[:, 4] > 0.005) & (gripper[:, 4] < 0.09)
                grasped += bool(((rise > lift_threshold) & holding[:, None] & (distance < max_distance)).any())
                total += 1
    return grasped / max(total, 1), total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs/collect/grasp.yaml")
    parser.add_argument("--num_trajectories", type=int, default=60, help="per measured collection")
    parser.add_argument("--bare_trajectories", type=int, default=20)
    parser.add_argument("--lift_threshold", type=float, default=0.01, help="grasp: m above the frame-0 height")
    parser.add_argument("--max_distance", type=float, default=0.08, help="grasp: object-gripper x/y distance (m)")
    parser.add_argument("--workdir", type=Path, default=None, help="keep the data here (default: a temp dir)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(1)

    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="bench_collect_"))
    results: dict[str, object] = {
        "config": str(args.config),
        "cpu_count": os.cpu_count(),
        "load_average_at_start": os.getloadavg()[0],
        "torch_threads": 1,
    }
    config = load_config(args.config, args.num_trajectories, 1)
    results["image"] = f"{config.env.num_cameras} cameras x {config.env.image_height}x{config.env.image_width}"
    results["T"] = config.trajectory_length
    results["bare_env_frames_per_s"] = round(bare_env_fps(config, args.bare_trajectories), 1)
    for workers in (1, 2):
        out = workdir / f"workers{workers}"
        shutil.rmtree(out, ignore_errors=True)
        cfg = load_config(args.config, args.num_trajectories, workers)
        start = time.perf_counter()
        collect(cfg, out, progress=False)
        elapsed = time.perf_counter() - start
        frames = args.num_trajectories * cfg.trajectory_length
        results[f"collect_{workers}_worker_frames_per_s"] = round(frames / elapsed, 1)
        results[f"collect_{workers}_worker_wall_s"] = round(elapsed, 1)
    out = workdir / "workers1"
    size = sum(p.stat().st_size for p in store.list_shards(out))
    results["measured_trajectories"] = args.num_trajectories
    results["bytes_measured"] = size
    results["MB_per_1000_trajectories"] = round(size / args.num_trajectories * 1000 / 1e6, 1)
    raw_bytes = config.trajectory_length * config.env.num_cameras * config.env.image_height * config.env.image_width * 3
    results["uncompressed_image_MB_per_1000_trajectories"] = round(raw_bytes * 1000 / 1e6, 1)
    if config.env.num_objects > 0:
        fraction, counted = grasp_fraction(out, args.lift_threshold, args.max_distance)
        results["grasp_fraction"] = round(fraction, 3)
        results["grasp_fraction_trajectories"] = counted
    results["load_average_at_end"] = os.getloadavg()[0]
    width = max(len(k) for k in results)
    for key, value in results.items():
        print(f"{key:<{width}}  {value}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    if args.workdir is None:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
