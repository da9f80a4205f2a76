"""Deep spatial autoencoder (Finn et al. 2016): the latent-distance baseline of paper §VII-C.

The encoder (three convolutions, the first with stride 2, then a spatial soft-argmax) maps an
image to feature points; a linear decoder reconstructs a downsampled grayscale image from
them (the original's slowness term needs videos and is left out: these are still images).
Trained on the same relative-arrangement images as the CAML classifier (any batch with
``support`` / ``query`` images, e.g. from
:class:`~vf_lightning.data.relative.RelativeTasksDataModule`), its feature points define a
goal cost: the distance of a predicted image's points to the goal examples' points
(:class:`~vf_lightning.planning.latent_cost.LatentDistanceCost`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from lightning.pytorch import LightningModule
from torch import nn

from vf_lightning.models.caml import SpatialSoftArgmax, check_images

__all__ = ["DSAEModule", "DeepSpatialAutoencoder"]


class DeepSpatialAutoencoder(nn.Module):
    """Images -> feature points -> low-resolution grayscale reconstruction.

    Args:
        in_channels: image channels.
        conv_channels: channels of the three convolutions (orig DSAE: 64, 32, 16; the last
            gives the number of feature points).
        kernel_sizes: kernel size per convolution (orig: 7, 5, 5).
        reconstruction_size: ``(h, w)`` of the grayscale target the decoder reconstructs.
        temperature: initial spatial-softmax temperature (learned).
    """

    def __init__(
        self,
        in_channels: int = 3,
        conv_channels: Sequence[int] = (64, 32, 16),
        kernel_sizes: Sequence[int] = (7, 5, 5),
        reconstruction_size: Sequence[int] = (12, 16),
        temperature: float = 0.1,
    ) -> None:
        super().__init__()
        conv_channels, kernel_sizes = [int(c) for c in conv_channels], [int(k) for k in kernel_sizes]
        if len(conv_channels) != len(kernel_sizes) or not conv_channels:
            raise ValueError(
                f"conv_channels={conv_channels} and kernel_sizes={kernel_sizes} must be non-empty and equally long"
            )
        if len(reconstruction_size) != 2 or min(reconstruction_size) < 1:
            raise ValueError(f"reconstruction_size must be (h, w) positive, got {reconstruction_size!r}")
        self.in_channels = int(in_channels)
        layers: list[nn.Module] = []
        prev = self.in_channels
        for i, (c, k) in enumerate(zip(conv_channels, kernel_sizes)):
            layers += [nn.Conv2d(prev, c, k, stride=2 if i == 0 else 1, padding=k // 2), nn.ReLU()]
            prev = c
        self.encoder = nn.Sequential(*layers)
        self.soft_argmax = SpatialSoftArgmax(temperature, learn_temperature=True)
        self.reconstruction_size = (int(reconstruction_size[0]), int(reconstruction_size[1]))
        self.decoder = nn.Linear(2 * prev, self.reconstruction_size[0] * self.reconstruction_size[1])

    def feature_points(self, images: torch.Tensor) -> torch.Tensor:
        """``images: [B, C, H, W]`` float in [0, 1] -> ``[B, 2 * conv_channels[-1]]`` in [-1, 1]."""
        check_images("images", images, self.in_channels)
        return self.soft_argmax(self.encoder(images - 0.5))

    def target(self, images: torch.Tensor) -> torch.Tensor:
        """Downsampled grayscale reconstruction target ``[B, h * w]``."""
        gray = images.mean(1, keepdim=True)
        return F.interpolate(gray, size=self.reconstruction_size, mode="area").flatten(1)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(feature_points [B, 2F], reconstruction [B, h * w])``."""
        points = self.feature_points(images)
        return points, self.decoder(points)


class DSAEModule(LightningModule):
    """Trains a :class:`DeepSpatialAutoencoder` on the images of relative-task batches.

    Args:
        in_channels: image channels.
        conv_channels: encoder channels (orig 64, 32, 16).
        kernel_sizes: encoder kernel sizes (orig 7, 5, 5).
        reconstruction_size: grayscale target size ``(h, w)``.
        temperature: initial spatial-softmax temperature.
        learning_rate: Adam learning rate.
    """

    def __init__(
        self,
        in_channels: int = 3,
        conv_channels: Sequence[int] = (64, 32, 16),
        kernel_sizes: Sequence[int] = (7, 5, 5),
        reconstruction_size: Sequence[int] = (12, 16),
        temperature: float = 0.1,
        learning_rate: float = 1e-3,
    ) -> None:
        super().__init__()
        if not learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
        self.save_hyperparameters()
        self.dsae = DeepSpatialAutoencoder(in_channels, conv_channels, kernel_sizes, reconstruction_size, temperature)
        self.learning_rate = float(learning_rate)

    @staticmethod
    def images_of(batch: dict[str, torch.Tensor] | torch.Tensor) -> torch.Tensor:
        """All images of a batch as ``[B, C, H, W]`` (task batches are flattened)."""
        if isinstance(batch, torch.Tensor):
            return batch.flatten(0, -4)
        parts = [batch[k].flatten(0, -4) for k in ("support", "query", "images") if k in batch]
        if not parts:
            raise KeyError(f"batch has none of 'support', 'query', 'images'; keys {sorted(batch)}")
        return torch.cat(parts)

    def _loss(self, images: torch.Tensor) -> torch.Tensor:
        _, recon = self.dsae(images)
        return F.mse_loss(recon, self.dsae.target(images))

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        loss = self._loss(self.images_of(batch))
        self.log("train/reconstruction", loss, prog_bar=True)
        return loss

    def validation_step(self, batch, batch_idx: int) -> None:
        self.log("val/reconstruction", self._loss(self.images_of(batch)), prog_bar=True)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.parameters(), lr=self.learning_rate)
