"""Classifier-based planning cost (paper §4.3): a few-shot goal classifier scores the futures.

The meta-learned CAML classifier (:mod:`vf_lightning.models.caml`) is adapted once to the
goal's ``K`` positive examples; each candidate's *final* predicted image is then classified.
Two conversions of the success probability ``p`` into a cost (lower is better):

* ``"threshold"`` (the paper): reward ``r = p`` if ``p >= threshold`` else ``0`` — the
  classifier is used conservatively, only confident successes earn reward — and
  ``cost = 1 − r``;
* ``"neg_log"``: ``cost = −log p`` (smooth, gives the optimizer a gradient of preference
  even far from success).

The goal's examples come from ``Goal.goal_examples`` ``[K, V, C, Hh, Ww]`` when set, otherwise
from the cost's ``support_images`` init arg (a tensor, or a ``.npy`` / ``.pt`` file holding
``[K, C, Hh, Ww]`` float in [0, 1] or ``[K, Hh, Ww, 3]`` uint8 images of the cost's view).
Adaptation runs with gradients (outside any ``inference_mode``) once per distinct set of
examples and is cached.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F

from vf_lightning.base import Cost, Goal, Rollout
from vf_lightning.models.caml import CAML, FastWeights

__all__ = ["ClassifierCost", "load_support_images"]


def load_support_images(source: torch.Tensor | np.ndarray | str | os.PathLike) -> torch.Tensor:
    """Support images as ``[K, C, H, W]`` float in [0, 1] from a tensor, array or file.

    Accepts ``[K, C, H, W]`` float in [0, 1] or ``[K, H, W, C]`` uint8 (channels last, as
    rendered), from a tensor, a NumPy array, or a ``.npy`` / ``.pt`` file.
    """
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if not path.exists():
            raise FileNotFoundError(f"support_images file {str(path)!r} does not exist")
        if path.suffix == ".npy":
            source = np.load(path)
        elif path.suffix in (".pt", ".pth"):
            source = torch.load(path, map_location="cpu", weights_only=True)
        else:
            raise ValueError(f"support_images file {str(path)!r} must end in .npy or .pt")
    x = torch.as_tensor(source)
    if x.ndim != 4:
        raise ValueError(
            f"support_images must be [K, C, H, W] float or [K, H, W, C] uint8, got shape {tuple(x.shape)}"
        )
    if x.dtype == torch.uint8:
        x = x.permute(0, 3, 1, 2).float() / 255.0
    return x.float()


class ClassifierCost(Cost):
    """Cost from a few-shot goal classifier adapted to the goal's positive examples.

    Args:
        checkpoint: a :class:`~vf_lightning.models.caml_module.CAMLModule` checkpoint
            (``python -m vf_lightning fit --config configs/caml.yaml`` writes them).
        model: an already built :class:`CAML` (instead of ``checkpoint``; used by tests).
        support_images: the goal's ``K`` positive examples for ``view`` (see
            :func:`load_support_images`), used when ``Goal.goal_examples`` is ``None``.
        view: which camera of ``rollout.images`` (and of ``Goal.goal_examples``) the classifier
            looks at.
        mode: ``"threshold"`` (paper) or ``"neg_log"``.
        threshold: success-probability threshold of ``"threshold"`` mode.
        num_steps: inner gradient steps of the test-time adaptation; ``None`` = the model's
            ``test_inner_steps`` (orig: up to 10).
        inner_lr: adaptation step size; ``None`` = the model's ``inner_lr``.
        device: where the classifier runs (``None``: where the model's parameters are).
    """

    #: image-only: classifies the predicted frames, reads no designated pixels (no tracker needed)
    uses_designated_pixels: ClassVar[bool] = False

    def __init__(
        self,
        checkpoint: str | None = None,
        model: CAML | None = None,
        support_images: torch.Tensor | str | None = None,
        view: int = 0,
        mode: Literal["threshold", "neg_log"] = "threshold",
        threshold: float = 0.5,
        num_steps: int | None = None,
        inner_lr: float | None = None,
        device: str | None = None,
    ) -> None:
        if (checkpoint is None) == (model is None):
            raise ValueError(
                f"give exactly one of checkpoint (got {checkpoint!r}) and model (got "
                f"{type(model).__name__ if model is not None else None})"
            )
        if mode not in ("threshold", "neg_log"):
            raise ValueError(f"mode must be 'threshold' or 'neg_log', got {mode!r}")
        if not 0.0 <= threshold < 1.0:
            raise ValueError(f"threshold must be in [0, 1), got {threshold!r}")
        if view < 0:
            raise ValueError(f"view must be >= 0, got {view!r}")
        if num_steps is not None and num_steps < 0:
            raise ValueError(f"num_steps must be >= 0 or None, got {num_steps!r}")
        if checkpoint is not None:
            from vf_lightning.models.caml_module import CAMLModule

            if not Path(checkpoint).exists():
                raise FileNotFoundError(f"classifier checkpoint {checkpoint!r} does not exist")
            model = CAMLModule.load_from_checkpoint(checkpoint, map_location="cpu").caml
        if not isinstance(model, CAML):
            raise TypeError(f"model must be a vf_lightning.models.caml.CAML, got {type(model).__name__}")
        self.model = model.eval()
        if device is not None:
            self.model.to(device)
        self.device = next(self.model.parameters()).device
        self.support_images = None if support_images is None else load_support_images(support_images)
        self.view = int(view)
        self.mode = mode
        self.threshold = float(threshold)
        self.num_steps = num_steps
        self.inner_lr = inner_lr
        self._cached_support: torch.Tensor | None = None
        self._cached_weights: FastWeights | None = None

    # ------------------------------------------------------------------ adaptation
    def _support(self, goal: Goal) -> torch.Tensor:
        if goal.goal_examples is not None:
            ex = goal.goal_examples
            if ex.ndim != 5:
                raise ValueError(f"goal.goal_examples must be [K, V, C, Hh, Ww], got shape {tuple(ex.shape)}")
            if not self.view < ex.shape[1]:
                raise ValueError(f"view={self.view} is out of range for goal.goal_examples with V={ex.shape[1]}")
            return ex[:, self.view]
        if self.support_images is None:
            raise ValueError(
                "ClassifierCost needs the goal's positive examples: set goal.goal_examples "
                "[K, V, C, Hh, Ww] or the support_images init arg"
            )
        return self.support_images

    def adapt(self, support: torch.Tensor) -> FastWeights:
        """Fast weights for ``support: [K, C, H, W]`` (cached for the same examples)."""
        with torch.inference_mode(False):
            support = support.detach().clone().to(self.device, torch.float32)
            if self._cached_support is not None and self._cached_support.shape == support.shape and torch.equal(
                self._cached_support, support
            ):
                return self._cached_weights  # type: ignore[return-value]
            weights = self.model.adapt(support, num_steps=self.num_steps, inner_lr=self.inner_lr, create_graph=False)
            self._cached_support, self._cached_weights = support, weights
            return weights

    # ------------------------------------------------------------------ cost
    def success_logits(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` success logits of each candidate's final predicted image of ``view``."""
        images = rollout.images
        if images is None:
            raise ValueError("ClassifierCost needs rollout.images [M, H, V, C, Hh, Ww]; the predictor gave None")
        if images.ndim != 6:
            raise ValueError(f"rollout.images must be [M, H, V, C, Hh, Ww], got shape {tuple(images.shape)}")
        if not self.view < images.shape[2]:
            raise ValueError(f"view={self.view} is out of range for rollout.images with V={images.shape[2]}")
        weights = self.adapt(self._support(goal))
        final = images[:, -1, self.view].to(self.device, torch.float32).clamp(0.0, 1.0)
        support_hw = self._cached_support.shape[-2:]  # type: ignore[union-attr]
        if final.shape[-2:] != support_hw:
            raise ValueError(
                f"rollout images are {tuple(final.shape[-2:])} but the goal examples are "
                f"{tuple(support_hw)}; both must have one size"
            )
        with torch.no_grad():
            return self.model.predict(final, weights).to(images.device)

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` costs: ``1 − thresholded p`` or ``−log p`` of the final predicted image."""
        logits = self.success_logits(rollout, goal)
        if self.mode == "neg_log":
            return F.softplus(-logits)  # −log σ(logit), stable
        p = torch.sigmoid(logits)
        return 1.0 - torch.where(p >= self.threshold, p, torch.zeros_like(p))
