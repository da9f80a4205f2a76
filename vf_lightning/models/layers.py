"""Building blocks shared by the video predictor and the registration network."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["flow_to_grid", "warp"]


def flow_to_grid(flow: torch.Tensor) -> torch.Tensor:
    """Sampling grid for :func:`torch.nn.functional.grid_sample` from a pixel flow.

    Args:
        flow: ``[B, 2, H, W]`` displacement in pixels, channel 0 = rows (y), 1 = cols (x).
            The output pixel ``(r, c)`` samples the input at ``(r + flow_y, c + flow_x)``.

    Returns:
        ``[B, H, W, 2]`` grid in normalised ``(x, y)`` coordinates (align_corners=True).
    """
    b, _, h, w = flow.shape
    rows = torch.arange(h, device=flow.device, dtype=flow.dtype).view(1, h, 1)
    cols = torch.arange(w, device=flow.device, dtype=flow.dtype).view(1, 1, w)
    y = rows + flow[:, 0]
    x = cols + flow[:, 1]
    x = 2.0 * x / max(w - 1, 1) - 1.0
    y = 2.0 * y / max(h - 1, 1) - 1.0
    return torch.stack((x, y), dim=-1)


def warp(image: torch.Tensor, flow: torch.Tensor, padding_mode: str = "border") -> torch.Tensor:
    """Backward-warp ``image`` by ``flow`` with bilinear sampling.

    Args:
        image: ``[B, C, H, W]``.
        flow: ``[B, 2, H, W]`` pixel displacements (rows, cols); see :func:`flow_to_grid`.
        padding_mode: ``grid_sample`` padding for samples outside the image.

    Returns:
        ``[B, C, H, W]`` where ``out[:, :, r, c] = image[:, :, r + flow_y, c + flow_x]``.
    """
    if image.shape[0] != flow.shape[0] or image.shape[-2:] != flow.shape[-2:] or flow.shape[1] != 2:
        raise ValueError(
            f"warp expects image [B, C, H, W] and flow [B, 2, H, W] of one size; got "
            f"image {tuple(image.shape)} and flow {tuple(flow.shape)}"
        )
    grid = flow_to_grid(flow)
    return F.grid_sample(image, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True)
