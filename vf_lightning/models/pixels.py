"""Designated pixels <-> pixel distributions (paper §3: ``P_0`` and its advected ``P_t``).

Used by the planners (through :mod:`vf_lightning.planning.pixels`) and by the predictor's
object-track loss (:class:`vf_lightning.models.video_prediction.VideoPredictionModule`).
"""

from __future__ import annotations

import torch

__all__ = ["distribution_mean", "points_to_distributions"]


def points_to_distributions(points: torch.Tensor, height: int, width: int, sigma: float = 0.0) -> torch.Tensor:
    """Pixel distributions concentrated at sub-pixel ``(row, col)`` points.

    ``sigma = 0`` splats each point bilinearly onto its 4 neighbouring pixels (the expected
    position is then exactly the point); ``sigma > 0`` gives an isotropic Gaussian blob of that
    std in pixels. Points outside the image are clamped onto its border.

    Args:
        points: ``[..., 2]`` float ``(row, col)`` in pixels.
        height: ``Hh``.
        width: ``Ww``.
        sigma: blob std in pixels, ``>= 0``.

    Returns:
        ``[..., Hh, Ww]`` non-negative maps, each summing to 1.
    """
    if points.shape[-1] != 2:
        raise ValueError(f"points must be [..., 2] (row, col); got shape {tuple(points.shape)}")
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0; got {sigma}")
    pts = points.to(torch.float32)
    r = pts[..., 0].clamp(0, height - 1)
    c = pts[..., 1].clamp(0, width - 1)
    rows = torch.arange(height, dtype=torch.float32, device=pts.device)
    cols = torch.arange(width, dtype=torch.float32, device=pts.device)
    if sigma == 0:
        wr = (1 - (rows - r[..., None]).abs()).clamp_min(0)  # [..., Hh] tent = bilinear weights
        wc = (1 - (cols - c[..., None]).abs()).clamp_min(0)
    else:
        wr = torch.exp(-0.5 * ((rows - r[..., None]) / sigma) ** 2)
        wc = torch.exp(-0.5 * ((cols - c[..., None]) / sigma) ** 2)
    maps = wr[..., :, None] * wc[..., None, :]
    return maps / maps.sum((-2, -1), keepdim=True)


def distribution_mean(distributions: torch.Tensor) -> torch.Tensor:
    """Expected ``(row, col)`` of ``[..., Hh, Ww]`` maps (normalised first) -> ``[..., 2]``."""
    h, w = distributions.shape[-2:]
    total = distributions.sum((-2, -1)).clamp_min(1e-12)
    rows = torch.arange(h, dtype=distributions.dtype, device=distributions.device)
    cols = torch.arange(w, dtype=distributions.dtype, device=distributions.device)
    r = (distributions.sum(-1) * rows).sum(-1) / total
    c = (distributions.sum(-2) * cols).sum(-1) / total
    return torch.stack((r, c), -1)
