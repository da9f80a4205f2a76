"""HDF5 shard store for play data: writer, reader, integrity checks and ``manifest.json``.

Layout of a data set directory::

    manifest.json            what was collected and how (see :func:`build_manifest`)
    shard-00000.h5           trajectories 0 .. K-1
    shard-00001.h5           trajectories K .. 2K-1
    ...

A shard file holds one group per trajectory, ``traj-<global index:07d>``, with

* ``images``  ``[T, V, H, W, 3]`` uint8, chunked one frame per chunk, compressed;
* ``actions`` ``[T-1, A]`` float32;
* ``states``  ``[T, S]`` float32;
* ``ground_truth/`` a group of arrays for oracles and scoring (e.g. ``object_positions
  [T, N, 3]``, ``object_pixels [T, N, V, 2]``, ``object_visible [T, N, V]``). Models read
  them only when asked: ``PlayDataModule(object_tracks=True)`` for the predictor's
  object-track loss;
* attributes ``index``, ``env_seed``, ``sampler_seed``.

Every dataset carries the HDF5 Fletcher-32 filter, so a damaged chunk fails loudly on read.

Integrity: a shard is written under a temporary name (``.shard-00000.h5.tmp-<pid>``) and only
renamed to its final name when it is complete (root attribute ``complete = True``, file
closed, sha256 computed). The rename never replaces an existing file, so a finished shard is
never overwritten; a stale temporary file (a crashed run) is simply discarded on resume.
:func:`check_shard` reports a truncated or corrupt shard with its path
(:class:`CorruptShardError`), and the manifest keeps each shard's sha256 so that a copy that
went wrong is caught before training reads it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import re
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "CorruptShardError",
    "ManifestMismatchError",
    "ShardBusyError",
    "ShardWriter",
    "Trajectory",
    "check_shard",
    "list_shards",
    "load_manifest",
    "lock_shards",
    "read_trajectory",
    "sha256_file",
    "shard_name",
    "subset_dataset",
    "trajectory_key",
    "update_manifest",
    "verify_dataset",
]

FORMAT = "vf_lightning.play_data"
FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"
_SHARD_RE = re.compile(r"^shard-(\d{5,})\.h5$")

log = logging.getLogger(__name__)


class CorruptShardError(RuntimeError):
    """A shard file is truncated, damaged, incomplete or does not match its checksum."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"corrupt or truncated shard {self.path}: {reason}")


class ManifestMismatchError(ValueError):
    """An existing data set was collected with a different specification."""


class ShardBusyError(RuntimeError):
    """Another process is collecting a shard that this one was asked to write."""


@dataclass
class Trajectory:
    """One play trajectory of ``T`` frames.

    Attributes:
        images: ``[T, V, H, W, 3]`` uint8 camera images.
        actions: ``[T-1, A]`` float32 actions; ``actions[t]`` leads from frame t to t+1.
        states: ``[T, S]`` float32 robot states (gripper x, y, z, yaw, opening).
        ground_truth: arrays (or nested mappings of arrays) with a leading ``T`` axis, kept
            apart from the training data (object poses, object pixels per camera, ...).
        index: global trajectory index in the collection.
        env_seed: seed the environment was reset with.
        sampler_seed: seed the sampler was reset with.
    """

    images: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    ground_truth: dict[str, Any] = field(default_factory=dict)
    index: int = 0
    env_seed: int = 0
    sampler_seed: int = 0

    def validate(self) -> None:
        """Raise ``ValueError`` naming the offending array if shapes or dtypes are off."""
        im, ac, st = self.images, self.actions, self.states
        if im.dtype != np.uint8 or im.ndim != 5 or im.shape[-1] != 3:
            raise ValueError(f"images must be uint8 [T, V, H, W, 3], got {im.dtype} {im.shape}")
        t = im.shape[0]
        if ac.ndim != 2 or ac.shape[0] != t - 1:
            raise ValueError(f"actions must be [T-1, A] = [{t - 1}, A], got {ac.shape}")
        if st.ndim != 2 or st.shape[0] != t:
            raise ValueError(f"states must be [T, S] = [{t}, S], got {st.shape}")


def shard_name(index: int) -> str:
    """File name of shard ``index``: ``shard-00012.h5``."""
    return f"shard-{int(index):05d}.h5"


def trajectory_key(index: int) -> str:
    """Group name of the trajectory with global index ``index``: ``traj-0000123``."""
    return f"traj-{int(index):07d}"


def sha256_file(path: str | os.PathLike, chunk_bytes: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk_bytes), b""):
            digest.update(block)
    return digest.hexdigest()


# ---------------------------------------------------------------------------------- writing
class ShardWriter:
    """Writes one shard under a temporary name; :meth:`close` publishes it atomically.

    Use as a context manager: on a clean exit the shard is completed and renamed, on an
    exception the temporary file is deleted and nothing is published::

        with ShardWriter(directory, 3, attrs={...}) as writer:
            for trajectory in trajectories:
                writer.add(trajectory)
        writer.sha256  # checksum of the published file

    Args:
        directory: data set directory (created if missing).
        index: shard index; the final file is ``shard_name(index)``.
        attrs: JSON-serialisable values stored as root attributes (JSON-encoded).
        compression: ``"gzip"``, ``"lzf"`` or ``None``.
        compression_level: gzip level 0-9 (ignored for lzf).

    Raises:
        FileExistsError: the final shard already exists (finished shards are never rewritten).
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        index: int,
        attrs: Mapping[str, Any] | None = None,
        compression: str | None = "gzip",
        compression_level: int = 4,
    ) -> None:
        if compression not in ("gzip", "lzf", None):
            raise ValueError(f"compression must be 'gzip', 'lzf' or None, got {compression!r}")
        if compression == "gzip" and not 0 <= int(compression_level) <= 9:
            raise ValueError(f"compression_level must be in 0..9 for gzip, got {compression_level!r}")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.index = int(index)
        self.path = self.directory / shard_name(self.index)
        if self.path.exists():
            raise FileExistsError(f"shard {self.path} already exists; finished shards are never overwritten")
        self.temp_path = self.directory / f".{shard_name(self.index)}.tmp-{os.getpid()}"
        self._compression = compression
        self._opts = {"compression_opts": int(compression_level)} if compression == "gzip" else {}
        self._file = h5py.File(self.temp_path, "w")
        self._file.attrs["format"] = FORMAT
        self._file.attrs["format_version"] = FORMAT_VERSION
        self._file.attrs["shard_index"] = self.index
        self._file.attrs["complete"] = False
        for key, value in (attrs or {}).items():
            self._file.attrs[key] = json.dumps(value)
        self.trajectory_indices: list[int] = []
        self.sha256: str | None = None
        self.num_bytes: int | None = None

    def _dataset(self, group: h5py.Group, name: str, data: np.ndarray, chunks: tuple[int, ...] | bool = True) -> None:
        data = np.asarray(data)
        if data.ndim == 0:
            group.create_dataset(name, data=data)
            return
        group.create_dataset(
            name, data=data, chunks=chunks, compression=self._compression, fletcher32=True, **self._opts
        )

    def _write_tree(self, group: h5py.Group, tree: Mapping[str, Any]) -> None:
        for key, value in tree.items():
            if isinstance(value, Mapping):
                self._write_tree(group.create_group(key), value)
            else:
                self._dataset(group, key, np.asarray(value))

    def add(self, trajectory: Trajectory) -> None:
        """Append one trajectory (validated) to the shard."""
        if self._file is None:
            raise RuntimeError(f"shard writer for {self.path} is closed")
        trajectory.validate()
        key = trajectory_key(trajectory.index)
        if key in self._file:
            raise ValueError(f"trajectory {trajectory.index} is already in shard {self.temp_path}")
        group = self._file.create_group(key)
        images = np.ascontiguousarray(trajectory.images)
        self._dataset(group, "images", images, chunks=(1, *images.shape[1:]))
        self._dataset(group, "actions", np.asarray(trajectory.actions, dtype=np.float32))
        self._dataset(group, "states", np.asarray(trajectory.states, dtype=np.float32))
        self._write_tree(group.create_group("ground_truth"), trajectory.ground_truth)
        group.attrs["index"] = int(trajectory.index)
        group.attrs["env_seed"] = int(trajectory.env_seed)
        group.attrs["sampler_seed"] = int(trajectory.sampler_seed)
        self.trajectory_indices.append(int(trajectory.index))

    def close(self) -> Path:
        """Mark complete, close, checksum and publish the shard under its final name."""
        if self._file is None:
            return self.path
        self._file.attrs["complete"] = True
        self._file.attrs["num_trajectories"] = len(self.trajectory_indices)
        self._file.close()
        self._file = None
        self.sha256 = sha256_file(self.temp_path)
        self.num_bytes = self.temp_path.stat().st_size
        _publish(self.temp_path, self.path)
        return self.path

    def abort(self) -> None:
        """Discard the temporary file; nothing is published."""
        if self._file is not None:
            with contextlib.suppress(Exception):
                self._file.close()
            self._file = None
        with contextlib.suppress(FileNotFoundError):
            self.temp_path.unlink()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _publish(temp_path: Path, final_path: Path) -> None:
    """Give ``temp_path`` the name ``final_path`` without ever replacing an existing file."""
    try:
        os.link(temp_path, final_path)  # fails with FileExistsError instead of overwriting
    except FileExistsError:
        temp_path.unlink()
        raise FileExistsError(f"shard {final_path} appeared while this one was written; kept the existing file") from None
    except OSError:  # file system without hard links: fall back to a checked rename
        if final_path.exists():
            temp_path.unlink()
            raise FileExistsError(f"shard {final_path} already exists; kept the existing file") from None
        os.rename(temp_path, final_path)
        return
    temp_path.unlink()


# ---------------------------------------------------------------------------------- reading
def list_shards(directory: str | os.PathLike) -> list[Path]:
    """Published shard files in ``directory``, sorted by index (temporary files excluded)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted((p for p in directory.iterdir() if _SHARD_RE.match(p.name)), key=lambda p: p.name)


def _tree_shapes(group: h5py.Group) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, item in group.items():
        out[key] = _tree_shapes(item) if isinstance(item, h5py.Group) else list(item.shape)
    return out


def check_shard(path: str | os.PathLike, expected_sha256: str | None = None, read_data: bool = False) -> dict[str, Any]:
    """Check a shard and describe it; raise :class:`CorruptShardError` (naming ``path``) if bad.

    Checks, in order: the sha256 (when ``expected_sha256`` is given), that HDF5 can open the
    file (a truncated file cannot), the ``complete`` flag, the trajectory count, every
    trajectory's datasets and their shapes, and with ``read_data`` every byte of every dataset
    (the Fletcher-32 filter then catches damaged chunks).

    Returns:
        ``{"path", "num_trajectories", "trajectories": {key: T}, "shapes": {...}}`` where
        ``shapes`` are the per-trajectory shapes of the first trajectory.
    """
    path = Path(path)
    if expected_sha256 is not None:
        actual = sha256_file(path)
        if actual != expected_sha256:
            raise CorruptShardError(path, f"sha256 {actual} does not match the manifest's {expected_sha256}")
    try:
        fh = h5py.File(path, "r")
    except Exception as exc:  # h5py raises OSError for truncated or non-HDF5 files
        raise CorruptShardError(path, f"HDF5 cannot open it ({type(exc).__name__}: {exc})") from exc
    try:
        with fh:
            if fh.attrs.get("format") != FORMAT:
                raise CorruptShardError(path, f"format attribute is {fh.attrs.get('format')!r}, expected {FORMAT!r}")
            if not bool(fh.attrs.get("complete", False)):
                raise CorruptShardError(path, "not marked complete (the writer did not finish)")
            keys = sorted(k for k in fh if k.startswith("traj-"))
            expected = int(fh.attrs.get("num_trajectories", -1))
            if len(keys) != expected:
                raise CorruptShardError(path, f"holds {len(keys)} trajectories, its header says {expected}")
            lengths: dict[str, int] = {}
            shapes: dict[str, Any] = {}
            for key in keys:
                group = fh[key]
                missing = [name for name in ("images", "actions", "states") if name not in group]
                if missing:
                    raise CorruptShardError(path, f"trajectory {key} lacks {missing}")
                t = group["images"].shape[0]
                if group["actions"].shape[0] != t - 1 or group["states"].shape[0] != t:
                    raise CorruptShardError(
                        path,
                        f"trajectory {key} has images {group['images'].shape}, actions "
                        f"{group['actions'].shape}, states {group['states'].shape}: lengths disagree",
                    )
                if read_data:
                    _read_all(group)
                lengths[key] = int(t)
                if not shapes:
                    shapes = _tree_shapes(group)
            return {"path": str(path), "num_trajectories": len(keys), "trajectories": lengths, "shapes": shapes}
    except CorruptShardError:
        raise
    except Exception as exc:
        raise CorruptShardError(path, f"{type(exc).__name__}: {exc}") from exc


def _read_all(group: h5py.Group) -> None:
    for item in group.values():
        if isinstance(item, h5py.Group):
            _read_all(item)
        else:
            item[()]


def read_trajectory(
    group: h5py.Group,
    start: int = 0,
    stop: int | None = None,
    views: Sequence[int] | None = None,
    ground_truth: bool = False,
) -> dict[str, Any]:
    """Read frames ``start:stop`` of one trajectory group.

    Returns:
        ``images [L, V', H, W, 3]`` uint8, ``actions [L-1, A]``, ``states [L, S]`` (float32),
        and with ``ground_truth`` a nested dict of its arrays sliced the same way.
    """
    t = group["images"].shape[0]
    stop = t if stop is None else stop
    if not 0 <= start < stop <= t:
        raise IndexError(f"frames {start}:{stop} are outside trajectory {group.name} of {t} frames")
    images = group["images"][start:stop]
    if views is not None:
        images = images[:, list(views)]
    out: dict[str, Any] = {
        "images": images,
        "actions": group["actions"][start : stop - 1],
        "states": group["states"][start:stop],
    }
    if ground_truth:
        out["ground_truth"] = _read_tree(group["ground_truth"], start, stop)
    return out


def _read_tree(group: h5py.Group, start: int, stop: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, item in group.items():
        if isinstance(item, h5py.Group):
            out[key] = _read_tree(item, start, stop)
        else:
            out[key] = item[start:stop] if item.ndim else item[()]
    return out


# ---------------------------------------------------------------------------------- manifest
def load_manifest(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The parsed ``manifest.json`` of ``directory``, or ``None`` when there is none."""
    path = Path(directory) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"manifest {path} is not valid JSON: {exc}") from exc
    if manifest.get("format") != FORMAT:
        raise ValueError(f"manifest {path} has format {manifest.get('format')!r}, expected {FORMAT!r}")
    return manifest


def _write_json_atomic(path: Path, payload: Mapping[str, Any]) -> None:
    temp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    temp.write_text(json.dumps(payload, indent=2, sort_keys=False) + "\n")
    os.replace(temp, path)


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """Exclusive lock on the data set directory (serialises manifest updates across processes)."""
    with open(directory / ".manifest.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@contextlib.contextmanager
def lock_shards(directory: str | os.PathLike, names: Sequence[str]) -> Iterator[None]:
    """Hold an exclusive lock on each shard name in ``directory`` while writing them.

    Two collections into one directory may each take their own part (``shard_index`` /
    ``num_shards``) at the same time. Two that claim the same shard would remove each other's
    temporary files and race to publish it; the second one fails here instead, before it
    touches anything. The locks are ``.lock-<name>`` files (``flock``, released when the
    process ends, also by a crash).

    Raises:
        ShardBusyError: another process holds one of the locks (the message names it).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        for name in names:
            path = directory / f".lock-{name}"
            fh = stack.enter_context(open(path, "a+"))
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.seek(0)
                holder = fh.read().strip() or "unknown"
                raise ShardBusyError(
                    f"{directory / name} is being collected by another process (pid {holder}); "
                    f"wait for it to finish, or collect a different part (--shard_index/--num_shards) "
                    f"or into another output_dir"
                ) from None
            stack.callback(fcntl.flock, fh, fcntl.LOCK_UN)
            fh.seek(0)
            fh.truncate()
            fh.write(str(os.getpid()))
            fh.flush()
        yield


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys where two JSON-like values differ."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            out += _diff(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [f"{prefix[:-1] or '<root>'}: {a!r} != {b!r}"]


def spec_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Human-readable list of the collection-spec fields that differ."""
    return _diff(json.loads(json.dumps(old)), json.loads(json.dumps(new)))


def _holds_no_shard_data(directory: Path) -> bool:
    """No published shard, no temporary shard file and no shard lock held by a process."""
    if list_shards(directory) or any(directory.glob(".shard-*.h5.tmp-*")):
        return False
    for lock in directory.glob(".lock-shard-*"):
        with open(lock, "a+") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False  # a collection is writing a shard here right now
            fcntl.flock(fh, fcntl.LOCK_UN)
    return True


def update_manifest(
    directory: str | os.PathLike,
    spec: Mapping[str, Any],
    new_shards: Mapping[str, Mapping[str, Any]] | None = None,
    extra: Mapping[str, Any] | None = None,
    replace_unused: bool = False,
) -> dict[str, Any]:
    """Merge shard entries into ``manifest.json`` under a lock, atomically; return it.

    Args:
        directory: data set directory.
        spec: the collection specification (env config, sampler, seed, counts); must equal
            the one already in the manifest, else :class:`ManifestMismatchError` lists the
            differences (data from two specifications are never mixed).
        new_shards: ``{shard file name: entry}`` for shards finished by this process; an
            entry has ``trajectories`` (global indices), ``sha256``, ``bytes``, ``seeds``.
        extra: top-level fields to set (``shapes``, ``camera_names``...), first writer wins.
        replace_unused: a manifest of another specification that lists no shards, in a
            directory holding no shard files, temporary shard files or busy shard locks (a
            collection that failed before writing any data), is replaced by a new one for
            ``spec`` instead of refused: there is no data to mix.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with _locked(directory):
        fresh = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "spec": json.loads(json.dumps(spec)),
            "shards": {},
        }
        manifest = load_manifest(directory) or fresh
        diffs = spec_differences(manifest["spec"], spec)
        if diffs and replace_unused and not manifest["shards"] and _holds_no_shard_data(directory):
            log.warning(
                "replacing %s, which lists no shards, by the new specification (%s)",
                directory / MANIFEST_NAME, "; ".join(diffs),
            )
            manifest, diffs = fresh, []
        if diffs:
            raise ManifestMismatchError(
                f"{directory / MANIFEST_NAME} was collected with a different specification; "
                f"refusing to mix data. Differences (manifest != requested): {'; '.join(diffs)}"
            )
        for key, value in (extra or {}).items():
            manifest.setdefault(key, json.loads(json.dumps(value)))
        for name, entry in (new_shards or {}).items():
            old = manifest["shards"].get(name)
            if old is not None and old.get("sha256") != entry.get("sha256"):
                raise CorruptShardError(
                    directory / name, f"manifest already lists sha256 {old.get('sha256')}, new entry has {entry.get('sha256')}"
                )
            manifest["shards"][name] = json.loads(json.dumps(entry))
        manifest["shards"] = dict(sorted(manifest["shards"].items()))
        total = sum(len(e["trajectories"]) for e in manifest["shards"].values())
        expected = int(spec.get("num_trajectories", total))
        manifest["counts"] = {
            "trajectories": total,
            "frames": total * int(spec.get("trajectory_length", 0)),
            "shards": len(manifest["shards"]),
            "expected_trajectories": expected,
            "complete": total == expected,
        }
        _write_json_atomic(directory / MANIFEST_NAME, manifest)
        return manifest


def verify_dataset(directory: str | os.PathLike, checksums: bool = True) -> dict[str, Any]:
    """Check every shard the manifest lists (presence, sha256, structure); return the manifest.

    Raises:
        FileNotFoundError: no manifest, or a listed shard is missing (path named).
        CorruptShardError: a shard fails :func:`check_shard` (path named).
    """
    directory = Path(directory)
    manifest = load_manifest(directory)
    if manifest is None:
        raise FileNotFoundError(f"no {MANIFEST_NAME} in {directory}: not a collected data set")
    for name, entry in manifest["shards"].items():
        path = directory / name
        if not path.exists():
            raise FileNotFoundError(f"shard {path} is listed in {directory / MANIFEST_NAME} but missing")
        info = check_shard(path, expected_sha256=entry.get("sha256") if checksums else None)
        if info["num_trajectories"] != len(entry["trajectories"]):
            raise CorruptShardError(
                path, f"holds {info['num_trajectories']} trajectories, the manifest lists {len(entry['trajectories'])}"
            )
    return manifest


def subset_dataset(source: str | os.PathLike, destination: str | os.PathLike, num_shards: int) -> dict[str, Any]:
    """Copy the first ``num_shards`` shards of a complete data set into a new, complete one.

    For moving a smaller data set to another machine (a device run whose upload is capped,
    ``benchmarks/device/``) or for a quicker experiment. Each copy is checked against the
    source manifest's sha256; the new manifest keeps the source's spec with
    ``num_trajectories`` and ``num_shards_total`` cut to the subset and ``subset_of`` naming
    the source, so training on it warns about the spec difference instead of collecting more.

    The subset is built in a temporary sibling directory (``.<destination name>.subset-tmp-<pid>``)
    and renamed to ``destination`` once complete, so a failure (a bad checksum, a full disk)
    leaves nothing behind and the same call can be repeated.

    Raises:
        FileNotFoundError: ``source`` has no manifest.
        ValueError: ``source`` is incomplete, ``num_shards`` is out of range, or
            ``destination`` already holds a manifest or shards (nothing there is replaced).
        CorruptShardError: a copied shard's sha256 differs from the source manifest's.
    """
    source, destination = Path(source), Path(destination)
    manifest = load_manifest(source)
    if manifest is None:
        raise FileNotFoundError(f"no {MANIFEST_NAME} in {source}: not a collected data set")
    if not manifest.get("counts", {}).get("complete"):
        raise ValueError(f"{source} is not a complete data set (counts {manifest.get('counts')}); finish collecting it first")
    names = sorted(manifest["shards"])
    if not 1 <= int(num_shards) <= len(names):
        raise ValueError(f"num_shards must be in [1, {len(names)}] (the shards of {source}); got {num_shards}")
    if load_manifest(destination) is not None or list_shards(destination):
        raise ValueError(f"{destination} already holds a data set; give an empty or new directory")
    chosen = {name: manifest["shards"][name] for name in names[: int(num_shards)]}
    spec = json.loads(json.dumps(manifest["spec"]))
    spec["num_trajectories"] = sum(len(e["trajectories"]) for e in chosen.values())
    spec["num_shards_total"] = len(chosen)
    spec["subset_of"] = {"path": str(source), "num_shards": len(names)}
    extra = {key: manifest[key] for key in ("shapes", "camera_names", "action_names") if key in manifest}
    destination.parent.mkdir(parents=True, exist_ok=True)
    staging = destination.with_name(f".{destination.name}.subset-tmp-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)  # a crashed earlier call of this process id
    staging.mkdir()
    try:
        for name, entry in chosen.items():
            temp = staging / f".{name}.copy"
            shutil.copyfile(source / name, temp)
            digest = sha256_file(temp)
            if digest != entry.get("sha256"):
                raise CorruptShardError(source / name, f"the copy has sha256 {digest}, the manifest lists {entry.get('sha256')}")
            _publish(temp, staging / name)
        result = update_manifest(staging, spec, chosen, extra)
        _move_into(staging, destination, list(chosen))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return result


def _move_into(staging: Path, destination: Path, shard_names: Sequence[str]) -> None:
    """Give the finished ``staging`` directory the name ``destination``.

    A missing or empty ``destination`` is replaced by one rename. One that holds other files
    (no data set: that was checked) gets the shards, then the manifest last; if that fails,
    the shards moved so far are taken out again.
    """
    try:
        os.rename(staging, destination)  # atomic; replaces an empty directory
        return
    except OSError:
        if not destination.is_dir():
            raise
    moved: list[Path] = []
    try:
        for name in shard_names:
            _publish(staging / name, destination / name)
            moved.append(destination / name)
        os.replace(staging / MANIFEST_NAME, destination / MANIFEST_NAME)
    except BaseException:
        for path in moved:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
        raise
