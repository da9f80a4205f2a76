"""SNA video predictor and its DNA baseline (paper §IV and appendix A; DESIGN.md §6).

A deterministic, action-conditioned, recurrent, transformation-based predictor in the style of
SAVP (Lee et al. 2018). At every step ``t`` the network reads the current frame ``I_t`` (real
while in the context or when scheduled sampling picks ground truth, else its own prediction),
the action ``a_t`` (and optionally the state ``s_t``), and outputs

* ``last_frames * num_transformed_images`` dense flow fields (SAVP "flow" transformation)
  that warp the last ``last_frames`` frames ``I_t, I_{t-1}`` with bilinear sampling
  (:func:`~vf_lightning.models.layers.warp`),
* softmax compositing masks over those transformed images plus, for **SNA**, the untransformed
  previous frame ``I_t`` and the untransformed **first frame** ``I_0`` (the temporal skip
  connection that lets occluded objects reappear). **DNA** composites the transformed images
  only: same code, ``variant="dna"``.

Designated-pixel distributions ``P`` (one channel per designated pixel) are advected with the
very same flows and masks: ``P_{t+1} = sum_k M_k (F_k ⋄ P_src(k))`` where the previous-frame
mask carries ``P_t`` and the first-frame mask carries ``P_0``; each map is renormalised to sum
to one (paper eq. 3). Views are folded into the batch (weights shared across cameras, one
recurrent state per view); actions are shared by all views of a sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from vf_lightning.models.action_maps import commanded_pixels, render_maps
from vf_lightning.models.layers import (
    ConvLSTMCell,
    ConvNormReLU,
    Downsample,
    Upsample,
    flow_to_grid,
    tile_concat,
)

__all__ = ["PredictionOutput", "SNAPredictor", "blend", "composite", "normalize_distributions"]

LSTMState = tuple[torch.Tensor, torch.Tensor] | None


@dataclass
class PredictionOutput:
    """What :meth:`SNAPredictor.forward` and :meth:`SNAPredictor.rollout` return.

    ``N`` is the number of predicted frames (``T - 1`` for :meth:`~SNAPredictor.forward`, the
    horizon ``H`` for :meth:`~SNAPredictor.rollout`).

    Attributes:
        images: ``[B, N, V, C, H, W]`` predicted frames in [0, 1] (not clipped during training).
        pixel_distributions: ``[B, N, V, P, H, W]`` advected designated-pixel distributions,
            each map summing to 1, or ``None`` when none were given.
        states: ``[B, N, S]`` predicted robot states, or ``None`` unless ``use_state``.
        masks: ``[B, N, V, K, H, W]`` compositing masks (softmax over ``K``), or ``None`` when
            internals were not kept.
        flows: ``[B, N, V, L*F, 2, H, W]`` flow fields in pixels (rows, cols), or ``None``.
    """

    images: torch.Tensor
    pixel_distributions: torch.Tensor | None = None
    states: torch.Tensor | None = None
    masks: torch.Tensor | None = None
    flows: torch.Tensor | None = None


def normalize_distributions(distributions: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Renormalise each ``[H, W]`` map to sum to one.

    Args:
        distributions: ``[..., H, W]`` non-negative.
        eps: guards maps whose mass has vanished (they stay zero instead of becoming NaN).

    Returns:
        Same shape, each map summing to 1 (or 0 where all mass was lost).
    """
    distributions = distributions.clamp_min(0.0)
    return distributions / distributions.sum(dim=(-2, -1), keepdim=True).clamp_min(eps)


def composite(
    candidates: torch.Tensor,
    masks: torch.Tensor,
    candidate_distributions: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Blend candidate images (and their pixel distributions) with compositing masks.

    Args:
        candidates: ``[N, K, C, H, W]`` transformed / skip images.
        masks: ``[N, K, H, W]`` non-negative, summing to 1 over ``K`` (a softmax).
        candidate_distributions: ``[N, K, P, H, W]`` the distributions carried by each
            candidate, or ``None``.

    Returns:
        ``image [N, C, H, W]`` and ``distributions [N, P, H, W]`` renormalised (or ``None``).
    """
    image = blend(candidates.unbind(1), masks)
    if candidate_distributions is None:
        return image, None
    return image, normalize_distributions(blend(candidate_distributions.unbind(1), masks))


def blend(candidates: Sequence[torch.Tensor], masks: torch.Tensor) -> torch.Tensor:
    """``sum_k masks[:, k] * candidates[k]``: ``K`` tensors ``[N, C, H, W]`` (views are fine),
    masks ``[N, K, H, W]`` -> ``[N, C, H, W]``.

    One multiply-add per candidate into one output, instead of a ``[N, K, C, H, W]``
    product and a sum over it: the candidates need not be stacked (a copy) and the
    products never exist at once (measured in benchmarks/planning_results.md, session 16).
    """
    if len(candidates) != masks.shape[1]:
        raise ValueError(f"blend: {len(candidates)} candidates for {masks.shape[1]} masks")
    out = masks[:, :1] * candidates[0]
    for k in range(1, len(candidates)):
        out = out.addcmul_(masks[:, k : k + 1], candidates[k])
    return out


def _repeat(x: torch.Tensor | None, repeats: int, group: int = 1) -> torch.Tensor | None:
    """Repeat each block of ``group`` rows ``repeats`` times along dim 0 (``None`` passes).

    With views folded into the batch (``[B*V, ...]``, sample-major) ``group = V`` keeps the
    views of one sample together.
    """
    if x is None:
        return None
    rows = x.shape[0] // group
    return (
        x.reshape(rows, group, *x.shape[1:])
        .repeat_interleave(repeats, dim=0)
        .reshape(-1, *x.shape[1:])
    )


class _EncoderLayer(nn.Module):
    """conv (+ actions) -> instance norm -> ReLU -> avg-pool ×½ -> optional ConvLSTM (+ actions)."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int,
        lstm_kernel_size: int,
        use_lstm: bool,
        film: bool = False,
    ) -> None:
        super().__init__()
        film_dim = cond_dim if film else 0
        self.conv = ConvNormReLU(in_channels + cond_dim, out_channels, kernel_size, film_dim)
        self.down = Downsample(2)
        self.lstm = (
            ConvLSTMCell(out_channels + cond_dim, out_channels, lstm_kernel_size, film_dim=film_dim)
            if use_lstm
            else None
        )

    def forward(
        self, h: torch.Tensor, cond: torch.Tensor | None, state: LSTMState
    ) -> tuple[torch.Tensor, LSTMState]:
        h = self.down(self.conv(tile_concat(h, cond), cond))
        if self.lstm is not None:
            h, state = self.lstm(tile_concat(h, cond), state, cond)
        return h, state


class _DecoderLayer(nn.Module):
    """bilinear ×2 -> conv (+ actions) -> instance norm -> ReLU -> optional ConvLSTM (+ actions)."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int,
        lstm_kernel_size: int,
        use_lstm: bool,
        film: bool = False,
    ) -> None:
        super().__init__()
        film_dim = cond_dim if film else 0
        self.up = Upsample(2)
        self.conv = ConvNormReLU(in_channels + cond_dim, out_channels, kernel_size, film_dim)
        self.lstm = (
            ConvLSTMCell(out_channels + cond_dim, out_channels, lstm_kernel_size, film_dim=film_dim)
            if use_lstm
            else None
        )

    def forward(
        self, h: torch.Tensor, cond: torch.Tensor | None, state: LSTMState
    ) -> tuple[torch.Tensor, LSTMState]:
        h = self.conv(tile_concat(self.up(h), cond), cond)
        if self.lstm is not None:
            h, state = self.lstm(tile_concat(h, cond), state, cond)
        return h, state


class SNAPredictor(nn.Module):
    """Skip-connection neural advection (SNA) predictor; ``variant="dna"`` gives the DNA baseline.

    Args:
        action_dim: ``A``, size of one action vector (must match the data).
        state_dim: ``S``, size of one robot-state vector; only used when ``use_state``.
        image_channels: ``C`` (3 for RGB).
        variant: ``"sna"`` composites the transformed images, the untransformed previous frame
            and the untransformed first frame; ``"dna"`` only the transformed images.
        ngf: base width; encoder widths are ``ngf * encoder_multipliers``, decoder widths
            ``ngf * decoder_multipliers`` (original: 16-32).
        context_frames: real frames given before predicting (original: 2).
        last_frames: how many of the most recent frames are warped (original: 2).
        num_transformed_images: flow fields (transformed images) per warped frame (original: 4).
        encoder_multipliers: width multipliers of the encoder layers (original ``(1, 2, 4)``);
            each layer halves the resolution, so ``H`` and ``W`` must be divisible by
            ``2 ** len(encoder_multipliers)``.
        decoder_multipliers: width multipliers of the decoder layers (original ``(2, 1, 1)``);
            as many as encoder layers (U-Net skips pair them up).
        encoder_lstm: which encoder layers end with a ConvLSTM.
        decoder_lstm: which decoder layers end with a ConvLSTM.
        first_kernel_size: kernel of the first encoder conv (5 in SAVP).
        kernel_size: kernel of the other convs (3 in SAVP).
        lstm_kernel_size: ConvLSTM kernel (5 in the original).
        use_state: tile the robot state next to the action into every input, and predict the
            next state with a residual linear layer (SAVP); rollouts then need context states.
        dependent_mask: the mask head also sees the candidate images (SAVP default).
        flow_init_std: std of the flow head's initial weights; small, so flows start near zero.
        action_scale: actions are multiplied by this before they enter the network (e.g.
            ``1 / max_delta`` so pushes of ±5 cm become ±1); callers always pass raw actions.
            One float for every dimension, or one per action dimension (for action spaces
            whose dimensions have different ranges, e.g. ``(dx, dy, dz, dyaw, grasp)``).
        state_scale: the same for states (inputs only; predicted states stay in raw units).
        channels_last: keep conv weights (hence activations) in ``torch.channels_last`` memory
            format; on this CPU 1.3x (fp32) to 1.5x (bf16) faster training, same numbers.
        action_film: also modulate every normalised conv and ConvLSTM-gate output with a
            per-channel scale and shift computed from the action (and state) (:class:`FiLM`,
            zero-initialised). The paper/SAVP only concatenate the tiled action to the conv
            inputs; instance normalisation then subtracts that per-channel constant again, so
            the action reaches the features only through the zero-padded borders (about 20x
            weaker at 48x48) and the flow head. False = the paper's network.
        action_map_sigma: > 0 adds two input channels to the first layer at every step: Gaussian
            blobs (this std, in pixels) at the commanded fingertip pixel before and after the
            step's action (:mod:`vf_lightning.models.action_maps`: last context state plus the
            running sum of the actions, through each view's camera matrix). Unrolls then need
            ``states`` (x, y, z first) and ``camera_matrices``. 0 = off, the paper's network.
        action_map_workspace: ``[[x_low, y_low], [x_high, y_high]]`` (m), the workspace the
            controller clips its target to (``TabletopConfig.workspace_low/high``); the
            commanded path is clipped the same way. ``None``: no clip.
        action_map_z_limits: ``[z_low, z_high]`` (m): the maps follow the commanded height too
            (``dz``, the third action entry of the ``xyz*`` action spaces), clipped to these
            (``TabletopConfig`` workspace z, as the grasp sampler's ``z_limits``), so that a
            lift moves the side view's blob. ``None``: the height stays at the last context
            state's, right for ``"xy"`` pushing whose gripper height is fixed.
    """

    def __init__(
        self,
        action_dim: int = 4,
        state_dim: int = 0,
        image_channels: int = 3,
        variant: Literal["sna", "dna"] = "sna",
        ngf: int = 16,
        context_frames: int = 2,
        last_frames: int = 2,
        num_transformed_images: int = 4,
        encoder_multipliers: tuple[int, ...] = (1, 2, 4),
        decoder_multipliers: tuple[int, ...] = (2, 1, 1),
        encoder_lstm: tuple[bool, ...] = (True, True, True),
        decoder_lstm: tuple[bool, ...] = (True, True, False),
        first_kernel_size: int = 5,
        kernel_size: int = 3,
        lstm_kernel_size: int = 5,
        use_state: bool = False,
        dependent_mask: bool = True,
        flow_init_std: float = 1e-3,
        action_scale: float | list[float] = 1.0,
        state_scale: float = 1.0,
        channels_last: bool = False,
        action_film: bool = False,
        action_map_sigma: float = 0.0,
        action_map_workspace: list[list[float]] | None = ((-0.25, -0.25), (0.25, 0.25)),
        action_map_z_limits: list[float] | None = None,
    ) -> None:
        super().__init__()
        if not action_map_sigma >= 0:
            raise ValueError(f"action_map_sigma must be >= 0 pixels (0: off); got {action_map_sigma}")
        if variant not in ("sna", "dna"):
            raise ValueError(f"variant must be 'sna' or 'dna'; got {variant!r}")
        for name, value in (
            ("action_dim", action_dim),
            ("image_channels", image_channels),
            ("ngf", ngf),
            ("context_frames", context_frames),
            ("last_frames", last_frames),
            ("num_transformed_images", num_transformed_images),
        ):
            if value < 1:
                raise ValueError(f"{name} must be >= 1; got {value}")
        if last_frames > 2:
            raise ValueError(
                f"last_frames must be 1 or 2 (I_t and I_t-1 are warped); got {last_frames}"
            )
        if use_state and state_dim < 1:
            raise ValueError(f"use_state=True needs state_dim >= 1; got state_dim={state_dim}")
        encoder_multipliers, decoder_multipliers = (
            tuple(encoder_multipliers),
            tuple(decoder_multipliers),
        )
        encoder_lstm, decoder_lstm = tuple(encoder_lstm), tuple(decoder_lstm)
        if len(decoder_multipliers) != len(encoder_multipliers) or not encoder_multipliers:
            raise ValueError(
                f"encoder_multipliers {encoder_multipliers} and decoder_multipliers "
                f"{decoder_multipliers} must be non-empty and of equal length (U-Net skips)"
            )
        if len(encoder_lstm) != len(encoder_multipliers) or len(decoder_lstm) != len(
            decoder_multipliers
        ):
            raise ValueError(
                f"encoder_lstm {encoder_lstm} / decoder_lstm {decoder_lstm} need one flag per layer "
                f"({len(encoder_multipliers)})"
            )
        #: the init arguments (YAML-able), stored in checkpoints to rebuild the network.
        self.init_kwargs = {
            "action_dim": action_dim, "state_dim": state_dim, "image_channels": image_channels,
            "variant": variant, "ngf": ngf, "context_frames": context_frames,
            "last_frames": last_frames, "num_transformed_images": num_transformed_images,
            "encoder_multipliers": list(encoder_multipliers),
            "decoder_multipliers": list(decoder_multipliers),
            "encoder_lstm": list(encoder_lstm), "decoder_lstm": list(decoder_lstm),
            "first_kernel_size": first_kernel_size, "kernel_size": kernel_size,
            "lstm_kernel_size": lstm_kernel_size, "use_state": use_state,
            "dependent_mask": dependent_mask, "flow_init_std": flow_init_std,
            "action_scale": action_scale, "state_scale": state_scale,
            "channels_last": channels_last, "action_film": action_film,
            "action_map_sigma": action_map_sigma,
            "action_map_workspace": None if action_map_workspace is None else [list(map(float, b)) for b in action_map_workspace],
            "action_map_z_limits": None if action_map_z_limits is None else [float(z) for z in action_map_z_limits],
        }  # fmt: skip
        self.action_map_bounds: tuple[tuple[float, float], tuple[float, float]] | tuple[None, None] = (None, None)
        if action_map_workspace is not None:
            bounds = [tuple(float(x) for x in b) for b in action_map_workspace]
            if len(bounds) != 2 or any(len(b) != 2 for b in bounds) or not all(lo < hi for lo, hi in zip(*bounds)):
                raise ValueError(
                    f"action_map_workspace must be [[x_low, y_low], [x_high, y_high]] with low < high; got {action_map_workspace}"
                )
            self.action_map_bounds = (bounds[0], bounds[1])
        self.action_map_z_limits: tuple[float, float] | None = None
        if action_map_z_limits is not None:
            z = [float(v) for v in action_map_z_limits]
            if len(z) != 2 or not z[0] < z[1]:
                raise ValueError(f"action_map_z_limits must be [z_low, z_high] with z_low < z_high; got {action_map_z_limits}")
            if action_dim < 3:
                raise ValueError(f"action_map_z_limits needs actions with dz third (action_dim >= 3); got action_dim={action_dim}")
            self.action_map_z_limits = (z[0], z[1])
        self.action_map_sigma = float(action_map_sigma)
        #: extra first-layer input channels (commanded gripper before/after the action).
        self.num_action_maps = 2 if self.action_map_sigma > 0 else 0
        self.channels_last = bool(channels_last)
        if isinstance(action_scale, int | float):
            scale = [float(action_scale)] * action_dim
        else:
            scale = [float(v) for v in action_scale]
            if len(scale) != action_dim:
                raise ValueError(
                    f"action_scale has {len(scale)} values {scale}, expected one float or "
                    f"action_dim={action_dim} values"
                )
        # [A], broadcast over the batch; not persistent, so it is rebuilt from the init args.
        self.register_buffer("action_scale", torch.tensor(scale), persistent=False)
        self.state_scale = float(state_scale)
        self.action_dim = action_dim
        self.state_dim = state_dim
        self.image_channels = image_channels
        self.variant = variant
        self.context_frames = context_frames
        self.last_frames = last_frames
        self.num_transformed_images = num_transformed_images
        self.use_state = use_state
        self.dependent_mask = dependent_mask
        self.num_layers = len(encoder_multipliers)
        cond_dim = action_dim + (state_dim if use_state else 0)

        self.encoder = nn.ModuleList()
        in_ch = image_channels + self.num_action_maps
        enc_out = []
        for i, (mult, lstm) in enumerate(zip(encoder_multipliers, encoder_lstm)):
            out = ngf * mult
            k = first_kernel_size if i == 0 else kernel_size
            self.encoder.append(
                _EncoderLayer(in_ch, out, cond_dim, k, lstm_kernel_size, lstm, action_film)
            )
            enc_out.append(out)
            in_ch = out
        self.decoder = nn.ModuleList()
        for i, (mult, lstm) in enumerate(zip(decoder_multipliers, decoder_lstm)):
            out = ngf * mult
            skip = enc_out[self.num_layers - i - 1] if i > 0 else 0
            self.decoder.append(
                _DecoderLayer(
                    in_ch + skip, out, cond_dim, kernel_size, lstm_kernel_size, lstm, action_film
                )
            )
            in_ch = out

        num_flows = last_frames * num_transformed_images
        self.flow_head = nn.Conv2d(
            in_ch + cond_dim, 2 * num_flows, kernel_size, padding=kernel_size // 2
        )
        nn.init.normal_(self.flow_head.weight, std=flow_init_std)
        nn.init.zeros_(self.flow_head.bias)
        self.num_masks = num_flows + (2 if variant == "sna" else 0)
        self.mask_features = ConvNormReLU(
            in_ch + cond_dim, ngf, kernel_size, cond_dim if action_film else 0
        )
        mask_in = ngf + (self.num_masks * image_channels if dependent_mask else 0)
        self.mask_head = nn.Conv2d(mask_in, self.num_masks, kernel_size, padding=kernel_size // 2)
        self.state_head = nn.Linear(state_dim + action_dim, state_dim) if use_state else None
        if self.state_head is not None:
            nn.init.zeros_(self.state_head.weight)
            nn.init.zeros_(self.state_head.bias)
        self.num_lstm = sum(encoder_lstm) + sum(decoder_lstm)
        if self.channels_last:
            # 4-D conv weights only; .to(device) and load_state_dict keep these strides.
            self.to(memory_format=torch.channels_last)

    # ------------------------------------------------------------------ one step
    def step(
        self,
        image: torch.Tensor,
        previous_image: torch.Tensor,
        first_image: torch.Tensor,
        cond: torch.Tensor | None,
        lstm_states: list[LSTMState],
        distribution: torch.Tensor | None = None,
        previous_distribution: torch.Tensor | None = None,
        first_distribution: torch.Tensor | None = None,
        action_maps: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor, list[LSTMState]]:
        """Predict frame ``t+1`` from frame ``t`` (one network step, views folded into ``N``).

        Args:
            image: ``[N, C, H, W]`` frame ``I_t`` (real or predicted).
            previous_image: ``[N, C, H, W]`` frame ``I_{t-1}`` (``I_t`` at ``t = 0``).
            first_image: ``[N, C, H, W]`` the first context frame ``I_0`` (SNA skip).
            cond: ``[N, D]`` action (and state) tiled into every layer, or ``None``.
            lstm_states: one ``(h, c)`` or ``None`` per ConvLSTM.
            distribution: ``[N, P, H, W]`` ``P_t`` or ``None`` (then no advection).
            previous_distribution: ``[N, P, H, W]`` ``P_{t-1}``.
            first_distribution: ``[N, P, H, W]`` ``P_0``.
            action_maps: ``[N, 2, H, W]`` the commanded-gripper maps of this step (needed
                when ``action_map_sigma > 0``, else ignored).

        Returns:
            ``image [N, C, H, W]``, ``distribution [N, P, H, W] | None``, ``masks [N, K, H, W]``,
            ``flows [N, L*F, 2, H, W]`` and the new LSTM states.
        """
        n, c, height, width = image.shape
        h = image
        if self.num_action_maps:
            if action_maps is None or tuple(action_maps.shape) != (n, self.num_action_maps, height, width):
                got = None if action_maps is None else tuple(action_maps.shape)
                raise ValueError(
                    f"action_map_sigma={self.action_map_sigma} needs action_maps [N={n}, "
                    f"{self.num_action_maps}, {height}, {width}]; got {got}"
                )
            h = torch.cat((image, action_maps.to(image.dtype)), dim=1)
        skips = []
        new_states: list[LSTMState] = []
        k = 0
        for layer in self.encoder:
            state = lstm_states[k] if layer.lstm is not None else None
            h, state = layer(h, cond, state)
            if layer.lstm is not None:
                new_states.append(state)
                k += 1
            skips.append(h)
        for i, layer in enumerate(self.decoder):
            if i > 0:
                h = torch.cat((h, skips[self.num_layers - i - 1]), dim=1)
            state = lstm_states[k] if layer.lstm is not None else None
            h, state = layer(h, cond, state)
            if layer.lstm is not None:
                new_states.append(state)
                k += 1
        h = tile_concat(h, cond)

        num_t = self.num_transformed_images
        nl = self.last_frames
        flows = self.flow_head(h).view(n, nl * num_t, 2, height, width)
        # One grid_sample for all L*F transformed images, the F flows of each source stacked
        # along the output rows: sources [N*L, C, H, W] sampled at [N*L, F*H, W, 2] give
        # [N*L, C, F*H, W], without a copy of every source per flow. Candidate k = l*F + f is
        # warped[:, l, :, f], then (SNA) the current and the first frame.
        grid = flow_to_grid(flows.reshape(-1, 2, height, width).float())
        grid = grid.view(n * nl, num_t * height, width, 2)
        sources = torch.stack([image, previous_image][:nl], dim=1)
        warped = F.grid_sample(
            sources.reshape(n * nl, c, height, width),
            grid.to(sources.dtype),
            mode="bilinear",
            padding_mode="border",
            align_corners=True,
        ).view(n, nl, c, num_t, height, width)
        extra = [image, first_image] if self.variant == "sna" else []
        candidates = [warped[:, i, :, f] for i in range(nl) for f in range(num_t)] + extra

        mask_h = self.mask_features(h, cond)
        if self.dependent_mask:
            logits = self._dependent_mask_logits(mask_h, warped, extra)
        else:
            logits = self.mask_head(mask_h)
        masks = torch.softmax(logits.float(), dim=1)
        next_image = blend([x.float() for x in candidates], masks)

        next_distribution = None
        if distribution is not None:
            p = distribution.shape[1]
            dsrc = torch.stack([distribution, previous_distribution][:nl], dim=1)
            # Mass that leaves the image is lost (zeros padding), then renormalised.
            dwarped = F.grid_sample(
                dsrc.reshape(n * nl, p, height, width).to(grid.dtype),
                grid,
                mode="bilinear",
                padding_mode="zeros",
                align_corners=True,
            ).view(n, nl, p, num_t, height, width)
            dcand = [dwarped[:, i, :, f] for i in range(nl) for f in range(num_t)]
            if self.variant == "sna":
                dcand += [distribution.to(grid.dtype), first_distribution.to(grid.dtype)]
            next_distribution = normalize_distributions(blend(dcand, masks))
        return next_image, next_distribution, masks, flows, new_states

    def _dependent_mask_logits(
        self, mask_h: torch.Tensor, warped: torch.Tensor, extra: list[torch.Tensor]
    ) -> torch.Tensor:
        """The mask head over ``[mask features, candidate images]`` (the dependent mask).

        ``mask_head`` was built for candidates stacked as ``(k = l*F + f, c)`` channels;
        ``warped [N, L, C, F, H, W]`` is laid out ``(l, c, f)``, so the weight's candidate
        block is permuted to match it instead of copying the images into that order.
        """
        n, nl, c, num_t, height, width = warped.shape
        weight = self.mask_head.weight
        k_out, _, kh, kw = weight.shape
        own = mask_h.shape[1]
        block = nl * num_t * c
        w_warped = (
            weight[:, own : own + block]
            .reshape(k_out, nl, num_t, c, kh, kw)
            .transpose(2, 3)
            .reshape(k_out, block, kh, kw)
        )
        full = torch.cat((weight[:, :own], w_warped, weight[:, own + block :]), dim=1)
        inputs = torch.cat(
            [mask_h, warped.reshape(n, block, height, width).to(mask_h.dtype)]
            + [x.to(mask_h.dtype) for x in extra],
            dim=1,
        )
        if self.channels_last:
            full = full.contiguous(memory_format=torch.channels_last)
        return F.conv2d(inputs, full, self.mask_head.bias, padding=self.mask_head.padding)

    # ------------------------------------------------------------------ unrolling
    def _check_images(self, images: torch.Tensor, name: str) -> None:
        if images.dim() != 6 or images.shape[3] != self.image_channels:
            raise ValueError(
                f"{name} must be [B, T, V, C={self.image_channels}, H, W]; got {tuple(images.shape)}"
            )
        factor = 2**self.num_layers
        if images.shape[-2] % factor or images.shape[-1] % factor:
            raise ValueError(
                f"{name} H, W = {tuple(images.shape[-2:])} must be divisible by {factor} "
                f"(2 ** number of encoder layers)"
            )

    def _unroll(
        self,
        context_images: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor | None,
        pixel_distributions: torch.Tensor | None,
        ground_truth_images: torch.Tensor | None,
        ground_truth_mask: torch.Tensor | None,
        keep_internals: bool,
        first_output_step: int,
        action_pixels: torch.Tensor | None = None,
    ) -> PredictionOutput:
        """Shared loop of :meth:`forward` and :meth:`rollout`; outputs of steps
        ``>= first_output_step`` are returned.

        ``context_images [B0, Tc, V, C, H, W]`` may have ``B0 = 1`` while ``actions [B, N, A]``
        has ``B`` rows: the context steps (which use the shared past actions ``actions[:1]``)
        then run once and their recurrent state is broadcast to ``B`` before the first
        sample-specific action. ``action_pixels [B, N, V, 2, 2]`` (the commanded gripper pixels
        of :func:`~vf_lightning.models.action_maps.commanded_pixels`) feed the action maps.
        """
        b0, tc, v, c, height, width = context_images.shape
        b, num_steps, _ = actions.shape
        nlstm: list[LSTMState] = [None] * self.num_lstm

        def fold(x: torch.Tensor) -> torch.Tensor:  # [B, V, ...] -> [B*V, ...]
            return x.reshape(x.shape[0] * v, *x.shape[2:])

        first = fold(context_images[:, 0])
        current = first
        previous = first
        dist = first_dist = prev_dist = None
        if pixel_distributions is not None:
            dist = first_dist = prev_dist = fold(
                normalize_distributions(pixel_distributions.float())
            )
        state = states[:, 0] if states is not None else None

        out_images, out_dists, out_states, out_masks, out_flows = [], [], [], [], []
        for t in range(num_steps):
            rows = current.shape[0] // v
            if rows != b:
                if t < tc - 1:
                    step_actions = actions[:rows, t]
                else:  # broadcast the shared context state to all B samples
                    r = b // rows
                    current, previous, first = (
                        _repeat(x, r, v) for x in (current, previous, first)
                    )
                    dist, prev_dist, first_dist = (
                        _repeat(x, r, v) for x in (dist, prev_dist, first_dist)
                    )
                    state = _repeat(state, r)
                    nlstm = [
                        None if s is None else (_repeat(s[0], r, v), _repeat(s[1], r, v))
                        for s in nlstm
                    ]
                    rows = b
                    step_actions = actions[:, t]
            else:
                step_actions = actions[:, t]
            scaled = step_actions * self.action_scale
            cond = (
                scaled
                if state is None
                else torch.cat((scaled, state.to(scaled.dtype) * self.state_scale), dim=-1)
            )
            cond_n = cond.repeat_interleave(v, dim=0)
            maps = None
            if action_pixels is not None:
                step_pixels = action_pixels[:rows, t].reshape(rows * v, 2, 2)
                maps = render_maps(step_pixels, height, width, self.action_map_sigma)
            pred, pred_dist, masks, flows, nlstm = self.step(
                current, previous, first, cond_n, nlstm, dist, prev_dist, first_dist, maps
            )
            pred_state = None
            if self.state_head is not None:
                pred_state = state + self.state_head(torch.cat((state, step_actions), dim=-1))
            if t >= first_output_step:
                out_images.append(pred.view(rows, v, c, height, width))
                if pred_dist is not None:
                    out_dists.append(pred_dist.view(rows, v, *pred_dist.shape[1:]))
                if pred_state is not None:
                    out_states.append(pred_state)
                if keep_internals:
                    out_masks.append(masks.view(rows, v, *masks.shape[1:]))
                    out_flows.append(flows.view(rows, v, *flows.shape[1:]))
            # Inputs of step t+1.
            previous, prev_dist = current, dist
            if t + 1 < tc:
                current = fold(context_images[:, t + 1])
                state = states[:, t + 1] if states is not None else None
                # P is only given for the current frame; context frames share it.
            else:
                current, dist, state = pred, pred_dist, pred_state
                if ground_truth_mask is not None and ground_truth_images is not None:
                    use_gt = ground_truth_mask[:, t].to(torch.bool)
                    gt = fold(ground_truth_images[:, t + 1])
                    current = torch.where(use_gt.repeat_interleave(v).view(-1, 1, 1, 1), gt, pred)
                    if state is not None and states is not None and states.shape[1] > t + 1:
                        state = torch.where(
                            use_gt.view(-1, 1), states[:, t + 1].to(state.dtype), state
                        )

        if not out_images:
            raise ValueError(f"nothing to predict: {num_steps} actions for {tc} context frames")
        return PredictionOutput(
            images=torch.stack(out_images, dim=1),
            pixel_distributions=torch.stack(out_dists, dim=1) if out_dists else None,
            states=torch.stack(out_states, dim=1) if out_states else None,
            masks=torch.stack(out_masks, dim=1) if keep_internals else None,
            flows=torch.stack(out_flows, dim=1) if keep_internals else None,
        )

    def forward(
        self,
        images: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor | None = None,
        pixel_distributions: torch.Tensor | None = None,
        ground_truth_mask: torch.Tensor | None = None,
        keep_internals: bool = True,
        camera_matrices: torch.Tensor | None = None,
    ) -> PredictionOutput:
        """Training/validation unroll over a whole sequence.

        Frames ``1 .. T-1`` are predicted; the first ``context_frames`` inputs are real, later
        inputs are the model's own predictions unless ``ground_truth_mask`` says otherwise
        (scheduled sampling).

        Args:
            images: ``[B, T, V, C, H, W]`` float in [0, 1].
            actions: ``[B, T-1, A]``; ``actions[:, t]`` moves frame ``t`` to ``t+1``.
            states: ``[B, T, S]`` (needed when ``use_state``; only ``[:, :context]`` is read
                unless ``ground_truth_mask`` feeds real states).
            pixel_distributions: ``[B, V, P, H, W]`` designated-pixel distributions at the
                context frames (shared by all of them), or ``None``.
            ground_truth_mask: ``[B, T-1]`` bool; ``mask[:, t]`` feeds the real frame ``t+1``
                instead of the prediction as input of step ``t+1``. ``None``: never.
            keep_internals: also return masks and flows (needed for the flow TV loss).
            camera_matrices: ``[B, V, 3, 4]`` each view's calibration (needed, with ``states``,
                when ``action_map_sigma > 0``).

        Returns:
            :class:`PredictionOutput` with ``N = T - 1`` predicted frames (frame ``t+1`` at
            index ``t``).
        """
        self._check_images(images, "images")
        b, t = images.shape[:2]
        self._check_actions(actions, b, t - 1, "actions")
        if t < 2:
            raise ValueError(f"images need T >= 2 frames; got T={t}")
        ctx = min(self.context_frames, t - 1)
        action_pixels = self._action_pixels(states, actions, camera_matrices, ctx, images.shape[2])
        states = self._check_states(states, b, t)
        if ground_truth_mask is not None and tuple(ground_truth_mask.shape) != (b, t - 1):
            raise ValueError(
                f"ground_truth_mask must be [B, T-1] = {(b, t - 1)}; got {tuple(ground_truth_mask.shape)}"
            )
        if pixel_distributions is not None:
            self._check_distributions(pixel_distributions, images, b)
        return self._unroll(
            images[:, :ctx],
            actions,
            states,
            pixel_distributions,
            images,
            ground_truth_mask,
            keep_internals,
            first_output_step=0,
            action_pixels=action_pixels,
        )

    def rollout(
        self,
        context_images: torch.Tensor,
        context_states: torch.Tensor | None,
        actions: torch.Tensor,
        pixel_distributions: torch.Tensor | None = None,
        context_actions: torch.Tensor | None = None,
        enable_grad: bool = False,
        camera_matrices: torch.Tensor | None = None,
    ) -> PredictionOutput:
        """Batched open-loop prediction for planning: all ``M`` action sequences in one call.

        Args:
            context_images: ``[B, Tc, V, C, H, W]`` float in [0, 1], ``Tc = context_frames``,
                the last frame being the current observation; ``B`` is 1 (shared by all
                samples: the context is then encoded once) or ``M``.
            context_states: ``[B, Tc, S]`` (required when ``use_state``) or ``None``.
            actions: ``[M, H, A]`` candidate future actions, ``actions[:, 0]`` applied at the
                current frame.
            pixel_distributions: ``[B, V, P, H, W]`` designated-pixel distributions at the
                current frame (e.g. one-hot maps), or ``None``.
            context_actions: ``[B, Tc-1, A]`` the actions actually executed between the
                context frames; ``None`` means zeros (robot at rest).
            enable_grad: keep the autograd graph (default runs under ``inference_mode``).
            camera_matrices: ``[B, V, 3, 4]`` each view's calibration (needed, with
                ``context_states``, when ``action_map_sigma > 0``).

        Returns:
            :class:`PredictionOutput` with ``images [M, H, V, C, H, W]`` clipped to [0, 1] and
            ``pixel_distributions [M, H, V, P, H, W]`` (or ``None``); no masks/flows.
        """
        self._check_images(context_images, "context_images")
        b, tc = context_images.shape[:2]
        if tc != self.context_frames:
            raise ValueError(
                f"context_images must hold context_frames={self.context_frames} frames; got Tc={tc}"
            )
        if actions.dim() != 3 or actions.shape[-1] != self.action_dim or actions.shape[1] < 1:
            raise ValueError(
                f"actions must be [M, H>=1, A={self.action_dim}]; got {tuple(actions.shape)}"
            )
        m = actions.shape[0]
        if b not in (1, m):
            raise ValueError(
                f"context batch B={b} must be 1 or M={m} (the number of action sequences)"
            )
        if context_actions is None:
            context_actions = actions.new_zeros(b, tc - 1, self.action_dim)
        self._check_actions(context_actions, b, tc - 1, "context_actions")
        raw_states = context_states
        context_states = self._check_states(context_states, b, tc)
        if pixel_distributions is not None:
            self._check_distributions(pixel_distributions, context_images, b)
        if b == 1 and m > 1:
            past = context_actions.expand(m, -1, -1)
        else:
            past = context_actions
        all_actions = torch.cat((past.to(actions.dtype), actions), dim=1)
        action_pixels = None
        if self.num_action_maps:
            cams = camera_matrices
            if raw_states is not None and raw_states.shape[0] == 1 and m > 1:
                raw_states = raw_states.expand(m, -1, -1)
            if cams is not None and cams.dim() == 4 and cams.shape[0] == 1 and m > 1:
                cams = cams.expand(m, -1, -1, -1)
            action_pixels = self._action_pixels(raw_states, all_actions, cams, tc, context_images.shape[2])
        ctx = torch.enable_grad() if enable_grad else torch.inference_mode()
        with ctx:
            out = self._unroll(
                context_images,
                all_actions,
                context_states,
                pixel_distributions,
                None,
                None,
                keep_internals=False,
                first_output_step=tc - 1,
                action_pixels=action_pixels,
            )
        out.images = out.images.clamp(0.0, 1.0)
        return out

    # ------------------------------------------------------------------ checks
    def _check_actions(self, actions: torch.Tensor, b: int, n: int, name: str) -> None:
        if actions.dim() != 3 or tuple(actions.shape) != (b, n, self.action_dim):
            raise ValueError(
                f"{name} must be [B, N, A] = {(b, n, self.action_dim)}; got {tuple(actions.shape)}"
            )

    def _action_pixels(
        self,
        states: torch.Tensor | None,
        actions: torch.Tensor,
        camera_matrices: torch.Tensor | None,
        context: int,
        views: int,
    ) -> torch.Tensor | None:
        """``[B, N, V, 2, 2]`` commanded gripper pixels, or ``None`` without action maps."""
        if not self.num_action_maps:
            return None
        b = actions.shape[0]
        if states is None or states.dim() != 3 or states.shape[0] != b or states.shape[1] < context or states.shape[2] < 3:
            got = None if states is None else tuple(states.shape)
            raise ValueError(
                f"action_map_sigma={self.action_map_sigma} needs states [B={b}, T>={context}, S>=3] "
                f"(gripper x, y, z first); got {got}"
            )
        if camera_matrices is None or tuple(camera_matrices.shape) != (b, views, 3, 4):
            got = None if camera_matrices is None else tuple(camera_matrices.shape)
            raise ValueError(
                f"action_map_sigma={self.action_map_sigma} needs camera_matrices [B={b}, V={views}, 3, 4]; got {got}"
            )
        return commanded_pixels(
            states[:, :context], actions, camera_matrices, context - 1, *self.action_map_bounds, self.action_map_z_limits
        )

    def _check_states(self, states: torch.Tensor | None, b: int, t: int) -> torch.Tensor | None:
        if not self.use_state:
            return None
        if (
            states is None
            or states.dim() != 3
            or states.shape[0] != b
            or states.shape[1] < min(t, self.context_frames)
            or states.shape[2] != self.state_dim
        ):
            got = None if states is None else tuple(states.shape)
            raise ValueError(
                f"use_state=True needs states [B={b}, T, S={self.state_dim}]; got {got}"
            )
        return states

    def _check_distributions(
        self, pixel_distributions: torch.Tensor, images: torch.Tensor, b: int
    ) -> None:
        v, _, h, w = images.shape[2:]
        if (
            pixel_distributions.dim() != 5
            or pixel_distributions.shape[0] != b
            or pixel_distributions.shape[1] != v
            or tuple(pixel_distributions.shape[-2:]) != (h, w)
        ):
            raise ValueError(
                f"pixel_distributions must be [B={b}, V={v}, P, H={h}, W={w}]; got {tuple(pixel_distributions.shape)}"
            )
