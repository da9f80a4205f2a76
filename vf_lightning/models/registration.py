"""Self-supervised image registration (Ebert, Finn et al. 2018, §4.2 "Registration-Based Cost").

The registration network ``R`` takes the current image ``I_t`` and a reference image ``I_r``
(the start image ``I_0`` or the goal image ``I_g``) and returns a flow field
``F_{r<-t} = R(I_t, I_r)`` on the reference image's pixel grid, such that warping the
current image by it reproduces the reference: ``warp(I_t, F_{r<-t}) ~= I_r`` (paper eq. 2,
the same bilinear warp the video predictor uses, :func:`vf_lightning.models.layers.warp`).
A designated pixel ``d_r`` marked in the reference is then found in the current image at
``d_r + F_{r<-t}(d_r)`` (paper eq. 3), where the flow vector is the median over a
``(2w+1)^2`` window around ``d_r`` to make it robust.

Training is self-supervised with the UnFlow losses (Meister et al. 2018): Charbonnier
photometric loss, census (ternary) loss, second-order smoothness and optional
forward-backward occlusion masking; see :class:`UnFlowLoss`. The Lightning side (pairs of
frames ``t`` and ``t + h`` with a curriculum on ``h``) is in
:mod:`vf_lightning.models.registration_module`.

Conventions: flows are ``[B, 2, H, W]`` pixel displacements, channel 0 = rows (y), channel
1 = cols (x); pixel coordinates are ``(row, col)`` floats with the origin at the top-left
pixel centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from vf_lightning.models.layers import warp

__all__ = [
    "Registration",
    "RegistrationNetwork",
    "UnFlowLoss",
    "census_loss",
    "charbonnier",
    "correlation",
    "displacement_grid",
    "displacement_inside",
    "forward_backward_occlusion",
    "locate",
    "photometric_errors",
    "registration_weights",
    "second_order_smoothness",
    "track",
]

_NORMS = ("instance", "batch", "none")
_HEADS = ("flow", "correlation")


def _check_images(name: str, images: torch.Tensor, ndim: int = 4) -> None:
    if images.dim() != ndim or not images.is_floating_point():
        raise ValueError(
            f"{name} must be a float tensor with {ndim} dims "
            f"({'[B, C, H, W]' if ndim == 4 else f'{ndim}-d'}), got dtype {images.dtype} "
            f"and shape {tuple(images.shape)}"
        )


def _check_flow(flow: torch.Tensor) -> None:
    if flow.dim() != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must be [B, 2, H, W], got shape {tuple(flow.shape)}")


# --------------------------------------------------------------------------------------------
# Network
# --------------------------------------------------------------------------------------------


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=True)
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    return nn.Identity()


class _ConvBlock(nn.Sequential):
    """conv (stride 1, same padding) -> norm -> leaky ReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, norm: str, slope: float):
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, stride=1, padding=kernel_size // 2),
            _norm(norm, out_channels),
            nn.LeakyReLU(slope),
        )


class RegistrationNetwork(nn.Module):
    """Fully convolutional registration network ``R`` (paper §4.2, "Training procedure").

    Input: the current and the reference image stacked along channels. Encoder: three
    ``conv + bilinear x0.5`` stages; decoder: three ``conv + bilinear x2`` stages; a final
    convolution gives a 2-channel flow at full resolution. All convolutions have stride 1;
    bilinear resampling instead of strided (de)convolutions avoids checkerboard artefacts,
    as the paper argues. Decoder stages may concatenate the encoder features of the same
    resolution (U-Net skips) to recover fine localisation. Any image size works (the
    resampling sizes are computed per input, no divisibility needed).

    Args:
        in_channels: channels per image (3 for RGB).
        down_channels: widths of the three encoder convolutions (orig 32, 64, 128).
        up_channels: widths of the three decoder convolutions (orig 64, 32, 16).
        kernel_size: kernel of the encoder/decoder convolutions (orig 3).
        flow_kernel_size: kernel of the final flow convolution (orig 5).
        norm: ``"instance"``, ``"batch"`` or ``"none"``: normalisation after each convolution.
        skip_connections: concatenate same-resolution encoder features in the decoder.
        leaky_relu_slope: negative slope of the leaky ReLUs.
        zero_init_flow: start from the identity registration (zero flow) by zeroing the
            last layer, which keeps early training stable (``head="flow"`` only).
        head: ``"flow"``: the paper's network. Both images are stacked on the input, and the
            final convolution regresses the 2-channel flow. ``"correlation"``: the same
            encoder-decoder runs on each image alone (shared weights) and its final
            convolution gives ``feature_channels`` features per pixel, each normalised to unit
            length and then average-pooled by ``correlation_stride`` into ``phi`` (pooled unit
            vectors: norm <= 1, exactly 1 only at stride 1 or where the pooled vectors agree).
            Every displacement ``d`` of the correlation grid with ``|d_y|, |d_x| <=
            max_displacement`` gets the logit ``scale * <phi_ref(x), phi_cur(x + d)>``, a dot
            product (the cosine only at stride 1). The flow is the expectation of ``d`` under
            their softmax. This makes registration a search over displacements.
            Trained with :class:`UnFlowLoss`'s ``match_weight`` term, it escapes the narrow
            basin of the photometric loss; see ``docs/DESIGN.md`` ("Models") and
            ``benchmarks/registration_results.md``.
        max_displacement: search radius of the correlation head in pixels: the largest
            motion it can register.
        feature_channels: feature width of the correlation head.
        initial_scale: starting inverse temperature of the correlation softmax (learned).
        correlation_stride: the correlation head compares features average-pooled by this
            factor, with candidates ``s`` pixels apart (``(2 ceil(R/s) + 1)^2`` of them). Its
            flow is upsampled bilinearly to full resolution; the soft-argmax gives sub-grid
            values. With stride 2 a step costs about a tenth of stride 1, where the measured
            accuracy of plain census block matching barely changes (benchmarks/registration_results.md).
    """

    def __init__(
        self,
        in_channels: int = 3,
        down_channels: Sequence[int] = (32, 64, 128),
        up_channels: Sequence[int] = (64, 32, 16),
        kernel_size: int = 3,
        flow_kernel_size: int = 5,
        norm: str = "instance",
        skip_connections: bool = True,
        leaky_relu_slope: float = 0.2,
        zero_init_flow: bool = True,
        head: str = "flow",
        max_displacement: int = 10,
        feature_channels: int = 16,
        initial_scale: float = 10.0,
        correlation_stride: int = 2,
    ) -> None:
        super().__init__()
        down_channels, up_channels = tuple(down_channels), tuple(up_channels)
        if len(down_channels) != 3 or len(up_channels) != 3 or min(down_channels + up_channels) < 1:
            raise ValueError(
                "down_channels and up_channels must each hold three positive widths (the paper's "
                f"three down- and three up-sampling stages), got {down_channels} and {up_channels}"
            )
        if in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {in_channels}")
        for name, k in (("kernel_size", kernel_size), ("flow_kernel_size", flow_kernel_size)):
            if k < 1 or k % 2 == 0:
                raise ValueError(f"{name} must be a positive odd integer, got {k}")
        if norm not in _NORMS:
            raise ValueError(f"norm must be one of {_NORMS}, got {norm!r}")
        if head not in _HEADS:
            raise ValueError(f"head must be one of {_HEADS}, got {head!r}")
        if max_displacement < 1 or feature_channels < 1 or not initial_scale > 0 or correlation_stride < 1:
            raise ValueError(
                "need max_displacement >= 1, feature_channels >= 1, initial_scale > 0 and "
                f"correlation_stride >= 1, got {max_displacement}, {feature_channels}, {initial_scale} "
                f"and {correlation_stride}"
            )
        #: the init args, stored in checkpoints to rebuild the network for planning.
        self.config = {
            "in_channels": in_channels,
            "down_channels": list(down_channels),
            "up_channels": list(up_channels),
            "kernel_size": kernel_size,
            "flow_kernel_size": flow_kernel_size,
            "norm": norm,
            "skip_connections": skip_connections,
            "leaky_relu_slope": leaky_relu_slope,
            "zero_init_flow": zero_init_flow,
            "head": head,
            "max_displacement": max_displacement,
            "feature_channels": feature_channels,
            "initial_scale": initial_scale,
            "correlation_stride": correlation_stride,
        }
        self.head = head
        self.max_displacement = max_displacement
        self.correlation_stride = correlation_stride
        self.in_channels = in_channels
        self.skip_connections = skip_connections
        self.down = nn.ModuleList()
        prev = 2 * in_channels if head == "flow" else in_channels
        for ch in down_channels:
            self.down.append(_ConvBlock(prev, ch, kernel_size, norm, leaky_relu_slope))
            prev = ch
        # Skips, from coarse to fine: encoder stage 3 (1/4), stage 2 (1/2), stage 1 (full).
        skips = tuple(reversed(down_channels)) if skip_connections else (0, 0, 0)
        self.up = nn.ModuleList()
        for i, ch in enumerate(up_channels):
            in_ch = prev + (skips[i - 1] if i > 0 else 0)
            self.up.append(_ConvBlock(in_ch, ch, kernel_size, norm, leaky_relu_slope))
            prev = ch
        out_channels = 2 if head == "flow" else feature_channels
        self.flow = nn.Conv2d(prev + skips[2], out_channels, flow_kernel_size, padding=flow_kernel_size // 2)
        if head == "flow" and zero_init_flow:
            nn.init.zeros_(self.flow.weight)
            nn.init.zeros_(self.flow.bias)
        if head == "correlation":
            self.log_scale = nn.Parameter(torch.tensor(math.log(initial_scale)))
            #: search radius in correlation-grid cells.
            self.search_radius = math.ceil(max_displacement / correlation_stride)
            #: ``[K, 2]`` the candidate displacements (rows, cols) in correlation-grid cells,
            #: row-major over ``(d_y, d_x)``.
            self.register_buffer("displacements", displacement_grid(self.search_radius), persistent=False)

    def forward(self, current: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Predict ``F_{reference <- current}``.

        Args:
            current: ``[B, C, H, W]`` float in [0, 1], the image the points are searched in.
            reference: ``[B, C, H, W]`` float in [0, 1], the image the points are marked in.

        Returns:
            ``[B, 2, H, W]`` flow on the reference grid (rows, cols) with
            ``warp(current, flow) ~= reference``.
        """
        if self.head == "correlation":
            return self.match(current, reference)[0]
        self._check_pair(current, reference)
        return self._encode_decode(torch.cat((current, reference), dim=1))

    def _check_pair(self, current: torch.Tensor, reference: torch.Tensor) -> None:
        _check_images("current", current)
        _check_images("reference", reference)
        if current.shape != reference.shape or current.shape[1] != self.in_channels:
            raise ValueError(
                f"current and reference must both be [B, {self.in_channels}, H, W]; got "
                f"{tuple(current.shape)} and {tuple(reference.shape)}"
            )

    def match(self, current: torch.Tensor, reference: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Correlation head: the flow and the distribution over displacements it averages.

        Args:
            current: ``[B, C, H, W]`` float in [0, 1], the image the points are searched in.
            reference: ``[B, C, H, W]`` float in [0, 1], the image the points are marked in.

        Returns:
            ``(flow, probs)``: ``[B, 2, H, W]`` ``F_{reference <- current}`` and
            ``[B, K, H/s, W/s]`` ``p(d_k | x)`` on the correlation grid (stride
            ``s = correlation_stride``, sizes rounded up) over :attr:`displacements` (in grid
            cells of ``s`` pixels), zero where ``x + d_k`` leaves the image.
        """
        self._check_pair(current, reference)
        b = current.shape[0]
        features = self.features(torch.cat((reference, current)))
        return self.match_features(features[:b], features[b:], current.shape[-2:])

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """Correlation head: features ``[B, F, H/s, W/s]`` of each image on its own.

        Each full-resolution feature vector is normalised to unit length *before* the average
        pooling by ``s = correlation_stride``, so the returned vectors are means of ``s x s``
        unit vectors: norm <= 1 (1 at stride 1), not unit length. Trained checkpoints depend on
        this order. :meth:`match` is ``match_features(features(reference), features(current))``;
        computing the features of a pair once serves both directions (training registers both
        ways).
        """
        if self.head != "correlation":
            raise ValueError(f"match() and features() need head='correlation', this network has head={self.head!r}")
        _check_images("images", images)
        return _downsample(F.normalize(self._encode_decode(images), dim=1), self.correlation_stride)

    def match_features(
        self, reference: torch.Tensor, current: torch.Tensor, size: Sequence[int]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`match` from :meth:`features` of both images; ``size`` is the full ``(H, W)``.

        The logits are ``exp(log_scale)`` times the dot products of the (pooled, norm <= 1)
        features, see :meth:`features`.
        """
        r = self.search_radius
        logits = correlation(reference, current, r) * self.log_scale.exp()
        inside = displacement_inside(*reference.shape[-2:], r, reference.device)
        probs = torch.softmax(logits.masked_fill(~inside, float("-inf")), dim=1)
        flow = torch.einsum("bkhw,kc->bchw", probs, self.displacements.to(probs.dtype))
        if self.correlation_stride > 1:
            flow = F.interpolate(flow * self.correlation_stride, size=tuple(size), mode="bilinear", align_corners=False)
        return flow, probs

    def _encode_decode(self, x: torch.Tensor) -> torch.Tensor:
        sizes, features = [], []
        for block in self.down:
            x = block(x)
            features.append(x)
            sizes.append(x.shape[-2:])
            half = (max(1, math.ceil(x.shape[-2] / 2)), max(1, math.ceil(x.shape[-1] / 2)))
            x = F.interpolate(x, size=half, mode="bilinear", align_corners=False)
        for i, block in enumerate(self.up):
            if i > 0 and self.skip_connections:
                x = torch.cat((x, features[3 - i]), dim=1)
            x = block(x)
            x = F.interpolate(x, size=sizes[2 - i], mode="bilinear", align_corners=False)
        if self.skip_connections:
            x = torch.cat((x, features[0]), dim=1)
        return self.flow(x)

    @torch.no_grad()
    def register(self, current: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Test-time registration ``F_{reference <- current} = R(current, reference)`` (eq. 1).

        Same as :meth:`forward` without gradients; call ``.eval()`` first if ``norm="batch"``.

        Args:
            current: ``[B, C, H, W]`` float in [0, 1].
            reference: ``[B, C, H, W]`` float in [0, 1].

        Returns:
            ``[B, 2, H, W]`` flow (rows, cols) on the reference grid.
        """
        return self(current, reference)


def displacement_grid(radius: int) -> torch.Tensor:
    """``[(2r+1)^2, 2]`` integer displacements ``(d_y, d_x)`` in ``[-r, r]^2``, row-major."""
    offsets = torch.arange(-radius, radius + 1, dtype=torch.float32)
    dy, dx = torch.meshgrid(offsets, offsets, indexing="ij")
    return torch.stack((dy.reshape(-1), dx.reshape(-1)), dim=-1)


def correlation(reference: torch.Tensor, current: torch.Tensor, radius: int) -> torch.Tensor:
    """Local correlation volume ``<reference(x), current(x + d)>`` for ``|d_y|, |d_x| <= radius``.

    Args:
        reference: ``[B, F, H, W]`` features on the reference grid.
        current: ``[B, F, H, W]`` features of the image searched in.
        radius: search radius ``r``.

    Returns:
        ``[B, (2r+1)^2, H, W]`` scores in the order of :func:`displacement_grid`; 0 where
        ``x + d`` lies outside the image (see :func:`displacement_inside`).
    """
    b, f, h, w = reference.shape
    k = 2 * radius + 1
    padded = F.pad(current, (radius, radius, radius, radius))
    rows = []
    for dy in range(k):
        windows = padded[:, :, dy : dy + h].unfold(3, k, 1)  # [B, F, H, W, k] over d_x
        rows.append((windows * reference.unsqueeze(-1)).sum(1))  # [B, H, W, k]
    return torch.stack(rows, dim=3).reshape(b, h, w, k * k).permute(0, 3, 1, 2)


def displacement_inside(height: int, width: int, radius: int, device: torch.device | None = None) -> torch.Tensor:
    """``[1, (2r+1)^2, H, W]`` bool: ``x + d`` lies inside the image, per :func:`displacement_grid` entry."""
    k = 2 * radius + 1
    inside = F.pad(torch.ones(1, 1, height, width, device=device), (radius,) * 4)
    return F.unfold(inside, k).view(1, k * k, height, width) > 0.5


# --------------------------------------------------------------------------------------------
# Test-time API: locate, photometric error, lambda weights
# --------------------------------------------------------------------------------------------


def _check_points(points: torch.Tensor, height: int, width: int) -> None:
    if points.dim() != 3 or points.shape[-1] != 2:
        raise ValueError(f"points must be [B, P, 2] (row, col), got shape {tuple(points.shape)}")
    if not torch.isfinite(points).all():
        raise ValueError(f"points must be finite, got {points.tolist()}")
    bad = (points[..., 0] < -0.5) | (points[..., 0] > height - 0.5)
    bad |= (points[..., 1] < -0.5) | (points[..., 1] > width - 0.5)
    if bad.any():
        raise ValueError(
            f"points must lie inside the {height}x{width} image (row in [-0.5, {height - 0.5}], "
            f"col in [-0.5, {width - 0.5}]); got out-of-image points {points[bad].tolist()}"
        )


def clamp_to_image(points: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """``(row, col)`` points ``[..., 2]`` moved onto the nearest pixel centre inside the image."""
    return torch.stack((points[..., 0].clamp(0, height - 1), points[..., 1].clamp(0, width - 1)), -1)


def locate(points: torch.Tensor, flow: torch.Tensor, window: int = 2) -> torch.Tensor:
    """Find reference points in the current image: ``d_t = d_r + median F_{r<-t}`` (eq. 3).

    The flow vector is the per-component median (rows and cols separately, as the paper
    does) over the ``(2 window + 1)^2`` pixels around the point's nearest pixel; window
    pixels outside the image are ignored.

    Args:
        points: ``[B, P, 2]`` (row, col) designated pixels in the reference image.
        flow: ``[B, 2, H, W]`` ``F_{reference <- current}`` from :meth:`RegistrationNetwork.register`.
        window: half width ``w`` of the median window (0 = the single nearest flow vector).

    Returns:
        ``[B, P, 2]`` (row, col) of the points in the current image.
    """
    _check_flow(flow)
    b, _, h, w = flow.shape
    _check_points(points, h, w)
    if points.shape[0] != b:
        raise ValueError(f"points batch {points.shape[0]} != flow batch {b}")
    if window < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    padded = F.pad(flow, (window, window, window, window), value=float("nan"))
    centre = points.round().long()
    centre[..., 0].clamp_(0, h - 1)
    centre[..., 1].clamp_(0, w - 1)
    offsets = torch.arange(-window, window + 1, device=flow.device)
    dr, dc = torch.meshgrid(offsets, offsets, indexing="ij")
    rows = centre[..., 0, None] + dr.reshape(-1) + window  # [B, P, K]
    cols = centre[..., 1, None] + dc.reshape(-1) + window
    batch = torch.arange(b, device=flow.device).view(b, 1, 1)
    vectors = padded[batch, :, rows, cols]  # [B, P, K, 2]
    median = vectors.nanmedian(dim=2).values
    return points + median.to(points.dtype)


def _sample_points(images: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Bilinear values ``[B, P, C]`` of ``images [B, C, H, W]`` at ``points [B, P, 2]``."""
    _, _, h, w = images.shape
    y = 2.0 * points[..., 0] / max(h - 1, 1) - 1.0
    x = 2.0 * points[..., 1] / max(w - 1, 1) - 1.0
    grid = torch.stack((x, y), dim=-1).unsqueeze(1).to(images.dtype)  # [B, 1, P, 2]
    values = F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return values[:, :, 0].transpose(1, 2)


def photometric_errors(
    reference: torch.Tensor, warped: torch.Tensor, points: torch.Tensor, window: int = 0
) -> torch.Tensor:
    """``||I_r(d_r) - Î_r(d_r)||_2`` at each designated pixel, the input of eq. 4.

    Args:
        reference: ``[B, C, H, W]`` the reference image ``I_r``.
        warped: ``[B, C, H, W]`` the current image warped onto it, ``Î_r = warp(I_t, F_{r<-t})``.
        points: ``[B, P, 2]`` (row, col) designated pixels ``d_r`` in the reference.
        window: if > 0, average the per-pixel error over the ``(2 window + 1)^2`` neighbours
            (clamped to the image) for a less noisy estimate; 0 is the paper's point error.

    Returns:
        ``[B, P]`` non-negative errors.
    """
    _check_images("reference", reference)
    if warped.shape != reference.shape:
        raise ValueError(f"warped {tuple(warped.shape)} must match reference {tuple(reference.shape)}")
    _, _, h, w = reference.shape
    _check_points(points, h, w)
    if window < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    offsets = torch.arange(-window, window + 1, device=points.device, dtype=points.dtype)
    dr, dc = torch.meshgrid(offsets, offsets, indexing="ij")
    shifted = points[:, :, None, :] + torch.stack((dr, dc), -1).reshape(1, 1, -1, 2)
    shifted = clamp_to_image(shifted, h, w).flatten(1, 2)
    diff = _sample_points(reference, shifted) - _sample_points(warped, shifted)
    err = diff.norm(dim=-1).view(points.shape[0], points.shape[1], -1)
    return err.mean(dim=-1)


def registration_weights(
    errors: torch.Tensor, dim: int | Sequence[int] = -1, eps: float = 1e-6
) -> torch.Tensor:
    """The paper's λ (eq. 4): inverse photometric errors normalised to sum to one.

    ``λ_i = e_i^{-1} / Σ_j e_j^{-1}``, where ``j`` runs over the entries of ``dim`` (start and
    goal image, views, and optionally designated pixels). A well-registered point (low
    error) gets a high weight.

    Args:
        errors: non-negative photometric errors of any shape, e.g. ``[B, R, V, P]`` for ``R``
            reference images (start, goal), ``V`` views and ``P`` designated pixels.
        dim: dimension(s) to normalise over.
        eps: floor on the errors so that a perfect match gets a finite (large) weight.

    Returns:
        Weights of ``errors``' shape, summing to 1 over ``dim``.
    """
    if eps <= 0:
        raise ValueError(f"eps must be > 0, got {eps}")
    if not torch.isfinite(errors).all() or (errors < 0).any():
        raise ValueError(f"errors must be finite and non-negative, got {errors.tolist()}")
    dims = (dim,) if isinstance(dim, int) else tuple(dim)
    inverse = errors.clamp_min(eps).reciprocal()
    return inverse / inverse.sum(dim=dims, keepdim=True)


@dataclass
class Registration:
    """Result of :func:`track`: where the designated pixels are now, and how much to trust it.

    Attributes:
        points: ``[B, R, V, P, 2]`` (row, col) of each reference's designated pixels located
            in the current image, ``d_hat_{r,t}`` (eq. 3).
        errors: ``[B, R, V, P]`` photometric error at each designated pixel.
        weights: ``[B, R, V, P]`` λ (eq. 4), summing to 1 over the normalised dims.
        flows: ``[B, R, V, 2, H, W]`` ``F_{r <- t}`` per reference and view.
        warped: ``[B, R, V, C, H, W]`` the current image warped onto each reference.
    """

    points: torch.Tensor
    errors: torch.Tensor
    weights: torch.Tensor
    flows: torch.Tensor
    warped: torch.Tensor


@torch.no_grad()
def track(
    network: RegistrationNetwork,
    current: torch.Tensor,
    references: torch.Tensor,
    reference_points: torch.Tensor,
    window: int = 2,
    error_window: int = 0,
    normalize_over_points: bool = False,
    eps: float = 1e-6,
) -> Registration:
    """Register the current image to every reference (start, goal) in every view.

    This is the whole test-time procedure of §4.2: flows ``F_{r<-t} = R(I_t, I_r)``, points
    ``d_r + median F``, photometric errors and λ weights normalised over references and views
    (and over designated pixels if ``normalize_over_points``).

    Args:
        network: a trained :class:`RegistrationNetwork`.
        current: ``[B, V, C, H, W]`` float in [0, 1], the current images ``I_t`` per view.
        references: ``[B, R, V, C, H, W]`` float in [0, 1], e.g. ``R = 2`` for ``(I_0, I_g)``.
        reference_points: ``[B, R, V, P, 2]`` (row, col) designated pixels marked in each
            reference image (``d_0`` and ``d_g``).
        window: half width of the flow median window (see :func:`locate`).
        error_window: half width of the photometric error window (see :func:`photometric_errors`).
        normalize_over_points: also normalise λ over the ``P`` designated pixels.
        eps: error floor of :func:`registration_weights`.

    Returns:
        A :class:`Registration`.
    """
    _check_images("current", current, ndim=5)
    _check_images("references", references, ndim=6)
    b, v, c, h, w = current.shape
    if references.shape[0] != b or references.shape[2:] != current.shape[1:]:
        raise ValueError(
            f"references must be [B, R, V, C, H, W] = [{b}, R, {v}, {c}, {h}, {w}], "
            f"got {tuple(references.shape)}"
        )
    r = references.shape[1]
    if reference_points.dim() != 5 or reference_points.shape[:3] != (b, r, v) or reference_points.shape[-1] != 2:
        raise ValueError(
            f"reference_points must be [B, R, V, P, 2] = [{b}, {r}, {v}, P, 2], got "
            f"{tuple(reference_points.shape)}"
        )
    p = reference_points.shape[3]
    cur = current.unsqueeze(1).expand(b, r, v, c, h, w).reshape(-1, c, h, w)
    ref = references.reshape(-1, c, h, w)
    pts = reference_points.reshape(-1, p, 2)
    flows = network.register(cur, ref)
    warped = warp(cur, flows)
    located = locate(pts, flows, window)
    errors = photometric_errors(ref, warped, pts, error_window).view(b, r, v, p)
    dims = (1, 2, 3) if normalize_over_points else (1, 2)
    return Registration(
        points=located.view(b, r, v, p, 2),
        errors=errors,
        weights=registration_weights(errors, dims, eps),
        flows=flows.view(b, r, v, 2, h, w),
        warped=warped.view(b, r, v, c, h, w),
    )


# --------------------------------------------------------------------------------------------
# UnFlow losses
# --------------------------------------------------------------------------------------------


def charbonnier(x: torch.Tensor, alpha: float = 0.45, epsilon: float = 1e-3) -> torch.Tensor:
    """Generalised Charbonnier penalty ``(x^2 + epsilon^2)^alpha``, element-wise (UnFlow)."""
    return (x * x + epsilon * epsilon).pow(alpha)


def _masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return values.mean()
    mask = mask.expand_as(values)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


def _census_transform(images: torch.Tensor, radius: int) -> torch.Tensor:
    """Soft census descriptor ``[B, (2r+1)^2, H, W]`` of the grey-scale image (0..255 scale)."""
    if images.shape[1] == 3:
        luma = images.new_tensor([0.2989, 0.5870, 0.1140]).view(1, 3, 1, 1)
        grey = (images * luma).sum(1, keepdim=True) * 255.0
    else:
        grey = images.mean(1, keepdim=True) * 255.0
    k = 2 * radius + 1
    b, _, h, w = grey.shape
    patches = F.unfold(grey, k, padding=radius).view(b, k * k, h, w)
    diff = patches - grey
    return diff * torch.rsqrt(0.81 + diff * diff)


def _soft_hamming(t1: torch.Tensor, t2: torch.Tensor, dim: int) -> torch.Tensor:
    """UnFlow's soft Hamming distance of census descriptors along ``dim`` (kept)."""
    sq = (t1 - t2).pow(2)
    return (sq / (0.1 + sq)).sum(dim, keepdim=True)


def census_loss(
    image: torch.Tensor,
    warped: torch.Tensor,
    mask: torch.Tensor | None = None,
    radius: int = 3,
    alpha: float = 0.45,
    epsilon: float = 1e-3,
) -> torch.Tensor:
    """Census (ternary) loss of UnFlow: a soft Hamming distance between census transforms.

    Robust to brightness changes, and it sees a (2 radius + 1)^2 neighbourhood, so it gives
    gradients where a per-pixel photometric loss is flat (uniform regions near edges).

    Args:
        image: ``[B, C, H, W]`` target image in [0, 1].
        warped: ``[B, C, H, W]`` the other image warped onto it.
        mask: ``[B, 1, H, W]`` optional validity (non-occluded) mask.
        radius: census window half width (UnFlow: 3, a 7x7 window).
        alpha, epsilon: Charbonnier parameters applied to the distance.

    Returns:
        Scalar loss.
    """
    distance = _soft_hamming(_census_transform(image, radius), _census_transform(warped, radius), dim=1)
    border = torch.zeros_like(distance)
    border[..., radius : distance.shape[-2] - radius, radius : distance.shape[-1] - radius] = 1.0
    mask = border if mask is None else mask * border
    return _masked_mean(charbonnier(distance, alpha, epsilon), mask)


_SECOND_ORDER_KERNELS = torch.tensor(
    [
        [[0, 0, 0], [1, -2, 1], [0, 0, 0]],  # x (along columns)
        [[0, 1, 0], [0, -2, 0], [0, 1, 0]],  # y (along rows)
        [[1, 0, 0], [0, -2, 0], [0, 0, 1]],  # main diagonal
        [[0, 0, 1], [0, -2, 0], [1, 0, 0]],  # anti-diagonal
    ],
    dtype=torch.float32,
).unsqueeze(1)


def second_order_smoothness(flow: torch.Tensor, alpha: float = 0.45, epsilon: float = 1e-3) -> torch.Tensor:
    """Charbonnier of the flow's second differences in x, y and both diagonals (UnFlow).

    Piecewise-affine flows (translations, rotations, zooms) cost nothing, unlike a
    first-order penalty.

    Args:
        flow: ``[B, 2, H, W]``.

    Returns:
        Scalar loss.
    """
    _check_flow(flow)
    b, _, h, w = flow.shape
    if h < 3 or w < 3:
        raise ValueError(f"second-order smoothness needs H, W >= 3, got {h}x{w}")
    kernels = _SECOND_ORDER_KERNELS.to(flow)
    deltas = F.conv2d(flow.reshape(b * 2, 1, h, w), kernels)
    return charbonnier(deltas, alpha, epsilon).mean()


def forward_backward_occlusion(
    flow_fw: torch.Tensor, flow_bw: torch.Tensor, alpha1: float = 0.01, alpha2: float = 0.5
) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward-backward consistency check (UnFlow / Sundaram et al.).

    ``flow_fw = F_{a<-b}`` lives on image ``a``'s grid, ``flow_bw = F_{b<-a}`` on ``b``'s. A
    pixel ``p`` of ``a`` maps to ``p + flow_fw(p)`` in ``b``, whose backward flow should bring
    it back: ``flow_fw(p) + flow_bw(p + flow_fw(p)) ~= 0``. Pixels where the squared mismatch
    exceeds ``alpha1 (|flow_fw|^2 + |flow_bw_warped|^2) + alpha2`` are marked occluded.

    Args:
        flow_fw: ``[B, 2, H, W]``.
        flow_bw: ``[B, 2, H, W]``.
        alpha1, alpha2: relative and absolute tolerances (UnFlow: 0.01, 0.5).

    Returns:
        ``(occluded, mismatch)``: ``[B, 1, H, W]`` float 0/1 occlusion mask of image ``a``
        (no gradient) and ``[B, 2, H, W]`` the mismatch ``flow_fw + flow_bw_warped``.
    """
    _check_flow(flow_fw)
    _check_flow(flow_bw)
    flow_bw_warped = warp(flow_bw, flow_fw)
    mismatch = flow_fw + flow_bw_warped
    sq = mismatch.pow(2).sum(1, keepdim=True)
    bound = alpha1 * (flow_fw.pow(2).sum(1, keepdim=True) + flow_bw_warped.pow(2).sum(1, keepdim=True)) + alpha2
    return (sq > bound).float().detach(), mismatch


def _in_bounds(flow: torch.Tensor) -> torch.Tensor:
    """``[B, 1, H, W]`` 1 where ``p + flow(p)`` samples inside the image."""
    _, _, h, w = flow.shape
    rows = torch.arange(h, device=flow.device, dtype=flow.dtype).view(1, h, 1) + flow[:, 0]
    cols = torch.arange(w, device=flow.device, dtype=flow.dtype).view(1, 1, w) + flow[:, 1]
    inside = (rows >= 0) & (rows <= h - 1) & (cols >= 0) & (cols <= w - 1)
    return inside.unsqueeze(1).float().detach()


def _downsample(images: torch.Tensor, factor: int) -> torch.Tensor:
    return images if factor == 1 else F.avg_pool2d(images, factor, ceil_mode=True)


def _times(mask: torch.Tensor | None, weights: torch.Tensor | None) -> torch.Tensor | None:
    """A validity mask times data-term weights, either of which may be absent."""
    if mask is None or weights is None:
        return weights if mask is None else mask
    return mask * weights


class UnFlowLoss(nn.Module):
    """Bidirectional UnFlow loss for a pair of images and the two predicted flows.

    For images ``a`` (frame ``t``) and ``b`` (frame ``t + h``) and flows ``flow_ab = F_{a<-b}``,
    ``flow_ba = F_{b<-a}``, the warped images are ``â = warp(b, flow_ab)`` and
    ``b̂ = warp(a, flow_ba)`` (paper eq. 5). The loss adds, for both directions,
    ``photometric_weight * Charbonnier(a - â) + census_weight * census(a, â)`` on valid
    pixels, ``smoothness_weight * second_order_smoothness(flow)`` and, with
    ``occlusion_masking``, ``fb_weight`` times a forward-backward consistency term; the data
    terms then ignore occluded pixels. With several ``scales`` the data and smoothness
    terms are also computed on average-pooled images and flows (scaled to that resolution),
    which widens the basin for large displacements.

    Args:
        photometric_weight: weight of the Charbonnier photometric term.
        census_weight: weight of the census (ternary) term.
        smoothness_weight: weight of the second-order smoothness term.
        alpha: Charbonnier exponent (UnFlow 0.45).
        epsilon: Charbonnier epsilon (UnFlow 1e-3).
        census_radius: census window half width (UnFlow 3).
        occlusion_masking: mask occluded pixels by the forward-backward check.
        occlusion_alpha1: relative tolerance of the check (UnFlow 0.01).
        occlusion_alpha2: absolute tolerance in px^2 (UnFlow 0.5).
        fb_weight: weight of the forward-backward consistency term (used with masking). The
            occluded fraction is reported but, as in UnFlow, the hard mask carries no gradient.
        mask_out_of_bounds: drop pixels whose flow samples outside the image from the data terms.
        scales: per-level weights of a pyramid (level ``k`` pools by ``2^k``); ``[1.0]`` is
            full resolution only.
        change_weight: extra weight of the data terms on pixels where the two images differ
            (self-supervised: no labels, only ``|a - b|``). ``0`` is UnFlow's uniform weighting.
            With a static, textureless background the moving gripper and objects are a few
            percent of the pixels; ``w`` gives them ``1 + w`` times the weight of the rest.
        change_threshold: per-pixel max over channels of ``|a - b|`` (images in [0, 1]) above
            which a pixel counts as changed.
        change_radius: the changed mask is dilated by this many pixels (a ``2r+1`` max pool),
            so it covers an object's old and new place and their surroundings.
        match_weight: weight of the matching term, for networks with
            ``head="correlation"``. It is the expected data cost under the predicted
            distribution over displacements, ``E_{d ~ p(.|x)}[cost(x, d)]``. Here
            ``cost(x, d)`` is ``photometric_weight`` times the Charbonnier and
            ``census_weight`` times the census distance between ``target(x)`` and
            ``source(x + d)``, which are the two data terms above at one integer displacement.
            Every candidate displacement gets a gradient, not only the neighbours of the
            current flow, so objects that moved farther than their own width are found.
            ``0`` turns it off.
        match_pixels: pixels per image pair on which the matching term is evaluated. They are
            drawn in proportion to the change weights (uniformly if ``change_weight`` is 0), so
            the plain mean over them estimates the weighted mean. ``0`` (or at least the pixels
            of the correlation grid) evaluates all pixels and takes the weighted mean exactly.
        warp_weight: factor on UnFlow's data terms, the photometric and census terms of the
            image warped by the flow. ``1`` is UnFlow. With a correlation head and the matching
            term, ``0`` trains on the matching term and smoothness alone.
    """

    def __init__(
        self,
        photometric_weight: float = 1.0,
        census_weight: float = 1.0,
        smoothness_weight: float = 1.0,
        alpha: float = 0.45,
        epsilon: float = 1e-3,
        census_radius: int = 3,
        occlusion_masking: bool = False,
        occlusion_alpha1: float = 0.01,
        occlusion_alpha2: float = 0.5,
        fb_weight: float = 0.2,
        mask_out_of_bounds: bool = True,
        scales: Sequence[float] = (1.0,),
        change_weight: float = 0.0,
        change_threshold: float = 0.05,
        change_radius: int = 2,
        match_weight: float = 0.0,
        match_pixels: int = 256,
        warp_weight: float = 1.0,
    ) -> None:
        super().__init__()
        weights = {
            "match_weight": match_weight,
            "warp_weight": warp_weight,
            "photometric_weight": photometric_weight,
            "census_weight": census_weight,
            "smoothness_weight": smoothness_weight,
            "fb_weight": fb_weight,
            "change_weight": change_weight,
        }
        for name, value in weights.items():
            if value < 0 or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite non-negative number, got {value}")
        if photometric_weight == 0 and census_weight == 0:
            raise ValueError("at least one of photometric_weight and census_weight must be > 0")
        if match_pixels < 0:
            raise ValueError(f"match_pixels must be >= 0 (0 = every pixel), got {match_pixels}")
        if not 0 < alpha <= 1 or epsilon <= 0:
            raise ValueError(f"need 0 < alpha <= 1 and epsilon > 0, got alpha={alpha}, epsilon={epsilon}")
        if census_radius < 1:
            raise ValueError(f"census_radius must be >= 1, got {census_radius}")
        scales = tuple(float(s) for s in scales)
        if not scales or any(s < 0 for s in scales) or sum(scales) == 0:
            raise ValueError(f"scales must be non-empty, non-negative and not all zero, got {scales}")
        self.photometric_weight = photometric_weight
        self.census_weight = census_weight
        self.smoothness_weight = smoothness_weight
        self.alpha = alpha
        self.epsilon = epsilon
        self.census_radius = census_radius
        self.occlusion_masking = occlusion_masking
        self.occlusion_alpha1 = occlusion_alpha1
        self.occlusion_alpha2 = occlusion_alpha2
        self.fb_weight = fb_weight
        if not 0 < change_threshold < 1:
            raise ValueError(f"change_threshold must be in (0, 1) (images in [0, 1]), got {change_threshold}")
        if change_radius < 0:
            raise ValueError(f"change_radius must be >= 0, got {change_radius}")
        self.mask_out_of_bounds = mask_out_of_bounds
        self.scales = scales
        self.change_weight = change_weight
        self.change_threshold = change_threshold
        self.change_radius = change_radius
        self.match_weight = match_weight
        self.match_pixels = match_pixels
        self.warp_weight = warp_weight
        #: the init args, stored in RegistrationModule checkpoints to rebuild the loss.
        self.config = {
            "photometric_weight": photometric_weight,
            "census_weight": census_weight,
            "smoothness_weight": smoothness_weight,
            "alpha": alpha,
            "epsilon": epsilon,
            "census_radius": census_radius,
            "occlusion_masking": occlusion_masking,
            "occlusion_alpha1": occlusion_alpha1,
            "occlusion_alpha2": occlusion_alpha2,
            "fb_weight": fb_weight,
            "mask_out_of_bounds": mask_out_of_bounds,
            "scales": list(scales),
            "change_weight": change_weight,
            "change_threshold": change_threshold,
            "change_radius": change_radius,
            "match_weight": match_weight,
            "match_pixels": match_pixels,
            "warp_weight": warp_weight,
        }

    def change_weights(self, image_a: torch.Tensor, image_b: torch.Tensor) -> torch.Tensor | None:
        """``[B, 1, H, W]`` data-term weights ``1 + change_weight * changed`` (``None`` if uniform)."""
        if self.change_weight == 0:
            return None
        changed = ((image_a - image_b).abs().amax(1, keepdim=True) > self.change_threshold).float()
        if self.change_radius > 0:
            k = 2 * self.change_radius + 1
            changed = F.max_pool2d(changed, k, stride=1, padding=self.change_radius)
        return (1.0 + self.change_weight * changed).detach()

    def _descriptors(self, images: torch.Tensor) -> torch.Tensor:
        """Per-pixel values the data terms compare: the image and its census transform."""
        parts = []
        if self.photometric_weight > 0:
            parts.append(images)
        if self.census_weight > 0:
            parts.append(_census_transform(images, self.census_radius))
        return torch.cat(parts, dim=1)

    def _pixel_cost(self, target: torch.Tensor, source: torch.Tensor, channels: int) -> torch.Tensor:
        """Data cost per pixel and candidate from descriptors ``[..., D]`` (D = image + census)."""
        cost = target.new_zeros(())
        if self.photometric_weight > 0:
            photo = charbonnier(target[..., :channels] - source[..., :channels], self.alpha, self.epsilon)
            cost = cost + self.photometric_weight * photo.mean(-1)
            target, source = target[..., channels:], source[..., channels:]
        if self.census_weight > 0:
            distance = _soft_hamming(target, source, dim=-1).squeeze(-1)
            cost = cost + self.census_weight * charbonnier(distance, self.alpha, self.epsilon)
        return cost

    def match_cost(
        self,
        target: torch.Tensor,
        source: torch.Tensor,
        probs: torch.Tensor,
        displacements: torch.Tensor,
        weights: torch.Tensor | None = None,
        stride: int = 1,
    ) -> torch.Tensor:
        """Expected data cost ``E_{d ~ p(.|x)}[cost(x, d)]`` (the ``match_weight`` term).

        Args:
            target: ``[B, C, H, W]`` the image the distribution lives on (``a`` for ``flow_ab``).
            source: ``[B, C, H, W]`` the image the displacements point into.
            probs: ``[B, K, H, W]`` ``p(d_k | x)``, summing to 1 over ``K``.
            displacements: ``[K, 2]`` integer ``(d_y, d_x)`` of the candidates.
            weights: ``[B, 1, H, W]`` optional pixel weights (the change weights).
            stride: the grid of ``probs``: images and weights are average-pooled by it and
                displacements count in its cells (:attr:`RegistrationNetwork.correlation_stride`).

        Returns:
            Scalar: the expected cost's mean over pixels weighted by ``weights`` (uniform if
            ``None``), per image and then over the batch. With ``match_pixels`` below the
            pixels of the grid, the plain mean over pixels drawn in proportion to the weights
            estimates it; otherwise every pixel enters with its weight.
        """
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        target, source = _downsample(target, stride), _downsample(source, stride)
        weights = None if weights is None else _downsample(weights, stride)
        b, c, h, w = target.shape
        k = displacements.shape[0]
        if probs.shape != (b, k, h, w) or displacements.shape != (k, 2):
            raise ValueError(
                f"probs must be [B, K, H, W] = [{b}, K, {h}, {w}] with displacements [K, 2]; got "
                f"{tuple(probs.shape)} and {tuple(displacements.shape)}"
            )
        n = h * w if self.match_pixels == 0 or self.match_pixels >= h * w else self.match_pixels
        with torch.no_grad():
            if n == h * w:
                pixels = torch.arange(h * w, device=target.device).expand(b, -1)
            else:
                density = torch.ones(b, h * w, device=target.device) if weights is None else weights.flatten(1)
                pixels = torch.multinomial(density, n, replacement=True)  # [B, n]
            radius = int(displacements.abs().max().item())
            d = displacements.long()
            rows = torch.div(pixels, w, rounding_mode="floor")[..., None] + d[:, 0]  # [B, n, K]
            cols = (pixels % w)[..., None] + d[:, 1]
            padded_w = w + 2 * radius
            source_index = (rows + radius) * padded_w + cols + radius
            tgt = self._descriptors(target).flatten(2)  # [B, D, HW]
            src = F.pad(self._descriptors(source), (radius,) * 4).flatten(2)  # [B, D, (H+2r)(W+2r)]
            dims = tgt.shape[1]
            tgt = tgt.gather(2, pixels[:, None].expand(-1, dims, -1)).transpose(1, 2)  # [B, n, D]
            src = src.gather(2, source_index.view(b, 1, -1).expand(-1, dims, -1))
            src = src.view(b, dims, n, k).permute(0, 2, 3, 1)  # [B, n, K, D]
            cost = self._pixel_cost(tgt[:, :, None], src, c)  # [B, n, K]
        p = probs.flatten(2).gather(2, pixels[:, None].expand(-1, k, -1)).transpose(1, 2)  # [B, n, K]
        expected = (p * cost).sum(-1)  # [B, n]
        if n == h * w and weights is not None:  # every pixel (in order): the weighted mean itself
            pixel_weights = weights.flatten(1)  # [B, HW], >= 1
            return ((expected * pixel_weights).sum(1) / pixel_weights.sum(1)).mean()
        return expected.mean()

    def _direction(
        self, target: torch.Tensor, source: torch.Tensor, flow: torch.Tensor, mask: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Photometric, census and smoothness terms for ``target ~= warp(source, flow)``."""
        warped = warp(source, flow)
        if self.mask_out_of_bounds:
            inside = _in_bounds(flow)
            mask = inside if mask is None else mask * inside
        zero = target.new_zeros(())
        photo = (
            _masked_mean(charbonnier(target - warped, self.alpha, self.epsilon), mask)
            if self.photometric_weight > 0 and self.warp_weight > 0
            else zero
        )
        census = (
            census_loss(target, warped, mask, self.census_radius, self.alpha, self.epsilon)
            if self.census_weight > 0 and self.warp_weight > 0
            else zero
        )
        smooth = (
            second_order_smoothness(flow, self.alpha, self.epsilon)
            if self.smoothness_weight > 0 and min(flow.shape[-2:]) >= 3
            else zero
        )
        return photo, census, smooth

    def forward(
        self,
        image_a: torch.Tensor,
        image_b: torch.Tensor,
        flow_ab: torch.Tensor,
        flow_ba: torch.Tensor,
        probs_ab: torch.Tensor | None = None,
        probs_ba: torch.Tensor | None = None,
        displacements: torch.Tensor | None = None,
        stride: int = 1,
    ) -> dict[str, torch.Tensor]:
        """Compute the loss terms.

        Args:
            image_a: ``[B, C, H, W]`` frame ``t``, float in [0, 1].
            image_b: ``[B, C, H, W]`` frame ``t + h``.
            flow_ab: ``[B, 2, H, W]`` ``F_{a<-b} = R(b, a)`` (warps ``b`` onto ``a``).
            flow_ba: ``[B, 2, H, W]`` ``F_{b<-a} = R(a, b)``.
            probs_ab, probs_ba: ``[B, K, H, W]`` the correlation head's distributions behind
                the two flows; needed when ``match_weight > 0``.
            displacements: ``[K, 2]`` their candidate displacements.
            stride: the grid of the distributions (see :meth:`match_cost`).

        Returns:
            Dict with ``loss`` (the weighted total) and the unweighted terms ``photometric``,
            ``census``, ``smoothness``, ``match``, ``fb`` and ``occluded`` (occluded pixel
            fraction).
        """
        _check_images("image_a", image_a)
        if image_b.shape != image_a.shape:
            raise ValueError(f"image_b {tuple(image_b.shape)} must match image_a {tuple(image_a.shape)}")
        _check_flow(flow_ab)
        _check_flow(flow_ba)
        if flow_ab.shape[-2:] != image_a.shape[-2:] or flow_ba.shape != flow_ab.shape:
            raise ValueError(
                f"flows {tuple(flow_ab.shape)}, {tuple(flow_ba.shape)} must be [B, 2, H, W] of "
                f"images {tuple(image_a.shape)}"
            )
        zero = image_a.new_zeros(())
        fb = occluded = zero
        mask_a = mask_b = None
        if self.occlusion_masking:
            occ_a, mismatch_a = forward_backward_occlusion(
                flow_ab, flow_ba, self.occlusion_alpha1, self.occlusion_alpha2
            )
            occ_b, mismatch_b = forward_backward_occlusion(
                flow_ba, flow_ab, self.occlusion_alpha1, self.occlusion_alpha2
            )
            mask_a, mask_b = 1.0 - occ_a, 1.0 - occ_b
            fb = 0.5 * (
                _masked_mean(charbonnier(mismatch_a, self.alpha, self.epsilon), mask_a)
                + _masked_mean(charbonnier(mismatch_b, self.alpha, self.epsilon), mask_b)
            )
            occluded = 0.5 * (occ_a.mean() + occ_b.mean())
        weights = self.change_weights(image_a, image_b)
        photo = census = smooth = zero
        total_scale = sum(self.scales)
        for level, scale in enumerate(self.scales):
            if scale == 0:
                continue
            factor = 2**level
            a, b = _downsample(image_a, factor), _downsample(image_b, factor)
            fab, fba = _downsample(flow_ab, factor) / factor, _downsample(flow_ba, factor) / factor
            ma = None if mask_a is None else (_downsample(mask_a, factor) > 0.5).float()
            mb = None if mask_b is None else (_downsample(mask_b, factor) > 0.5).float()
            wt = None if weights is None else _downsample(weights, factor)
            ma, mb = _times(ma, wt), _times(mb, wt)
            p1, c1, s1 = self._direction(a, b, fab, ma)
            p2, c2, s2 = self._direction(b, a, fba, mb)
            w = scale / total_scale
            photo = photo + w * 0.5 * (p1 + p2)
            census = census + w * 0.5 * (c1 + c2)
            smooth = smooth + w * 0.5 * (s1 + s2)
        loss = (
            self.warp_weight * (self.photometric_weight * photo + self.census_weight * census)
            + self.smoothness_weight * smooth
        )
        if self.occlusion_masking:
            loss = loss + self.fb_weight * fb
        match = zero
        if self.match_weight > 0:
            if probs_ab is None or probs_ba is None or displacements is None:
                raise ValueError(
                    f"match_weight={self.match_weight} needs probs_ab, probs_ba and displacements from "
                    "a network with head='correlation' (set match_weight 0 for head='flow')"
                )
            match = 0.5 * (
                self.match_cost(image_a, image_b, probs_ab, displacements, weights, stride)
                + self.match_cost(image_b, image_a, probs_ba, displacements, weights, stride)
            )
            loss = loss + self.match_weight * match
        return {
            "loss": loss,
            "photometric": photo,
            "census": census,
            "smoothness": smooth,
            "match": match,
            "fb": fb,
            "occluded": occluded,
        }
