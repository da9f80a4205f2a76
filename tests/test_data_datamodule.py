"""PlayDataModule: batch contract, split by trajectory, views, workers, corrupt shards."""

import re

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

    def start_of(window, trajectory):
        matches = [s for s in range(8 - 3 + 1) if np.array_equal(window["states"].numpy(), trajectory.states[s : s + 3])]
        assert len(matches) == 1  # the window is a real stretch of its trajectory
        return matches[0]

    torch.manual_seed(1)
    assert {start_of(dm.val_set[0], traj) for _ in range(10)} == {start}
    _, train_key, _ = dm.train_trajectories[0]
    train_traj = make_trajectory(int(train_key.split("-")[1]), length=8)
    starts = set()
    for _ in range(30):
        window = dm.train_set[0]
        s = start_of(window, train_traj)
        np.testing.assert_array_equal(window["actions"].numpy(), train_traj.actions[s : s + 2])
        torch.testing.assert_close(window["images"], torch.from_numpy(train_traj.images[s : s + 3]).permute(0, 1, 4, 2, 3).float() / 255)
        starts.add(s)
    assert len(starts) >= 4  # 6 possible starts, drawn afresh on every access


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

    def affine(x: torch.Tensor, y: torch.Tensor) -> tuple[float, float, float]:
        """Fit ``y = gain * x + offset`` on the pixels the clamp left alone: ``(gain, offset,
        max residual)`` over every frame and view at once."""
        keep = (y > 0) & (y < 1)
        xs, ys = x[keep].double(), y[keep].double()
        design = torch.stack([xs, torch.ones_like(xs)], dim=1)
        gain, offset = torch.linalg.lstsq(design, ys[:, None]).solution[:, 0].tolist()
        return gain, offset, float((gain * xs + offset - ys).abs().max())

    # one brightness/contrast draw per item, the same for all 6 frames and both views: a
    # single affine map of the plain window reproduces the augmented one everywhere
    assert a["images"].shape[:2] == (6, 2)
    gain, offset, residual = affine(b["images"], a["images"])
    assert residual < 1e-5 and abs(gain - 1) <= 0.1 + 1e-6  # contrast=0.1
    shift = offset - (1 - gain) * float(b["images"].mean())
    assert 0 < abs(shift) <= 0.3 + 1e-6  # brightness=0.3
    # each access draws anew
    gain2, offset2, residual2 = affine(b["images"], aug.train_set[0]["images"])
    assert residual2 < 1e-5 and (abs(gain2 - gain) > 1e-4 or abs(offset2 - offset) > 1e-4)
    # train only: validation windows are never augmented
    plain_val = PlayDataModule(data_dir=str(tmp_path), context_frames=5, horizon=1, num_workers=0, val_fraction=0.5)
    aug_val = PlayDataModule(data_dir=str(tmp_path), context_frames=5, horizon=1, num_workers=0, val_fraction=0.5, augment=True, brightness=0.3)
    plain_val.setup()
    aug_val.setup()
    assert torch.equal(aug_val.val_set[0]["images"], plain_val.val_set[0]["images"])
    assert not torch.equal(aug_val.train_set[0]["images"], plain_val.train_set[0]["images"])


def test_corrupt_shard_is_refused_with_its_path(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=6)
    path = tmp_path / "shard-00001.h5"
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size - 1000)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0)
    with pytest.raises(CorruptShardError, match=str(path)):
        dm.setup()


def _flip_image_bytes(path) -> None:
    """Invert 16 bytes inside the first image chunk of the first trajectory of ``path``
    (the HDF5 structure stays intact; only the data and so the file's sha256 change)."""
    import h5py

    with h5py.File(path, "r") as fh:
        key = sorted(k for k in fh if k.startswith("traj-"))[0]
        info = fh[key]["images"].id.get_chunk_info(0)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        data = fh.read(16)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes(255 - x for x in data))


def test_verify_checksums_refuses_a_changed_shard_naming_its_sha256(tmp_path):
    from vf_lightning.data import store

    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=6)
    path = tmp_path / "shard-00001.h5"
    recorded = store.load_manifest(tmp_path)["shards"]["shard-00001.h5"]["sha256"]
    _flip_image_bytes(path)
    actual = store.sha256_file(path)
    assert actual != recorded
    with pytest.raises(CorruptShardError, match=re.escape(f"{path}: sha256 {actual} does not match the manifest's {recorded}")):
        PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0).setup()
    # without the checksums the (structurally intact) shard is accepted
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, num_workers=0, val_fraction=0.25, verify_checksums=False)
    dm.setup()
    assert len(dm.train_trajectories) + len(dm.val_trajectories) == 4
    dm.teardown()


def test_windows_per_trajectory_repeats_every_training_trajectory(tmp_path):
    write_dataset(tmp_path, num_trajectories=4, per_shard=2, length=6)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=2, batch_size=2, num_workers=0, val_fraction=0.25, windows_per_trajectory=3)
    dm.setup()
    n_train = len(dm.train_trajectories)
    assert n_train == 3 and len(dm.train_set) == 3 * n_train
    assert len(dm.val_set) == len(dm.val_trajectories) == 1  # validation keeps one window each
    assert sum(batch["images"].shape[0] for batch in dm.train_dataloader()) == 3 * n_train
    # item i and i + n_train are windows of the same trajectory
    from test_data_store import make_trajectory

    for i in range(n_train):
        traj = make_trajectory(int(dm.train_trajectories[i][1].split("-")[1]), length=6)
        for copy in range(3):
            states = dm.train_set[i + copy * n_train]["states"].numpy()
            assert any(np.array_equal(states, traj.states[s : s + 4]) for s in range(3))
    with pytest.raises(IndexError, match="index 9 out of range for 9 windows"):
        dm.train_set[9]
    with pytest.raises(ValueError, match="windows_per_trajectory must be >= 1, got 0"):
        PlayDataModule(windows_per_trajectory=0)


def test_an_existing_data_set_with_another_spec_is_used_with_a_warning(tmp_path, caplog, monkeypatch):
    from dataclasses import replace

    from vf_lightning.data import datamodule, store
    from vf_lightning.data.collect import CollectionConfig, collect
    from vf_lightning.envs.config import TabletopConfig

    config = CollectionConfig(
        env=TabletopConfig(image_height=16, image_width=16, num_objects=1, cameras=("front",)),
        num_trajectories=2, trajectory_length=4, trajectories_per_shard=2,
    )
    collect(config, tmp_path, progress=False)
    manifest_bytes = (tmp_path / "manifest.json").read_bytes()
    stamps = {p.name: p.stat().st_mtime_ns for p in store.list_shards(tmp_path)}

    def no_collection(*args, **kwargs):
        raise AssertionError("an existing complete data set must not be re-collected")

    monkeypatch.setattr(datamodule, "collect", no_collection)
    with caplog.at_level("WARNING", logger="vf_lightning"):
        PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=1, num_workers=0, collection=config).prepare_data()
    assert not [r for r in caplog.records if r.levelname == "WARNING"]  # the same spec: silent
    with caplog.at_level("WARNING", logger="vf_lightning"):
        dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=1, num_workers=0, val_fraction=0.5, collection=replace(config, seed=1))
        dm.prepare_data()
        dm.setup()
    (record,) = [r for r in caplog.records if r.levelname == "WARNING"]
    message = record.getMessage()
    assert f"using the existing data set {tmp_path}" in message and "seed: 0 != 1" in message
    assert (tmp_path / "manifest.json").read_bytes() == manifest_bytes
    assert {p.name: p.stat().st_mtime_ns for p in store.list_shards(tmp_path)} == stamps
    assert len(dm.train_trajectories) + len(dm.val_trajectories) == 2
    dm.teardown()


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


def _write_motion_dataset(directory, length=10, move_at=6):
    """4 trajectories; in 0 and 1 one object moves 2 cm during step ``move_at`` only, 2 and 3 are still."""
    from test_data_store import SPEC, make_trajectory

    from vf_lightning.data import store
    from vf_lightning.data.store import ShardWriter

    spec = dict(SPEC, num_trajectories=4, trajectory_length=length)
    with ShardWriter(directory, 0) as writer:
        for i in range(4):
            traj = make_trajectory(i, length)
            traj.states[:, 0] = 100 * i + np.arange(length)  # the frame index, to find the window start
            positions = np.zeros((length, 2, 3))
            if i < 2:
                positions[move_at + 1 :, 0, 0] = 0.02
            traj.ground_truth["object_positions"] = positions
            writer.add(traj)
    entry = {"trajectories": [0, 1, 2, 3], "sha256": writer.sha256, "bytes": writer.num_bytes, "seeds": [[100 + i, 200 + i] for i in range(4)]}
    extra = {"shapes": {"images": [length, 2, 32, 32, 3], "actions": [length - 1, 4], "states": [length, 5]}, "camera_names": ["front", "side"]}
    store.update_manifest(directory, spec, {store.shard_name(0): entry}, extra)


def test_motion_weight_oversamples_windows_in_which_an_object_moves(tmp_path):
    _write_motion_dataset(tmp_path)
    kwargs = dict(data_dir=str(tmp_path), context_frames=1, horizon=2, batch_size=8, num_workers=0, val_fraction=0.0)
    dm = PlayDataModule(motion_weight=30.0, **kwargs)
    dm.setup()
    # windows of 3 frames span steps s, s+1: the move at step 6 is inside for starts 5 and 6
    weights = {key: w for (_, key, _), w in zip(dm.train_trajectories, dm.train_start_weights)}
    np.testing.assert_array_equal(weights["traj-0000000"], [1, 1, 1, 1, 1, 30, 30, 1])
    np.testing.assert_array_equal(weights["traj-0000003"], np.ones(8))
    expected = 4 * 30 / (4 * 30 + 28)
    assert dm.motion_fraction() == pytest.approx(expected)
    torch.manual_seed(0)
    starts = []
    for _ in range(40):
        batch = next(iter(dm.train_dataloader()))
        starts += [(int(s) // 100, int(s) % 100) for s in batch["states"][:, 0, 0]]
    moving = np.mean([traj < 2 and start in (5, 6) for traj, start in starts])
    assert abs(moving - expected) < 0.06, moving
    # uniform sampling (the default) sees motion in 4 of 32 windows
    uniform = PlayDataModule(**kwargs)
    uniform.setup()
    assert uniform.train_start_weights is None and np.isnan(uniform.motion_fraction())
    starts = [int(s) for _ in range(40) for s in next(iter(uniform.train_dataloader()))["states"][:, 0, 0]]
    assert np.mean([s // 100 < 2 and s % 100 in (5, 6) for s in starts]) < 0.25


def test_motion_weight_needs_object_positions_and_a_positive_value(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=8)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=2, num_workers=0, val_fraction=0.5, motion_weight=4.0)
    with pytest.raises(ValueError, match="motion_weight=4.0 needs ground_truth/object_positions, which trajectory traj-000000[01]"):
        dm.setup()
    with pytest.raises(ValueError, match="motion_weight must be a finite number > 0, got 0.0"):
        PlayDataModule(motion_weight=0.0)
    with pytest.raises(ValueError, match="motion_threshold must be a finite number >= 0 \\(m\\), got -1.0"):
        PlayDataModule(motion_threshold=-1.0)


def _write_track_dataset(directory, length=8, objects=3, views=2):
    """2 trajectories whose stored object pixels ``[T, N, V, 2]`` encode (t, object, view)."""
    from test_data_store import SPEC, make_trajectory

    from vf_lightning.data import store
    from vf_lightning.data.store import ShardWriter

    spec = dict(SPEC, num_trajectories=2, trajectory_length=length)
    with ShardWriter(directory, 0) as writer:
        for i in range(2):
            traj = make_trajectory(i, length, views)
            traj.states[:, 0] = np.arange(length)  # the frame index, to find the window start
            t, n, v = np.meshgrid(np.arange(length), np.arange(objects), np.arange(views), indexing="ij")
            traj.ground_truth["object_pixels"] = np.stack((100.0 * t + 10 * n, v + 0.5 + 0 * t), -1)
            traj.ground_truth["object_visible"] = (n != 1) | (t < 3)  # object 1 leaves the image at t = 3
            writer.add(traj)
    entry = {"trajectories": [0, 1], "sha256": writer.sha256, "bytes": writer.num_bytes, "seeds": [[100, 200], [101, 201]]}
    extra = {"shapes": {"images": [length, views, 32, 32, 3], "actions": [length - 1, 4], "states": [length, 5]}, "camera_names": ["front", "side"]}
    store.update_manifest(directory, spec, {store.shard_name(0): entry}, extra)


def test_object_tracks_are_returned_per_view_like_the_images(tmp_path):
    _write_track_dataset(tmp_path)
    kwargs = dict(data_dir=str(tmp_path), context_frames=2, horizon=3, batch_size=2, num_workers=0, val_fraction=0.5)
    plain = PlayDataModule(**kwargs)
    plain.setup()
    assert "object_pixels" not in next(iter(plain.val_dataloader()))  # off by default
    dm = PlayDataModule(object_tracks=True, views=["side"], **kwargs)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    pixels, visible = batch["object_pixels"], batch["object_visible"]
    b = batch["images"].shape[0]
    assert pixels.shape == (b, 5, 1, 3, 2) and pixels.dtype == torch.float32  # [B, T, V, N, 2]
    assert visible.shape == (b, 5, 1, 3) and visible.dtype == torch.bool
    start = batch["states"][:, 0, 0].long()  # the window's first frame
    frames = start[:, None] + torch.arange(5)
    for n in range(3):
        torch.testing.assert_close(pixels[:, :, 0, n, 0], 100.0 * frames + 10 * n)
    assert torch.all(pixels[..., 1] == 1.5)  # the side view (index 1) only
    torch.testing.assert_close(visible[:, :, 0, 1], frames < 3)
    assert visible[:, :, 0, [0, 2]].all()


def test_object_tracks_need_the_simulator_ground_truth(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=8)  # object_pixels, no object_visible
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=2, num_workers=0, val_fraction=0.5, object_tracks=True)
    dm.setup()
    with pytest.raises(ValueError, match="object_tracks=True needs ground_truth/object_pixels and object_visible, which trajectory traj-000000[01]"):
        next(iter(dm.val_dataloader()))


def test_gripper_track_projects_the_simulator_fingertip_through_the_stored_cameras(tmp_path):
    """A real MuJoCo collection: gripper_pixels are the fingertip's pixels in the chosen view, as
    the env's own projection puts them, frame by frame; the fingertip in the real image is the
    gripper's dark grey."""
    import h5py

    from vf_lightning.data import store
    from vf_lightning.data.collect import CollectionConfig, collect
    from vf_lightning.envs import cameras as cams
    from vf_lightning.envs.config import TabletopConfig

    env = TabletopConfig(image_height=48, image_width=64, num_objects=1, action_space="xy")
    sampler = {"name": "gaussian", "std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]}
    collect(CollectionConfig(env=env, sampler=sampler, num_trajectories=2, trajectory_length=8, trajectories_per_shard=2, workers=1), tmp_path)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=4, batch_size=1, num_workers=0, val_fraction=0.5,
                        views=["side"], gripper_track=True)
    dm.setup()
    item = dm.val_set[0]
    pixels, visible = item["gripper_pixels"], item["gripper_visible"]
    assert pixels.shape == (6, 1, 1, 2) and pixels.dtype == torch.float32 and visible.shape == (6, 1, 1) and visible.all()
    shard, key, _ = dm.val_trajectories[0]
    start = dm.val_set._fixed_starts[0]
    with h5py.File(tmp_path / shard, "r") as f:
        gt = f[key]["ground_truth"]
        xyz, mats = gt["gripper"][start : start + 6, :3], gt["camera_matrices"][start : start + 6]
        frames = store.read_trajectory(f[key], start, start + 6)["images"]
    for t in range(6):
        expected, _ = cams.project(xyz[t : t + 1], mats[t, 1])  # the side camera
        np.testing.assert_allclose(pixels[t, 0, 0].numpy(), expected[0], atol=1e-4)
    # just above the fingertip the side image shows the gripper (grey, darker than the table)
    r, c = np.round(pixels[0, 0, 0].numpy()).astype(int)
    rgb = frames[0, 1, r - 1, c].astype(float)
    table = np.median(frames[0, 1].reshape(-1, 3), axis=0)
    assert rgb.max() - rgb.min() < 25 and rgb.mean() < table.mean() - 20, (rgb, table)


def test_gripper_track_needs_the_simulator_ground_truth(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=8)  # no ground_truth/gripper
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=2, num_workers=0, val_fraction=0.5, gripper_track=True)
    dm.setup()
    assert dm.val_set.gripper_track
    with pytest.raises(ValueError, match="gripper_track=True needs ground_truth/gripper and camera_matrices, which trajectory traj-000000[01]"):
        next(iter(dm.val_dataloader()))


def test_camera_matrices_and_the_commanded_path_on_a_real_collection(tmp_path):
    """A real MuJoCo collection: camera_matrices are the stored calibration of the chosen views;
    the commanded fingertip path of the action maps starts on the fingertip's pixel at the last
    context frame and stays within a few pixels of where the gripper really goes."""
    import h5py

    from vf_lightning.data.collect import CollectionConfig, collect
    from vf_lightning.envs.config import TabletopConfig
    from vf_lightning.models.action_maps import commanded_pixels

    env = TabletopConfig(image_height=48, image_width=64, num_objects=1, action_space="xy")
    sampler = {"name": "gaussian", "std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]}
    collect(CollectionConfig(env=env, sampler=sampler, num_trajectories=2, trajectory_length=10, trajectories_per_shard=2, workers=1), tmp_path)
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=6, batch_size=2, num_workers=0, val_fraction=0.5,
                        views=["side", "front"], gripper_track=True, camera_matrices=True)
    dm.setup()
    item = dm.val_set[0]
    shard, key, _ = dm.val_trajectories[0]
    with h5py.File(tmp_path / shard, "r") as f:
        stored = f[key]["ground_truth/camera_matrices"][dm.val_set._fixed_starts[0]]
    assert item["camera_matrices"].shape == (2, 3, 4) and item["camera_matrices"].dtype == torch.float32
    np.testing.assert_allclose(item["camera_matrices"].numpy(), stored[[1, 0]], rtol=1e-6)
    batch = next(iter(dm.val_dataloader()))
    assert batch["camera_matrices"].shape == (1, 2, 3, 4)
    bounds = env.workspace_low[:2], env.workspace_high[:2]
    pix = commanded_pixels(item["states"][None, :2], item["actions"][None], item["camera_matrices"][None], 1, *bounds)[0]
    gripper = item["gripper_pixels"][:, :, 0]  # [T, V, 2] where the fingertip really is
    torch.testing.assert_close(pix[1, :, 0], gripper[1], atol=1e-3, rtol=0)  # before action 1: the anchor frame
    lag = (pix[1:, :, 1] - gripper[2:]).norm(dim=-1)  # after action t vs the real frame t + 1
    still = (gripper[1:2] - gripper[2:]).norm(dim=-1)  # a pixel left where the gripper was
    assert lag.mean() < 3.5 and lag.mean() < still.mean(), (lag, still)  # the servo lags by ~half an action


def test_camera_matrices_need_the_stored_calibration(tmp_path):
    write_dataset(tmp_path, num_trajectories=2, per_shard=2, length=8)  # no ground truth
    dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=2, num_workers=0, val_fraction=0.5, camera_matrices=True)
    dm.setup()
    with pytest.raises(ValueError, match="camera_matrices=True needs ground_truth/camera_matrices, which trajectory traj-000000[01]"):
        next(iter(dm.val_dataloader()))


def _grasp_and_cloth_collections():
    from vf_lightning.data.collect import CollectionConfig
    from vf_lightning.envs.config import TabletopConfig

    common = dict(image_height=32, image_width=32, cameras=("front", "side"), action_space="xyz_yaw_grasp")
    grasp = {"name": "grasp_reflex", "std": [0.05, 0.05, 0.15, 0.17], "action_repeat": 3,
             "low": [-0.05, -0.05, -0.05, -0.39], "high": [0.05, 0.05, 0.05, 0.39]}
    cloth = dict(grasp, name="cloth")
    spec = dict(num_trajectories=2, trajectory_length=8, trajectories_per_shard=2, workers=1)
    return (
        CollectionConfig(env=TabletopConfig(num_objects=2, **common), sampler=grasp, **spec),
        CollectionConfig(env=TabletopConfig(num_objects=0, cloth=True, **common), sampler=cloth, **spec),
    )


def test_several_data_sets_are_collected_split_and_mixed_into_one_batch(tmp_path):
    """The multitask model's data: real grasp (2 blocks) and cloth (no block) collections,
    each collected by prepare_data from its own spec, split on its own, and batched together;
    the cloth windows' object tracks are padded and invisible."""
    grasp, cloth = _grasp_and_cloth_collections()
    dirs = [str(tmp_path / "grasp"), str(tmp_path / "cloth")]
    dm = PlayDataModule(data_dir=dirs, collection=[grasp, cloth], context_frames=2, horizon=3, batch_size=2,
                        num_workers=0, val_fraction=0.5, object_tracks=True, camera_matrices=True)
    dm.prepare_data()
    dm.setup()
    assert [len(dm.train_trajectories), len(dm.val_trajectories)] == [2, 2]
    # validation alternates the data sets (limit_val_batches sees both), training holds both
    assert [ref[0].split("/")[-2] for ref in dm.val_trajectories] == ["grasp", "cloth"]
    assert {ref[0].split("/")[-2] for ref in dm.train_trajectories} == {"grasp", "cloth"}
    batch = next(iter(dm.val_dataloader()))
    assert batch["images"].shape == (2, 5, 2, 3, 32, 32) and batch["actions"].shape == (2, 4, 5)
    assert batch["object_pixels"].shape == (2, 5, 2, 2, 2) and batch["camera_matrices"].shape == (2, 2, 3, 4)
    assert batch["object_visible"][0].any() and not batch["object_visible"][1].any()  # cloth: padding only
    assert torch.all(batch["object_pixels"][1] == 0)
    scenes = dm.state_dict()
    assert scenes["data_env"]["num_objects"] == 2 and [e["cloth"] for e in scenes["data_envs"]] == [False, True]
    # a data set given alone keeps the single-directory layout (shard names relative to it)
    single = PlayDataModule(data_dir=dirs[1], context_frames=2, horizon=3, num_workers=0, val_fraction=0.5, object_tracks=True)
    single.setup()
    assert not single.val_trajectories[0][0].startswith("/") and "data_envs" not in single.state_dict()
    assert single.val_set[0]["object_pixels"].shape == (5, 2, 0, 2)


def test_data_sets_that_cannot_share_a_batch_are_refused_by_name(tmp_path):
    write_dataset(tmp_path / "a", num_trajectories=2, per_shard=2, length=8, size=32)
    write_dataset(tmp_path / "b", num_trajectories=2, per_shard=2, length=8, size=16)
    write_dataset(tmp_path / "c", num_trajectories=2, per_shard=2, length=8, views=1, size=32)
    kwargs = dict(context_frames=1, horizon=2, num_workers=0, val_fraction=0.5)
    with pytest.raises(ValueError, match=r"data sets .*a and .*b cannot be mixed: images \[V, H, W, C\] \[2, 32, 32, 3\] against \[2, 16, 16, 3\]"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "b")], **kwargs).setup()
    with pytest.raises(ValueError, match=r"cannot be mixed: camera_names \['front', 'side'\] against \['front'\]"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "c")], **kwargs).setup()
    with pytest.raises(ValueError, match="collection has 1 specs for 2 data_dir entries"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "b")], collection=[None], **kwargs)
    grasp, _cloth = _grasp_and_cloth_collections()
    with pytest.raises(ValueError, match="one collection spec for 2 data_dir entries .* is ambiguous"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "b")], collection=grasp, **kwargs)
    with pytest.raises(ValueError, match=r"data_dir=\[\] names no data set"):
        PlayDataModule(data_dir=[], **kwargs)
    missing = PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "none")], collection=[None, None], **kwargs)
    with pytest.raises(FileNotFoundError, match="no complete data set at .*none"):
        missing.prepare_data()


def test_mixing_data_sets_from_other_viewpoints_lights_or_friction_is_warned_by_name(tmp_path, caplog):
    """Real collections with the same cameras and shapes but a moved front camera and a
    slipperier table can share batches (a randomised scene), with a warning that names what
    differs; data sets of one scene mix silently."""
    import logging

    from vf_lightning.data.collect import CollectionConfig, collect
    from vf_lightning.envs.config import TabletopConfig

    common = dict(image_height=16, image_width=16, cameras=("front",), num_objects=1)
    spec = dict(num_trajectories=2, trajectory_length=4, trajectories_per_shard=2, workers=1)
    scenes = {
        "a": TabletopConfig(**common),
        "b": TabletopConfig(**common),
        "moved": TabletopConfig(
            **common,
            table_friction=(0.3, 0.005, 0.0001),
            camera_placements={"front": {"position": [0.05, -0.45, 0.6], "target": [0, 0, 0], "fovy": 45}},
        ),
    }
    for name, env in scenes.items():
        collect(CollectionConfig(env=env, seed=len(name), **spec), tmp_path / name, progress=False)
    kwargs = dict(context_frames=1, horizon=2, num_workers=0, val_fraction=0.5)
    with caplog.at_level(logging.WARNING, logger="vf_lightning.data.datamodule"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "b")], **kwargs).setup()
    assert "different scenes" not in caplog.text
    with caplog.at_level(logging.WARNING, logger="vf_lightning.data.datamodule"):
        PlayDataModule(data_dir=[str(tmp_path / "a"), str(tmp_path / "moved")], **kwargs).setup()
    (line,) = [r.getMessage() for r in caplog.records if "different scenes" in r.getMessage()]
    assert "camera_placements: a={'front'" in line and "fovy': 45.0" in line
    assert "table_friction: a=(0.6, 0.005, 0.0001) b=(0.3, 0.005, 0.0001)" in line
