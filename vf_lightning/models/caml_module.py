"""LightningModule that meta-trains the few-shot goal classifier with CAML (paper §V-C).

Every training step takes a meta-batch of tasks (orig: 8), adapts the classifier to each task
from its ``K`` support positives (inner loop, second order) and minimises the cross-entropy of
the adapted classifiers on the tasks' query positives and negatives with Adam (orig: 1e-3).

Logged (``train/`` and ``val/``): ``loss`` (query loss after adaptation), ``loss_before``,
``acc_before`` (query accuracy of the unadapted initialisation ``θ``: chance level when it
learned nothing task-specific), ``acc_after`` (after ``train_inner_steps``), and in
validation also ``acc_after_test_steps`` / ``loss_after_test_steps`` (after
``test_inner_steps``, the test-time setting). Validation adapts with gradients even when the
Trainer runs it under ``inference_mode`` (it is switched off locally).

Batches (from :class:`~vf_lightning.data.relative.RelativeTasksDataModule`):
``support [N, K, C, H, W]``, ``query [N, Q, C, H, W]`` float in [0, 1],
``query_labels [N, Q]`` in {0, 1}.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from lightning.pytorch import LightningModule

from vf_lightning.models.caml import CAML, GoalClassifier

__all__ = ["CAMLModule"]


class CAMLModule(LightningModule):
    """Meta-training of :class:`~vf_lightning.models.caml.CAML` (``python -m vf_lightning fit``).

    Args:
        in_channels: image channels.
        conv_channels: output channels of the three convolutions (paper: 32 each).
        kernel_size: convolution kernel size (paper: 3).
        strides: stride per convolution (see :class:`GoalClassifier`).
        fc_widths: hidden fully connected widths (one more layer gives the logit).
        temperature: initial spatial-softmax temperature.
        learn_temperature: learn the spatial-softmax temperature.
        zero_init_output: zero-initialise the logit layer (see :class:`GoalClassifier`).
        head: ``"linear"`` (paper) or ``"distance"`` logit layer (see :class:`GoalClassifier`).
        inner_lr: inner-loop step size ``α`` (orig: ~1.0).
        train_inner_steps: inner steps during meta-training (orig: 1).
        test_inner_steps: inner steps at test time (orig: up to 10), also evaluated in
            validation.
        inner_reduction: ``"mean"`` (MAML-code convention) or ``"sum"`` (paper formula) over the
            support positives (see :class:`CAML`).
        first_order: first-order approximation (no gradient through the inner gradient).
        learn_inner_lr: meta-learn a step size per parameter tensor (see :class:`CAML`).
        inner_parameters: ``"all"`` (MAML, paper) or ``"fc"`` (only the fully connected
            layers adapt; see :class:`CAML`).
        learning_rate: Adam learning rate of the outer loop (orig: 1e-3).
    """

    def __init__(
        self,
        in_channels: int = 3,
        conv_channels: Sequence[int] = (32, 32, 32),
        kernel_size: int = 3,
        strides: Sequence[int] = (2, 2, 1),
        fc_widths: Sequence[int] = (64,),
        temperature: float = 0.1,
        learn_temperature: bool = True,
        zero_init_output: bool = True,
        head: Literal["linear", "distance"] = "linear",
        inner_lr: float = 1.0,
        train_inner_steps: int = 1,
        test_inner_steps: int = 10,
        inner_reduction: Literal["sum", "mean"] = "mean",
        first_order: bool = False,
        learn_inner_lr: bool = False,
        inner_parameters: Literal["all", "fc"] = "all",
        learning_rate: float = 1e-3,
    ) -> None:
        super().__init__()
        if not learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
        self.save_hyperparameters()
        self.caml = CAML(
            GoalClassifier(
                in_channels=in_channels,
                conv_channels=conv_channels,
                kernel_size=kernel_size,
                strides=strides,
                fc_widths=fc_widths,
                temperature=temperature,
                learn_temperature=learn_temperature,
                zero_init_output=zero_init_output,
                head=head,
            ),
            inner_lr=inner_lr,
            train_inner_steps=train_inner_steps,
            test_inner_steps=test_inner_steps,
            inner_reduction=inner_reduction,
            first_order=first_order,
            learn_inner_lr=learn_inner_lr,
            inner_parameters=inner_parameters,
        )
        self.learning_rate = float(learning_rate)

    @property
    def classifier(self) -> GoalClassifier:
        return self.caml.classifier

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Unadapted logits of ``images: [B, C, H, W]`` -> ``[B]``."""
        return self.caml.predict(images)

    @staticmethod
    def _unpack(batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        for key in ("support", "query", "query_labels"):
            if key not in batch:
                raise KeyError(f"batch lacks {key!r}; got keys {sorted(batch)}")
        return batch["support"], batch["query"], batch["query_labels"]

    def _log_metrics(self, stage: str, out: dict[str, torch.Tensor], batch_size: int, suffix: str = "") -> None:
        on_step = stage == "train"
        self.log(f"{stage}/loss{suffix}", out["loss"].detach(), prog_bar=not suffix, on_step=on_step, on_epoch=True, batch_size=batch_size)
        self.log(f"{stage}/acc_after{suffix}", out["accuracy"], prog_bar=not suffix, on_step=on_step, on_epoch=True, batch_size=batch_size)
        if not suffix:
            self.log(f"{stage}/loss_before", out["loss_before"], on_step=on_step, on_epoch=True, batch_size=batch_size)
            self.log(f"{stage}/acc_before", out["accuracy_before"], prog_bar=True, on_step=on_step, on_epoch=True, batch_size=batch_size)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        support, query, labels = self._unpack(batch)
        out = self.caml.meta_loss(support, query, labels)
        self._log_metrics("train", out, support.shape[0])
        return out["loss"]

    def _evaluate(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        support, query, labels = self._unpack(batch)
        # Adaptation needs autograd even when Lightning evaluates under inference_mode;
        # clone() turns inference tensors of the batch into normal ones.
        with torch.inference_mode(False), torch.enable_grad():
            support, query, labels = support.clone(), query.clone(), labels.clone()
            out = self.caml.meta_loss(support, query, labels, num_steps=self.caml.train_inner_steps)
            self._log_metrics(stage, out, support.shape[0])
            if self.caml.test_inner_steps != self.caml.train_inner_steps:
                out_test = self.caml.meta_loss(support, query, labels, num_steps=self.caml.test_inner_steps)
                self._log_metrics(stage, out_test, support.shape[0], suffix="_test_steps")

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._evaluate("val", batch)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._evaluate("test", batch)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.parameters(), lr=self.learning_rate)
