"""The only place planning sees models: batched rollouts of candidate action sequences.

A :class:`Predictor` turns the current planning context and ``M`` candidate action sequences
into a :class:`~vf_lightning.base.Rollout` that costs can score:

* :class:`VideoPredictor` wraps a trained action-conditioned video predictor (the SNA/DNA
  network of :mod:`vf_lightning.models.sna`, or any ``nn.Module`` with the same batched
  ``rollout(context_images, context_states, actions, pixel_distributions)``); all ``M``
  sequences go through the network in one batched call (optionally in fixed-size chunks to
  bound memory) under ``torch.inference_mode``, never one sample at a time.
* :class:`EnsemblePredictor` averages several predictors' rollouts (an equal-weight mixture
  of their designated-pixel distributions), so a cost linear in the distributions, like
  ``pixel_distance`` and ``registration``, scores each sample by its mean cost over the
  members: CEM cannot pick a sample for one model's idiosyncratic error.
* :class:`SimulatorPredictor` is the oracle ("simulator-as-model" row of the benchmark): it
  restores the simulator's exact state and executes each candidate in MuJoCo itself, reading
  where the designated objects go from the simulator's ground truth. MuJoCo steps one state
  at a time, so this one loops over samples; it is an upper bound, not a model.
* :class:`RegistrationModel` wraps the registration network of
  :mod:`vf_lightning.models.registration` for the registration tracker.

Checkpoints are loaded with :func:`load_module`: a Lightning checkpoint (``.ckpt``, loaded
through the LightningModule class named in the config or stored in the checkpoint) whose
module exposes the network as an attribute, or the network itself.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from vf_lightning.base import Rollout
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
from vf_lightning.precision import resolve_conv_backend, resolve_precision, use_conv_backend
from vf_lightning.registry import import_class_path

__all__ = [
    "EnsemblePredictor",
    "PlanningContext",
    "Predictor",
    "RegistrationModel",
    "SimulatorPredictor",
    "VideoPredictor",
    "find_submodule",
    "load_module",
]


@dataclass
class PlanningContext:
    """What a predictor conditions on at one replanning step.

    Attributes:
        images: ``[Tc, V, C, Hh, Ww]`` float in [0, 1]: the last ``Tc`` real frames, the last
            one being the current observation.
        states: ``[Tc, S]`` robot states of those frames, or ``None``.
        actions: ``[Tc - 1, A]`` actions executed between those frames, or ``None`` (at rest).
        sim_state: the simulator snapshot of the current frame (oracle predictor only).
        designated_objects: ``[P]`` object index of each designated pixel (oracle only).
        camera_matrices: ``[V, 3, 4]`` the cameras' calibration, or ``None``; predictors that
            draw action maps (``SNAPredictor(action_map_sigma > 0)``) need it and ``states``.
        extras: anything else.
    """

    images: torch.Tensor
    states: torch.Tensor | None = None
    actions: torch.Tensor | None = None
    sim_state: Any = None
    designated_objects: Sequence[int] | None = None
    camera_matrices: torch.Tensor | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_history(
        cls,
        frames: Sequence[torch.Tensor],
        states: Sequence[Any],
        executed: Sequence[torch.Tensor],
        context_frames: int,
        action_dim: int,
        sim_state: Any = None,
        designated_objects: Sequence[int] | None = None,
        camera_matrices: torch.Tensor | None = None,
    ) -> PlanningContext:
        """The context of the current step from an episode's history.

        Args:
            frames: every real frame so far, ``[V, C, Hh, Ww]`` each, the current one last.
            states: their robot states ``[S]`` (empty: no states).
            executed: the actions ``[A]`` executed between them.
            context_frames: ``Tc``; before ``Tc`` frames exist, the first is repeated, at rest
                (zero actions).
        """
        tc = int(context_frames)
        if tc < 1:
            raise ValueError(f"context_frames must be >= 1; got {context_frames}")
        recent = list(frames[-tc:])
        recent = [frames[0]] * (tc - len(recent)) + recent
        acts = list(executed[-(tc - 1):]) if tc > 1 else []
        acts = [torch.zeros(action_dim)] * (tc - 1 - len(acts)) + acts
        stacked_states = None
        if len(states):
            st = list(states[-tc:])
            st = [states[0]] * (tc - len(st)) + st
            stacked_states = torch.stack([torch.as_tensor(s, dtype=torch.float32) for s in st])
        return cls(
            images=torch.stack(recent),
            states=stacked_states,
            actions=torch.stack(acts) if tc > 1 else None,
            sim_state=sim_state,
            designated_objects=designated_objects,
            camera_matrices=None if camera_matrices is None else torch.as_tensor(camera_matrices, dtype=torch.float32),
        )


class Predictor(ABC):
    """Batched rollouts ``[M, H, A] -> Rollout`` for the planner."""

    #: frames the predictor wants in :attr:`PlanningContext.images`.
    context_frames: int = 1

    @abstractmethod
    def rollout(
        self, context: PlanningContext, actions: torch.Tensor, pixel_distributions: torch.Tensor | None
    ) -> Rollout:
        """Predict the futures of ``M`` action sequences.

        Args:
            context: the current context.
            actions: ``[M, H, A]`` candidate per-step action sequences.
            pixel_distributions: ``[V, P, Hh, Ww]`` where each designated pixel is now.

        Returns:
            A :class:`Rollout` with ``pixel_distributions [M, H, V, P, Hh, Ww]`` (when given
            pixels) and, if the predictor makes them, ``images [M, H, V, C, Hh, Ww]``.
        """


def load_module(path: str | Path, class_path: str | None = None, map_location: str = "cpu") -> nn.Module:
    """Load a trained module from a checkpoint file, in eval mode.

    Args:
        path: a Lightning ``.ckpt`` (``state_dict`` + ``hyper_parameters``) or a file saved
            with ``torch.save(module)``.
        class_path: ``package.module.Class`` of the LightningModule that wrote a Lightning
            checkpoint; if ``None``, the checkpoint must hold the pickled module itself.
        map_location: device to load onto.

    Returns:
        The module, ``.eval()``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    if class_path is not None:
        cls = import_class_path(class_path)
        if not hasattr(cls, "load_from_checkpoint"):
            raise TypeError(f"{class_path!r} is not a LightningModule (no load_from_checkpoint)")
        module = cls.load_from_checkpoint(str(path), map_location=map_location)
    else:
        obj = torch.load(str(path), map_location=map_location, weights_only=False)
        if not isinstance(obj, nn.Module):
            keys = sorted(obj)[:8] if isinstance(obj, dict) else type(obj).__name__
            raise ValueError(
                f"checkpoint {str(path)!r} holds {keys}, not a module; give the LightningModule's "
                f"class_path to load a Lightning checkpoint"
            )
        module = obj
    return module.eval()


def find_submodule(module: nn.Module, method: str, names: Sequence[str] = ("model", "predictor", "network", "net")) -> nn.Module:
    """``module`` itself if it has ``method``, else its first attribute in ``names`` that does."""
    if callable(getattr(module, method, None)):
        return module
    for name in names:
        sub = getattr(module, name, None)
        if isinstance(sub, nn.Module) and callable(getattr(sub, method, None)):
            return sub
    raise TypeError(
        f"{type(module).__name__} has no {method}() and none of its attributes {list(names)} does; "
        f"expected a trained predictor network or a LightningModule wrapping one"
    )


class VideoPredictor(Predictor):
    """A trained video predictor (SNA/DNA) as the planner's model.

    Args:
        network: a module with ``rollout(context_images [1,Tc,V,C,H,W], context_states,
            actions [M,H,A], pixel_distributions [1,V,P,H,W], context_actions)`` returning an
            object with ``images`` and ``pixel_distributions`` (see
            :meth:`vf_lightning.models.sna.SNAPredictor.rollout`).
        device: where the network runs.
        chunk_size: evaluate the ``M`` samples in batches of this many (``None`` = all at
            once); each chunk is one batched call.
        return_images: keep the predicted frames (needed by image costs and GIFs).
        precision: ``"32"`` (fp32), ``"bf16"`` (autocast to bfloat16: ~1.7x faster on CPUs with
            AMX/AVX512-bf16, several times slower on CPUs without; the expected designated pixel
            stays within 0.03 px of fp32, single map entries within 0.02, measured on the trained
            291-step SNA) or ``"auto"`` (bf16 where ``device`` runs it natively, else fp32; see
            :mod:`vf_lightning.precision`). :attr:`precision` holds the resolved value.
        conv_backend: CPU convolution kernels of the rollouts: ``"onednn"`` (PyTorch's
            default), ``"native"`` (oneDNN off around the rollout: 1.2x faster fp32 rollouts
            on an AVX2 CPU) or ``"auto"`` (``"native"`` for fp32 on a CPU with NNPACK, else
            ``"onednn"``); see :func:`vf_lightning.precision.resolve_conv_backend`.
            :attr:`conv_backend` holds the resolved value.
    """

    def __init__(
        self,
        network: nn.Module,
        device: str = "cpu",
        chunk_size: int | None = None,
        return_images: bool = True,
        precision: str = "32",
        conv_backend: str = "onednn",
    ) -> None:
        if chunk_size is not None and chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1 or None; got {chunk_size}")
        self.precision = resolve_precision(precision, device)
        self.conv_backend = resolve_conv_backend(conv_backend, self.precision, device)
        self.network = find_submodule(network, "rollout").to(device).eval()
        self.device = torch.device(device)
        self.chunk_size = chunk_size
        self.return_images = return_images
        self.context_frames = int(getattr(self.network, "context_frames", 2))
        self.action_dim = getattr(self.network, "action_dim", None)
        self.use_state = bool(getattr(self.network, "use_state", False))

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str | Path,
        class_path: str | None = None,
        device: str = "cpu",
        chunk_size: int | None = None,
        return_images: bool = True,
        precision: str = "32",
        conv_backend: str = "onednn",
    ) -> VideoPredictor:
        """Load the network from a ``VideoPredictionModule`` checkpoint (``fit`` output).

        ``class_path`` names another LightningModule class instead (see :func:`load_module`).
        """
        if class_path is None:
            from vf_lightning.models.video_prediction import load_predictor

            network = load_predictor(checkpoint, device)
        else:
            network = load_module(checkpoint, class_path, device)
        return cls(network, device, chunk_size, return_images, precision, conv_backend)

    def rollout(self, context: PlanningContext, actions: torch.Tensor, pixel_distributions: torch.Tensor | None) -> Rollout:
        """All ``M`` sequences in one batched, inference-mode call (or a few chunks)."""
        if context.images.dim() != 5:
            raise ValueError(f"context.images must be [Tc, V, C, H, W]; got {tuple(context.images.shape)}")
        if context.images.shape[0] != self.context_frames:
            raise ValueError(f"the predictor needs {self.context_frames} context frames; got {context.images.shape[0]}")
        dev = self.device
        images = context.images.to(dev, torch.float32).unsqueeze(0)
        maps = int(getattr(self.network, "num_action_maps", 0))
        wants_states = self.use_state or maps > 0
        states = context.states.to(dev, torch.float32).unsqueeze(0) if (wants_states and context.states is not None) else None
        extra = {}
        if maps:
            if context.camera_matrices is None or context.states is None:
                raise ValueError(
                    f"this predictor draws action maps (action_map_sigma > 0), so the planning context needs "
                    f"the robot states and the cameras' camera_matrices [V, 3, 4]; got states "
                    f"{None if context.states is None else tuple(context.states.shape)}, camera_matrices "
                    f"{None if context.camera_matrices is None else tuple(context.camera_matrices.shape)}"
                )
            extra["camera_matrices"] = context.camera_matrices.to(dev, torch.float32).unsqueeze(0)
        past = context.actions.to(dev, torch.float32).unsqueeze(0) if context.actions is not None else None
        pd = pixel_distributions.to(dev, torch.float32).unsqueeze(0) if pixel_distributions is not None else None
        actions_dev = actions.to(dev, torch.float32)
        m = actions.shape[0]
        size = m if self.chunk_size is None else self.chunk_size
        outs_img, outs_pd = [], []
        autocast = torch.autocast(dev.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")
        with torch.inference_mode(), autocast, use_conv_backend(self.conv_backend):
            for start in range(0, m, size):
                out = self.network.rollout(images, states, actions_dev[start : start + size], pd, context_actions=past, **extra)
                if self.return_images:
                    outs_img.append(out.images.float())
                if pd is not None:
                    outs_pd.append(out.pixel_distributions.float())
        extras = {}
        if maps:  # where each sample commands the fingertip, as the action maps draw it
            extras["commanded_pixels"] = self._commanded_pixels(context, actions_dev).to(actions.device)
        return Rollout(
            actions=actions,
            images=torch.cat(outs_img) if outs_img else None,
            pixel_distributions=torch.cat(outs_pd) if outs_pd else None,
            extras=extras,
        )

    def _commanded_pixels(self, context: PlanningContext, actions: torch.Tensor) -> torch.Tensor:
        """``[M, H, V, 2]``: the commanded fingertip pixel (row, col) after each planned action in
        every view: the current state plus the running sum of the actions, clipped to the
        workspace as the network's action maps are
        (:func:`~vf_lightning.models.action_maps.commanded_pixels`), through the calibration."""
        from vf_lightning.models.action_maps import commanded_pixels

        m = actions.shape[0]
        now = context.states[-1:].to(actions.device, torch.float32).unsqueeze(0).expand(m, 1, -1)
        cams = context.camera_matrices.to(actions.device, torch.float32).unsqueeze(0).expand(m, -1, -1, -1)
        low, high = getattr(self.network, "action_map_bounds", (None, None))
        z_limits = getattr(self.network, "action_map_z_limits", None)
        return commanded_pixels(now, actions, cams, 0, low, high, z_limits)[..., 1, :]  # after each action


class EnsemblePredictor(Predictor):
    """Several predictors as one model: their rollouts averaged.

    Each member predicts all ``M`` sequences (one batched call each, in turn); the ensemble's
    ``pixel_distributions`` are the members' mean, an equal-weight mixture that stays a
    distribution, and its ``images`` the members' mean frames. The expected distance of a
    mixture is the mean of the members' expected distances, so the ``pixel_distance`` and
    ``registration`` costs of an ensemble rollout are the members' costs averaged, as in
    PETS-style ensemble planning; planning time is the members' times summed. Its ``extras``
    are those every member returns alike (``commanded_pixels``); others are left out.

    Args:
        members: two or more predictors with the same ``context_frames``.
    """

    def __init__(self, members: Sequence[Predictor]) -> None:
        members = list(members)
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 predictors; got {len(members)}")
        frames = sorted({int(getattr(m, "context_frames", 1)) for m in members})
        if len(frames) != 1:
            raise ValueError(f"the ensemble's predictors want different context_frames {frames}; they must agree")
        self.members = members
        self.context_frames = frames[0]

    def rollout(self, context: PlanningContext, actions: torch.Tensor, pixel_distributions: torch.Tensor | None) -> Rollout:
        """Every member's rollout of the same ``M`` sequences, averaged."""
        outs = [m.rollout(context, actions, pixel_distributions) for m in self.members]
        # an extra is kept where every member returns the same (the commanded fingertip pixels of
        # the same actions); one that differs or that some member lacks cannot be averaged and is
        # left out, so a cost that needs it says so by name
        extras: dict[str, torch.Tensor] = {}
        for key in sorted({k for o in outs for k in o.extras}):
            values = [o.extras.get(key) for o in outs]
            if all(v is not None for v in values) and all(torch.equal(values[0], v) for v in values[1:]):
                extras[key] = values[0]
        if pixel_distributions is not None and any(o.pixel_distributions is None for o in outs):
            missing = [type(m).__name__ for m, o in zip(self.members, outs) if o.pixel_distributions is None]
            raise ValueError(f"ensemble members {missing} returned no pixel distributions")
        images = [o.images for o in outs]
        return Rollout(
            actions=actions,
            images=torch.stack(images).mean(0) if all(i is not None for i in images) else None,
            pixel_distributions=None if pixel_distributions is None else torch.stack([o.pixel_distributions for o in outs]).mean(0),
            extras=extras,
        )


def _points(ground_truth: Any) -> np.ndarray:
    """``[N, V, 2]`` pixels of the trackable points: objects, then cloth points (if any)."""
    pts = getattr(ground_truth, "point_pixels", None)
    return np.asarray(ground_truth.object_pixels if pts is None else pts)


class SimulatorPredictor(Predictor):
    """The simulator as the model (oracle upper bound of the benchmark).

    Restores ``context.sim_state`` and executes each of the ``M`` sequences in MuJoCo, then
    reads the designated objects' ground-truth pixels after every step. Each given pixel
    distribution moves with its object and keeps its start offset from the object's reference
    pixel; with ``R * P`` distributions per view (``R`` registration sources, source-major)
    each source keeps its own offset and the rollout has ``R * P`` too.

    Args:
        env: a :class:`~vf_lightning.envs.tabletop.TabletopEnv` used only for these rollouts
            (not the one being controlled), built with the same config and scene.
        pixel_sigma: std in pixels of the predicted pixel distributions (0 = bilinear point
            mass at the true pixel).
        render_images: also render the predicted frames (slow; needed by image costs).
    """

    context_frames = 1

    def __init__(self, env: Any, pixel_sigma: float = 0.0, render_images: bool = False) -> None:
        self.env = env
        self.pixel_sigma = pixel_sigma
        self.render_images = render_images

    def rollout(self, context: PlanningContext, actions: torch.Tensor, pixel_distributions: torch.Tensor | None) -> Rollout:
        """Execute each sequence in the simulator (a loop over samples: MuJoCo is sequential)."""
        if context.sim_state is None:
            raise ValueError("SimulatorPredictor needs context.sim_state (a TabletopEnv.get_sim_state() snapshot)")
        if context.designated_objects is None:
            raise ValueError("SimulatorPredictor needs context.designated_objects: the object index of each designated pixel")
        objects = list(context.designated_objects)
        acts = actions.detach().cpu().numpy().astype(np.float64)
        m, h, _ = acts.shape
        _, v, c, hh, ww = context.images.shape
        # R estimates per designated pixel (the registration tracker's sources, source-major:
        # entry s * P + p is source s of pixel p), each following its pixel's object
        num_sources = 1
        if pixel_distributions is not None:
            n = pixel_distributions.shape[-3]
            if n % len(objects):
                raise ValueError(
                    f"SimulatorPredictor: {n} pixel distributions per view is not a multiple of the "
                    f"{len(objects)} designated objects {objects} (expected R * P, source-major)"
                )
            num_sources = n // len(objects)
        pixels = np.zeros((m, h, v, num_sources * len(objects), 2))
        frames = np.zeros((m, h, v, hh, ww, 3), np.uint8) if self.render_images else None

        def tracked(ground_truth: Any) -> np.ndarray:
            """``[V, R * P, 2]`` the designated objects' reference pixels, once per source."""
            return np.tile(_points(ground_truth)[objects].transpose(1, 0, 2), (1, num_sources, 1))

        # designated pixels need not sit on the object's reference point: each estimate keeps its offset
        self.env.set_sim_state(context.sim_state)
        offset = 0.0
        if pixel_distributions is not None:
            offset = distribution_mean(pixel_distributions).numpy() - tracked(self.env.ground_truth())
        env, physics = self.env, self.env.physics
        for i in range(m):
            env.set_sim_state(context.sim_state)
            for t in range(h):
                # what dm_control's Environment.step does, minus rendering an observation
                env.task.before_step(acts[i, t], physics)
                physics.step(env.config.substeps)
                env.task.after_step(physics)
                gt = self.env.ground_truth()
                pixels[i, t] = tracked(gt)  # [V, R * P, 2]
                if frames is not None:
                    frames[i, t] = self.env.render()
        self.env.set_sim_state(context.sim_state)
        pts = torch.as_tensor(pixels + offset, dtype=torch.float32)
        pd = points_to_distributions(pts, hh, ww, self.pixel_sigma)
        images = None
        if frames is not None:
            images = torch.as_tensor(frames).permute(0, 1, 2, 5, 3, 4).float() / 255.0
        return Rollout(actions=actions, images=images, pixel_distributions=pd)


class RegistrationModel:
    """A trained registration network ``R`` and the test-time procedure of paper §4.2.

    Args:
        network: :class:`~vf_lightning.models.registration.RegistrationNetwork` (or a
            LightningModule holding one).
        window: half width of the flow-median window around each designated pixel.
        error_window: half width of the photometric-error window (0 = the paper's point error).
        device: where the network runs.
    """

    def __init__(self, network: nn.Module, window: int = 2, error_window: int = 0, device: str = "cpu") -> None:
        self.network = find_submodule(network, "register").to(device).eval()
        self.window = window
        self.error_window = error_window
        self.device = torch.device(device)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, class_path: str | None = None, window: int = 2, error_window: int = 0, device: str = "cpu") -> RegistrationModel:
        """Load the network from a ``RegistrationModule`` checkpoint (``fit`` output).

        ``class_path`` names another LightningModule class instead (see :func:`load_module`).
        """
        if class_path is None:
            from vf_lightning.models.registration_module import load_registration_network

            return cls(load_registration_network(checkpoint, device), window, error_window, device)
        return cls(load_module(checkpoint, class_path, device), window, error_window, device)

    def track(self, current: torch.Tensor, references: torch.Tensor, reference_points: torch.Tensor):
        """Locate the references' designated pixels in the current image.

        Args:
            current: ``[V, C, H, W]`` float in [0, 1].
            references: ``[R, V, C, H, W]`` (start image, goal image).
            reference_points: ``[R, V, P, 2]`` designated pixels marked in each reference.

        Returns:
            ``(points [R, V, P, 2], errors [R, V, P])``: located pixels and photometric errors.
        """
        from vf_lightning.models.registration import track

        with torch.inference_mode():
            reg = track(
                self.network,
                current.to(self.device, torch.float32).unsqueeze(0),
                references.to(self.device, torch.float32).unsqueeze(0),
                reference_points.to(self.device, torch.float32).unsqueeze(0),
                window=self.window,
                error_window=self.error_window,
                normalize_over_points=True,
            )
        return reg.points[0].cpu(), reg.errors[0].cpu()


def _ranks(x: torch.Tensor) -> torch.Tensor:
    return torch.argsort(torch.argsort(x)).double()


def term_statistics(terms: dict[str, torch.Tensor], total: torch.Tensor) -> dict[str, float]:
    """Which of a cost's terms ranks the samples: per term ``std_<term>``, its standard deviation
    over the samples, and ``rho_<term>``, the rank correlation (Spearman, ties broken by order)
    of the term with the total cost; 0 for a term or a total that does not vary (or one sample)."""
    total = total.detach().flatten().double()
    out: dict[str, float] = {}
    for name, value in terms.items():
        v = value.detach().flatten().double()
        varies = v.numel() > 1 and bool(v.std() > 0) and bool(total.std() > 0)
        out[f"std_{name}"] = float(v.std()) if v.numel() > 1 else 0.0
        out[f"rho_{name}"] = float(torch.corrcoef(torch.stack((_ranks(v), _ranks(total))))[0, 1]) if varies else 0.0
    return out


def objective(
    predictor: Predictor,
    cost: Callable,
    context: PlanningContext,
    pixel_distributions: torch.Tensor | None,
    goal: Any,
    diagnostics: dict[str, list[float]] | None = None,
) -> Callable[[torch.Tensor], torch.Tensor]:
    """The optimizer's black box: ``actions [M, H, A] -> cost(predictor.rollout(...), goal) [M]``.

    ``diagnostics``: when given (and the rollout carries designated-pixel distributions), each
    call appends to ``diagnostics["max_pixel_motion"]`` the largest predicted displacement
    (px) of a designated pixel's expected position, from the start to the last predicted
    frame, over the samples, views and pixels. 0 for every sample means that the model
    predicted no sample moving the designated object, e.g. no contact within the horizon.
    A cost with ``last_terms`` (:class:`~vf_lightning.planning.approach_cost.ApproachCost`)
    also appends to ``diagnostics["cost_terms"]`` :func:`term_statistics` of its terms.
    """
    start = distribution_mean(pixel_distributions.float()) if pixel_distributions is not None else None  # [V, P, 2]

    def evaluate(actions: torch.Tensor) -> torch.Tensor:
        rollout = predictor.rollout(context, actions, pixel_distributions)
        if diagnostics is not None and start is not None and rollout.pixel_distributions is not None:
            final = distribution_mean(rollout.pixel_distributions[:, -1].float())  # [M, V, P, 2]
            motion = (final - start.to(final.device)).norm(dim=-1)
            diagnostics.setdefault("max_pixel_motion", []).append(float(motion.max()))
        costs = cost(rollout, goal)
        terms = getattr(cost, "last_terms", None)
        if diagnostics is not None and terms:
            diagnostics.setdefault("cost_terms", []).append(term_statistics(terms, costs))
        return costs

    return evaluate
