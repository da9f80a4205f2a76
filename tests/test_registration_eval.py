"""Registration evaluation against ground truth: pairs, baselines and the play-data path."""

import math

import numpy as np
import pytest
import torch

from vf_lightning.evaluation.registration_eval import (
    HeldoutTrajectory,
    collect_pairs,
    evaluate_registration,
    format_report,
    load_heldout,
    track_lk,
    track_mil,
)
from vf_lightning.models.registration import RegistrationNetwork

SMALL = {"down_channels": (4, 8, 8), "up_channels": (8, 4, 4)}


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def moving_block_trajectory(frames: int = 6, speed: int = 2) -> HeldoutTrajectory:
    """One view: a textured block moving ``speed`` px right per frame, a second block standing still."""
    rng = np.random.default_rng(0)
    texture = rng.integers(60, 255, (8, 8, 3), dtype=np.uint8)
    still = rng.integers(60, 255, (6, 6, 3), dtype=np.uint8)
    images = np.zeros((frames, 1, 48, 64, 3), dtype=np.uint8)
    pixels = np.zeros((frames, 2, 1, 2))
    for t in range(frames):
        img = np.full((48, 64, 3), 40, dtype=np.uint8)
        c = 8 + speed * t
        img[20:28, c : c + 8] = texture
        img[36:42, 50:56] = still
        images[t, 0] = img
        pixels[t, 0, 0] = (23.5, c + 3.5)
        pixels[t, 1, 0] = (38.5, 52.5)
    return HeldoutTrajectory("synthetic", images, pixels, np.ones((frames, 2, 1), dtype=bool))


def test_collect_pairs_counts_and_motion():
    traj = moving_block_trajectory()
    pairs = collect_pairs([traj], gap=2)
    assert len(pairs) == 2 * (6 - 2)  # two objects, t = 0..3
    assert pairs.moving.sum() == 4 and (~pairs.moving).sum() == 4
    assert np.allclose(np.linalg.norm(pairs.target_points - pairs.reference_points, axis=-1)[pairs.moving], 4.0)
    sub = collect_pairs([traj], gap=2, max_static_pairs=1)
    assert sub.moving.sum() == 4 and (~sub.moving).sum() == 1
    with pytest.raises(ValueError, match="gap must be >= 1, got 0"):
        collect_pairs([traj], gap=0)


def test_trackers_follow_a_moving_block():
    traj = moving_block_trajectory()
    frames = traj.images[:, 0]
    start, end = traj.pixels[0, 0, 0], traj.pixels[-1, 0, 0]
    motion = np.linalg.norm(end - start)
    for estimate in (track_mil(frames, start), track_lk(frames, start, upscale=2)):
        assert np.linalg.norm(estimate - end) < motion / 3, (estimate, end)
    # a box at the image border is shifted inside instead of failing
    assert np.isfinite(track_mil(frames, np.array([0.0, 0.0]))).all()


def test_evaluate_identity_and_untrained_network():
    traj = moving_block_trajectory()
    report = evaluate_registration([traj], RegistrationNetwork(**SMALL), gaps=[1, 3])
    assert report.moving_count == {1: 5, 3: 3} and report.static_count == {1: 5, 3: 3}
    for g, motion in ((1, 2.0), (3, 6.0)):
        assert report.moving_error["identity"][g] == pytest.approx(motion)
        assert report.static_error["identity"][g] == 0.0
        # a zero-initialised network predicts zero flow: identity
        assert report.moving_error["network"][g] == pytest.approx(motion)
        assert report.moving_error["lk"][g] < motion and report.moving_error["mil"][g] < motion
        assert report.moving_stderr["identity"][g] == pytest.approx(0.0)  # every pair moved the same
        assert report.moving_stderr["mil"][g] >= 0.0
    text = format_report(report)
    assert "| identity | 2.00 | 6.00 |" in text
    with pytest.raises(ValueError, match="'sift'"):
        evaluate_registration([traj], None, methods=["sift"])
    with pytest.raises(ValueError, match="needs a registration network"):
        evaluate_registration([traj], None, methods=["network"])


class _ConstantFlow(RegistrationNetwork):
    """Registers every pair with the same flow (0, ``cols``) px; 2 is the synthetic block's per-frame motion."""

    cols = 2.0

    def register(self, current, reference):
        flow = torch.zeros(current.shape[0], 2, *current.shape[2:])
        flow[:, 1] = self.cols
        return flow


class _FastFlow(_ConstantFlow):
    cols = 5.0


def test_network_sequential_chains_the_consecutive_flows():
    traj = moving_block_trajectory()
    report = evaluate_registration(
        [traj], _ConstantFlow(**SMALL), gaps=[1, 3], methods=["network", "network_sequential"]
    )
    # chained through 3 frames, (0, 2) per frame adds up to the block's 6 px; one direct
    # registration of the same network moves the point 2 px only
    assert report.moving_error["network_sequential"][3] == pytest.approx(0.0, abs=1e-5)
    assert report.moving_error["network"][3] == pytest.approx(4.0, abs=1e-5)
    assert report.static_error["network_sequential"][3] == pytest.approx(6.0, abs=1e-5)
    assert report.moving_error["network_sequential"][1] == pytest.approx(0.0, abs=1e-5)


def test_network_sequential_stops_a_point_at_the_image_border():
    """A chained point that the flows carry out of the image stays on its border column."""
    traj = moving_block_trajectory()
    pairs = collect_pairs([traj], 5)
    report = evaluate_registration([traj], _FastFlow(**SMALL), gaps=[5], methods=["network_sequential"])
    # the still block at col 52.5 is carried 5 px per frame: clamped at col 63 after 3 frames
    still = int(np.nonzero(~pairs.moving)[0][0])
    assert report.static_error["network_sequential"][5] == pytest.approx(63.0 - pairs.target_points[still, 1], abs=1e-5)


def test_load_heldout_from_play_data(tmp_path):
    """The held-out split of a real (tiny) collection carries images and GT object pixels."""
    from vf_lightning.data.collect import CollectionConfig, collect
    from vf_lightning.envs.config import TabletopConfig

    config = CollectionConfig(
        env=TabletopConfig(num_objects=1, image_height=32, image_width=32),
        sampler={"name": "gaussian", "std": [0.05, 0.05]},
        num_trajectories=4,
        trajectory_length=6,
        trajectories_per_shard=2,
    )
    collect(config, tmp_path, progress=False)
    held = load_heldout(tmp_path, val_fraction=0.5)
    assert len(held) == 2
    # the held-out ones are the DataModule's validation trajectories, none of its training ones
    import h5py

    from vf_lightning.data.datamodule import PlayDataModule
    from vf_lightning.data.store import read_trajectory

    def split(seed: int) -> tuple[list[str], set[str]]:
        dm = PlayDataModule(data_dir=str(tmp_path), context_frames=1, horizon=1, val_fraction=0.5, seed=seed, num_workers=0)
        dm.setup("fit")
        return [f"{s}/{k}" for s, k, _ in dm.val_trajectories], {f"{s}/{k}" for s, k, _ in dm.train_trajectories}

    val, train = split(0)
    assert [t.name for t in held] == val and not set(val) & train and len(train) == 2
    for t in held:
        shard, key = t.name.split("/")
        with h5py.File(tmp_path / shard, "r") as fh:
            np.testing.assert_array_equal(t.images, read_trajectory(fh[key])["images"])
    # the seed selects the split as it does for training
    other = next(seed for seed in range(1, 50) if split(seed)[0] != val)
    assert [t.name for t in load_heldout(tmp_path, val_fraction=0.5, seed=other)] == split(other)[0]
    traj = held[0]
    assert traj.images.shape == (6, 2, 32, 32, 3) and traj.images.dtype == np.uint8
    assert traj.pixels.shape == (6, 1, 2, 2) and traj.visible.shape == (6, 1, 2)
    report = evaluate_registration(held, None, gaps=[1], methods=["identity", "lk"])
    assert report.moving_count[1] + report.static_count[1] > 0
    for table in (report.moving_error, report.static_error):
        count = report.moving_count if table is report.moving_error else report.static_count
        for method in ("identity", "lk"):
            assert math.isnan(table[method][1]) == (count[1] == 0)
