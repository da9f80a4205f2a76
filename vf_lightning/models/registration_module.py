"""Lightning training of the registration network with a curriculum on the frame gap ``h``.

Paper §4.2 "Training procedure": two frames ``t`` and ``t + h`` of one play-data trajectory
are registered in both directions and each is warped onto the other with the bilinear warp
the video predictor uses (:func:`vf_lightning.models.layers.warp`); the UnFlow loss
(:class:`vf_lightning.models.registration.UnFlowLoss`) compares them. The gap ``h`` grows
linearly from 1 to ``h_max`` (8) over the first part of training (orig: 20k of 60k steps),
which the paper found to give better final accuracy.

Data: any DataModule whose batches hold ``images [B, T, V, C, H, W]`` float in [0, 1] with
``T >= h_max + 1`` consecutive frames, e.g. :class:`vf_lightning.data.datamodule.PlayDataModule`
with ``context_frames=1, horizon=h_max``. Each item contributes one pair per view: a gap
``h <= current curriculum h`` and a start ``t`` drawn uniformly inside the window, so random
windows cover every ``(t, h)`` of the trajectories.

Turned pairs (``rotation_deg``, ``rotation_probability``): at test time the tracker registers a
frame in which a push has turned the block to a reference that shows it at its start yaw, while
play pairs ``h <= 8`` steps apart hardly turn anything. A chosen share of the training pairs
therefore has its second frame turned in the image plane about a random pixel by a random angle
(:func:`rotate_about_centres`), so the correlation features must match turned content. A turn
is a flow with no second derivative, which the smoothness term does not penalise.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch import LightningModule

from vf_lightning.checkpoints import INSTANTIATOR, instantiable_spec
from vf_lightning.models.layers import warp
from vf_lightning.models.registration import RegistrationNetwork, UnFlowLoss

__all__ = ["RegistrationModule", "curriculum_gap", "flow_to_rgb", "load_registration_network", "rotate_about_centres"]

_GAP_SAMPLING = ("uniform", "fixed")


def curriculum_gap(
    step: int, total_steps: int, h_min: int = 1, h_max: int = 8, fraction: float = 1.0 / 3.0
) -> float:
    """Curriculum value of the frame gap ``h`` at optimisation step ``step``.

    Linear from ``h_min`` at step 0 to ``h_max`` at step ``fraction * total_steps``, constant
    afterwards (paper: 1 to 8 over 20k of 60k steps).

    Args:
        step: global optimisation step, >= 0.
        total_steps: total optimisation steps of the run, >= 1.
        h_min: gap at the start.
        h_max: gap at the end of the ramp.
        fraction: fraction of training the ramp takes, in [0, 1]; 0 = ``h_max`` from the start.

    Returns:
        The (real-valued) curriculum gap; training uses gaps up to ``floor`` of it.
    """
    if step < 0 or total_steps < 1:
        raise ValueError(f"need step >= 0 and total_steps >= 1, got step={step}, total_steps={total_steps}")
    if not 1 <= h_min <= h_max:
        raise ValueError(f"need 1 <= h_min <= h_max, got h_min={h_min}, h_max={h_max}")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    ramp = fraction * total_steps
    if ramp <= 0 or step >= ramp:
        return float(h_max)
    return h_min + (h_max - h_min) * step / ramp


def flow_to_rgb(flow: torch.Tensor, max_magnitude: float | None = None) -> torch.Tensor:
    """Colour-code flows (hue = direction, brightness = magnitude) for visualisation.

    Args:
        flow: ``[B, 2, H, W]`` (rows, cols).
        max_magnitude: magnitude shown at full brightness; default the batch maximum.

    Returns:
        ``[B, 3, H, W]`` float RGB in [0, 1].
    """
    dy, dx = flow[:, 0], flow[:, 1]
    magnitude = torch.sqrt(dx * dx + dy * dy)
    scale = float(magnitude.max()) if max_magnitude is None else float(max_magnitude)
    value = (magnitude / max(scale, 1e-6)).clamp(0, 1)
    hue = (torch.atan2(dy, dx) / (2 * math.pi)) % 1.0 * 6.0  # sector in [0, 6)
    # HSV -> RGB with full saturation.
    k = torch.stack([(5.0 + hue) % 6, (3.0 + hue) % 6, (1.0 + hue) % 6], dim=1)
    rgb = 1.0 - torch.clamp(torch.minimum(k, 4.0 - k), 0.0, 1.0)
    return rgb * value.unsqueeze(1)


def rotate_about_centres(images: torch.Tensor, degrees: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """``images [N, C, H, W]`` each turned in the image plane by ``degrees [N]`` (counter-clockwise
    on screen, rows pointing down) about ``centres [N, 2]`` (row, col): the output at pixel ``x``
    samples the input at ``c + R(-degrees) (x - c)``, bilinearly; outside the frame the border
    repeats. 0 degrees returns the images unchanged."""
    if images.dim() != 4 or degrees.shape != images.shape[:1] or centres.shape != (images.shape[0], 2):
        raise ValueError(f"need images [N, C, H, W], degrees [N] and centres [N, 2]; got {tuple(images.shape)}, "
                         f"{tuple(degrees.shape)}, {tuple(centres.shape)}")
    n, _, h, w = images.shape
    th = torch.deg2rad(degrees.to(images.dtype)).view(n, 1, 1)
    rows = torch.arange(h, dtype=images.dtype, device=images.device).view(1, h, 1)
    cols = torch.arange(w, dtype=images.dtype, device=images.device).view(1, 1, w)
    cr, cc = centres[:, 0].to(images.dtype).view(n, 1, 1), centres[:, 1].to(images.dtype).view(n, 1, 1)
    dr, dc = rows - cr, cols - cc
    # a counter-clockwise turn on screen (rows down): (dr, dc) -> (cos dr - sin dc, sin dr + cos dc)^-1
    src_r = cr + torch.cos(th) * dr + torch.sin(th) * dc
    src_c = cc - torch.sin(th) * dr + torch.cos(th) * dc
    grid = torch.stack((2 * src_c / max(w - 1, 1) - 1, 2 * src_r / max(h - 1, 1) - 1), dim=-1)
    return torch.nn.functional.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=True)


def load_registration_network(checkpoint_path: str | Path, map_location: str | torch.device = "cpu") -> RegistrationNetwork:
    """Rebuild the trained :class:`RegistrationNetwork` from a :class:`RegistrationModule` checkpoint.

    The module stores the network's init args in the checkpoint (``registration_network_config``,
    written by every RegistrationModule checkpoint, old ones included), so this works without
    the training config (e.g. in the planner). ``RegistrationModule.load_from_checkpoint``
    rebuilds the whole module (network and loss) from checkpoints that also hold them in their
    hyper-parameters; older ones lack those and only load here.

    Args:
        checkpoint_path: a ``.ckpt`` written by Lightning while training a RegistrationModule.
        map_location: device for the weights.

    Returns:
        The network in eval mode.
    """
    checkpoint = torch.load(checkpoint_path, map_location=map_location, weights_only=True)
    config = checkpoint.get("registration_network_config")
    if config is None:
        raise ValueError(
            f"{checkpoint_path} holds no 'registration_network_config'; is it a RegistrationModule "
            f"checkpoint? (keys: {sorted(checkpoint)})"
        )
    network = RegistrationNetwork(**config)
    prefix = "network."
    state = {k[len(prefix) :]: v for k, v in checkpoint["state_dict"].items() if k.startswith(prefix)}
    network.load_state_dict(state)
    return network.eval()


class RegistrationModule(LightningModule):
    """Self-supervised training of the registration network (paper §4.2).

    Args:
        network: the :class:`RegistrationNetwork`; default widths (32, 64, 128)/(64, 32, 16).
        loss: the :class:`UnFlowLoss` with its weights; default UnFlow settings.
        learning_rate: Adam learning rate.
        h_min: frame gap at the start of the curriculum.
        h_max: frame gap at the end of the curriculum (orig 8); batches need ``h_max + 1`` frames.
        curriculum_fraction: fraction of training over which ``h`` ramps up (orig 20k/60k = 1/3).
        curriculum_steps: total steps the fraction refers to; ``None`` = the trainer's
            ``estimated_stepping_batches`` (``max_steps`` or epochs x batches).
        gap_sampling: ``"uniform"``: each pair's gap is uniform in ``1..floor(h)`` (every gap
            the planner will meet stays in training); ``"fixed"``: every pair uses ``floor(h)``.
        val_gaps: gaps evaluated in validation (each window's pair ``(0, h)``); ``None`` =
            ``1..h_max``.
        panel_every_n_steps: log a warped-image panel to the loggers every this many training
            steps (0 = never); one is always logged in the first validation batch.
        panel_examples: pairs shown in a panel.
        rotation_deg: the largest turn (degrees, either way) of a turned training pair's second
            frame (see the module docstring); validation pairs are never turned.
        rotation_probability: the share of training pairs turned (0: none, the paper's training).
    """

    def __init__(
        self,
        network: RegistrationNetwork | None = None,
        loss: UnFlowLoss | None = None,
        learning_rate: float = 1e-3,
        h_min: int = 1,
        h_max: int = 8,
        curriculum_fraction: float = 1.0 / 3.0,
        curriculum_steps: int | None = None,
        gap_sampling: str = "uniform",
        val_gaps: list[int] | None = None,
        panel_every_n_steps: int = 500,
        panel_examples: int = 4,
        rotation_deg: float = 0.0,
        rotation_probability: float = 0.0,
    ) -> None:
        super().__init__()
        for name, value, top in (("rotation_deg", rotation_deg, 180.0), ("rotation_probability", rotation_probability, 1.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and 0.0 <= value <= top):
                raise ValueError(f"{name} must be a number in [0, {top:g}], got {value!r}")
        if rotation_probability > 0 and rotation_deg == 0:
            raise ValueError(f"rotation_probability={rotation_probability!r} turns pairs by at most rotation_deg=0 degrees; "
                             "set rotation_deg > 0 or rotation_probability 0")
        if learning_rate <= 0:
            raise ValueError(f"learning_rate must be > 0, got {learning_rate}")
        if not 1 <= h_min <= h_max:
            raise ValueError(f"need 1 <= h_min <= h_max, got h_min={h_min}, h_max={h_max}")
        if not 0.0 <= curriculum_fraction <= 1.0:
            raise ValueError(f"curriculum_fraction must be in [0, 1], got {curriculum_fraction}")
        if curriculum_steps is not None and curriculum_steps < 1:
            raise ValueError(f"curriculum_steps must be >= 1 or None, got {curriculum_steps}")
        if gap_sampling not in _GAP_SAMPLING:
            raise ValueError(f"gap_sampling must be one of {_GAP_SAMPLING}, got {gap_sampling!r}")
        self.val_gaps = list(range(1, h_max + 1)) if val_gaps is None else [int(g) for g in val_gaps]
        if not self.val_gaps or min(self.val_gaps) < 1:
            raise ValueError(f"val_gaps must be non-empty positive gaps, got {val_gaps}")
        if panel_every_n_steps < 0 or panel_examples < 1:
            raise ValueError(
                f"need panel_every_n_steps >= 0 and panel_examples >= 1, got {panel_every_n_steps}, {panel_examples}"
            )
        self.save_hyperparameters(ignore=["network", "loss"])
        self.network = network if network is not None else RegistrationNetwork()
        self.loss = loss if loss is not None else UnFlowLoss()
        # The network and the loss are saved as their YAML configs (class_path + init_args),
        # never pickled, as VideoPredictionModule's net: load_from_checkpoint (weights_only)
        # rebuilds them through LightningCLI's instantiator instead of the defaults.
        for key, part in (("network", self.network), ("loss", self.loss)):
            self.hparams[key] = instantiable_spec(part, "config")
        self.hparams["_instantiator"] = INSTANTIATOR
        if self.loss.match_weight > 0 and self.network.head != "correlation":
            raise ValueError(
                f"loss.match_weight={self.loss.match_weight} needs network.head='correlation' (the "
                f"network has head={self.network.head!r}); set match_weight 0 or change the head"
            )
        self.learning_rate = learning_rate
        self.h_min = h_min
        self.h_max = h_max
        self.curriculum_fraction = curriculum_fraction
        self.curriculum_steps = curriculum_steps
        self.gap_sampling = gap_sampling
        self.panel_every_n_steps = panel_every_n_steps
        self.panel_examples = panel_examples
        self.rotation_deg = float(rotation_deg)
        self.rotation_probability = float(rotation_probability)

    # ------------------------------------------------------------------ test time
    def forward(self, current: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """``F_{reference <- current}``, see :meth:`RegistrationNetwork.forward`."""
        return self.network(current, reference)

    def register(self, current: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Test-time registration, see :meth:`RegistrationNetwork.register`."""
        return self.network.register(current, reference)

    # ------------------------------------------------------------------ curriculum
    def total_curriculum_steps(self) -> int:
        """Steps the curriculum fraction refers to (``curriculum_steps`` or the trainer's)."""
        if self.curriculum_steps is not None:
            return self.curriculum_steps
        total = self.trainer.estimated_stepping_batches
        if not math.isfinite(total) or total < 1:
            raise ValueError(
                f"the curriculum needs a finite run length: set trainer.max_steps / max_epochs or "
                f"model.curriculum_steps (trainer estimates {total} steps)"
            )
        return int(total)

    def current_gap(self) -> float:
        """The curriculum gap ``h`` at the current global step."""
        return curriculum_gap(
            self.global_step, self.total_curriculum_steps(), self.h_min, self.h_max, self.curriculum_fraction
        )

    # ------------------------------------------------------------------ pairs
    @staticmethod
    def _images(batch: Any) -> torch.Tensor:
        images = batch["images"] if isinstance(batch, dict) else batch
        if not torch.is_tensor(images) or images.dim() != 6 or not images.is_floating_point():
            shape = tuple(images.shape) if torch.is_tensor(images) else type(images).__name__
            raise ValueError(f"batch images must be a float tensor [B, T, V, C, H, W], got {shape}")
        return images

    def _sample_pairs(self, images: torch.Tensor, max_gap: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Frames ``t`` and ``t + h`` per item: ``[B*V, C, H, W]`` twice and the gaps ``[B]``."""
        b, t_len, v, c, h, w = images.shape
        if t_len < max_gap + 1:
            raise ValueError(
                f"batches hold {t_len} frames but the curriculum gap {max_gap} needs {max_gap + 1} "
                f"(use a DataModule window of h_max + 1 = {self.h_max + 1} frames)"
            )
        device = images.device
        if self.gap_sampling == "uniform":
            gaps = torch.randint(1, max_gap + 1, (b,), device=device)
        else:
            gaps = torch.full((b,), max_gap, device=device, dtype=torch.long)
        starts = (torch.rand(b, device=device) * (t_len - gaps)).long()  # uniform in [0, T-1-h]
        index = torch.arange(b, device=device)
        first = images[index, starts].reshape(b * v, c, h, w)
        second = images[index, starts + gaps].reshape(b * v, c, h, w)
        return first, second, gaps

    def _turn_pairs(self, second: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``second [N, C, H, W]`` with a ``rotation_probability`` share turned by uniform angles in
        ``[-rotation_deg, rotation_deg]`` about uniform pixels; returns it and the angles ``[N]``
        (0 for the pairs left as they are)."""
        n, _, h, w = second.shape
        device = second.device
        turned = torch.rand(n, device=device) < self.rotation_probability
        degrees = (torch.rand(n, device=device) * 2 - 1) * self.rotation_deg * turned
        if not turned.any():
            return second, degrees
        centres = torch.rand(n, 2, device=device) * torch.tensor([h - 1, w - 1], dtype=torch.float32, device=device)
        return torch.where(turned.view(n, 1, 1, 1), rotate_about_centres(second, degrees, centres), second), degrees

    def _pair_loss(self, first: torch.Tensor, second: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        # Both directions: F_{t<-t+h} = R(I_{t+h}, I_t) and F_{t+h<-t} = R(I_t, I_{t+h}).
        if self.network.head == "correlation":  # each image's features once, correlated both ways
            net = self.network
            feat_a, feat_b = net.features(torch.cat((first, second))).chunk(2)
            flow_ab, probs_ab = net.match_features(feat_a, feat_b, first.shape[-2:])
            flow_ba, probs_ba = net.match_features(feat_b, feat_a, first.shape[-2:])
            terms = self.loss(
                first, second, flow_ab, flow_ba, probs_ab, probs_ba, net.displacements, net.correlation_stride
            )
            return terms, flow_ab
        flow_ab, flow_ba = self.network(torch.cat((second, first)), torch.cat((first, second))).chunk(2)  # one call
        return self.loss(first, second, flow_ab, flow_ba), flow_ab

    # ------------------------------------------------------------------ steps
    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        images = self._images(batch)
        gap = self.current_gap()
        max_gap = int(math.floor(gap + 1e-9))
        first, second, gaps = self._sample_pairs(images, max_gap)
        if self.rotation_probability > 0:
            second, degrees = self._turn_pairs(second)
        terms, flow_ab = self._pair_loss(first, second)
        bs = images.shape[0]
        if self.rotation_probability > 0:
            self.log("train/turned_share", (degrees != 0).float().mean(), on_step=True, batch_size=bs)
        self.log("curriculum/h", gap, on_step=True, batch_size=bs)
        self.log("curriculum/mean_gap", gaps.float().mean(), on_step=True, batch_size=bs)
        self.log("train/loss", terms["loss"], prog_bar=True, on_step=True, batch_size=bs)
        for name in ("photometric", "census", "smoothness", "match", "fb", "occluded"):
            self.log(f"train/{name}", terms[name], on_step=True, batch_size=bs)
        if self.network.head == "correlation":  # inverse temperature of the displacement softmax
            self.log("train/correlation_scale", self.network.log_scale.detach().exp(), on_step=True, batch_size=bs)
        if self.panel_every_n_steps and self.global_step % self.panel_every_n_steps == 0:
            self._log_panel("train/panel", first, second, flow_ab.detach())
        return terms["loss"]

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        images = self._images(batch)
        b, t_len, v, c, h, w = images.shape
        gaps = [g for g in self.val_gaps if g < t_len]
        if not gaps:
            raise ValueError(f"validation windows of {t_len} frames hold none of the gaps {self.val_gaps}")
        losses = []
        for g in gaps:
            first = images[:, 0].reshape(b * v, c, h, w)
            second = images[:, g].reshape(b * v, c, h, w)
            terms, flow_ab = self._pair_loss(first, second)
            self.log(f"val/loss_h{g}", terms["loss"], batch_size=b)
            losses.append(terms["loss"])
            if batch_idx == 0 and g == gaps[-1]:
                self._log_panel(f"val/panel_h{g}", first, second, flow_ab)
        self.log("val/loss", torch.stack(losses).mean(), prog_bar=True, batch_size=b)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.network.parameters(), lr=self.learning_rate)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["registration_network_config"] = self.network.config

    # ------------------------------------------------------------------ panels
    def make_panel(self, first: torch.Tensor, second: torch.Tensor, flow_ab: torch.Tensor) -> np.ndarray:
        """A panel of registration results for the loggers.

        Columns: ``I_t``, ``I_{t+h}``, ``warp(I_{t+h}, F_{t<-t+h})`` (should look like ``I_t``),
        the colour-coded flow, and ``|I_t - warped|``; one row per example.

        Args:
            first: ``[N, C, H, W]`` frames ``t``.
            second: ``[N, C, H, W]`` frames ``t + h``.
            flow_ab: ``[N, 2, H, W]`` ``F_{t <- t+h}``.

        Returns:
            ``[rows * H, 5 * W, 3]`` uint8 image.
        """
        n = min(self.panel_examples, first.shape[0])
        first, second, flow_ab = first[:n].float(), second[:n].float(), flow_ab[:n].float()
        warped = warp(second, flow_ab)
        columns = [first, second, warped, flow_to_rgb(flow_ab), (first - warped).abs()]
        if first.shape[1] == 1:
            columns = [col.expand(-1, 3, -1, -1) if col.shape[1] == 1 else col for col in columns]
        grid = torch.cat([torch.cat(list(col), dim=1) for col in columns], dim=2)  # [3, n*H, 5*W]
        return (grid.clamp(0, 1) * 255).round().byte().permute(1, 2, 0).cpu().numpy()

    def _log_panel(self, key: str, first: torch.Tensor, second: torch.Tensor, flow_ab: torch.Tensor) -> None:
        if self._trainer is None or not self.loggers:
            return
        panel = None
        for logger in self.loggers:
            experiment = getattr(logger, "experiment", None)
            if hasattr(logger, "log_image"):  # WandbLogger and friends
                panel = self.make_panel(first, second, flow_ab) if panel is None else panel
                logger.log_image(key=key, images=[panel], step=self.global_step)
            elif hasattr(experiment, "add_image"):  # TensorBoardLogger
                panel = self.make_panel(first, second, flow_ab) if panel is None else panel
                experiment.add_image(key, panel, self.global_step, dataformats="HWC")
