"""Callback that logs predicted-vs-real videos with designated-pixel heat maps to any logger.

Each logged video is a grid: one row per validation sequence, and for every view three
panels side by side: the real frames, the predicted frames (context frames are real) and the
advected pixel distributions ``P_t`` drawn as a heat map over the prediction (designated pixel
0 red, 1 green, 2 blue, ...). TensorBoard gets ``add_video`` when moviepy is installed, else a
film strip image; Weights & Biases gets a GIF ``wandb.Video``; any other logger (CSV, none)
just gets the GIF file written under ``<log_dir>/media`` (``save_gif``).
"""

from __future__ import annotations

import importlib.util
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch import Callback, LightningModule, Trainer

__all__ = ["PredictionVideoLogger", "designated_pixel_maps", "prediction_grid", "read_gif", "send_video"]

log = logging.getLogger(__name__)

_COLOURS = torch.tensor([[1.0, 0.1, 0.1], [0.1, 1.0, 0.1], [0.2, 0.4, 1.0], [1.0, 1.0, 0.1]])


def designated_pixel_maps(pixels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """One-hot distributions at designated pixels.

    Args:
        pixels: ``[B, V, P, 2]`` integer (row, col) per sample, view and designated pixel.
        height: ``H``.
        width: ``W``.

    Returns:
        ``[B, V, P, H, W]`` float, 1 at each pixel and 0 elsewhere.
    """
    if pixels.dim() != 4 or pixels.shape[-1] != 2:
        raise ValueError(f"pixels must be [B, V, P, 2] (row, col); got {tuple(pixels.shape)}")
    rows, cols = pixels[..., 0].long(), pixels[..., 1].long()
    if (rows < 0).any() or (rows >= height).any() or (cols < 0).any() or (cols >= width).any():
        raise ValueError(
            f"designated pixels {pixels.tolist()} lie outside the {height}x{width} image"
        )
    maps = torch.zeros(*pixels.shape[:3], height * width, device=pixels.device)
    maps.scatter_(-1, (rows * width + cols).unsqueeze(-1), 1.0)
    return maps.view(*pixels.shape[:3], height, width)


def prediction_grid(
    real: torch.Tensor, predicted: torch.Tensor, distributions: torch.Tensor | None
) -> torch.Tensor:
    """Tile real / predicted / heat-map panels into one video.

    Args:
        real: ``[B, T, V, C, H, W]`` in [0, 1].
        predicted: ``[B, T, V, C, H, W]`` in [0, 1] (context frames real).
        distributions: ``[B, T, V, P, H, W]`` maps summing to 1, or ``None``.

    Returns:
        ``[T, 3, B*H, V*panels*W]`` uint8 video (``panels`` = 3 with distributions, else 2).
    """
    real = real.detach().float().cpu().clamp(0, 1)
    predicted = predicted.detach().float().cpu().clamp(0, 1)
    if real.shape[3] == 1:
        real, predicted = (
            real.expand(-1, -1, -1, 3, -1, -1),
            predicted.expand(-1, -1, -1, 3, -1, -1),
        )
    panels = [real, predicted]
    if distributions is not None:
        d = distributions.detach().float().cpu()
        d = d / d.amax(dim=(-2, -1), keepdim=True).clamp_min(1e-12)  # per map, peak = 1
        colours = _COLOURS[torch.arange(d.shape[3]) % len(_COLOURS)]  # [P, 3]
        heat = torch.einsum("btvphw,pc->btvchw", d, colours).clamp(0, 1)
        alpha = d.amax(dim=3, keepdim=True).clamp(0, 1)
        panels.append(predicted * 0.5 * (1 - alpha) + heat * alpha)
    b, t, v, _c, h, w = real.shape
    stacked = torch.stack(panels, dim=3)  # [B, T, V, panels, 3, H, W]
    grid = stacked.permute(1, 4, 0, 5, 2, 3, 6).reshape(t, 3, b * h, v * len(panels) * w)
    return (grid * 255).round().to(torch.uint8)


class PredictionVideoLogger(Callback):
    """Log predicted-vs-real videos and pixel-distribution heat maps during validation.

    Runs the model open loop on the first validation batch of every ``every_n_epochs``-th
    validation (rank 0 only), with designated pixels at the image centre and at the pixel
    that changes most over the real sequence (usually on the moving arm or object).

    Args:
        every_n_epochs: log every n-th validation run (counted across a resume: the count is
            in the checkpoint), and always the validation at ``trainer.max_steps`` (the final
            model).
        num_sequences: sequences (rows) in the video.
        fps: frames per second of the video/GIF.
        save_gif: also write ``<log_dir>/media/predictions_step<N>.gif``.
        tag: name of the logged video.
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        num_sequences: int = 4,
        fps: int = 4,
        save_gif: bool = True,
        tag: str = "val/predictions",
    ) -> None:
        super().__init__()
        if every_n_epochs < 1 or num_sequences < 1 or fps < 1:
            raise ValueError(
                f"every_n_epochs, num_sequences and fps must be >= 1; got {every_n_epochs}, {num_sequences}, {fps}"
            )
        self.every_n_epochs = every_n_epochs
        self.num_sequences = num_sequences
        self.fps = fps
        self.save_gif = save_gif
        self.tag = tag
        self._validations = 0
        self.last_gif: Path | None = None

    def state_dict(self) -> dict[str, Any]:
        """The count of validations, saved in checkpoints so a resumed fit keeps the schedule."""
        return {"validations": self._validations}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._validations = int(state_dict.get("validations", 0))

    def on_validation_epoch_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if not trainer.sanity_checking:
            self._validations += 1

    def on_validation_batch_end(
        self,
        trainer: Trainer,
        pl_module: LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if (
            batch_idx != 0
            or dataloader_idx != 0
            or trainer.sanity_checking
            or not trainer.is_global_zero
        ):
            return
        last = trainer.max_steps is not None and trainer.max_steps > 0 and trainer.global_step >= trainer.max_steps
        if (self._validations - 1) % self.every_n_epochs and not last:  # the final model is always shown
            return
        video = self.render(pl_module, batch)
        self.log_video(trainer, video)

    @torch.no_grad()
    def render(self, pl_module: LightningModule, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Run the model on the first ``num_sequences`` windows; ``[T, 3, H', W']`` uint8."""
        images = batch["images"][: self.num_sequences]
        actions = batch["actions"][: self.num_sequences]
        states = batch.get("states")
        states = states[: self.num_sequences] if states is not None else None
        b, t, v, _c, h, w = images.shape
        change = (images[:, -1] - images[:, 0]).abs().sum(dim=2).flatten(2).argmax(dim=-1)  # [B, V]
        moving = torch.stack((change // w, change % w), dim=-1)
        centre = torch.tensor([h // 2, w // 2], device=images.device).expand(b, v, 2)
        pixels = torch.stack((centre, moving), dim=2)  # [B, V, 2, 2]
        maps = designated_pixel_maps(pixels, h, w)
        net = pl_module.net
        was_training = net.training
        net.eval()
        cams = batch.get("camera_matrices") if getattr(net, "num_action_maps", 0) else None
        cams = cams[: self.num_sequences] if cams is not None else None
        out = net(images, actions, states, pixel_distributions=maps, keep_internals=False, camera_matrices=cams)
        net.train(was_training)
        context = net.context_frames
        predicted = torch.cat(
            (images[:, :context], out.images[:, context - 1 :].to(images.dtype)), dim=1
        )
        dists = torch.cat(
            (
                maps.unsqueeze(1).expand(-1, context, -1, -1, -1, -1),
                out.pixel_distributions[:, context - 1 :],
            ),
            dim=1,
        )
        return prediction_grid(images, predicted, dists)

    def log_video(self, trainer: Trainer, video: torch.Tensor) -> None:
        """Send ``video [T, 3, H, W]`` uint8 to every configured logger (and maybe a GIF file)."""
        step = trainer.global_step
        gif_path = None
        if self.save_gif or any(type(lg).__name__ == "WandbLogger" for lg in trainer.loggers):
            media = _media_dir(trainer)
            media.mkdir(parents=True, exist_ok=True)
            gif_path = media / f"predictions_step{step:07d}.gif"
            _write_gif(gif_path, video, self.fps)
            self.last_gif = gif_path
        send_video(trainer.loggers, self.tag, video, step, self.fps, gif_path)


def tensorboard_video_supported() -> bool:
    """Whether TensorBoard's ``add_video`` can encode: it imports ``moviepy.editor``, which
    moviepy 2 removed. With moviepy 2 installed it prints a warning and writes an event with no
    image in it, so testing only that moviepy is installed lost every video."""
    if importlib.util.find_spec("moviepy") is None:
        return False
    try:
        importlib.import_module("moviepy.editor")
    except Exception:  # noqa: BLE001 (any failure to import means add_video cannot encode)
        return False
    return True


def send_video(
    loggers: Any, tag: str, video: torch.Tensor, step: int, fps: int, gif_path: os.PathLike | None = None
) -> None:
    """Send ``video [T, 3, H, W]`` uint8 to each logger under ``tag`` at ``step``.

    TensorBoard: ``add_video`` where it works (:func:`tensorboard_video_supported`), else a
    film strip image (``<tag>_filmstrip``). Weights & Biases: the GIF at ``gif_path`` (required for it).
    Other loggers have no video support and get nothing.
    """
    for logger in loggers:
        name = type(logger).__name__
        if name == "TensorBoardLogger":
            writer = logger.experiment
            if tensorboard_video_supported():
                writer.add_video(tag, video.unsqueeze(0), global_step=step, fps=fps)
            else:  # add_video needs moviepy 1.x: log a film strip of the frames instead
                strip = torch.cat(list(video), dim=-1)
                writer.add_image(tag + "_filmstrip", strip, global_step=step, dataformats="CHW")
        elif name == "WandbLogger":
            if gif_path is None:
                raise ValueError(f"the W&B logger needs the video as a GIF file; none given for {tag!r}")
            logger.log_video(tag, videos=[str(gif_path)], step=step, format=["gif"])
        else:
            log.debug("logger %s has no video support; %s not logged", name, tag)


def read_gif(path: os.PathLike) -> torch.Tensor:
    """Frames of a GIF as ``[T, 3, H, W]`` uint8 (the inverse of ``_write_gif``)."""
    import imageio.v2 as imageio

    frames = [np.asarray(f)[..., :3] for f in imageio.mimread(path)]
    return torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).contiguous()


def _media_dir(trainer: Trainer) -> Path:
    """``<first logger's log_dir>/media`` (else ``<default_root_dir>/media``).

    Not ``trainer.log_dir``: that broadcasts from rank 0, and this runs on rank 0 only, so
    under DDP it would wait forever for the other ranks.
    """
    for logger in trainer.loggers:
        log_dir = getattr(logger, "log_dir", None)
        if log_dir:
            return Path(log_dir) / "media"
    return Path(trainer.default_root_dir) / "media"


def _write_gif(path: os.PathLike, video: torch.Tensor, fps: int) -> None:
    """Write ``video [T, 3, H, W]`` uint8 as a looping GIF at ``fps`` frames per second."""
    import imageio.v2 as imageio

    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    frames = [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in video]
    # imageio >= 2.28 (pillow plugin) takes a GIF's frame duration in milliseconds, not seconds
    imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
