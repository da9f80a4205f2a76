"""``python -m vf_lightning collect``: unsupervised play data from a sampler in the tabletop.

The robot executes actions from a registered sampler (``gaussian``, ``grasp_reflex``,
``cloth``, ``object_push`` or a plugin), with no reward and no human (paper §3, "Unsupervised
data collection"). Before every action the sampler is shown the simulator's ground truth
(``Sampler.observe``: ``object_push`` aims its pokes with it, the others ignore it). Every
trajectory of ``T`` frames is written to an HDF5 shard (:mod:`vf_lightning.data.store`).

Seeds: trajectory ``i`` uses ``numpy.random.SeedSequence(seed, spawn_key=(i,))`` -- the i-th
child of ``SeedSequence(seed).spawn(...)`` -- and draws ``(env_seed, sampler_seed)`` from it.
A worker's seed stream is therefore the children of the shards it writes, independent of the
number of workers and of how the collection is split over machines: ``--workers 1`` and
``--workers 4`` write identical shards.

Splitting and resuming: the collection is cut into ``ceil(num_trajectories /
trajectories_per_shard)`` shards; ``--num_shards N --shard_index i`` makes this process write
the shards ``s`` with ``s % N == i`` (one process per machine). Finished shards are never
rewritten: a re-run skips them, discards stale temporary files and writes the rest.

Example::

    python -m vf_lightning collect --config configs/collect/push.yaml --workers 2
    python -m vf_lightning collect --config configs/collect/push.yaml --print_config
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing as mp
import os
import queue
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from vf_lightning.data.store import (
    ManifestMismatchError,
    ShardBusyError,
    ShardWriter,
    Trajectory,
    check_shard,
    list_shards,
    load_manifest,
    lock_shards,
    sha256_file,
    shard_name,
    spec_differences,
    update_manifest,
)
from vf_lightning.envs.config import TabletopConfig

__all__ = ["CollectionConfig", "as_recorded", "collect", "collect_trajectory", "main", "resolved_sampler", "trajectory_seeds"]

log = logging.getLogger(__name__)


#: Default sampler, matching the default ``"xy"`` action space: Gaussian pushes (orig xy std
#: 0.05) held for 3 steps and clipped to the environment's default ``max_delta_xy``.
DEFAULT_SAMPLER: dict[str, Any] = {"name": "gaussian", "std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]}


@dataclass
class CollectionConfig:
    """What to collect: environment, sampler, how many trajectories and how long.

    Attributes:
        env: tabletop environment configuration (objects, cameras, image size, action space).
        sampler: the action sampler, by registered name and init args
            (``{"name": "gaussian", "std": [0.05, 0.05]}``) or ``class_path``/``init_args``.
        num_trajectories: trajectories in the whole collection (all shards).
        trajectory_length: frames per trajectory, ``T`` (orig: 30); ``T - 1`` actions.
        trajectories_per_shard: trajectories per HDF5 shard file.
        seed: root seed of the collection, an integer >= 0 (see the module docstring for the
            derivation).
        compression: HDF5 compression filter of the stored arrays.
        compression_level: gzip level 0-9 (recorded but unused with ``lzf`` and ``none``).
        workers: parallel worker processes (each with its own environment).
    """

    env: TabletopConfig = field(default_factory=TabletopConfig)
    sampler: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_SAMPLER))
    num_trajectories: int = 1000
    trajectory_length: int = 30
    trajectories_per_shard: int = 50
    seed: int = 0
    compression: Literal["gzip", "lzf", "none"] = "gzip"
    compression_level: int = 4
    workers: int = 1

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad value."""
        if self.num_trajectories < 1:
            raise ValueError(f"num_trajectories must be >= 1, got {self.num_trajectories!r}")
        if self.trajectory_length < 2:
            raise ValueError(f"trajectory_length must be >= 2 (one action), got {self.trajectory_length!r}")
        if self.trajectories_per_shard < 1:
            raise ValueError(f"trajectories_per_shard must be >= 1, got {self.trajectories_per_shard!r}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers!r}")
        if self.compression not in ("gzip", "lzf", "none"):
            raise ValueError(f"compression must be 'gzip', 'lzf' or 'none', got {self.compression!r}")
        # Checked here, before manifest.json is written, not first in ShardWriter.
        if not _is_int(self.compression_level):
            raise ValueError(f"compression_level must be an integer, got {self.compression_level!r}")
        if self.compression == "gzip" and not 0 <= self.compression_level <= 9:
            raise ValueError(
                f"compression_level must be in 0..9 for compression='gzip' (HDF5's gzip levels), "
                f"got {self.compression_level!r}"
            )
        if not _is_int(self.seed) or self.seed < 0:
            raise ValueError(
                f"seed must be an integer >= 0 (numpy.random.SeedSequence entropy), got {self.seed!r}"
            )
        if not isinstance(self.sampler, dict | str):
            raise ValueError(f"sampler must be a mapping {{'name': ..., **init_args}}, got {self.sampler!r}")
        self.env.validate()
        # dm_control ends the episode once time_limit is reached and resets the scene on the
        # next step, ignoring its action: every trajectory must fit in one episode.
        needed = (self.trajectory_length - 1) * self.env.control_timestep
        if math.isfinite(self.env.time_limit) and self.env.time_limit < needed * (1 - 1e-6):
            raise ValueError(
                f"env.time_limit={self.env.time_limit} s is shorter than a trajectory: "
                f"trajectory_length={self.trajectory_length} frames take (trajectory_length - 1) x "
                f"control_timestep = {self.trajectory_length - 1} x {self.env.control_timestep:g} s = "
                f"{needed:g} s; set env.time_limit >= {needed:g} or inf"
            )

    @property
    def num_shards_total(self) -> int:
        """Shard files of the whole collection."""
        return math.ceil(self.num_trajectories / self.trajectories_per_shard)

    def shard_trajectories(self, shard: int) -> range:
        """Global trajectory indices stored in shard ``shard``."""
        start = shard * self.trajectories_per_shard
        return range(start, min(start + self.trajectories_per_shard, self.num_trajectories))

    def spec(self) -> dict[str, Any]:
        """The JSON spec recorded in (and compared with) the manifest; ``workers`` excluded."""
        env = {k: _json_value(v) for k, v in self.env.recorded_settings().items()}
        sampler = {"name": self.sampler} if isinstance(self.sampler, str) else dict(self.sampler)
        return {
            "env": env,
            "sampler": sampler,
            "num_trajectories": int(self.num_trajectories),
            "trajectory_length": int(self.trajectory_length),
            "trajectories_per_shard": int(self.trajectories_per_shard),
            "num_shards_total": self.num_shards_total,
            "seed": int(self.seed),
            "seed_derivation": "trajectory i: numpy.random.SeedSequence(seed, spawn_key=(i,)).generate_state(2) -> (env_seed, sampler_seed)",
            "compression": self.compression,
            "compression_level": int(self.compression_level),
        }


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _json_value(value: Any) -> Any:
    """Tuples as lists and non-finite floats as strings ("inf"), so the manifest is strict JSON."""
    if isinstance(value, tuple | list):
        return [_json_value(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def trajectory_seeds(seed: int, index: int) -> tuple[int, int]:
    """``(env_seed, sampler_seed)`` of trajectory ``index``: the index-th SeedSequence child."""
    env_seed, sampler_seed = np.random.SeedSequence(int(seed), spawn_key=(int(index),)).generate_state(2)
    return int(env_seed), int(sampler_seed)


# ---------------------------------------------------------------------------------- env access
def make_env(config: TabletopConfig):
    """Build the tabletop environment of ``config`` (one per worker process)."""
    from vf_lightning.envs.tabletop import make_env as _make

    return _make(config)


def _reset(env, seed: int):
    return env.reset(seed=seed)


def _observation(timestep) -> tuple[np.ndarray, np.ndarray]:
    obs = timestep.observation
    return np.asarray(obs["images"], dtype=np.uint8), np.asarray(obs["state"], dtype=np.float32)


def _ground_truth(env) -> dict[str, np.ndarray]:
    return env.ground_truth().as_dict()


def _executed_action(env, action: np.ndarray) -> np.ndarray:
    """The action ``env`` executes for ``action`` (clipped to its bounds), float32 as stored.

    Equal to ``action`` bit for bit whenever the sampler's bounds lie within the env's (a
    float32 sampler value at the bound maps back to itself), so data of such samplers is
    unchanged; a wider sampler's actions are stored as executed, not as drawn.
    """
    return np.asarray(env.task.check_action(action), dtype=np.float32)


def collect_trajectory(env, sampler, length: int, index: int, seed: int) -> Trajectory:
    """Run ``sampler`` in ``env`` for ``length`` frames (``length - 1`` actions).

    The stored actions are the executed ones: the sampler's, clipped to the environment's
    action bounds (``TabletopTask.check_action``).

    Args:
        env: tabletop environment.
        sampler: a :class:`vf_lightning.base.Sampler`; ``observe(ground_truth)`` then
            ``act(state)`` give each action.
        length: frames ``T``.
        index: global trajectory index (selects the seeds).
        seed: root seed of the collection.

    Returns:
        The trajectory: images ``[T, V, H, W, 3]`` uint8, actions ``[T-1, A]``, states
        ``[T, S]``, and ground truth stacked over the ``T`` frames.

    Raises:
        RuntimeError: the environment ended the episode before the last frame (its next
            step would reset the scene and ignore the action); the message names the frame
            and ``time_limit``.
    """
    env_seed, sampler_seed = trajectory_seeds(seed, index)
    timestep = _reset(env, env_seed)
    sampler.reset(sampler_seed)
    images, states, actions, truth = [], [], [], []
    for t in range(length):
        frame, state = _observation(timestep)
        images.append(frame)
        states.append(state)
        truth.append(_ground_truth(env))
        if t == length - 1:
            break
        sampler.observe(truth[-1])
        action = np.asarray(sampler.act(state), dtype=np.float32)
        actions.append(_executed_action(env, action))
        timestep = env.step(action)
        if (timestep.last() and t + 1 < length - 1) or timestep.first():
            time_limit = getattr(getattr(env, "config", None), "time_limit", None)
            raise RuntimeError(
                f"the environment ended the episode at frame {t + 1} of trajectory {index}, "
                f"before its last frame {length - 1} (trajectory_length={length}, "
                f"env.time_limit={time_limit} s); the next step would reset the scene. Raise "
                "env.time_limit (inf: no limit)"
            )
    ground_truth = {key: np.stack([g[key] for g in truth]) for key in truth[0]}
    return Trajectory(
        images=np.stack(images),
        actions=np.stack(actions),
        states=np.stack(states),
        ground_truth=ground_truth,
        index=index,
        env_seed=env_seed,
        sampler_seed=sampler_seed,
    )


def _build_sampler(config: CollectionConfig):
    from vf_lightning.registry import build

    sampler = build("samplers", config.sampler)
    if sampler.action_dim != config.env.action_dim:
        raise ValueError(
            f"sampler {config.sampler!r} produces {sampler.action_dim}-dimensional actions but the "
            f"environment's action_space {config.env.action_space!r} takes {config.env.action_dim} "
            f"({', '.join(config.env.action_names)})"
        )
    return sampler


def _write_shard(
    config: CollectionConfig,
    output_dir: Path,
    shard: int,
    env,
    sampler,
    on_trajectory: Callable[[], None],
) -> dict[str, Any]:
    """Collect and publish one shard; return its manifest entry."""
    indices = config.shard_trajectories(shard)
    compression = None if config.compression == "none" else config.compression
    seeds: list[list[int]] = []
    shapes: dict[str, Any] = {}
    with ShardWriter(
        output_dir,
        shard,
        attrs={"spec": config.spec(), "trajectories": list(indices)},
        compression=compression,
        compression_level=config.compression_level,
    ) as writer:
        for index in indices:
            trajectory = collect_trajectory(env, sampler, config.trajectory_length, index, config.seed)
            writer.add(trajectory)
            seeds.append([trajectory.env_seed, trajectory.sampler_seed])
            if not shapes:
                shapes = {
                    "images": list(trajectory.images.shape),
                    "actions": list(trajectory.actions.shape),
                    "states": list(trajectory.states.shape),
                    "ground_truth": {k: list(v.shape) for k, v in trajectory.ground_truth.items()},
                }
            on_trajectory()
    return {
        "trajectories": list(indices),
        "sha256": writer.sha256,
        "bytes": writer.num_bytes,
        "seeds": seeds,
        "shapes": shapes,
    }


def _worker_main(config: CollectionConfig, output_dir: str, tasks, results) -> None:
    """Worker process: build env and sampler, then write shards from ``tasks`` until None."""
    try:
        env = make_env(config.env)
        sampler = _build_sampler(config)
    except BaseException:
        results.put(("error", None, traceback.format_exc()))
        return
    while True:
        shard = tasks.get()
        if shard is None:
            break
        try:
            entry = _write_shard(config, Path(output_dir), shard, env, sampler, lambda s=shard: results.put(("trajectory", s, None)))
        except BaseException:
            results.put(("error", shard, traceback.format_exc()))
            return
        results.put(("shard", shard, entry))
    with contextlib.suppress(Exception):
        env.close()


def _extra(config: CollectionConfig, entry: dict[str, Any]) -> dict[str, Any]:
    return {"shapes": entry.pop("shapes"), "camera_names": list(config.env.cameras), "action_names": list(config.env.action_names)}


def _progress_bar(total: int, enabled: bool, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="traj", desc=desc, disable=not enabled, dynamic_ncols=True, file=sys.stderr)


def _resolve_sampler(sampler: Any) -> dict[str, Any] | None:
    """What a sampler spec builds (:func:`vf_lightning.registry.resolved_spec`), or ``None``
    where it cannot be resolved without building it."""
    from vf_lightning.registry import resolved_spec

    try:
        return resolved_spec("samplers", sampler)
    except (ValueError, TypeError, KeyError, ImportError):
        return None


def resolved_sampler(config: CollectionConfig) -> dict[str, Any] | None:
    """What ``config``'s sampler builds, or ``None`` where it cannot be resolved."""
    return _resolve_sampler(config.sampler)


def as_recorded(config: CollectionConfig, manifest: dict[str, Any] | None) -> CollectionConfig:
    """``config`` with its sampler written as ``manifest``'s spec writes it, where the two build
    the same sampler: a name or a class path, flat or ``init_args``, a default given or left out.
    So a rerun with such a rewritten config resumes the collection instead of being refused.

    "The same" is judged against ``manifest["sampler_resolved"]``, what the sampler resolved to
    when the collection began, not against today's defaults (a default changed since would
    otherwise let a rewording mix two samplers); a manifest written before that record
    existed keeps the comparison as written. Else ``config`` unchanged.
    """
    if not manifest:
        return config
    theirs, resolved = (manifest.get("spec") or {}).get("sampler"), manifest.get("sampler_resolved")
    if theirs is None or resolved is None or theirs == config.spec()["sampler"]:
        return config
    return replace(config, sampler=dict(theirs)) if resolved_sampler(config) == resolved else config


def _sampler_differences(manifest: dict[str, Any] | None, config: CollectionConfig) -> str:
    """``"init_args.x: a != b; ..."`` where ``manifest``'s sampler (as resolved when it began, or
    its wording resolved today) and ``config``'s build differently; ``""`` when either cannot be
    resolved here."""
    manifest = manifest or {}
    theirs = manifest.get("sampler_resolved")
    if theirs is None and (manifest.get("spec") or {}).get("sampler") is not None:
        theirs = _resolve_sampler(manifest["spec"]["sampler"])
    ours = resolved_sampler(config)
    return "" if theirs is None or ours is None else "; ".join(spec_differences(theirs, ours))


def collect(
    config: CollectionConfig,
    output_dir: str | os.PathLike,
    shard_index: int = 0,
    num_shards: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Collect (or resume collecting) this process's shards into ``output_dir``.

    Args:
        config: what to collect.
        output_dir: data set directory (created if missing).
        shard_index: which part of the collection this process writes, ``0 <= shard_index <
            num_shards``: the shard files ``s`` with ``s % num_shards == shard_index``.
        num_shards: number of parts the collection is split into (e.g. one per machine).
        progress: show a tqdm progress bar (stderr).

    Returns:
        The manifest after this run.

    Raises:
        ValueError: a bad option (the message names it).
        ManifestMismatchError: ``output_dir`` already holds data of another specification.
        CorruptShardError: an existing shard not in the manifest fails its check.
        ShardBusyError: another process is collecting one of this part's shards.
        RuntimeError: a worker failed (its traceback is included).
    """
    if num_shards < 1:
        raise ValueError(f"num_shards must be >= 1, got {num_shards!r}")
    if not 0 <= shard_index < num_shards:
        raise ValueError(f"shard_index must be in 0..{num_shards - 1} (num_shards={num_shards}), got {shard_index!r}")
    config.validate()
    sampler = _build_sampler(config)  # fail fast on an unknown sampler or a wrong action dimension
    output_dir = Path(output_dir)
    before = load_manifest(output_dir)
    config = as_recorded(config, before)
    spec = config.spec()
    # what the sampler builds, recorded by the collection's first run (first writer wins): the
    # reference against which a rerun's rewritten sampler is judged the same (as_recorded)
    resolved = resolved_sampler(config)
    extra = {"sampler_resolved": resolved} if resolved is not None and not (before and before.get("shards")) else None
    # A manifest that lists no shards, with no shard files beside it (an earlier run that failed
    # before writing any), is replaced by this spec instead of refusing it.
    try:
        manifest = update_manifest(output_dir, spec, extra=extra, replace_unused=True)
    except ManifestMismatchError as exc:
        hint = _sampler_differences(before, config)
        if hint:
            raise ManifestMismatchError(f"{exc}. What the samplers build differs in: {hint}") from None
        raise
    recorded = manifest.get("sampler_resolved")
    if recorded is not None and resolved is not None and recorded != resolved:
        log.warning(
            "%s: the sampler, written as in the manifest, now builds another sampler than when the "
            "collection began (its defaults changed?): %s", output_dir, "; ".join(spec_differences(recorded, resolved)),
        )
    mine = [s for s in range(config.num_shards_total) if s % num_shards == shard_index]
    mine_names = {shard_name(s): s for s in mine}
    pending = [name for name in mine_names if name not in manifest["shards"]]
    with lock_shards(output_dir, pending):  # held until this part is written
        for stale in output_dir.glob(".shard-*.h5.tmp-*"):
            if stale.name.split(".tmp-")[0].lstrip(".") in mine_names:
                log.info("removing stale temporary shard %s", stale)
                stale.unlink()
        adopted: dict[str, dict[str, Any]] = {}
        adopted_shapes: dict[str, Any] = {}
        for path in list_shards(output_dir):
            if path.name in manifest["shards"] or path.name not in mine_names:
                continue
            info = check_shard(path, read_data=True)  # published but not yet recorded: check it
            wanted = list(config.shard_trajectories(mine_names[path.name]))
            found = sorted(int(k.split("-")[1]) for k in info["trajectories"])
            if found != wanted:
                raise ValueError(f"shard {path} holds trajectories {found}, this collection expects {wanted} there")
            with h5py.File(path, "r") as fh:
                shard_spec = json.loads(fh.attrs.get("spec", "null"))
            diffs = spec_differences(shard_spec or {}, spec)
            if diffs:
                raise ManifestMismatchError(f"shard {path} was collected with a different specification: {'; '.join(diffs)}")
            log.info("recording finished shard %s that the manifest did not list", path)
            adopted[path.name] = {
                "trajectories": wanted,
                "sha256": sha256_file(path),
                "bytes": path.stat().st_size,
                "seeds": [list(trajectory_seeds(config.seed, i)) for i in wanted],
            }
            adopted_shapes = adopted_shapes or {"shapes": info["shapes"]}
        if adopted:
            manifest = update_manifest(output_dir, spec, adopted, _extra(config, adopted_shapes))
        todo = [s for s in mine if shard_name(s) not in manifest["shards"]]
        total = sum(len(config.shard_trajectories(s)) for s in todo)
        done_before = sum(len(config.shard_trajectories(s)) for s in mine) - total
        if not todo:
            log.info("%s: all %d shards of part %d/%d are already collected", output_dir, len(mine), shard_index, num_shards)
            return manifest
        log.info(
            "collecting %d trajectories (%d shards, %d already done) into %s with %d worker(s)",
            total, len(todo), done_before, output_dir, min(config.workers, len(todo)),
        )
        bar = _progress_bar(total, progress, f"collect {output_dir.name}")
        try:
            if config.workers == 1 or len(todo) == 1:
                env = make_env(config.env)
                try:
                    for shard in todo:
                        entry = _write_shard(config, output_dir, shard, env, sampler, lambda: bar.update(1))
                        manifest = update_manifest(output_dir, spec, {shard_name(shard): entry}, _extra(config, entry))
                finally:
                    with contextlib.suppress(Exception):
                        env.close()
            else:
                manifest = _collect_parallel(config, output_dir, todo, spec, bar)
        finally:
            bar.close()
        return manifest


def _collect_parallel(config: CollectionConfig, output_dir: Path, todo: Sequence[int], spec: dict[str, Any], bar) -> dict[str, Any]:
    """Distribute ``todo`` shards over ``config.workers`` spawned processes."""
    ctx = mp.get_context("spawn")  # MuJoCo/EGL contexts and h5py handles must not be forked
    tasks, results = ctx.Queue(), ctx.Queue()
    num_workers = min(config.workers, len(todo))
    for shard in todo:
        tasks.put(shard)
    for _ in range(num_workers):
        tasks.put(None)
    workers = [ctx.Process(target=_worker_main, args=(config, str(output_dir), tasks, results), daemon=True) for _ in range(num_workers)]
    for worker in workers:
        worker.start()
    remaining = set(todo)
    manifest = load_manifest(output_dir)
    try:
        while remaining:
            try:
                kind, shard, payload = results.get(timeout=1.0)
            except queue.Empty:
                dead = [w for w in workers if not w.is_alive() and w.exitcode not in (0, None)]
                if dead or all(not w.is_alive() for w in workers):
                    time.sleep(0.5)  # let a last message arrive
                    if results.empty():
                        codes = [w.exitcode for w in workers]
                        raise RuntimeError(
                            f"collection workers stopped with exit codes {codes} before shards "
                            f"{sorted(remaining)} were written"
                        ) from None
                continue
            if kind == "trajectory":
                bar.update(1)
            elif kind == "shard":
                manifest = update_manifest(output_dir, spec, {shard_name(shard): payload}, _extra(config, payload))
                remaining.discard(shard)
            else:
                where = "while starting" if shard is None else f"writing shard {shard_name(shard)}"
                raise RuntimeError(f"a collection worker failed {where}:\n{payload}")
    finally:
        for worker in workers:
            if worker.is_alive() and remaining:
                worker.terminate()
            worker.join(timeout=10)
    return manifest


# ---------------------------------------------------------------------------------- CLI
def build_parser():
    """The jsonargparse parser of ``python -m vf_lightning collect``."""
    from jsonargparse import ActionConfigFile, ArgumentParser

    parser = ArgumentParser(
        prog="python -m vf_lightning collect",
        description="Gather unsupervised play data: a registered sampler acts in the tabletop "
        "environment; trajectories go to HDF5 shards with a manifest.json.",
    )
    parser.add_argument("--config", action=ActionConfigFile, help="YAML file with any of the options below")
    parser.add_class_arguments(CollectionConfig, nested_key=None, fail_untyped=True)
    parser.add_argument("--output_dir", type=str, default="data/push", help="data set directory (created if missing)")
    parser.add_argument("--shard_index", type=int, default=0, help="part of the collection this process writes (0 .. num_shards-1)")
    parser.add_argument("--num_shards", type=int, default=1, help="parts the collection is split into, e.g. one per machine")
    parser.add_argument("--progress", type=bool, default=True, help="show a progress bar")
    return parser


def main(argv: Sequence[str]) -> int:
    """Run the ``collect`` command; returns the exit status."""
    parser = build_parser()
    cfg = parser.parse_args(list(argv))
    init = parser.instantiate(cfg) if hasattr(parser, "instantiate") else parser.instantiate_classes(cfg)
    fields = {f: init[f] for f in CollectionConfig.__dataclass_fields__}
    config = CollectionConfig(**fields)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("vf_lightning").setLevel(logging.INFO)
    if cfg.num_shards < 1:
        parser.error(f"--num_shards must be >= 1, got {cfg.num_shards}")
    if not 0 <= cfg.shard_index < cfg.num_shards:
        parser.error(f"--shard_index {cfg.shard_index} must be in 0..{cfg.num_shards - 1} for --num_shards {cfg.num_shards}")
    try:
        manifest = collect(config, cfg.output_dir, cfg.shard_index, cfg.num_shards, progress=cfg.progress)
    except (ValueError, KeyError, ShardBusyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    counts = manifest["counts"]
    print(
        f"{cfg.output_dir}: {counts['trajectories']}/{counts['expected_trajectories']} trajectories in "
        f"{counts['shards']} shards ({'complete' if counts['complete'] else 'incomplete'})"
    )
    return 0
