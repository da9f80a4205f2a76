"""HDF5 shard store: round trip, temp-then-rename, never overwriting, corruption detection."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from vf_lightning.data import store
from vf_lightning.data.store import (
    CorruptShardError,
    ManifestMismatchError,
    ShardWriter,
    Trajectory,
)

SPEC = {"env": {"image_height": 32}, "sampler": {"name": "gaussian"}, "num_trajectories": 4, "trajectory_length": 6, "seed": 0}


def make_trajectory(index: int, length: int = 6, views: int = 2, size: int = 32, action_dim: int = 4) -> Trajectory:
    rng = np.random.default_rng(index)
    return Trajectory(
        images=rng.integers(0, 256, size=(length, views, size, size, 3), dtype=np.uint8),
        actions=rng.normal(size=(length - 1, action_dim)).astype(np.float32),
        states=rng.normal(size=(length, 5)).astype(np.float32),
        ground_truth={"object_poses": rng.normal(size=(length, 2, 7)), "object_pixels": rng.normal(size=(length, views, 2, 2))},
        index=index,
        env_seed=100 + index,
        sampler_seed=200 + index,
    )


def write_dataset(directory, num_trajectories=4, per_shard=2, length=6, views=2, size=32):
    """A real data set on disk: shards via ShardWriter, manifest via update_manifest."""
    spec = dict(SPEC, num_trajectories=num_trajectories, trajectory_length=length)
    for shard in range(int(np.ceil(num_trajectories / per_shard))):
        indices = range(shard * per_shard, min((shard + 1) * per_shard, num_trajectories))
        with ShardWriter(directory, shard) as writer:
            for i in indices:
                writer.add(make_trajectory(i, length, views, size))
        entry = {"trajectories": list(indices), "sha256": writer.sha256, "bytes": writer.num_bytes, "seeds": [[100 + i, 200 + i] for i in indices]}
        extra = {
            "shapes": {"images": [length, views, size, size, 3], "actions": [length - 1, 4], "states": [length, 5]},
            "camera_names": ["front", "side", "top"][:views],
        }
        store.update_manifest(directory, spec, {store.shard_name(shard): entry}, extra)
    return spec


def test_round_trip_and_layout(tmp_path):
    traj = make_trajectory(3)
    with ShardWriter(tmp_path, 0, compression="gzip") as writer:
        writer.add(traj)
    path = tmp_path / "shard-00000.h5"
    assert path.exists()
    with h5py.File(path, "r") as fh:
        group = fh["traj-0000003"]
        assert group["images"].chunks == (1, 2, 32, 32, 3)
        assert group["images"].compression == "gzip" and group["images"].fletcher32
        assert group.attrs["env_seed"] == 103 and group.attrs["sampler_seed"] == 203
        data = store.read_trajectory(group, 1, 4, views=[1], ground_truth=True)
    np.testing.assert_array_equal(data["images"], traj.images[1:4, [1]])
    np.testing.assert_array_equal(data["actions"], traj.actions[1:3])
    np.testing.assert_array_equal(data["states"], traj.states[1:4])
    np.testing.assert_allclose(data["ground_truth"]["object_poses"], traj.ground_truth["object_poses"][1:4])
    info = store.check_shard(path, expected_sha256=writer.sha256, read_data=True)
    assert info["num_trajectories"] == 1 and info["trajectories"] == {"traj-0000003": 6}


def test_temp_name_until_complete_then_rename(tmp_path):
    writer = ShardWriter(tmp_path, 7)
    writer.add(make_trajectory(0))
    assert writer.temp_path.exists() and writer.temp_path.name.startswith(".shard-00007.h5.tmp-")
    assert not (tmp_path / "shard-00007.h5").exists()
    assert store.list_shards(tmp_path) == []
    writer.close()
    assert not writer.temp_path.exists()
    assert store.list_shards(tmp_path) == [tmp_path / "shard-00007.h5"]
    assert writer.sha256 == store.sha256_file(tmp_path / "shard-00007.h5")


def test_failed_write_publishes_nothing(tmp_path):
    with pytest.raises(RuntimeError, match="boom"), ShardWriter(tmp_path, 0) as writer:
        writer.add(make_trajectory(0))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_finished_shard_is_never_overwritten(tmp_path):
    with ShardWriter(tmp_path, 0) as writer:
        writer.add(make_trajectory(0))
    before = store.sha256_file(tmp_path / "shard-00000.h5")
    with pytest.raises(FileExistsError, match="shard-00000.h5 already exists"):
        ShardWriter(tmp_path, 0)
    # a second writer that started before the first finished cannot replace it either
    late = ShardWriter.__new__(ShardWriter)
    temp = tmp_path / ".shard-00000.h5.tmp-999"
    temp.write_bytes(b"other")
    with pytest.raises(FileExistsError, match="kept the existing file"):
        store._publish(temp, tmp_path / "shard-00000.h5")
    del late
    assert store.sha256_file(tmp_path / "shard-00000.h5") == before
    assert not temp.exists()


def test_truncated_shard_is_reported_with_its_path(tmp_path):
    with ShardWriter(tmp_path, 0) as writer:
        writer.add(make_trajectory(0))
    path = tmp_path / "shard-00000.h5"
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    with pytest.raises(CorruptShardError, match=f"corrupt or truncated shard {path}") as err:
        store.check_shard(path)
    assert err.value.path == str(path)


def test_damaged_bytes_are_caught_by_checksum_and_fletcher32(tmp_path):
    with ShardWriter(tmp_path, 0, compression=None) as writer:
        writer.add(make_trajectory(0))
    path = tmp_path / "shard-00000.h5"
    with h5py.File(path, "r") as fh:
        offset = fh["traj-0000000/images"].id.get_chunk_info(2).byte_offset
    with open(path, "r+b") as fh:  # flip bytes inside the image data
        fh.seek(offset + 100)
        fh.write(b"\x00\xff\x00\xff")
    with pytest.raises(CorruptShardError, match="sha256 .* does not match the manifest"):
        store.check_shard(path, expected_sha256=writer.sha256)
    with pytest.raises(CorruptShardError, match=str(path)):
        store.check_shard(path, read_data=True)


def test_incomplete_flag_is_reported(tmp_path):
    writer = ShardWriter(tmp_path, 0)
    writer.add(make_trajectory(0))
    writer._file.close()
    os.rename(writer.temp_path, tmp_path / "shard-00000.h5")
    with pytest.raises(CorruptShardError, match="not marked complete"):
        store.check_shard(tmp_path / "shard-00000.h5")


def test_manifest_checksums_counts_and_verification(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["counts"] == {"trajectories": 4, "frames": 24, "shards": 2, "expected_trajectories": 4, "complete": True}
    for name, entry in manifest["shards"].items():
        assert entry["sha256"] == store.sha256_file(tmp_path / name)
    assert manifest["spec"]["sampler"] == {"name": "gaussian"}
    assert manifest["shards"]["shard-00001.h5"]["seeds"] == [[102, 202], [103, 203]]
    store.verify_dataset(tmp_path)
    with open(tmp_path / "shard-00001.h5", "ab") as fh:
        fh.write(b"garbage")
    with pytest.raises(CorruptShardError, match="shard-00001.h5: sha256"):
        store.verify_dataset(tmp_path)
    (tmp_path / "shard-00001.h5").unlink()
    with pytest.raises(FileNotFoundError, match="shard-00001.h5 is listed .* but missing"):
        store.verify_dataset(tmp_path)


def test_manifest_refuses_a_different_spec(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2)
    other = dict(SPEC, num_trajectories=2, seed=1)
    with pytest.raises(ManifestMismatchError, match="seed: 0 != 1"):
        store.update_manifest(tmp_path, other)


def test_bad_trajectory_shapes_name_the_array(tmp_path):
    traj = make_trajectory(0)
    traj.actions = traj.actions[:-1]
    with pytest.raises(ValueError, match=r"actions must be \[T-1, A\] = \[5, A\], got \(4, 4\)"), ShardWriter(tmp_path, 0) as writer:
        writer.add(traj)


def test_subset_copies_the_first_shards_into_a_complete_verified_data_set(tmp_path):
    src, dst = tmp_path / "full", tmp_path / "sub"
    write_dataset(src, num_trajectories=6, per_shard=2)
    manifest = store.subset_dataset(src, dst, 2)
    assert sorted(p.name for p in store.list_shards(dst)) == ["shard-00000.h5", "shard-00001.h5"]
    assert manifest["counts"] == {"trajectories": 4, "frames": 24, "shards": 2, "expected_trajectories": 4, "complete": True}
    assert manifest["spec"]["num_trajectories"] == 4 and manifest["spec"]["subset_of"] == {"path": str(src), "num_shards": 3}
    assert manifest["camera_names"] == ["front", "side"]
    assert store.verify_dataset(dst) == json.loads((dst / "manifest.json").read_text())
    with h5py.File(src / "shard-00001.h5", "r") as fa, h5py.File(dst / "shard-00001.h5", "r") as fb:
        key = store.trajectory_key(3)
        np.testing.assert_array_equal(store.read_trajectory(fa[key])["images"], store.read_trajectory(fb[key])["images"])
    assert not [p for p in dst.iterdir() if p.name.endswith(".copy")]


def test_subset_refuses_bad_requests_and_keeps_what_is_there(tmp_path):
    src, dst = tmp_path / "full", tmp_path / "sub"
    write_dataset(src, num_trajectories=4, per_shard=2)
    with pytest.raises(ValueError, match=r"num_shards must be in \[1, 2\] .*got 3"):
        store.subset_dataset(src, dst, 3)
    with pytest.raises(FileNotFoundError, match="no manifest.json in"):
        store.subset_dataset(tmp_path / "nothing", dst, 1)
    store.subset_dataset(src, dst, 1)
    before = (dst / "manifest.json").read_bytes()
    with pytest.raises(ValueError, match="already holds a data set"):
        store.subset_dataset(src, dst, 2)
    assert (dst / "manifest.json").read_bytes() == before
    assert [p.name for p in store.list_shards(dst)] == ["shard-00000.h5"]
    # a damaged source shard is caught by its checksum, and nothing of the subset is published:
    # no shard 0 without a manifest, no staging directory, so the same call can be repeated
    with open(src / "shard-00001.h5", "ab") as fh:
        fh.write(b"garbage")
    leftovers = set(tmp_path.iterdir())
    with pytest.raises(CorruptShardError, match="shard-00001.h5: the copy has sha256"):
        store.subset_dataset(src, tmp_path / "sub2", 2)
    assert not (tmp_path / "sub2").exists() and set(tmp_path.iterdir()) == leftovers
    (tmp_path / "sub3").mkdir()  # an empty destination that exists
    with pytest.raises(CorruptShardError):
        store.subset_dataset(src, tmp_path / "sub3", 2)
    assert list((tmp_path / "sub3").iterdir()) == []
    for name in ("sub2", "sub3"):  # the undamaged first shard alone still subsets
        assert store.subset_dataset(src, tmp_path / name, 1)["counts"]["complete"]
        store.verify_dataset(tmp_path / name)


def test_subset_into_a_directory_holding_other_files(tmp_path):
    src, dst = tmp_path / "full", tmp_path / "sub"
    write_dataset(src, num_trajectories=4, per_shard=2)
    dst.mkdir()
    (dst / "README").write_text("not a data set")
    store.subset_dataset(src, dst, 2)
    assert sorted(p.name for p in store.list_shards(dst)) == ["shard-00000.h5", "shard-00001.h5"]
    assert (dst / "README").read_text() == "not a data set"
    store.verify_dataset(dst)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_an_empty_manifest_is_replaced_only_where_no_shard_data_exists(tmp_path):
    store.update_manifest(tmp_path, SPEC)
    other = dict(SPEC, seed=1)
    with pytest.raises(ManifestMismatchError, match="seed: 0 != 1"):
        store.update_manifest(tmp_path, other)  # the default: refuse
    assert store.update_manifest(tmp_path, other, replace_unused=True)["spec"]["seed"] == 1
    # another process holds a shard's lock (it is writing that shard): not replaced
    with store.lock_shards(tmp_path, ["shard-00000.h5"]):
        code = (
            "import sys; from vf_lightning.data import store\n"
            f"try: store.update_manifest({str(tmp_path)!r}, {SPEC!r}, replace_unused=True)\n"
            "except store.ManifestMismatchError as e: print('refused', e)"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert "refused" in out.stdout and "seed: 1 != 0" in out.stdout, out.stderr
    write_dataset(tmp_path / "full", num_trajectories=2, per_shard=2)
    with pytest.raises(ManifestMismatchError, match="seed: 0 != 1"):
        store.update_manifest(tmp_path / "full", other, replace_unused=True)
