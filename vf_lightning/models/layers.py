"""Building blocks shared by the video predictor and the registration network."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "ConvLSTMCell",
    "ConvNormReLU",
    "Downsample",
    "Upsample",
    "flow_to_grid",
    "tile_concat",
    "warp",
]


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


def tile_concat(features: torch.Tensor, vector: torch.Tensor | None) -> torch.Tensor:
    """Tile a per-sample vector over space and concatenate it to feature maps.

    This is how actions (and optionally states) reach every conv and LSTM input.

    Args:
        features: ``[B, C, H, W]``.
        vector: ``[B, D]`` or ``None`` (returns ``features`` unchanged).

    Returns:
        ``[B, C + D, H, W]``.
    """
    if vector is None or vector.shape[-1] == 0:
        return features
    if vector.dim() != 2 or vector.shape[0] != features.shape[0]:
        raise ValueError(
            f"tile_concat expects vector [B, D] with B = {features.shape[0]}; got {tuple(vector.shape)}"
        )
    b, _, h, w = features.shape
    tiled = vector[:, :, None, None].to(features.dtype).expand(b, vector.shape[1], h, w)
    return torch.cat((features, tiled), dim=1)


class FiLM(nn.Module):
    """Per-channel scale and shift from a conditioning vector, applied after a normalisation.

    ``x * (1 + gamma(cond)) + beta(cond)`` with one linear layer giving ``gamma, beta``,
    initialised to zero so a fresh layer is the identity. Instance normalisation removes every
    per-channel constant, and an action tiled over space and concatenated to a conv input is
    such a constant except at the zero-padded border: at 48x48 the norm shrinks the action's
    effect on the interior features about 20x (``tests/test_models_sna.py``). After a norm,
    FiLM is a direct path by which the action reaches the features.

    Args:
        cond_dim: size ``D`` of the conditioning vector.
        channels: channels ``C`` of the modulated features.
    """

    def __init__(self, cond_dim: int, channels: int) -> None:
        super().__init__()
        self.linear = nn.Linear(cond_dim, 2 * channels)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        """``x: [B, C, H, W]``, ``cond: [B, D]`` -> ``[B, C, H, W]``."""
        if cond is None:
            raise ValueError("this layer has FiLM (film_dim > 0): pass cond [B, film_dim]")
        if cond.dim() != 2 or cond.shape[0] != x.shape[0]:
            raise ValueError(
                f"FiLM expects cond [B, D] with B = {x.shape[0]}; got {tuple(cond.shape)}"
            )
        gamma, beta = self.linear(cond).to(x.dtype)[:, :, None, None].chunk(2, dim=1)
        return x * (1 + gamma) + beta


class ConvNormReLU(nn.Module):
    """Stride-1 convolution, instance normalisation (affine) and ReLU (SAVP conv block).

    The conv has no bias: instance normalisation removes any per-channel constant.

    Args:
        in_channels: input channels ``C_in``.
        out_channels: output channels ``C_out``.
        kernel_size: odd square kernel size; padding keeps ``H, W``.
        film_dim: size of a conditioning vector that modulates the normalised features
            (:class:`FiLM`) before the ReLU; 0 = none (SAVP).
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int = 3, film_dim: int = 0
    ) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd to keep the spatial size; got {kernel_size}")
        self.conv = nn.Conv2d(
            in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=False
        )
        self.norm = nn.InstanceNorm2d(out_channels, affine=True)
        self.film = FiLM(film_dim, out_channels) if film_dim > 0 else None

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        """``x: [B, C_in, H, W]`` (``cond: [B, film_dim]`` with FiLM) -> ``[B, C_out, H, W]``."""
        h = self.norm(self.conv(x))
        if self.film is not None:
            h = self.film(h, cond)
        return F.relu(h)


class Downsample(nn.Module):
    """Average-pool by ``factor`` (the SAVP replacement for strided convolutions)."""

    def __init__(self, factor: int = 2) -> None:
        super().__init__()
        self.factor = factor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: [B, C, H, W]`` with ``H, W`` divisible by ``factor`` -> ``[B, C, H/f, W/f]``."""
        if x.shape[-2] % self.factor or x.shape[-1] % self.factor:
            raise ValueError(
                f"Downsample by {self.factor} needs H and W divisible by {self.factor}; got "
                f"{tuple(x.shape[-2:])}"
            )
        return F.avg_pool2d(x, self.factor)


class Upsample(nn.Module):
    """Bilinear up-sampling by ``factor`` (instead of transposed convolutions)."""

    def __init__(self, factor: int = 2) -> None:
        super().__init__()
        self.factor = factor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: [B, C, H, W]`` -> ``[B, C, H*f, W*f]``."""
        return F.interpolate(x, scale_factor=self.factor, mode="bilinear", align_corners=False)


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM with instance-normalised pre-activations (SAVP, paper appendix A).

    One convolution over ``[x, h]`` gives the input gate ``i``, the candidate ``j``, the forget
    gate ``f`` and the output gate ``o``; each is instance-normalised (per channel, over space),
    then ``c' = norm(sigmoid(f + forget_bias) * c + sigmoid(i) * tanh(j))`` and
    ``h' = tanh(c') * sigmoid(o)``.

    Args:
        in_channels: channels of the input ``x`` (actions already tiled in).
        hidden_channels: channels ``C_h`` of ``h`` and ``c``.
        kernel_size: odd square kernel (5 in the original).
        forget_bias: added to the forget pre-activation so the cell starts by remembering.
        film_dim: size of a conditioning vector that modulates the normalised gate
            pre-activations (:class:`FiLM`); 0 = none (SAVP).
    """

    def __init__(
        self,
        in_channels: int,
        hidden_channels: int,
        kernel_size: int = 5,
        forget_bias: float = 1.0,
        film_dim: int = 0,
    ) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd to keep the spatial size; got {kernel_size}")
        self.hidden_channels = hidden_channels
        self.forget_bias = forget_bias
        self.conv = nn.Conv2d(
            in_channels + hidden_channels,
            4 * hidden_channels,
            kernel_size,
            padding=kernel_size // 2,
            bias=False,
        )
        # Instance norm is per channel, so one norm over the 4 stacked gates equals one per gate.
        self.gate_norm = nn.InstanceNorm2d(4 * hidden_channels, affine=True)
        self.cell_norm = nn.InstanceNorm2d(hidden_channels, affine=True)
        self.film = FiLM(film_dim, 4 * hidden_channels) if film_dim > 0 else None

    def initial_state(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero ``(h, c)``, each ``[B, C_h, H, W]``, matching ``x: [B, C_in, H, W]``."""
        b, _, h, w = x.shape
        zeros = x.new_zeros(b, self.hidden_channels, h, w)
        return zeros, zeros

    def forward(
        self,
        x: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor] | None = None,
        cond: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One step.

        Args:
            x: ``[B, C_in, H, W]``.
            state: ``(h, c)`` each ``[B, C_h, H, W]``, or ``None`` for zeros.
            cond: ``[B, film_dim]`` when the cell has FiLM.

        Returns:
            ``h'`` ``[B, C_h, H, W]`` and the new state ``(h', c')``.
        """
        if state is None:
            state = self.initial_state(x)
        h, c = state
        gates = self.gate_norm(self.conv(torch.cat((x, h), dim=1)))
        if self.film is not None:
            gates = self.film(gates, cond)
        i, j, f, o = gates.chunk(4, dim=1)
        c = self.cell_norm(
            torch.sigmoid(f + self.forget_bias) * c + torch.sigmoid(i) * torch.tanh(j)
        )
        h = torch.tanh(c) * torch.sigmoid(o)
        return h, (h, c)
