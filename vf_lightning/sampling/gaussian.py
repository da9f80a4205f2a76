"""Gaussian action sampler: the play-data distribution of the push data set (paper §5).

Actions are Cartesian deltas of the gripper, ``[dx, dy, dz, dyaw]`` by default, drawn from a
diagonal Gaussian and held for ``action_repeat`` consecutive steps (the original's "5 actions
x repeat 3" planning horizon, and its data collection). The same object draws one action per
step during data collection (:meth:`GaussianSampler.act`) and a batch of sequences ``[M, H,
A]`` for the first CEM iteration (:meth:`GaussianSampler.sample`), so that planning explores
the distribution the model was trained on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from vf_lightning.base import Sampler

__all__ = ["DEFAULT_STD", "GaussianSampler"]

#: Per-dimension standard deviation of ``[dx, dy, dz, dyaw]`` in the original code: 0.05 in
#: x and y, 0.15 in z, pi/18 (10 degrees) in yaw.
DEFAULT_STD: tuple[float, ...] = (0.05, 0.05, 0.15, math.pi / 18)


def _as_vector(name: str, value: Sequence[float] | float | None, dim: int, default: float) -> np.ndarray:
    """A float vector of length ``dim`` from a scalar, a sequence or ``None`` (-> default)."""
    if value is None:
        return np.full(dim, default, dtype=np.float64)
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(dim, float(arr), dtype=np.float64)
    if arr.shape != (dim,):
        raise ValueError(f"{name} must be a number or a list of {dim} numbers (one per action dimension), got {list(np.atleast_1d(arr))}")
    return arr


class GaussianSampler(Sampler):
    """Diagonal-Gaussian Cartesian deltas held for ``action_repeat`` steps, clipped to bounds.

    Args:
        std: per-dimension standard deviation of one action; its length sets the action
            dimension ``A``. Default ``[0.05, 0.05, 0.15, pi/18]`` for ``[dx, dy, dz, dyaw]``
            (original). Use three numbers for an environment without yaw.
        mean: per-dimension mean (a number or ``A`` numbers); default 0.
        action_repeat: how many consecutive steps share one drawn action (original: 3).
        low: per-dimension lower bound (a number or ``A`` numbers); sampled actions are
            clipped to it. ``None`` means unbounded.
        high: per-dimension upper bound, as ``low``.
    """

    def __init__(
        self,
        std: Sequence[float] = DEFAULT_STD,
        mean: Sequence[float] | float | None = None,
        action_repeat: int = 3,
        low: Sequence[float] | float | None = None,
        high: Sequence[float] | float | None = None,
    ) -> None:
        std_arr = np.atleast_1d(np.asarray(std, dtype=np.float64))
        if std_arr.ndim != 1 or std_arr.size == 0:
            raise ValueError(f"std must be a non-empty list of numbers, got {std!r}")
        if not np.all(np.isfinite(std_arr)) or np.any(std_arr < 0):
            raise ValueError(f"std must be finite and non-negative, got {std_arr.tolist()}")
        if int(action_repeat) != action_repeat or action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat!r}")
        dim = int(std_arr.size)
        self.std = std_arr
        self.mean = _as_vector("mean", mean, dim, 0.0)
        self.low = _as_vector("low", low, dim, -np.inf)
        self.high = _as_vector("high", high, dim, np.inf)
        if np.any(self.low > self.high):
            bad = [i for i in range(dim) if self.low[i] > self.high[i]]
            raise ValueError(
                f"low must be <= high in every dimension; dimensions {bad} have low "
                f"{self.low[bad].tolist()} > high {self.high[bad].tolist()}"
            )
        self.action_repeat = int(action_repeat)
        self.movement_dim = dim
        self.action_dim = dim
        self.reset()

    # ------------------------------------------------------------------ collection
    def reset(self, seed: int | None = None) -> None:
        """Start a trajectory: a fresh random stream (``seed``) and a new action at step 0."""
        self._rng = np.random.default_rng(seed)
        self._step = 0
        self._held = np.zeros(self.movement_dim)

    def _draw_movement(self) -> np.ndarray:
        """One movement action ``[movement_dim]`` from the Gaussian, clipped to the bounds."""
        raw = self.mean + self.std * self._rng.standard_normal(self.movement_dim)
        return np.clip(raw, self.low[: self.movement_dim], self.high[: self.movement_dim])

    def _next_movement(self) -> np.ndarray:
        """The movement part of this step's action: a new draw every ``action_repeat`` steps."""
        if self._step % self.action_repeat == 0:
            self._held = self._draw_movement()
        self._step += 1
        return self._held.copy()

    def act(self, state: np.ndarray) -> np.ndarray:
        """One action ``[A]`` float32 for data collection; ``state`` (``[S]``) is not used."""
        return self._next_movement().astype(np.float32)

    # ------------------------------------------------------------------ planning
    def _sample_movement(
        self, num_samples: int, horizon: int, device: torch.device, generator: torch.Generator | None
    ) -> torch.Tensor:
        """``[M, H, movement_dim]`` Gaussian deltas, each held ``action_repeat`` steps, clipped."""
        if int(num_samples) != num_samples or num_samples < 1:
            raise ValueError(f"num_samples must be an integer >= 1, got {num_samples!r}")
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        d = self.movement_dim
        num_draws = math.ceil(horizon / self.action_repeat)
        gen_device = generator.device if generator is not None else device
        noise = torch.randn(num_samples, num_draws, d, generator=generator, device=gen_device, dtype=torch.float32)
        noise = noise.to(device)
        mean = torch.as_tensor(self.mean[:d], dtype=torch.float32, device=device)
        std = torch.as_tensor(self.std[:d], dtype=torch.float32, device=device)
        low = torch.as_tensor(self.low[:d], dtype=torch.float32, device=device)
        high = torch.as_tensor(self.high[:d], dtype=torch.float32, device=device)
        draws = torch.clamp(mean + std * noise, min=low, max=high)
        return draws.repeat_interleave(self.action_repeat, dim=1)[:, :horizon]

    def sample(
        self,
        num_samples: int,
        horizon: int,
        state: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """``[M, H, A]`` float32 action sequences on ``state``'s device (CPU if ``None``)."""
        device = state.device if isinstance(state, torch.Tensor) else torch.device("cpu")
        return self._sample_movement(num_samples, horizon, device, generator)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(std={self.std.tolist()}, mean={self.mean.tolist()}, "
            f"action_repeat={self.action_repeat}, low={self.low.tolist()}, high={self.high.tolist()})"
        )
