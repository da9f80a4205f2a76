"""A tiny synthetic push-like DataModule for the SNA unit tests (test-only, not a product path).

A bright square "gripper" moves by the integrated actions ``(dx, dy)`` over a fixed random
background with two coloured blocks, so frames change with the actions and the gripper
occludes the blocks. Batches follow the PlayDataModule contract: ``images [B, T, V, C, H, W]``
float in [0, 1], ``actions [B, T-1, A]``, ``states [B, T, S]``.
"""

from __future__ import annotations

import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset


def render_trajectories(
    num_trajectories: int,
    length: int,
    views: int,
    height: int,
    width: int,
    action_dim: int,
    seed: int,
) -> dict[str, torch.Tensor]:
    """``images [N, T, V, 3, H, W]``, ``actions [N, T-1, A]``, ``states [N, T, 5]`` and the
    gripper square's centre ``pixels [N, T, V, 1, 2]`` (row, col) in every view."""
    g = torch.Generator().manual_seed(seed)
    images = torch.empty(num_trajectories, length, views, 3, height, width)
    actions = torch.zeros(num_trajectories, length - 1, action_dim)
    actions[..., :2] = torch.randn(num_trajectories, length - 1, 2, generator=g) * 0.08
    if action_dim > 2:
        actions[..., 2:] = (
            torch.randn(num_trajectories, length - 1, action_dim - 2, generator=g) * 0.02
        )
    states = torch.zeros(num_trajectories, length, 5)
    pixels = torch.zeros(num_trajectories, length, views, 1, 2)
    size = max(2, height // 6)
    for n in range(num_trajectories):
        background = 0.2 + 0.1 * torch.rand(views, 3, height, width, generator=g)
        for _block in range(2):
            r = int(torch.randint(0, height - size, (), generator=g))
            c = int(torch.randint(0, width - size, (), generator=g))
            background[:, :, r : r + size, c : c + size] = torch.rand(3, 1, 1, generator=g)
        pos = torch.rand(2, generator=g) * 0.5 + 0.25
        for t in range(length):
            if t > 0:
                pos = (pos + actions[n, t - 1, :2]).clamp(0.05, 0.95)
            states[n, t, :2] = pos
            frame = background.clone()
            for v in range(views):
                # each view sees the gripper at a (slightly) different place
                py = (
                    int(pos[0] * (height - size)) if v == 0 else int((1 - pos[0]) * (height - size))
                )
                px = int(pos[1] * (width - size))
                frame[v, :, py : py + size, px : px + size] = 0.95
                pixels[n, t, v, 0] = torch.tensor([py + (size - 1) / 2, px + (size - 1) / 2])
            images[n, t] = frame
    return {"images": images, "actions": actions, "states": states, "pixels": pixels}


class _Windows(Dataset):
    def __init__(
        self, data: dict[str, torch.Tensor], window: int, object_tracks: bool = False, gripper_track: bool = False
    ) -> None:
        self.data = data
        self.window = window
        self.object_tracks = object_tracks
        self.gripper_track = gripper_track
        self.starts = data["images"].shape[1] - window + 1

    def __len__(self) -> int:
        return self.data["images"].shape[0] * self.starts

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        n, s = divmod(i, self.starts)
        w = self.window
        item = {
            "images": self.data["images"][n, s : s + w],
            "actions": self.data["actions"][n, s : s + w - 1],
            "states": self.data["states"][n, s : s + w],
        }
        if self.object_tracks:  # the gripper square is the tracked "object"
            item["object_pixels"] = self.data["pixels"][n, s : s + w]
            item["object_visible"] = torch.ones(item["object_pixels"].shape[:-1], dtype=torch.bool)
        if self.gripper_track:  # ... and, as PlayDataModule(gripper_track=True) names it, the gripper
            item["gripper_pixels"] = self.data["pixels"][n, s : s + w]
            item["gripper_visible"] = torch.ones(item["gripper_pixels"].shape[:-1], dtype=torch.bool)
        return item


class SyntheticPushDataModule(LightningDataModule):
    """Synthetic windows for tests.

    Args:
        num_trajectories: training trajectories (validation gets 2 more, other seed).
        context_frames: context frames per window.
        horizon: predicted frames per window.
        trajectory_length: frames per trajectory (>= context + horizon).
        views: cameras.
        height: image height.
        width: image width.
        action_dim: action size.
        batch_size: windows per batch.
        seed: generator seed.
        object_tracks: batches also carry ``object_pixels [B, T, V, 1, 2]`` (the gripper
            square's centre) and ``object_visible``, as ``PlayDataModule(object_tracks=True)``.
        gripper_track: batches also carry the same centre as ``gripper_pixels`` and
            ``gripper_visible``, as ``PlayDataModule(gripper_track=True)``.
    """

    def __init__(
        self,
        num_trajectories: int = 4,
        context_frames: int = 2,
        horizon: int = 3,
        trajectory_length: int = 6,
        views: int = 1,
        height: int = 32,
        width: int = 32,
        action_dim: int = 4,
        batch_size: int = 4,
        seed: int = 0,
        object_tracks: bool = False,
        gripper_track: bool = False,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.window = context_frames + horizon
        if trajectory_length < self.window:
            raise ValueError(
                f"trajectory_length {trajectory_length} < context_frames + horizon {self.window}"
            )

    def setup(self, stage: str | None = None) -> None:
        h = self.hparams
        self.train_data = render_trajectories(
            h.num_trajectories,
            h.trajectory_length,
            h.views,
            h.height,
            h.width,
            h.action_dim,
            h.seed,
        )
        self.val_data = render_trajectories(
            2, h.trajectory_length, h.views, h.height, h.width, h.action_dim, h.seed + 1
        )

    def train_dataloader(self) -> DataLoader:
        return DataLoader(
            _Windows(self.train_data, self.window, self.hparams.object_tracks, self.hparams.gripper_track),
            batch_size=self.hparams.batch_size,
            shuffle=True,
            drop_last=True,
        )

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_Windows(self.val_data, self.window, self.hparams.object_tracks, self.hparams.gripper_track), batch_size=self.hparams.batch_size)
