"""Spatial action maps: where each action sends the gripper, drawn in every camera image.

The paper's networks (and SAVP's) see an action only as a vector tiled over the image. To
learn that a push moves the block it touches, the network must then work out on its own,
from pixels, where the gripper is and where the action sends it. On a CPU budget of a few
thousand training steps it does not (``benchmarks/planning_results.md``, sessions 11-12:
the predictions erase the gripper). A robot knows both already: its end-effector position
(proprioception) and its camera calibration. :func:`commanded_pixels` turns the robot state
at the last context frame and the delta actions into the commanded fingertip position
before and after every action, and projects it into each view; :func:`render_maps` draws
each as a Gaussian blob, the extra input channels of
:class:`~vf_lightning.models.sna.SNAPredictor` (``action_map_sigma > 0``).

The commanded path is open loop, the same in training and in planning: after the context it
is the last context state plus the running sum of the actions, clipped to the workspace after
every step as the tabletop's controller clips its position target
(``vf_lightning.envs.tabletop``). On 60 held-out play windows it stays 0.9-2.7 px (mean per
step) from the real fingertip over 13 steps; without the clip the error grew to 12 px, about
the no-motion baseline (random play runs into the workspace bounds). It ignores the servo lag
(about half an action), which the network sees in the images. Pixel
convention: ``(row, col)`` through ``[3, 4]`` pinhole matrices, as
:func:`vf_lightning.envs.projection.project`.
"""

from __future__ import annotations

import torch

__all__ = ["commanded_pixels", "commanded_positions", "project_points", "render_maps"]


def commanded_positions(
    states: torch.Tensor,
    actions: torch.Tensor,
    anchor: int,
    low: tuple[float, float] | None = None,
    high: tuple[float, float] | None = None,
    z_limits: tuple[float, float] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The commanded fingertip position before and after each action.

    Args:
        states: ``[B, T0, S]`` robot states, ``S >= 3`` with ``x, y, z`` (m) first;
            ``T0 > anchor``; only frames ``0 .. anchor`` are read.
        actions: ``[B, N, A]`` delta actions, ``A >= 2`` with ``dx, dy`` (m) first;
            ``actions[:, t]`` moves frame ``t`` to ``t + 1``.
        anchor: the last frame whose state is known (the last context frame, ``Tc - 1``).
        low, high: the workspace's ``(x, y)`` bounds (m): the path is clipped to them after
            every action, as the controller clips its target. ``None``: no clip.
        z_limits: ``(z_low, z_high)`` (m): the actions' third entry is ``dz`` (``A >= 3``,
            the ``xyz*`` action spaces) and the height is integrated too, clipped to these
            after every action. ``None``: ``z`` stays at the anchor's (``"xy"`` pushing).

    Returns:
        ``before, after``, each ``[B, N, 3]``. For ``t < anchor``: the state of frame ``t`` and
        it plus action ``t``. From ``anchor`` on: the state at ``anchor`` plus the sum of the
        actions so far (``before``) and including action ``t`` (``after``); without
        ``z_limits`` ``z`` stays at the anchor's.
    """
    if states.dim() != 3 or states.shape[-1] < 3:
        raise ValueError(f"states must be [B, T, S>=3] with x, y, z first; got {tuple(states.shape)}")
    if actions.dim() != 3 or actions.shape[-1] < 2 or actions.shape[0] != states.shape[0]:
        raise ValueError(
            f"actions must be [B={states.shape[0]}, N, A>=2] with dx, dy first; got {tuple(actions.shape)}"
        )
    if not 0 <= anchor < states.shape[1]:
        raise ValueError(f"anchor must index a given state frame in [0, {states.shape[1]}); got {anchor}")
    if z_limits is not None:
        if actions.shape[-1] < 3:
            raise ValueError(f"z_limits={z_limits} needs actions [B, N, A>=3] with dz third; got {tuple(actions.shape)}")
        if len(z_limits) != 2 or not float(z_limits[0]) < float(z_limits[1]):
            raise ValueError(f"z_limits must be (z_low, z_high) with z_low < z_high; got {z_limits}")
    b, n = actions.shape[:2]
    delta = torch.zeros(b, n, 3, dtype=torch.float32, device=actions.device)
    delta[..., :2] = actions[..., :2].float()
    if z_limits is not None:
        delta[..., 2] = actions[..., 2].float()
    xyz = states[..., :3].float()
    k = min(anchor, n)
    befores, afters = [], []
    if k > 0:
        befores.append(xyz[:, :k])
        afters.append(xyz[:, :k] + delta[:, :k])
    if (low is None) != (high is None):
        raise ValueError(f"give both workspace bounds or neither; got low={low}, high={high}")
    if n > k:
        if low is None and z_limits is None:
            path = xyz[:, anchor : anchor + 1] + torch.cumsum(delta[:, k:], dim=1)  # after each action
        else:
            z_lo, z_hi = (-torch.inf, torch.inf) if z_limits is None else (float(z_limits[0]), float(z_limits[1]))
            xy_lo, xy_hi = (low, high) if low is not None else ((-torch.inf,) * 2, (torch.inf,) * 2)
            lo = torch.tensor([*xy_lo, z_lo], dtype=torch.float32, device=actions.device)
            hi = torch.tensor([*xy_hi, z_hi], dtype=torch.float32, device=actions.device)
            if not (lo[:2] < hi[:2]).all():
                raise ValueError(f"workspace bounds need low < high; got low={low}, high={high}")
            target, steps = xyz[:, anchor], []
            for t in range(k, n):
                target = torch.minimum(torch.maximum(target + delta[:, t], lo), hi)
                steps.append(target)
            path = torch.stack(steps, dim=1)
        afters.append(path)
        befores.append(torch.cat((xyz[:, anchor : anchor + 1], path[:, :-1]), dim=1))
    return torch.cat(befores, dim=1), torch.cat(afters, dim=1)


def project_points(points: torch.Tensor, matrices: torch.Tensor) -> torch.Tensor:
    """``[B, N, 3]`` world points through ``[B, V, 3, 4]`` camera matrices: ``[B, N, V, 2]`` (row, col).

    Points at or behind a camera's plane land far outside the image (their maps are zero).
    """
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be [B, N, 3]; got {tuple(points.shape)}")
    if matrices.dim() != 4 or tuple(matrices.shape[-2:]) != (3, 4) or matrices.shape[0] != points.shape[0]:
        raise ValueError(f"camera_matrices must be [B={points.shape[0]}, V, 3, 4]; got {tuple(matrices.shape)}")
    m = matrices.float()
    hom = torch.einsum("bvij,bnj->bnvi", m[..., :3], points.float()) + m[:, None, :, :, 3]
    depth = hom[..., 2]
    far = torch.full_like(depth, 1e6)
    ok = depth > 1e-6
    safe = torch.where(ok, depth, torch.ones_like(depth))
    row = torch.where(ok, hom[..., 1] / safe, far)
    col = torch.where(ok, hom[..., 0] / safe, far)
    return torch.stack((row, col), dim=-1)


def commanded_pixels(
    states: torch.Tensor,
    actions: torch.Tensor,
    camera_matrices: torch.Tensor,
    anchor: int,
    low: tuple[float, float] | None = None,
    high: tuple[float, float] | None = None,
    z_limits: tuple[float, float] | None = None,
) -> torch.Tensor:
    """``[B, N, V, 2, 2]``: the commanded fingertip pixel (row, col) before ``[..., 0, :]`` and
    after ``[..., 1, :]`` each action, in every view (:func:`commanded_positions`)."""
    before, after = commanded_positions(states, actions, anchor, low, high, z_limits)
    return torch.stack((project_points(before, camera_matrices), project_points(after, camera_matrices)), dim=3)


def render_maps(pixels: torch.Tensor, height: int, width: int, sigma: float) -> torch.Tensor:
    """``[R, K, 2]`` pixels (row, col) -> ``[R, K, H, W]`` Gaussian blobs, 1 at the centre.

    ``exp(-d^2 / (2 sigma^2))``; separable, so one outer product per map.
    """
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0 pixels; got {sigma}")
    if pixels.dim() != 3 or pixels.shape[-1] != 2:
        raise ValueError(f"pixels must be [R, K, 2]; got {tuple(pixels.shape)}")
    rows = torch.arange(height, dtype=torch.float32, device=pixels.device)
    cols = torch.arange(width, dtype=torch.float32, device=pixels.device)
    p = pixels.float().clamp(-1e4, 1e4)
    gr = torch.exp(-((rows - p[..., :1]) ** 2) / (2 * sigma**2))  # [R, K, H]
    gc = torch.exp(-((cols - p[..., 1:]) ** 2) / (2 * sigma**2))  # [R, K, W]
    return gr.unsqueeze(-1) * gc.unsqueeze(-2)
