"""LightningModule that trains the SNA/DNA video predictor (DESIGN.md §6).

The module receives its network (``net``, an :class:`~vf_lightning.models.sna.SNAPredictor`
built from YAML by LightningCLI) and every training knob as typed init arguments, and saves them
with ``save_hyperparameters`` so :func:`load_predictor` can rebuild a trained predictor for
planning from a checkpoint path alone.

Batches follow the data contract of :class:`vf_lightning.data.datamodule.PlayDataModule`:
``images [B, T, V, C, H, W]`` float in [0, 1], ``actions [B, T-1, A]``, ``states [B, T, S]``.

Validation runs open loop (no ground truth after the context) and logs, per predicted step
and over all predicted frames, PSNR and SSIM of the model, of the copy-last-frame baseline
(the last context frame repeated) and, when ``comparison_checkpoint`` is set, of a second
trained predictor (e.g. DNA) on the very same windows.
"""

from __future__ import annotations

import math
import os
from typing import Any, Literal

import torch
import torch.nn.functional as F
from lightning.pytorch import LightningModule
from lightning.pytorch.utilities import rank_zero_info
from torchmetrics import Metric
from torchmetrics.functional.image import structural_similarity_index_measure

from vf_lightning.checkpoints import INSTANTIATOR, instantiable_spec
from vf_lightning.models.pixels import distribution_mean, points_to_distributions
from vf_lightning.models.sna import PredictionOutput, SNAPredictor

__all__ = [
    "SequenceImageMetrics",
    "VideoPredictionModule",
    "ground_truth_probability",
    "load_network_weights",
    "load_predictor",
]


def load_network_weights(net: SNAPredictor, checkpoint: str | os.PathLike) -> list[str]:
    """Copy a checkpoint's predictor weights into ``net``; returns the widened parameters.

    ``checkpoint`` is a :class:`VideoPredictionModule` checkpoint (``net.*`` weights) or a plain
    state dict of the network. Every parameter must exist with the same shape, except conv
    weights that gain input channels after the checkpoint's (the action-map channels of
    :class:`SNAPredictor` sit between the image and the tiled action): those keep the old
    weights for the old channels and zeros for the new ones.
    """
    path = os.fspath(checkpoint)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"init_checkpoint {path!r} is not a file")
    blob = torch.load(path, map_location="cpu", weights_only=True)
    state = blob.get("state_dict", blob) if isinstance(blob, dict) else None
    if not isinstance(state, dict):
        raise ValueError(f"init_checkpoint {path!r} holds no state dict")
    if any(k.startswith("net.") for k in state):
        state = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise ValueError(
            f"init_checkpoint {path!r} does not fit this network: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]} (same architecture except added input channels expected)"
        )
    extra = net.num_action_maps if hasattr(net, "num_action_maps") else 0
    image_channels = getattr(net, "image_channels", 0)
    widened, merged = [], {}
    for key, value in own.items():
        old = state[key]
        if old.shape == value.shape:
            merged[key] = old
            continue
        grows = (
            old.dim() == 4
            and value.dim() == 4
            and extra
            and old.shape[0] == value.shape[0]
            and old.shape[2:] == value.shape[2:]
            and value.shape[1] == old.shape[1] + extra
        )
        if not grows:
            raise ValueError(
                f"init_checkpoint {path!r}: {key} has shape {tuple(old.shape)}, this network "
                f"{tuple(value.shape)}; only the first conv may gain {extra} action-map input channels"
            )
        new = torch.zeros_like(value)
        new[:, :image_channels] = old[:, :image_channels]
        new[:, image_channels + extra :] = old[:, image_channels:]
        merged[key] = new
        widened.append(key)
    net.load_state_dict(merged)
    return widened


def ground_truth_probability(step: int, k: float | None, floor: float = 0.0) -> float:
    """Scheduled sampling: probability of feeding the real frame, ``k / (k + exp(step / k))``,
    never below ``floor``.

    Inverse-sigmoid decay (Bengio et al. 2015), as in the original DNA/SAVP code (k = 900).

    Args:
        step: global training step.
        k: decay constant; the probability is 1/2 at ``step = k ln k``. ``None`` or ``0``:
            no schedule, the probability is ``floor`` throughout (0: pure open-loop training).
        floor: lower bound of the probability in [0, 1) (0: anneal to fully open loop).
    """
    if not 0.0 <= floor < 1.0:
        raise ValueError(f"schedule_sampling_floor must be in [0, 1); got {floor}")
    if not k:
        return floor
    if k < 1:
        raise ValueError(f"schedule_sampling_k must be >= 1 (or 0/None to disable); got {k}")
    exponent = step / k
    if exponent > 700:  # exp overflow; the probability is 0 to double precision anyway
        return floor
    return max(floor, k / (k + math.exp(exponent)))


class SequenceImageMetrics(Metric):
    """Per-step PSNR and SSIM of predicted frames, accumulated over batches and processes.

    PSNR per step is computed from the mean squared error over all images of that step
    (``10 log10(1 / MSE)``, data range 1), so frames that happen to be predicted exactly
    cannot make it infinite; SSIM is the mean of per-image SSIM (Gaussian 11×11 window).

    Args:
        max_steps: capacity; steps beyond it raise.
    """

    full_state_update = False

    def __init__(self, max_steps: int = 64, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.max_steps = max_steps
        self.add_state(
            "squared_error",
            default=torch.zeros(max_steps, dtype=torch.float64),
            dist_reduce_fx="sum",
        )
        self.add_state(
            "ssim", default=torch.zeros(max_steps, dtype=torch.float64), dist_reduce_fx="sum"
        )
        self.add_state(
            "images", default=torch.zeros(max_steps, dtype=torch.float64), dist_reduce_fx="sum"
        )
        self.add_state(
            "pixels", default=torch.zeros(max_steps, dtype=torch.float64), dist_reduce_fx="sum"
        )

    def update(self, predictions: torch.Tensor, targets: torch.Tensor) -> None:
        """Add a batch.

        Args:
            predictions: ``[B, N, V, C, H, W]`` in [0, 1] (clipped here).
            targets: same shape.
        """
        if predictions.shape != targets.shape or predictions.dim() != 6:
            raise ValueError(
                f"predictions and targets must both be [B, N, V, C, H, W]; got "
                f"{tuple(predictions.shape)} and {tuple(targets.shape)}"
            )
        n = predictions.shape[1]
        if n > self.max_steps:
            raise ValueError(f"{n} predicted steps exceed max_steps={self.max_steps}")
        pred = predictions.float().clamp(0.0, 1.0)
        target = targets.float()
        se = (pred - target).pow(2).sum(dim=(0, 2, 3, 4, 5))
        b, _, v = pred.shape[:3]
        flat_p = pred.transpose(0, 1).reshape(n * b * v, *pred.shape[3:])
        flat_t = target.transpose(0, 1).reshape(n * b * v, *pred.shape[3:])
        # fp32 even inside bf16-mixed validation: SSIM's Gaussian convolutions under autocast
        # run in bf16, and its variances E[x^2] - E[x]^2 of near-flat tabletop images then
        # cancel to noise (measured: 0.94 in fp32, -0.94 in bf16 on the same play frames).
        with torch.autocast(device_type=flat_p.device.type, enabled=False):
            ssim = structural_similarity_index_measure(flat_p, flat_t, data_range=1.0, reduction="none")
        ssim = ssim.view(n, b * v).sum(dim=1)
        self.squared_error[:n] += se.double()
        self.ssim[:n] += ssim.double()
        self.images[:n] += b * v
        self.pixels[:n] += pred[:, 0].numel()

    def compute(self) -> dict[str, torch.Tensor]:
        """``psnr [N]``, ``ssim [N]`` per step and ``psnr_all``, ``ssim_all`` over all steps."""
        used = self.images > 0
        mse = self.squared_error[used] / self.pixels[used]
        mse_all = self.squared_error[used].sum() / self.pixels[used].sum()
        return {
            "psnr": (-10.0 * torch.log10(mse.clamp_min(1e-10))).float(),
            "ssim": (self.ssim[used] / self.images[used]).float(),
            "psnr_all": (-10.0 * torch.log10(mse_all.clamp_min(1e-10))).float(),
            "ssim_all": (self.ssim[used].sum() / self.images[used].sum()).float(),
        }


class VideoPredictionModule(LightningModule):
    """Trains an :class:`SNAPredictor` (SNA or DNA) on play-data windows.

    Args:
        net: the predictor; in YAML ``net: {class_path: vf_lightning.models.sna.SNAPredictor,
            init_args: {...}}``.
        loss: image reconstruction loss, ``"l1"`` (SAVP default) or ``"l2"`` (paper).
        tv_weight: weight of the total-variation (smoothness) loss on the flow fields (1e-3).
        state_weight: weight of the L2 loss on predicted states (only when ``net.use_state``).
        schedule_sampling_k: inverse-sigmoid scheduled-sampling constant ``k`` (orig 900; see
            :func:`ground_truth_probability`); ``0`` disables teacher forcing.
        schedule_sampling_floor: the ground-truth probability never falls below this (0: the
            schedule ends fully open loop, as the original). Measured reason for a floor:
            once open loop, the CPU-trained predictors learned to erase the gripper
            (benchmarks/planning_results.md, session 4).
        lr: Adam learning rate (1e-3).
        betas: Adam betas.
        weight_decay: Adam weight decay.
        lr_decay_steps: ``(start, end)`` global steps of a linear decay from ``lr`` to
            ``end_lr`` (SAVP: (200000, 300000)); ``None`` keeps ``lr`` constant.
        end_lr: learning rate at and after ``lr_decay_steps[1]``.
        comparison_checkpoint: path of another trained predictor checkpoint (e.g. the DNA
            baseline) evaluated on the same validation windows and logged as
            ``val/<comparison_name>/...``; ``None``: no comparison.
        comparison_name: metric prefix of the comparison model.
        track_weight: weight of the object-track loss (0: off, the paper's training). A one-hot
            distribution at every object's pixel in the last context frame is advected through
            the predicted frames, exactly as the planner's designated pixel, and the loss is the
            mean ``track_loss`` of its expected position's error against the object's true pixel
            (over predicted frames, views and the objects visible at both ends that move). Needs batches with
            ``object_pixels``/``object_visible`` (``PlayDataModule(object_tracks=True)``),
            i.e. the simulator's object positions: privileged supervision a real robot would
            replace by a tracker's (docs/DESIGN.md, "Models"). Whenever a validation batch
            carries them, ``val/track_px`` and ``val/track_static_px`` (a pixel that never
            moves) are logged, whatever the weight.
        track_loss: ``"squared"`` (the squared pixel distance: its minimiser is the mean
            displacement given the inputs, so an uncertain push still moves the pixel part
            of the way, in the expected direction) or ``"distance"`` (the Euclidean distance,
            whose minimiser is the median: with pushes in a minority of windows it kept the
            pixel exactly still; benchmarks/planning_results.md, session 7).
        track_moving_px: only objects whose true pixel moves by more than this from the last
            context frame to the window's last frame (in that view) enter the track loss; 0
            scores every visible object. Measured reason: with still objects in the loss
            (the large majority) the net learned to copy the previous frame everywhere, its
            flows fell to ~0.001 px within 500 steps and never recovered (session 7).
            ``val/track_px`` is reported over the same objects.
        track_still_weight: with ``track_moving_px > 0``, the objects that do not move enter the
            loss too, each with this weight relative to a moving one (the sum is still divided
            by the number of moving objects, so 0 is the moving-only loss). Measured reason:
            with moving objects only, nothing penalises a still pixel drifting, and the
            step-2200 model of session 8 moved the designated pixel 1.9 px on average for
            samples that never touch the block against 2.6 px for those that push it
            (10 px true; ``benchmarks/bench_cost_ranking.py``), so CEM could not tell them
            apart. 1 with ``track_moving_px 0`` is session 7's collapsed run A.
        gripper_track_weight: weight of the same track loss on the gripper's fingertip, a
            designated pixel advected from its true pixel in the last context frame (batches
            with ``gripper_pixels``/``gripper_visible``: ``PlayDataModule(gripper_track=True)``;
            windows in which it moves by more than ``track_moving_px``). 0: off. Measured reason
            (benchmarks/planning_results.md, session 11): open loop, the CPU-trained planning
            predictors smear and erase the gripper instead of moving it, so their predicted
            gripper motion is uncorrelated with the real one (+0.03 at the second predicted
            frame) and nothing they predict can depend on where the action takes it. Unlike
            the object tracks this needs no privileged data: the robot's own position through
            its calibrated cameras. Whenever a validation batch carries the gripper pixels,
            ``val/gripper_px`` and ``val/gripper_static_px`` are logged, whatever the weight.
        init_checkpoint: start the network from this checkpoint's weights (a new run: step,
            optimizer and schedule start afresh, unlike ``fit --ckpt_path``). The first layer's
            input channels that the checkpoint lacks (``net.action_map_sigma > 0`` from a
            checkpoint without action maps) start at zero, so the network computes what the
            checkpoint did until training uses them (:func:`load_network_weights`). Loaded in
            ``setup("fit")``, so ``fit --ckpt_path`` resumes over it and loading this module
            from its own checkpoint never reads it: a fine-tune's checkpoint loads, and resumes,
            where its parent file is gone. A new fit whose file is missing fails when fitting
            starts, before the first step (Lightning restores a resumed checkpoint only after
            ``setup``, so only then is it known that none replaces the network). ``None``:
            random initialisation.
    """

    def __init__(
        self,
        net: SNAPredictor,
        loss: Literal["l1", "l2"] = "l1",
        tv_weight: float = 1e-3,
        state_weight: float = 1e-4,
        schedule_sampling_k: float = 900.0,
        schedule_sampling_floor: float = 0.0,
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        weight_decay: float = 0.0,
        lr_decay_steps: tuple[int, int] | None = None,
        end_lr: float = 1e-8,
        comparison_checkpoint: str | None = None,
        comparison_name: str = "dna",
        track_weight: float = 0.0,
        track_loss: Literal["squared", "distance"] = "squared",
        track_moving_px: float = 1.0,
        track_still_weight: float = 0.0,
        gripper_track_weight: float = 0.0,
        init_checkpoint: str | None = None,
    ) -> None:
        super().__init__()
        if loss not in ("l1", "l2"):
            raise ValueError(f"loss must be 'l1' or 'l2'; got {loss!r}")
        if not track_moving_px >= 0:
            raise ValueError(f"track_moving_px must be >= 0 (pixels); got {track_moving_px}")
        if not track_still_weight >= 0:
            raise ValueError(f"track_still_weight must be >= 0; got {track_still_weight}")
        if track_loss not in ("squared", "distance"):
            raise ValueError(f"track_loss must be 'squared' or 'distance'; got {track_loss!r}")
        if lr_decay_steps is not None and not 0 <= lr_decay_steps[0] < lr_decay_steps[1]:
            raise ValueError(
                f"lr_decay_steps must be (start, end) with 0 <= start < end; got {lr_decay_steps}"
            )
        if tv_weight < 0 or state_weight < 0 or not track_weight >= 0 or not gripper_track_weight >= 0:
            raise ValueError(
                f"loss weights must be >= 0; got tv_weight={tv_weight}, state_weight={state_weight}, "
                f"track_weight={track_weight}, gripper_track_weight={gripper_track_weight}"
            )
        ground_truth_probability(0, schedule_sampling_k, schedule_sampling_floor)  # validates both
        if not (math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a finite number > 0; got lr={lr}")
        if not (math.isfinite(end_lr) and end_lr >= 0):
            raise ValueError(f"end_lr must be a finite number >= 0 (the learning rate after lr_decay_steps); got end_lr={end_lr}")
        # The network is saved as its YAML config (class_path + init_args), never pickled, and
        # rebuilt by LightningCLI's instantiator: checkpoints load with weights_only=True,
        # whether they were written by ``python -m vf_lightning fit`` or a plain Trainer.
        self.save_hyperparameters(ignore=["net"])
        self.hparams["net"] = instantiable_spec(net, "init_kwargs")
        self.hparams["_instantiator"] = INSTANTIATOR
        self.net = net
        # Not checked here: __init__ also runs in load_from_checkpoint, where the parent of a
        # fine-tune need not exist (its weights are in the checkpoint); see setup().
        self.init_checkpoint = init_checkpoint
        self._missing_init_checkpoint: str | None = None
        self.loss_name = loss
        self.tv_weight = tv_weight
        self.state_weight = state_weight
        self.schedule_sampling_k = schedule_sampling_k
        self.schedule_sampling_floor = schedule_sampling_floor
        self.lr = lr
        self.betas = tuple(betas)
        self.weight_decay = weight_decay
        self.lr_decay_steps = tuple(lr_decay_steps) if lr_decay_steps is not None else None
        self.end_lr = end_lr
        self.comparison_checkpoint = comparison_checkpoint
        self.comparison_name = comparison_name
        self.track_weight = float(track_weight)
        self.track_loss = track_loss
        self.track_moving_px = float(track_moving_px)
        self.track_still_weight = float(track_still_weight)
        self.gripper_track_weight = float(gripper_track_weight)
        self.val_model = SequenceImageMetrics()
        self.val_copy_last = SequenceImageMetrics()
        self.val_comparison = SequenceImageMetrics() if comparison_checkpoint else None
        self._comparison: list[SNAPredictor] = []  # a list: not a submodule, not in checkpoints

    def setup(self, stage: str) -> None:
        """Check the files a fit or validation reads and start a fit from ``init_checkpoint``."""
        if stage in ("fit", "validate") and self.comparison_checkpoint:
            if not os.path.isfile(os.fspath(self.comparison_checkpoint)):
                raise FileNotFoundError(
                    f"comparison_checkpoint {self.comparison_checkpoint!r} is not a file (expected a trained "
                    f"predictor's .ckpt, evaluated in every validation as val/{self.comparison_name})"
                )
        self._missing_init_checkpoint = None
        if stage == "fit" and self.init_checkpoint:
            if os.path.isfile(os.fspath(self.init_checkpoint)):
                widened = load_network_weights(self.net, self.init_checkpoint)
                rank_zero_info(f"init_checkpoint: network from {self.init_checkpoint}; zero-initialised new inputs of {widened}")
            else:
                # A resumed fit (``--ckpt_path``) replaces the network by its checkpoint's, which
                # Lightning restores after setup (trainer.ckpt_path is not set yet here): the
                # parent is not needed then. on_load_checkpoint clears this, _check_init_checkpoint raises.
                self._missing_init_checkpoint = os.fspath(self.init_checkpoint)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if self._missing_init_checkpoint is not None:
            rank_zero_info(
                f"init_checkpoint {self._missing_init_checkpoint!r} is missing and not needed: "
                "resuming, the network comes from the resumed checkpoint"
            )
        self._missing_init_checkpoint = None

    def on_fit_start(self) -> None:
        # strategies that restore after setup (DeepSpeed, FSDP) do so after this hook
        if not self.trainer.strategy.restore_checkpoint_after_setup:
            self._check_init_checkpoint()

    def on_train_start(self) -> None:
        self._check_init_checkpoint()

    def _check_init_checkpoint(self) -> None:
        """Raise if a fit that does not resume found no ``init_checkpoint`` file in setup."""
        if self._missing_init_checkpoint is not None:
            raise FileNotFoundError(
                f"init_checkpoint {self._missing_init_checkpoint!r} is not a file: a new fit starts its network "
                "from it (expected a VideoPredictionModule .ckpt or a state dict of the network; only "
                "`fit --ckpt_path` resuming this fit's own checkpoint runs without it)"
            )

    # ------------------------------------------------------------------ helpers
    def _unpack(
        self, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        try:
            images, actions = batch["images"], batch["actions"]
        except (KeyError, TypeError) as err:
            raise ValueError(
                f"batches must be dicts with 'images' [B,T,V,C,H,W], 'actions' [B,T-1,A] and "
                f"'states' [B,T,S]; got {type(batch).__name__} with keys "
                f"{list(batch) if isinstance(batch, dict) else None}"
            ) from err
        if actions.shape[-1] != self.net.action_dim:
            raise ValueError(
                f"the data has actions of size A={actions.shape[-1]} but net.action_dim="
                f"{self.net.action_dim}: set model.init_args.net.init_args.action_dim"
            )
        context = self.net.context_frames
        if images.shape[1] <= context:
            raise ValueError(
                f"windows of T={images.shape[1]} frames leave nothing to predict after {context} context frames"
            )
        return images, actions, batch.get("states")

    def _camera_inputs(self, batch: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """``camera_matrices [B, V, 3, 4]`` when the network draws action maps, else ``None``."""
        if not getattr(self.net, "num_action_maps", 0):
            return None
        cams = batch.get("camera_matrices")
        if cams is None:
            raise ValueError(
                f"net.action_map_sigma={self.net.action_map_sigma} needs batches with 'camera_matrices' "
                f"[B, V, 3, 4]: set data.init_args.camera_matrices true; got keys {sorted(batch)}"
            )
        return cams

    def _track_inputs(
        self, batch: dict[str, torch.Tensor], images: torch.Tensor, required: bool
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(object_pixels [B, T, V, N, 2], object_visible [B, T, V, N])`` of a batch, or None."""
        return self._point_inputs(batch, images, required, "object", "N", f"track_weight={self.track_weight}", "object_tracks")

    def _gripper_inputs(
        self, batch: dict[str, torch.Tensor], images: torch.Tensor, required: bool
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(gripper_pixels [B, T, V, 1, 2], gripper_visible [B, T, V, 1])`` of a batch, or None."""
        return self._point_inputs(
            batch, images, required, "gripper", "1", f"gripper_track_weight={self.gripper_track_weight}", "gripper_track"
        )

    @staticmethod
    def _point_inputs(
        batch: dict[str, torch.Tensor],
        images: torch.Tensor,
        required: bool,
        prefix: str,
        count: str,
        needed_by: str,
        data_flag: str,
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``({prefix}_pixels, {prefix}_visible)`` checked against the images, or None if absent."""
        pixels_key, visible_key = f"{prefix}_pixels", f"{prefix}_visible"
        if pixels_key not in batch or visible_key not in batch:
            if required:
                raise ValueError(
                    f"{needed_by} needs batches with '{pixels_key}' and '{visible_key}'; got keys "
                    f"{sorted(batch)}: set data.init_args.{data_flag}: true"
                )
            return None
        pixels, visible = batch[pixels_key], batch[visible_key]
        b, t, v = images.shape[:3]
        if pixels.dim() != 5 or tuple(pixels.shape[:3]) != (b, t, v) or pixels.shape[-1] != 2:
            raise ValueError(
                f"{pixels_key} must be [B, T, V, {count}, 2] = [{b}, {t}, {v}, {count}, 2]; got {tuple(pixels.shape)}"
            )
        if tuple(visible.shape) != tuple(pixels.shape[:-1]):
            raise ValueError(f"{visible_key} must be {tuple(pixels.shape[:-1])}; got {tuple(visible.shape)}")
        return pixels.float(), visible.bool()

    def _start_distributions(self, pixels: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
        """One-hot ``[B, V, N, H, W]`` at every object's pixel in the last context frame."""
        return points_to_distributions(pixels[:, self.net.context_frames - 1], *images.shape[-2:])

    def _track_errors(
        self,
        distributions: torch.Tensor,
        pixels: torch.Tensor,
        visible: torch.Tensor,
        still_weight: float | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mean pixel error of the advected points' expected positions, of static pixels, and
        the training loss (``track_loss`` of the same errors); ``distributions`` are the
        predicted ``[B, T-1, V, N, H, W]`` of these points, ``still_weight`` defaults to
        ``track_still_weight``."""
        still_weight = self.track_still_weight if still_weight is None else still_weight
        c = self.net.context_frames
        start, true = pixels[:, c - 1], pixels[:, c:]  # [B, V, N, 2], [B, T-c, V, N, 2]
        pred = distribution_mean(distributions[:, c - 1 :].float())
        seen = visible[:, c - 1 : c] & visible[:, c:]  # [B, T-c, V, N]
        still = torch.zeros_like(seen)
        valid = seen
        if self.track_moving_px > 0:
            moving = (pixels[:, -1] - start).norm(dim=-1) > self.track_moving_px  # [B, V, N]
            valid = seen & moving[:, None]
            still = seen & ~moving[:, None]
        valid = valid.float()
        count = valid.sum().clamp_min(1.0)
        # sqrt(d^2 + eps): the distance, with a finite gradient where it is 0
        squared = (pred - true).pow(2).sum(-1)
        error = (squared + 1e-6).sqrt()
        static = (start[:, None] - true).norm(dim=-1)
        loss = squared if self.track_loss == "squared" else error
        weight = valid + still_weight * still.float()
        return (error * valid).sum() / count, (static * valid).sum() / count, (loss * weight).sum() / count

    def _losses(
        self, out: PredictionOutput, images: torch.Tensor, states: torch.Tensor | None
    ) -> dict[str, torch.Tensor]:
        target = images[:, 1:]
        pred = out.images.float()
        recon = F.l1_loss(pred, target) if self.loss_name == "l1" else F.mse_loss(pred, target)
        losses = {"recon": recon}
        total = recon
        if self.tv_weight and out.flows is not None:
            flows = out.flows.float()
            tv = (flows[..., 1:, :] - flows[..., :-1, :]).abs().mean() + (
                flows[..., 1:] - flows[..., :-1]
            ).abs().mean()
            losses["tv"] = tv
            total = total + self.tv_weight * tv
        if self.state_weight and out.states is not None and states is not None:
            if states.shape[1] != images.shape[1]:
                raise ValueError(
                    f"the state loss (state_weight={self.state_weight}) needs states [B, T, S] for all "
                    f"T={images.shape[1]} frames of images {tuple(images.shape)}; got states {tuple(states.shape)}, "
                    f"whose states[:, 1:] {tuple(states[:, 1:].shape)} do not match the predicted states "
                    f"{tuple(out.states.shape)}"
                )
            state_loss = F.mse_loss(out.states.float(), states[:, 1:].float())
            losses["state"] = state_loss
            total = total + self.state_weight * state_loss
        losses["loss"] = total
        return losses

    def _predict_and_score(
        self,
        images: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor | None,
        tracks: tuple[torch.Tensor, torch.Tensor] | None,
        ground_truth_mask: torch.Tensor | None = None,
        gripper: tuple[torch.Tensor, torch.Tensor] | None = None,
        camera_matrices: torch.Tensor | None = None,
    ) -> tuple[PredictionOutput, dict[str, torch.Tensor]]:
        """One unroll and its losses; with ``tracks`` (``gripper``) the objects' (fingertip's)
        pixels are advected, in one unroll, and scored."""
        points = [p for p in (tracks, gripper) if p is not None]
        start = None
        if points:
            start = self._start_distributions(torch.cat([p[0] for p in points], dim=3), images)
        out = self.net(
            images,
            actions,
            states,
            pixel_distributions=start,
            ground_truth_mask=ground_truth_mask,
            keep_internals=self.tv_weight > 0,
            camera_matrices=camera_matrices,
        )
        losses = self._losses(out, images, states)
        n_obj = 0 if tracks is None else tracks[0].shape[3]
        if tracks is not None:
            losses["track_px"], losses["track_static_px"], losses["track"] = self._track_errors(
                out.pixel_distributions[:, :, :, :n_obj], *tracks
            )
            losses["loss"] = losses["loss"] + self.track_weight * losses["track"]
        if gripper is not None:
            losses["gripper_px"], losses["gripper_static_px"], losses["gripper_track"] = self._track_errors(
                out.pixel_distributions[:, :, :, n_obj:], *gripper, still_weight=0.0
            )
            losses["loss"] = losses["loss"] + self.gripper_track_weight * losses["gripper_track"]
        return out, losses

    # ------------------------------------------------------------------ steps
    def forward(
        self,
        images: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor | None = None,
        **kwargs: Any,
    ) -> PredictionOutput:
        """Open-loop prediction of frames ``1 .. T-1``; see :meth:`SNAPredictor.forward`."""
        return self.net(images, actions, states, **kwargs)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        images, actions, states = self._unpack(batch)
        b, t = images.shape[:2]
        p = ground_truth_probability(self.global_step, self.schedule_sampling_k, self.schedule_sampling_floor)
        # Exactly round(B * p) sequences get the real frame at each step (original DNA code).
        num_gt = int(round(b * p))
        ranks = torch.rand(b, t - 1, device=images.device).argsort(dim=0).argsort(dim=0)
        gt_mask = ranks < num_gt
        tracks = self._track_inputs(batch, images, required=True) if self.track_weight > 0 else None
        gripper = self._gripper_inputs(batch, images, required=True) if self.gripper_track_weight > 0 else None
        cams = self._camera_inputs(batch)
        _out, losses = self._predict_and_score(images, actions, states, tracks, gt_mask, gripper, cams)
        self.log_dict({f"train/{k}": v for k, v in losses.items() if k != "loss"}, batch_size=b)
        self.log("train/loss", losses["loss"], prog_bar=True, batch_size=b)
        self.log("train/ground_truth_probability", p, batch_size=b)
        return losses["loss"]

    def validation_step(
        self, batch: dict[str, torch.Tensor], batch_idx: int
    ) -> dict[str, torch.Tensor]:
        images, actions, states = self._unpack(batch)
        b = images.shape[0]
        context = self.net.context_frames
        tracks = self._track_inputs(batch, images, required=False)
        gripper = self._gripper_inputs(batch, images, required=False)
        cams = self._camera_inputs(batch)
        out, losses = self._predict_and_score(images, actions, states, tracks, gripper=gripper, camera_matrices=cams)
        self.log_dict({f"val/{k}": v for k, v in losses.items()}, sync_dist=True, batch_size=b)
        target = images[:, context:]
        predicted = out.images[:, context - 1 :]
        self.val_model.update(predicted, target)
        copy_last = images[:, context - 1 : context].expand_as(target)
        self.val_copy_last.update(copy_last, target)
        if self.val_comparison is not None:
            other_net = self._comparison_net()
            other_cams = cams if getattr(other_net, "num_action_maps", 0) else None
            other = other_net(images, actions, states, keep_internals=False, camera_matrices=other_cams)
            self.val_comparison.update(other.images[:, context - 1 :], target)
        return {"predictions": out.images.detach()}

    def on_validation_epoch_end(self) -> None:
        model = self.val_model.compute()
        copy = self.val_copy_last.compute()
        logs = {
            "val/ssim": model["ssim_all"],
            "val/psnr_copy_last": copy["psnr_all"],
            "val/ssim_copy_last": copy["ssim_all"],
            "val/psnr_gain_over_copy_last": model["psnr_all"] - copy["psnr_all"],
        }
        for i in range(model["psnr"].shape[0]):
            logs[f"val_step/psnr_{i + 1:02d}"] = model["psnr"][i]
            logs[f"val_step/ssim_{i + 1:02d}"] = model["ssim"][i]
            logs[f"val_step/psnr_copy_last_{i + 1:02d}"] = copy["psnr"][i]
            logs[f"val_step/ssim_copy_last_{i + 1:02d}"] = copy["ssim"][i]
        if self.val_comparison is not None:
            other = self.val_comparison.compute()
            name = self.comparison_name
            logs[f"val/psnr_{name}"] = other["psnr_all"]
            logs[f"val/ssim_{name}"] = other["ssim_all"]
            for i in range(other["psnr"].shape[0]):
                logs[f"val_step/psnr_{name}_{i + 1:02d}"] = other["psnr"][i]
                logs[f"val_step/ssim_{name}_{i + 1:02d}"] = other["ssim"][i]
            self.val_comparison.reset()
        self.log_dict(logs, prog_bar=False)
        self.log("val/psnr", model["psnr_all"], prog_bar=True)
        self.val_model.reset()
        self.val_copy_last.reset()

    def _comparison_net(self) -> SNAPredictor:
        if not self._comparison:
            if not os.path.isfile(str(self.comparison_checkpoint)):
                raise FileNotFoundError(
                    f"comparison_checkpoint {self.comparison_checkpoint!r} does not exist"
                )
            self._comparison.append(
                load_predictor(self.comparison_checkpoint, map_location=self.device)
            )
        net = self._comparison[0]
        if net.action_dim != self.net.action_dim or net.context_frames != self.net.context_frames:
            raise ValueError(
                f"comparison model (action_dim={net.action_dim}, context_frames={net.context_frames}) does not "
                f"match this model (action_dim={self.net.action_dim}, context_frames={self.net.context_frames})"
            )
        return net.to(self.device)

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self) -> dict[str, Any]:
        optimizer = torch.optim.Adam(
            self.net.parameters(), lr=self.lr, betas=self.betas, weight_decay=self.weight_decay
        )
        if self.lr_decay_steps is None:
            return {"optimizer": optimizer}
        start, end = self.lr_decay_steps
        ratio = self.end_lr / self.lr

        def factor(step: int) -> float:
            if step <= start:
                return 1.0
            if step >= end:
                return ratio
            return 1.0 + (ratio - 1.0) * (step - start) / (end - start)

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step"},
        }

    # ------------------------------------------------------------------ loading
    @classmethod
    def load_predictor(
        cls, checkpoint_path: str | os.PathLike, map_location: Any = "cpu"
    ) -> SNAPredictor:
        """See :func:`load_predictor`."""
        return load_predictor(checkpoint_path, map_location)


def load_predictor(checkpoint_path: str | os.PathLike, map_location: Any = "cpu") -> SNAPredictor:
    """Rebuild a trained predictor from a Lightning checkpoint, in eval mode, for planning.

    Works for checkpoints written by ``python -m vf_lightning fit`` (the network config is in the
    saved hyper-parameters) and by a plain ``Trainer`` run.

    Args:
        checkpoint_path: ``.ckpt`` file of a :class:`VideoPredictionModule`.
        map_location: device to load onto.

    Returns:
        The :class:`SNAPredictor`, ``eval()``-ed, gradients disabled.
    """
    path = os.fspath(checkpoint_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"predictor checkpoint {path!r} does not exist")
    # the weights a fine-tune started from are in this checkpoint's own: its init_checkpoint
    # (saved as a hyper-parameter) need not exist where the checkpoint is loaded
    module = VideoPredictionModule.load_from_checkpoint(path, map_location=map_location, weights_only=True, init_checkpoint=None)
    net = module.net.eval()
    net.requires_grad_(False)
    return net
