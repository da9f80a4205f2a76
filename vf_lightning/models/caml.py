"""Few-shot goal classifier meta-learned with CAML (paper §V-C; DESIGN.md §6).

A goal classifier ``ŷ = f(o; θ)`` says how likely an image ``o`` shows a successful end state
of a task. For a *new* task the user gives only ``K`` (= 5) positive examples ``D⁺``; the
classifier for that task is the meta-learned initialisation ``θ`` after a few gradient steps
on the cross-entropy of those positives alone (concept acquisition through meta-learning,
CAML, Grant et al.)::

    θ'_j = θ − α ∇_θ Σ_{(o_n, y_n=1) ∈ D⁺_j} L(y_n, f(o_n; θ))

Meta-training (:meth:`CAML.meta_loss`) learns ``θ`` so that this positives-only step yields a
classifier that is right on held-out positives *and negatives* of the task::

    min_θ Σ_i Σ_{(o_n, y_n) ∈ D^test_i} L(y_n, f(o_n; θ'_i))

The outer gradient flows *through* the inner update (second order, ``create_graph=True``);
the inner update is written with :func:`torch.func.functional_call` so the network's own
``nn.Parameter`` s are never modified in place.

Network (:class:`GoalClassifier`): three 3×3 convolutions (32 channels) each followed by
layer normalisation and a ReLU, a spatial soft-argmax that turns every feature map into an
expected image position (a *feature point*), and two fully connected layers down to one logit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call

__all__ = [
    "CAML",
    "DistanceHead",
    "FastWeights",
    "GoalClassifier",
    "SpatialSoftArgmax",
    "check_images",
]

#: Task-specific parameters after adaptation: parameter name (as in
#: ``GoalClassifier.named_parameters()``) -> tensor.
FastWeights = dict[str, torch.Tensor]


def check_images(name: str, images: object, channels: int | None = None) -> torch.Tensor:
    """Validate ``images: [B, C, H, W]`` float in [0, 1]; return it.

    Raises:
        TypeError: ``images`` is not a floating-point tensor.
        ValueError: wrong rank, wrong channel count, empty batch, or values outside [0, 1].
    """
    if not isinstance(images, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor [B, C, H, W], got {type(images).__name__}")
    if not images.is_floating_point():
        raise TypeError(
            f"{name} must be a float tensor in [0, 1], got dtype {images.dtype} "
            "(convert uint8 images with images.float() / 255)"
        )
    if images.ndim != 4:
        raise ValueError(f"{name} must have shape [B, C, H, W], got shape {tuple(images.shape)}")
    if images.shape[0] == 0:
        raise ValueError(f"{name} is an empty batch (shape {tuple(images.shape)})")
    if channels is not None and images.shape[1] != channels:
        raise ValueError(
            f"{name} has {images.shape[1]} channels (shape {tuple(images.shape)}), "
            f"expected {channels}"
        )
    lo, hi = (float(v) for v in images.detach().aminmax())
    if not (lo >= -1e-3 and hi <= 1 + 1e-3):  # also catches NaN
        raise ValueError(f"{name} must lie in [0, 1], got values in [{lo:.3g}, {hi:.3g}]")
    return images


class SpatialSoftArgmax(nn.Module):
    """Feature maps to feature points: the softmax-weighted mean position of each channel.

    ``softmax`` is taken over all ``H·W`` locations of a channel (divided by a learned
    temperature, as in deep spatial autoencoders); the output is the expected ``(x, y)`` in
    normalised coordinates ``[-1, 1]`` (x = column, left to right; y = row, top to bottom).

    Args:
        temperature: initial softmax temperature (learned, kept positive through its log).
        learn_temperature: make the temperature a parameter (adapted in the inner loop too).
    """

    def __init__(self, temperature: float = 1.0, learn_temperature: bool = True) -> None:
        super().__init__()
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        log_t = torch.tensor(float(temperature)).log()
        if learn_temperature:
            self.log_temperature = nn.Parameter(log_t)
        else:
            self.register_buffer("log_temperature", log_t)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``features: [B, C, H, W]`` -> feature points ``[B, 2C]`` ordered ``(x_1, y_1, x_2, ...)``."""
        b, c, h, w = features.shape
        attention = torch.softmax(features.flatten(2) / self.log_temperature.exp(), dim=-1)
        attention = attention.view(b, c, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=features.device, dtype=features.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=features.device, dtype=features.dtype)
        x = (attention.sum(dim=2) * xs).sum(dim=-1)  # [B, C]
        y = (attention.sum(dim=3) * ys).sum(dim=-1)  # [B, C]
        return torch.stack([x, y], dim=-1).flatten(1)


class DistanceHead(nn.Module):
    """Logit ``b − exp(log_scale) / 2 · Σ_j (h_j − c_j)²`` of features ``h: [B, D]`` -> ``[B, 1]``.

    ``c`` (``centre``, zeros), ``b`` (``bias``, 0) and ``log_scale`` (0) are parameters. The
    gradient of the positives' cross-entropy with respect to ``c`` is
    ``−mean_k σ(−f_k) · s · (h_k − c)``: it points from ``c`` to the examples' features, and
    with step size 1, scale 1 and confident negatives (σ(−f) ≈ 1, the state at
    initialisation) one step puts ``c`` on their mean. The inner loop of :class:`CAML` thus
    adapts the centre into a prototype of the task's examples; the outer loop learns the
    features in which that prototype separates the task's successes from its failures. (A
    mean over ``j`` instead of the sum shrinks that step by ``D``: in our runs meta-training
    then sat at chance until the learned step sizes grew, or for good.)
    """

    def __init__(self, width: int) -> None:
        super().__init__()
        if width < 1:
            raise ValueError(f"width must be >= 1, got {width!r}")
        self.centre = nn.Parameter(torch.zeros(int(width)))
        self.bias = nn.Parameter(torch.zeros(()))
        self.log_scale = nn.Parameter(torch.zeros(()))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return (self.bias - 0.5 * self.log_scale.exp() * (features - self.centre).pow(2).sum(-1)).unsqueeze(-1)


class GoalClassifier(nn.Module):
    """Success classifier ``f(o; θ)``: conv ×3 (+LayerNorm, ReLU) -> soft-argmax -> FC ×2 -> logit.

    Layer normalisation is the TF ``layer_norm`` of the original: statistics over
    ``(C, H, W)`` of each image, a learned scale and shift per channel (``GroupNorm`` with one
    group), so it does not depend on the image size.

    Args:
        in_channels: image channels (3 for RGB).
        conv_channels: output channels of each convolution (paper: three layers of 32).
        kernel_size: convolution kernel size (paper: 3).
        strides: stride of each convolution (the paper does not give them); ``(2, 2, 1)``
            gives 12×16 feature maps for 48×64 images (the soft-argmax is sub-pixel anyway)
            and keeps meta-training affordable on a CPU (~2 s per meta-batch of 8 tasks on
            one core vs ~3 s with ``(2, 1, 1)``). One entry per conv layer.
        fc_widths: widths of the hidden fully connected layers; one more linear layer maps to
            the logit (default: 2 FC layers in all).
        temperature: initial spatial-softmax temperature. The layer-normalised features have
            unit scale, so 1.0 gives an almost uniform softmax (feature points near the centre
            whatever the image) and meta-training stalls at chance; 0.1 gives sharp points.
        learn_temperature: learn the spatial-softmax temperature.
        zero_init_output: initialise the logit layer's weights to zero (MAML practice). The
            first inner step then changes the logit of an image ``x`` by
            ``α (1 − σ) (1 + h(x_s)·h(x))`` averaged over the support ``x_s`` (``h``: last
            hidden features), a learned similarity to the examples; with a random logit
            layer, meta-training on the relative tasks stayed at chance in our runs.
            (``head="linear"`` only.)
        head: the logit layer. ``"linear"`` (the paper: a fully connected layer) or
            ``"distance"`` (:class:`DistanceHead`: ``b − s/2 · Σ_j (h_j − c_j)²``, a learned
            centre ``c``). A positives-only gradient step moves ``c`` towards the examples'
            features, so one step turns the initialisation into a prototype classifier; on
            the relative tasks (with ``inner_parameters="fc"``) it reached 0.73 held-out
            accuracy where the linear one stayed at 0.55 (docs/DESIGN.md, "CAML, session
            23"). The last hidden layer then has no ReLU:
            the centre and the features live in a signed embedding.
    """

    def __init__(
        self,
        in_channels: int = 3,
        conv_channels: Sequence[int] = (32, 32, 32),
        kernel_size: int = 3,
        strides: Sequence[int] = (2, 2, 1),
        fc_widths: Sequence[int] = (64,),
        temperature: float = 0.1,
        learn_temperature: bool = True,
        zero_init_output: bool = True,
        head: Literal["linear", "distance"] = "linear",
    ) -> None:
        super().__init__()
        if head not in ("linear", "distance"):
            raise ValueError(f"head must be 'linear' or 'distance', got {head!r}")
        conv_channels = [int(c) for c in conv_channels]
        strides = [int(s) for s in strides]
        fc_widths = [int(w) for w in fc_widths]
        if in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {in_channels!r}")
        if not conv_channels or any(c < 1 for c in conv_channels):
            raise ValueError(f"conv_channels must be a non-empty list of positive ints, got {conv_channels!r}")
        if len(strides) != len(conv_channels) or any(s < 1 for s in strides):
            raise ValueError(
                f"strides={strides!r} must give one positive stride per conv layer "
                f"({len(conv_channels)} layers: conv_channels={conv_channels!r})"
            )
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be a positive odd int, got {kernel_size!r}")
        if any(w < 1 for w in fc_widths):
            raise ValueError(f"fc_widths must be positive ints, got {fc_widths!r}")
        self.in_channels = int(in_channels)
        layers: list[nn.Module] = []
        prev = self.in_channels
        for channels, stride in zip(conv_channels, strides):
            layers += [
                nn.Conv2d(prev, channels, kernel_size, stride=stride, padding=kernel_size // 2),
                nn.GroupNorm(1, channels),
                nn.ReLU(),
            ]
            prev = channels
        self.convs = nn.Sequential(*layers)
        self.soft_argmax = SpatialSoftArgmax(temperature, learn_temperature)
        fcs: list[nn.Module] = []
        width = 2 * prev
        for i, hidden in enumerate(fc_widths):
            fcs.append(nn.Linear(width, hidden))
            # the distance head measures in a signed embedding: no ReLU under it (a dead
            # ReLU layer there gives every image the same features for good)
            if head == "linear" or i < len(fc_widths) - 1:
                fcs.append(nn.ReLU())
            width = hidden
        if head == "distance":
            logit: nn.Module = DistanceHead(width)
        else:
            logit = nn.Linear(width, 1)
            if zero_init_output:
                nn.init.zeros_(logit.weight)
                nn.init.zeros_(logit.bias)
        fcs.append(logit)
        self.fc = nn.Sequential(*fcs)

    def feature_points(self, images: torch.Tensor) -> torch.Tensor:
        """``images: [B, C, H, W]`` float in [0, 1] -> feature points ``[B, 2 * conv_channels[-1]]``."""
        return self.soft_argmax(self.convs(images - 0.5))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``images: [B, C, H, W]`` float in [0, 1] -> success logits ``[B]``."""
        return self.fc(self.feature_points(images)).squeeze(-1)


class CAML(nn.Module):
    """Concept acquisition through meta-learning around a :class:`GoalClassifier`.

    Args:
        classifier: the network whose parameters are the meta-learned initialisation ``θ``.
        inner_lr: inner-loop step size ``α`` (paper / orig: ~1.0).
        train_inner_steps: gradient steps of the inner loop during meta-training (orig: 1).
        test_inner_steps: gradient steps when adapting to a new task at test time (orig: up to
            10). Used by :meth:`adapt` when it is called with ``num_steps=None`` outside
            training.
        inner_reduction: ``"mean"`` over the ``K`` positives (what MAML-derived code computes —
            its cross-entropy is divided by the batch size — and what ``α ≈ 1`` refers to) or
            ``"sum"`` (the paper's formula taken literally: ``K`` times larger steps; with
            ``α = 1`` it overshot in our runs, every query image becoming "positive").
        first_order: drop second-order terms (``create_graph=False`` in the inner loop) — the
            first-order MAML approximation, for comparison; the paper's method is second order.
        learn_inner_lr: meta-learn one step size per parameter tensor (Meta-SGD-style, in log
            space, initialised at ``inner_lr``) instead of the paper's fixed ``α``. The
            positives-only step raises every logit, and a learned bias step size lets the
            outer loop calibrate that within tens instead of hundreds of meta-steps. Learned
            step sizes receive gradients only in second-order mode.
        inner_parameters: which parameters the inner loop adapts: ``"all"`` (MAML, the
            paper) or ``"fc"`` (only the fully connected layers, names ``fc.*``: the
            convolutions and the soft-argmax become a meta-learned feature extractor, as in
            ANIL, Raghu et al. 2020; with the distance head on the relative tasks: 0.1 s per
            meta-step against 0.2, and 0.65-0.77 held-out accuracy against 0.60 with every
            layer adapted, in our runs).
    """

    def __init__(
        self,
        classifier: GoalClassifier,
        inner_lr: float = 1.0,
        train_inner_steps: int = 1,
        test_inner_steps: int = 10,
        inner_reduction: Literal["sum", "mean"] = "mean",
        first_order: bool = False,
        learn_inner_lr: bool = False,
        inner_parameters: Literal["all", "fc"] = "all",
    ) -> None:
        super().__init__()
        if not isinstance(classifier, nn.Module):
            raise TypeError(f"classifier must be an nn.Module, got {type(classifier).__name__}")
        if not inner_lr > 0:
            raise ValueError(f"inner_lr must be > 0, got {inner_lr!r}")
        if train_inner_steps < 1 or test_inner_steps < 1:
            raise ValueError(
                f"inner steps must be >= 1, got train_inner_steps={train_inner_steps!r}, "
                f"test_inner_steps={test_inner_steps!r}"
            )
        if inner_reduction not in ("sum", "mean"):
            raise ValueError(f"inner_reduction must be 'sum' or 'mean', got {inner_reduction!r}")
        if inner_parameters not in ("all", "fc"):
            raise ValueError(f"inner_parameters must be 'all' or 'fc', got {inner_parameters!r}")
        self.classifier = classifier
        self.inner_lr = float(inner_lr)
        self.train_inner_steps = int(train_inner_steps)
        self.test_inner_steps = int(test_inner_steps)
        self.inner_reduction = inner_reduction
        self.first_order = bool(first_order)
        self.learn_inner_lr = bool(learn_inner_lr)
        self._param_names = [n for n, _ in classifier.named_parameters()]
        self.inner_parameters = inner_parameters
        self._adapted_names = [n for n in self._param_names if inner_parameters == "all" or n.startswith("fc.")]
        if not self._adapted_names:
            raise ValueError(
                f"inner_parameters={inner_parameters!r} selects no parameter of {type(classifier).__name__} "
                f"(names: {self._param_names})"
            )
        if self.learn_inner_lr:
            self.log_inner_lrs = nn.Parameter(
                torch.full((len(self._param_names),), math.log(self.inner_lr))
            )

    def step_sizes(self) -> dict[str, torch.Tensor | float]:
        """Inner step size per classifier parameter name (learned tensors or the fixed ``α``)."""
        if not self.learn_inner_lr:
            return {n: self.inner_lr for n in self._param_names}
        lrs = self.log_inner_lrs.exp()
        return {n: lrs[i] for i, n in enumerate(self._param_names)}

    @property
    def in_channels(self) -> int:
        return int(getattr(self.classifier, "in_channels", 3))

    def initial_weights(self) -> FastWeights:
        """The meta-learned initialisation ``θ`` as a name -> parameter dict (not copies)."""
        return dict(self.classifier.named_parameters())

    def inner_loss(self, support_positives: torch.Tensor, weights: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Cross-entropy of the positives under ``weights`` (label 1 for all), reduced per ``inner_reduction``."""
        logits = functional_call(self.classifier, dict(weights), (support_positives,))
        losses = F.binary_cross_entropy_with_logits(logits, torch.ones_like(logits), reduction="none")
        return losses.sum() if self.inner_reduction == "sum" else losses.mean()

    def adapt(
        self,
        support_positives: torch.Tensor,
        num_steps: int | None = None,
        inner_lr: float | None = None,
        create_graph: bool | None = None,
    ) -> FastWeights:
        """Infer a task's classifier from ``K`` positive examples: ``θ' = θ − α ∇ L(D⁺)``, repeated.

        Args:
            support_positives: ``[K, C, H, W]`` float in [0, 1], images of success.
            num_steps: inner gradient steps; ``None`` = ``train_inner_steps`` in training mode,
                ``test_inner_steps`` otherwise.
            inner_lr: one step size ``α`` for all parameters; ``None`` = the module's (fixed
                ``inner_lr`` or the learned per-tensor step sizes).
            create_graph: keep the graph of the inner gradients so the outer loss can
                differentiate through them (second order); ``None`` = ``self.training and not
                first_order``. Without it, in training mode the result stays connected to ``θ``
                (first-order MAML); in eval mode it is detached.

        Returns:
            Fast weights: a dict name -> ``θ'`` tensor for :meth:`predict`. Works inside
            ``torch.no_grad`` (gradients are enabled locally); it must not be called inside
            ``torch.inference_mode``.
        """
        check_images("support_positives", support_positives, self.in_channels)
        if torch.is_inference_mode_enabled():
            raise RuntimeError(
                "CAML.adapt needs autograd and cannot run inside torch.inference_mode(); "
                "adapt once before planning (ClassifierCost does) or wrap the call in "
                "torch.inference_mode(False)"
            )
        steps = (self.train_inner_steps if self.training else self.test_inner_steps) if num_steps is None else int(num_steps)
        if steps < 0:
            raise ValueError(f"num_steps must be >= 0, got {num_steps!r}")
        if create_graph is None:
            create_graph = self.training and not self.first_order
        if inner_lr is not None:
            if not inner_lr > 0:
                raise ValueError(f"inner_lr must be > 0, got {inner_lr!r}")
            lrs: dict[str, torch.Tensor | float] = {n: float(inner_lr) for n in self._param_names}
        else:
            lrs = self.step_sizes()
            if not create_graph:
                lrs = {n: (v.detach() if isinstance(v, torch.Tensor) else v) for n, v in lrs.items()}
        # Three regimes: second order (meta-training: the graph of the inner gradients is
        # kept), first order (meta-training with first_order: θ' = θ − α·stopgrad(∇), so the
        # outer gradient reaches θ through the identity only), and detached (evaluation and
        # planning: no graph back to θ, works when θ is frozen).
        first_order = not create_graph and self.training and torch.is_grad_enabled()
        weights = self.initial_weights()
        names = self._adapted_names
        with torch.enable_grad():
            if not create_graph and not first_order:
                weights = {n: w.detach().requires_grad_(n in names) for n, w in weights.items()}
            for _ in range(steps):
                loss = self.inner_loss(support_positives, weights)
                grads = torch.autograd.grad(loss, [weights[n] for n in names], create_graph=create_graph)
                weights = dict(weights)
                if create_graph or first_order:
                    weights.update({n: weights[n] - lrs[n] * g for n, g in zip(names, grads)})
                else:
                    weights.update(
                        {n: (weights[n] - lrs[n] * g).detach().requires_grad_(True) for n, g in zip(names, grads)}
                    )
        if not create_graph and not first_order:
            weights = {n: w.detach() for n, w in weights.items()}
        return weights

    def predict(self, images: torch.Tensor, fast_weights: Mapping[str, torch.Tensor] | None = None) -> torch.Tensor:
        """Success logits of ``images: [B, C, H, W]`` (float in [0, 1]) -> ``[B]``.

        ``fast_weights`` from :meth:`adapt`; ``None`` uses the unadapted initialisation ``θ``
        (the "before adaptation" classifier).
        """
        check_images("images", images, self.in_channels)
        if fast_weights is None:
            return self.classifier(images)
        missing = set(dict(self.classifier.named_parameters())) - set(fast_weights)
        if missing:
            raise KeyError(f"fast_weights lacks parameters {sorted(missing)}; pass the dict CAML.adapt returned")
        return functional_call(self.classifier, dict(fast_weights), (images,))

    def meta_loss(
        self,
        support_positives: torch.Tensor,
        query_images: torch.Tensor,
        query_labels: torch.Tensor,
        num_steps: int | None = None,
    ) -> dict[str, torch.Tensor]:
        """Outer (meta) loss of a meta-batch of tasks.

        Args:
            support_positives: ``[N, K, C, H, W]`` float in [0, 1]: ``K`` positives per task.
            query_images: ``[N, Q, C, H, W]`` float in [0, 1]: held-out examples per task.
            query_labels: ``[N, Q]`` in {0, 1}: 1 = success (positive) for that task.
            num_steps: inner steps (default as in :meth:`adapt`).

        Returns:
            ``loss`` (mean query cross-entropy after adaptation, differentiable w.r.t. ``θ``
            through the inner loop), ``loss_before`` (query cross-entropy under ``θ``, no
            grad), ``accuracy`` / ``accuracy_before`` (query accuracy at threshold 0.5 after /
            before adaptation), ``logits`` ``[N, Q]`` after adaptation.
        """
        if support_positives.ndim != 5:
            raise ValueError(f"support_positives must be [N, K, C, H, W], got shape {tuple(support_positives.shape)}")
        if query_images.ndim != 5:
            raise ValueError(f"query_images must be [N, Q, C, H, W], got shape {tuple(query_images.shape)}")
        n, q = query_images.shape[:2]
        if support_positives.shape[0] != n or tuple(query_labels.shape) != (n, q):
            raise ValueError(
                f"inconsistent meta-batch: support_positives {tuple(support_positives.shape)}, "
                f"query_images {tuple(query_images.shape)}, query_labels {tuple(query_labels.shape)}; "
                "expected [N, K, ...], [N, Q, ...], [N, Q]"
            )
        labels = query_labels.to(query_images.dtype)
        losses, logits_after = [], []
        for task in range(n):
            fast = self.adapt(support_positives[task], num_steps=num_steps)
            logits = self.predict(query_images[task], fast)
            losses.append(F.binary_cross_entropy_with_logits(logits, labels[task]))
            logits_after.append(logits)
        logits_after_t = torch.stack(logits_after)
        with torch.no_grad():
            logits_before = self.predict(query_images.flatten(0, 1)).view(n, q)
            loss_before = F.binary_cross_entropy_with_logits(logits_before, labels)
        return {
            "loss": torch.stack(losses).mean(),
            "loss_before": loss_before,
            "accuracy": ((logits_after_t.detach() > 0) == (labels > 0.5)).float().mean(),
            "accuracy_before": ((logits_before > 0) == (labels > 0.5)).float().mean(),
            "logits": logits_after_t,
        }
