"""Online adaptation: the planning model learns from the episode it is planning in.

A video predictor trained on play data makes the same mistake replan after replan. On the
push suite the commonest one is a *phantom push*: from the goal side of a block, the model
predicts that moving the fingertip toward the goal drags the block along, the plan that
promises this wins every replan, and the real block never moves (17 of the first
fine-tune's 50 ground-truth-tracking tasks end untouched, 12 of them tasks the simulator
oracle solves; ``benchmarks/planning_results.md``, session 34). Closed-loop control already
observes what really happened: the real frames, the executed actions and where the tracker
says the designated pixels went.

:class:`AdaptivePredictor` wraps a :class:`~vf_lightning.planning.predictor.VideoPredictor`
and, before each replan, takes a few gradient steps on the episode so far: the network
unrolls open loop (as in planning) over the last ``window`` real frames from their first
``context_frames``, and is trained to reproduce the real frames (``recon_weight``, MSE) and
the tracker's designated-pixel positions (``track_weight``, squared pixel error of the
advected pixel's expected position, as the ``track_loss: squared`` training loss). The
weights are restored at the start of every episode, so each task starts from the trained
model and no task sees another's data (the optimizer state is reset too).

Which tracker supervises is the row's: the simulator's pixel for ground-truth tracking, the
registration network's for registration. With predictor propagation the "track" is the
model's own prediction, so only the image term carries information there.

This is per-episode fine-tuning of the whole network (mbrl-lib's online model training,
done inside one episode), not meta-learned adaptation: the network was not trained to adapt.

Measured in session 34 it is not an improvement: on replayed episodes it learns what it sees,
but closed loop the ground-truth row solved 7 of 32 tasks against 15 without it (the adapted
model predicts bigger pushes and the plans stop short), so ``predictor.adaptation`` is off by
default.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from vf_lightning.base import Rollout
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
from vf_lightning.planning.predictor import PlanningContext, Predictor, VideoPredictor

__all__ = ["AdaptivePredictor", "EpisodeHistory", "build_adaptive", "stack_history"]


class EpisodeHistory:
    """What the controller has seen of the episode so far, as tensors.

    Attributes:
        frames: ``[T, V, C, H, W]`` the real frames, the current one last.
        actions: ``[T - 1, A]`` the actions executed between them.
        states: ``[T, S]`` robot states, or ``None``.
        pixels: ``[T, V, P, 2]`` where the tracker put each designated pixel in each frame
            (one point per pixel: :func:`~vf_lightning.planning.mpc.estimate_points`), or ``None``.
        camera_matrices: ``[V, 3, 4]``, or ``None``.
    """

    def __init__(
        self,
        frames: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor | None = None,
        pixels: torch.Tensor | None = None,
        camera_matrices: torch.Tensor | None = None,
    ) -> None:
        if frames.dim() != 5:
            raise ValueError(f"frames must be [T, V, C, H, W]; got {tuple(frames.shape)}")
        t = frames.shape[0]
        if actions.dim() != 2 or actions.shape[0] != t - 1:
            raise ValueError(f"actions must be [T - 1, A] = [{t - 1}, A] for {t} frames; got {tuple(actions.shape)}")
        if states is not None and states.shape[0] != t:
            raise ValueError(f"states must have one row per frame ({t}); got {tuple(states.shape)}")
        if pixels is not None and (pixels.dim() != 4 or pixels.shape[0] != t or pixels.shape[1] != frames.shape[1] or pixels.shape[-1] != 2):
            raise ValueError(f"pixels must be [T, V, P, 2] = [{t}, {frames.shape[1]}, P, 2]; got {tuple(pixels.shape)}")
        self.frames, self.actions, self.states, self.pixels, self.camera_matrices = frames, actions, states, pixels, camera_matrices

    def __len__(self) -> int:
        return int(self.frames.shape[0])


class AdaptivePredictor(Predictor):
    """A video predictor that fine-tunes itself on the current episode before each replan.

    Args:
        base: the trained predictor; its network's weights change during an episode and are
            restored by :meth:`reset_episode`.
        steps: gradient steps per replan (0 turns adaptation off: the base predictor exactly).
        lr: Adam learning rate of the adaptation (the first fine-tune ran 3e-4 decaying to 3e-5;
            on replayed push episodes 3e-4 overfits, 1e-4 and 3e-5 do not: session 34).
        window: the last this many real frames are the training sequence (at least
            ``context_frames + 1``; 15 = the planning sequences' length).
        recon_weight: weight of the frames' mean squared error.
        track_weight: weight of the designated pixels' squared error in pixels (the push
            fine-tune's ``track_weight``, 0.01); 0 = images only.
        max_grad_norm: clip the gradient's global norm to this (``None``: no clipping).
        precision: ``"32"`` or ``"bf16"`` (autocast, as the base's rollouts); ``None`` = the base's.
    """

    def __init__(
        self,
        base: VideoPredictor,
        steps: int = 3,
        lr: float = 1e-4,
        window: int = 15,
        recon_weight: float = 1.0,
        track_weight: float = 0.01,
        max_grad_norm: float | None = 1.0,
        precision: str | None = None,
    ) -> None:
        if not isinstance(base, VideoPredictor):
            raise TypeError(f"AdaptivePredictor adapts a VideoPredictor (a trained network); got {type(base).__name__}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"adaptation steps must be a whole number >= 0; got {steps!r}")
        if not lr > 0:
            raise ValueError(f"adaptation lr must be > 0; got {lr!r}")
        if isinstance(window, bool) or not isinstance(window, int) or window < base.context_frames + 1:
            raise ValueError(f"adaptation window must be a whole number >= context_frames + 1 = {base.context_frames + 1}; got {window!r}")
        if recon_weight < 0 or track_weight < 0 or recon_weight + track_weight == 0:
            raise ValueError(f"recon_weight and track_weight must be >= 0 and not both 0; got {recon_weight!r}, {track_weight!r}")
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be > 0 or None; got {max_grad_norm!r}")
        if precision not in (None, "32", "bf16"):
            raise ValueError(f"adaptation precision must be '32', 'bf16' or None (the base's); got {precision!r}")
        self.base = base
        self.network = base.network
        self.context_frames = base.context_frames
        self.steps, self.lr, self.window = steps, float(lr), window
        self.recon_weight, self.track_weight = float(recon_weight), float(track_weight)
        self.max_grad_norm = max_grad_norm
        self.precision = base.precision if precision is None else precision
        self._initial = {k: v.detach().clone() for k, v in self.network.state_dict().items()}
        for parameter in self.network.parameters():  # loaded frozen for planning; this wrapper trains them
            parameter.requires_grad_(True)
        self._optimizer: torch.optim.Optimizer | None = None
        #: diagnostics of the last :meth:`adapt` call (losses before and after, seconds)
        self.last: dict[str, float] = {}

    def reset_episode(self) -> None:
        """Restore the trained weights and forget the optimizer state (a new episode)."""
        self.network.load_state_dict(self._initial)
        self._optimizer = None
        self.last = {}

    def rollout(self, context: PlanningContext, actions: torch.Tensor, pixel_distributions: torch.Tensor | None) -> Rollout:
        return self.base.rollout(context, actions, pixel_distributions)

    def _loss(self, history: EpisodeHistory) -> tuple[torch.Tensor, dict[str, float]]:
        net, dev = self.network, self.base.device
        t0 = max(0, len(history) - self.window)
        images = history.frames[t0:].to(dev, torch.float32).unsqueeze(0)  # [1, T, V, C, H, W]
        actions = history.actions[t0:].to(dev, torch.float32).unsqueeze(0)
        states = None if history.states is None else history.states[t0:].to(dev, torch.float32).unsqueeze(0)
        cams = None if history.camera_matrices is None else history.camera_matrices.to(dev, torch.float32).unsqueeze(0)
        c = self.context_frames
        use_track = self.track_weight > 0 and history.pixels is not None
        start = None
        if use_track:
            pixels = history.pixels[t0:].to(dev, torch.float32)  # [T, V, P, 2]
            start = points_to_distributions(pixels[c - 1], images.shape[-2], images.shape[-1]).unsqueeze(0)
        wants_states = self.base.use_state or int(getattr(net, "num_action_maps", 0)) > 0
        autocast = torch.autocast(dev.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")
        with autocast:
            out = net(images, actions, states if wants_states else None, pixel_distributions=start,
                      ground_truth_mask=None, keep_internals=False, camera_matrices=cams)
        recon = F.mse_loss(out.images.float(), images[:, 1:])
        loss = self.recon_weight * recon
        parts = {"recon": float(recon.detach())}
        if use_track:
            predicted = distribution_mean(out.pixel_distributions[0, c - 1 :].float())  # [T - c, V, P, 2]
            squared = (predicted - pixels[c:]).pow(2).sum(-1)
            track = squared.mean()
            loss = loss + self.track_weight * track
            parts["track_px"] = float(squared.detach().sqrt().mean())
        parts["loss"] = float(loss.detach())
        return loss, parts

    def adapt(self, history: EpisodeHistory) -> dict[str, float]:
        """Take :attr:`steps` gradient steps on the episode.

        Returns the losses of the first step (``loss``, ``recon``, ``track_px``: the model as
        it was) and of the last (``*_last``, before its update), ``seconds`` (wall) and ``cpu_seconds``
        (this process's CPU time, as :attr:`~vf_lightning.planning.mpc.PlanInfo.planning_cpu_seconds`); ``{}`` (and
        nothing done) before ``context_frames + 1`` frames exist or with 0 steps.
        """
        if self.steps == 0 or len(history) < self.context_frames + 1:
            self.last = {}
            return {}
        start, cpu_start = time.perf_counter(), time.process_time()
        if self._optimizer is None:
            self._optimizer = torch.optim.Adam(self.network.parameters(), lr=self.lr)
        first: dict[str, float] = {}
        parts: dict[str, float] = {}
        with torch.enable_grad():
            for i in range(self.steps):
                loss, parts = self._loss(history)
                if i == 0:
                    first = parts
                self._optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if self.max_grad_norm is not None:
                    torch.nn.utils.clip_grad_norm_(self.network.parameters(), self.max_grad_norm)
                self._optimizer.step()
        self._optimizer.zero_grad(set_to_none=True)
        result = {**first, **{f"{k}_last": v for k, v in parts.items()}, "seconds": time.perf_counter() - start,
                  "cpu_seconds": time.process_time() - cpu_start}
        self.last = result
        return result


def build_adaptive(base: Predictor, options: dict[str, Any] | None, where: str = "predictor.adaptation") -> Predictor:
    """``base`` wrapped in an :class:`AdaptivePredictor` with ``options`` (``None``: ``base`` itself).

    ``options`` are :class:`AdaptivePredictor`'s keyword arguments; unknown keys are refused by name.
    """
    if options is None:
        return base
    if not isinstance(options, dict):
        raise ValueError(f"{where} must be a mapping of AdaptivePredictor options or null; got {options!r}")
    allowed = [name for name in inspect.signature(AdaptivePredictor).parameters if name != "base"]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown option(s) {unknown}; expected some of {allowed}")
    if not isinstance(base, VideoPredictor):
        raise ValueError(f"{where} adapts one trained predictor; got {type(base).__name__} (an ensemble or the simulator cannot adapt)")
    return AdaptivePredictor(base, **options)


def stack_history(
    frames: Sequence[torch.Tensor],
    executed: Sequence[torch.Tensor],
    states: Sequence[Any],
    pixels: Sequence[torch.Tensor] | None,
    camera_matrices: Any,
) -> EpisodeHistory:
    """An :class:`EpisodeHistory` from the controller's lists (``pixels`` one ``[V, P, 2]`` per frame)."""
    return EpisodeHistory(
        torch.stack([f.float() for f in frames]),
        torch.stack([torch.as_tensor(a, dtype=torch.float32) for a in executed]) if len(executed) else torch.zeros(0, 0),
        torch.stack([torch.as_tensor(s, dtype=torch.float32) for s in states]) if len(states) == len(frames) and len(states) else None,
        None if pixels is None or len(pixels) != len(frames) else torch.stack([p.float() for p in pixels]),
        None if camera_matrices is None else torch.as_tensor(camera_matrices, dtype=torch.float32),
    )
