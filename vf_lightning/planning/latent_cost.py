"""Latent-distance goal cost from a deep spatial autoencoder (the DSAE baseline, paper §VII-C).

``cost = min_k || z(final predicted image) − z(goal example k) ||_2`` with ``z`` the DSAE
feature points; the goal examples are the same few images of success the classifier cost
gets (``Goal.goal_examples`` or the ``support_images`` init arg). Not registered as an entry
point (setup.cfg's entry-point section is fixed); select it in YAML with
``class_path: vf_lightning.planning.latent_cost.LatentDistanceCost``.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import torch

from vf_lightning.base import Cost, Goal, Rollout
from vf_lightning.models.dsae import DeepSpatialAutoencoder
from vf_lightning.planning.classifier_cost import load_support_images

__all__ = ["LatentDistanceCost"]


class LatentDistanceCost(Cost):
    """DSAE feature-point distance of the final predicted image to the nearest goal example.

    Args:
        checkpoint: a :class:`~vf_lightning.models.dsae.DSAEModule` checkpoint.
        model: an already built :class:`DeepSpatialAutoencoder` (instead of ``checkpoint``).
        support_images: goal examples of ``view`` (see
            :func:`~vf_lightning.planning.classifier_cost.load_support_images`), used when
            ``Goal.goal_examples`` is ``None``.
        view: camera index into ``rollout.images`` / ``Goal.goal_examples``.
        reduction: ``"min"`` (nearest example) or ``"mean"`` distance over the examples.
    """

    #: image-only: compares predicted frames with goal examples, reads no designated pixels
    uses_designated_pixels: ClassVar[bool] = False

    def __init__(
        self,
        checkpoint: str | None = None,
        model: DeepSpatialAutoencoder | None = None,
        support_images: torch.Tensor | str | None = None,
        view: int = 0,
        reduction: str = "min",
    ) -> None:
        if (checkpoint is None) == (model is None):
            raise ValueError(f"give exactly one of checkpoint (got {checkpoint!r}) and model")
        if reduction not in ("min", "mean"):
            raise ValueError(f"reduction must be 'min' or 'mean', got {reduction!r}")
        if view < 0:
            raise ValueError(f"view must be >= 0, got {view!r}")
        if checkpoint is not None:
            from vf_lightning.models.dsae import DSAEModule

            if not Path(checkpoint).exists():
                raise FileNotFoundError(f"DSAE checkpoint {checkpoint!r} does not exist")
            model = DSAEModule.load_from_checkpoint(checkpoint, map_location="cpu").dsae
        self.model = model.eval()
        self.support_images = None if support_images is None else load_support_images(support_images)
        self.view = int(view)
        self.reduction = reduction

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` latent distances of each candidate's final image of ``view`` to the goal."""
        images = rollout.images
        if images is None or images.ndim != 6:
            raise ValueError(
                "LatentDistanceCost needs rollout.images [M, H, V, C, Hh, Ww], got "
                f"{None if images is None else tuple(images.shape)}"
            )
        if not self.view < images.shape[2]:
            raise ValueError(f"view={self.view} is out of range for rollout.images with V={images.shape[2]}")
        if goal.goal_examples is not None:
            ex = goal.goal_examples
            if ex.ndim != 5:
                raise ValueError(f"goal.goal_examples must be [K, V, C, Hh, Ww], got shape {tuple(ex.shape)}")
            if not self.view < ex.shape[1]:
                raise ValueError(f"view={self.view} is out of range for goal.goal_examples with V={ex.shape[1]}")
            examples = ex[:, self.view]
        elif self.support_images is not None:
            examples = self.support_images
        else:
            raise ValueError("LatentDistanceCost needs goal.goal_examples or the support_images init arg")
        device = next(self.model.parameters()).device
        with torch.no_grad():
            z = self.model.feature_points(images[:, -1, self.view].to(device).clamp(0, 1))
            z_goal = self.model.feature_points(examples.to(device).float())
            d = torch.cdist(z, z_goal)  # [M, K]
            out = d.min(1).values if self.reduction == "min" else d.mean(1)
        return out.to(images.device)
