"""PlayDataModule: batch contract, split by trajectory, views, workers, corrupt shards."""

import numpy as np
import pytest
import torch
from test_data_store import write_dataset

from vf_lightning.data.datamodule import PlayDataModule
from vf_lightning.data.store import CorruptShardError


def test_batch_contract_shapes_and_range(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=8, views=2, size=32)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=3, batch_size=2, num_workers=0, val_fraction=0.25)
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"images", "actions", "states"}
    assert batch["images"].shape == (2, 5, 2, 3, 32, 32) and batch["images"].dtype == torch.float32
    assert batch["actions"].shape == (2, 4, 4) and batch["actions"].dtype == torch.float32
    assert batch["states"].shape == (2, 5, 5) and batch["states"].dtype == torch.float32
    assert 0.0 <= batch["images"].min() and batch["images"].max() <= 1.0
    assert batch["images"].max() > 0.9  # the uint8 range is mapped to [0, 1], not left at 0..255
    assert (dm.action_dim, dm.state_dim, dm.image_size, dm.camera_names) == (4, 5, (32, 32), ["front", "side"])


def test_window_content_matches_the_stored_trajectory(tmp_path):
    from test_data_store import make_trajectory

    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=8)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=2, batch_size=1, num_workers=0, val_fraction=0.5)
    dm.setup()
    item = dm.val_set[0]
    shard, key, _ = dm.val_trajectories[0]
    traj = make_trajectory(int(key.split("-")[1]), length=8)
    states = traj.states
    start = int(np.flatnonzero(np.isclose(states[:, 0], item["states"][0, 0].item()))[0])
    np.testing.assert_allclose(item["states"].numpy(), states[start : start + 3])
    np.testing.assert_allclose(item["actions"].numpy(), traj.actions[start : start + 2])
    expected = torch.from_numpy(traj.images[start : start + 3]).permute(0, 1, 4, 2, 3).float() / 255
    torch.testing.assert_close(item["images"], expected)
    # validation windows are fixed; training windows move
    assert torch.equal(dm.val_set[0]["states"], item["states"])


def test_split_is_by_trajectory_and_seeded(tmp_path):
    write_dataset(tmp_path, num_trajectories=10, per_shard=3, length=6)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0, val_fraction=0.3, seed=1)
    dm.setup()
    train = {key for _, key, _ in dm.train_trajectories}
    val = {key for _, key, _ in dm.val_trajectories}
    assert len(val) == 3 and len(train) == 7 and not train & val
    again = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0, val_fraction=0.3, seed=1)
    again.setup()
    assert {key for _, key, _ in again.val_trajectories} == val
    other = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0, val_fraction=0.3, seed=2)
    other.setup()
    assert {key for _, key, _ in other.val_trajectories} != val


def test_views_by_name_and_index(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=6, views=2)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0, views=["side"])
    dm.setup()
    assert dm.view_indices == [1] and dm.train_set[0]["images"].shape[1] == 1
    with pytest.raises(ValueError, match="view 'top' is not a camera .* stored cameras: \\['front', 'side'\\]"):
        PlayDataModule(data_dir=str(tmp_path), num_workers=0, context_frames=2, horizon=2, views=["top"]).setup()
    with pytest.raises(ValueError, match="view index 5 is out of range"):
        PlayDataModule(data_dir=str(tmp_path), num_workers=0, context_frames=2, horizon=2, views=[5]).setup()


def test_num_workers_one_reads_in_a_worker_process(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=6)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, batch_size=2, num_workers=1, val_fraction=0.25)
    dm.setup()
    batches = list(dm.train_dataloader())
    assert sum(b["images"].shape[0] for b in batches) == 3
    assert dm.train_set._files == {}  # the main process never opened a shard
    assert next(iter(dm.val_dataloader()))["images"].shape == (1, 4, 2, 3, 32, 32)
    dm.teardown()


def test_augmentation_changes_only_photometry(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=6)
    plain = PlayDataModule(data_dir=str(tmp_path), context_frames=5, horizon=1, num_workers=0, val_fraction=0.0)
    aug = PlayDataModule(data_dir=str(tmp_path), context_frames=5, horizon=1, num_workers=0, val_fraction=0.0, augment=True, brightness=0.3)
    plain.setup()
    aug.setup()
    torch.manual_seed(0)
    a = aug.train_set[0]
    b = plain.train_set[0]
    assert torch.equal(a["actions"], b["actions"]) and not torch.equal(a["images"], b["images"])
    assert 0.0 <= a["images"].min() and a["images"].max() <= 1.0


def test_corrupt_shard_is_refused_with_its_path(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=6)
    path = tmp_path / "shard-00001.h5"
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size - 1000)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0)
    with pytest.raises(CorruptShardError, match=str(path)):
        dm.setup()


def test_missing_data_without_collection_spec(tmp_path):
    dm = PlayDataModule(data_dir=str(tmp_path / "nothing"), num_workers=0)
    with pytest.raises(FileNotFoundError, match="no complete data set at .*nothing.* no `collection` spec"):
        dm.prepare_data()


@pytest.mark.parametrize(
    "kwargs, match",
    [({"val_fraction": 1.0}, "val_fraction must be in \\[0, 1\\), got 1.0"), ({"horizon": 0}, "horizon must be >= 1, got 0"), ({"batch_size": 0}, "batch_size must be >= 1, got 0")],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlayDataModule(**kwargs)


def test_window_longer_than_trajectory(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=6)
    with pytest.raises(ValueError, match="window of 15 frames is longer than trajectory traj-000000[01] .*\\(6 frames\\)"):
        PlayDataModule(data_dir=str(tmp_path), num_workers=0).setup()
