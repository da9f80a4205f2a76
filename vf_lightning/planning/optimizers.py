"""Sampling-based trajectory optimizers: CEM (the paper's), iCEM and MPPI.

Each optimizer minimises a batched black-box objective ``objective(actions[M, H, A]) -> [M]``
and knows nothing about images, models or costs (mbrl-lib's split; the objective hides the
predictor and the cost). The controller (:mod:`vf_lightning.planning.mpc`) adds the receding
horizon and the warm start between real-world steps.

Shared machinery (:class:`SamplingOptimizer`):

* **Action repeat** (paper Alg. 1 with the original code's ``nactions=5, repeat=3``): the
  optimizer searches over ``D = ceil(H / action_repeat)`` *decision* actions; each is repeated
  ``action_repeat`` times and the result cut to the ``H`` per-step actions the objective sees.
  Means, standard deviations and plans cross the public interface at the per-step level
  ``[H, A]``.
* **Admissible range** (paper §6: "check if sampled actions are within admissible range,
  otherwise resample"): with ``action_low``/``action_high`` set, a sampled sequence with any
  entry outside the box is redrawn (``inadmissible="resample"``, up to
  ``max_resample_rounds`` times, then the entries still outside alone as often again;
  sequences still outside are then rejected), or rejected at
  once (``"reject"``: it is never evaluated and can never be an elite), or clipped to the box
  (``"clip"``, only when configured).
* **Warm start** (paper Appendix "Improvements of the CEM-optimizer"):
  :meth:`SamplingOptimizer.warm_start` builds the first-iteration distribution of the next
  real-world step from the previous best plan: its mean is that plan shifted by the executed
  steps, its standard deviation is reduced (``warm_start_std_factor``) everywhere except at
  the end of the horizon, which keeps the full ``initial_std`` so that the last step can still
  explore.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import torch

from vf_lightning.base import OptimizationResult, Optimizer, Sampler

__all__ = [
    "CEM",
    "ICEM",
    "MPPI",
    "SamplingOptimizer",
    "colored_noise",
    "shifted_warm_start",
]

Objective = Callable[[torch.Tensor], torch.Tensor]
InadmissiblePolicy = Literal["resample", "reject", "clip"]


def shifted_warm_start(
    previous_plan: torch.Tensor,
    shift: int,
    full_std: torch.Tensor,
    std_factor: float,
    fill_mean: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's warm-start distribution for the first CEM iteration.

    Mean = the previous best plan without its first ``shift`` (already executed) actions,
    padded at the end with ``fill_mean``; std = ``std_factor * full_std`` for the steps taken
    from the previous plan and the full ``full_std`` for the padded steps at the end of the
    horizon (at least the last one), so the end of the horizon keeps exploring.

    Args:
        previous_plan: ``[H, A]`` best per-step action sequence of the previous replanning step.
        shift: how many of its actions were executed since (``1 <= shift <= H``).
        full_std: ``[A]`` or ``[H, A]`` the un-reduced standard deviation.
        std_factor: multiplier in ``(0, 1]`` for the reduced entries.
        fill_mean: ``[A]`` mean of the padded steps; zeros (the paper's ``N(0, I)``) if ``None``.

    Returns:
        ``(mean, std)``, each ``[H, A]``.
    """
    if previous_plan.dim() != 2:
        raise ValueError(f"previous_plan must be [H, A]; got shape {tuple(previous_plan.shape)}")
    horizon, action_dim = previous_plan.shape
    if not 1 <= shift <= horizon:
        raise ValueError(f"shift must be in [1, H={horizon}]; got {shift}")
    if not 0.0 < std_factor <= 1.0:
        raise ValueError(f"std_factor must be in (0, 1]; got {std_factor}")
    full = full_std.to(previous_plan).expand(horizon, action_dim)
    mean = torch.empty_like(previous_plan)
    mean[: horizon - shift] = previous_plan[shift:]
    mean[horizon - shift :] = 0.0 if fill_mean is None else fill_mean.to(previous_plan)
    std = full.clone()
    std[: horizon - shift] *= std_factor
    return mean, std


def colored_noise(
    beta: float,
    num_samples: int,
    length: int,
    action_dim: int,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Zero-mean, unit-variance Gaussian noise with power spectrum ``~ 1/f**beta`` over time.

    ``beta = 0`` is white noise; larger ``beta`` gives smoother, more temporally correlated
    sequences (iCEM, Pinneri et al. 2020). Built by shaping white noise in the frequency
    domain; the lowest frequency's amplitude is reused for the DC term so ``beta > 0`` stays
    finite, and the result is divided by its exact marginal standard deviation.

    Returns:
        ``[num_samples, length, action_dim]``.
    """
    if beta < 0:
        raise ValueError(f"coloured-noise exponent beta must be >= 0; got {beta}")
    if length < 1:
        raise ValueError(f"length must be >= 1; got {length}")
    if length == 1 or beta == 0:
        return torch.randn(num_samples, length, action_dim, generator=generator, device=device, dtype=dtype)
    freqs = torch.fft.rfftfreq(length, dtype=torch.float64)
    freqs[0] = freqs[1]
    scale = freqs.pow(-beta / 2.0)
    real = torch.randn(num_samples, action_dim, scale.numel(), generator=generator, device=device, dtype=torch.float64)
    imag = torch.randn(num_samples, action_dim, scale.numel(), generator=generator, device=device, dtype=torch.float64)
    scale = scale.to(real.device)
    if length % 2 == 0:
        imag[..., -1] = 0.0  # the Nyquist term of a real signal is real
    imag[..., 0] = 0.0
    spectrum = torch.complex(real * scale, imag * scale)
    signal = torch.fft.irfft(spectrum, n=length, dim=-1)
    # exact marginal variance of irfft: (s_0^2 + 4 sum_mid s_k^2 + [s_nyq^2]) / n^2
    s2 = scale.pow(2)
    if length % 2 == 0:
        var = s2[0] + 4.0 * s2[1:-1].sum() + s2[-1]
    else:
        var = s2[0] + 4.0 * s2[1:].sum()
    signal = signal / (var.sqrt() / length)
    return signal.transpose(1, 2).to(dtype).contiguous()


def _as_vector(value: float | Sequence[float] | None, name: str) -> torch.Tensor | None:
    if value is None:
        return None
    t = torch.as_tensor(value, dtype=torch.float32)
    if t.dim() > 1:
        raise ValueError(f"{name} must be a float or a list of floats (one per action dimension); got {value!r}")
    return t


def _format_bound(bound: torch.Tensor | None) -> str:
    return "None" if bound is None else "[" + ", ".join(f"{v:g}" for v in bound.reshape(-1).tolist()) + "]"


def _median_finite(costs: torch.Tensor) -> float:
    """Median of the evaluated (finite) costs: ``median - best`` says how much the objective
    separated the samples (0 = the best sample is no better than the median one)."""
    finite = costs[torch.isfinite(costs)]
    return float(finite.median()) if finite.numel() else math.inf


class SamplingOptimizer(Optimizer):
    """Shared machinery: decision space with action repeat, admissible range, warm start.

    Args:
        num_samples: ``M``, action sequences evaluated per iteration.
        num_iterations: optimisation iterations per replanning step.
        action_repeat: each decision action is applied this many consecutive steps.
        initial_std: std of the first-iteration Gaussian when no sampler is given, and the
            full std of a warm start (float, or one value per action dimension).
        warm_start_std_factor: the std multiplier for the first ``T-1`` steps of a warm start.
        action_low: lower bound of the admissible range per action dimension (or one float);
            ``None`` = unbounded.
        action_high: upper bound of the admissible range (as ``action_low``).
        inadmissible: what to do with a sampled sequence outside the admissible range:
            ``"resample"`` it, ``"reject"`` it (never evaluated), or ``"clip"`` it.
        max_resample_rounds: how often ``"resample"`` redraws before rejecting what is left.
        min_std: floor on refitted standard deviations (keeps the distribution proper).
    """

    def __init__(
        self,
        num_samples: int = 200,
        num_iterations: int = 3,
        action_repeat: int = 3,
        initial_std: float | list[float] = 1.0,
        warm_start_std_factor: float = 0.5,
        action_low: float | list[float] | None = None,
        action_high: float | list[float] | None = None,
        inadmissible: InadmissiblePolicy = "resample",
        max_resample_rounds: int = 20,
        min_std: float = 1e-4,
    ) -> None:
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1; got {num_samples}")
        if num_iterations < 1:
            raise ValueError(f"num_iterations must be >= 1; got {num_iterations}")
        if action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1; got {action_repeat}")
        if inadmissible not in ("resample", "reject", "clip"):
            raise ValueError(f"inadmissible must be 'resample', 'reject' or 'clip'; got {inadmissible!r}")
        if not 0.0 < warm_start_std_factor <= 1.0:
            raise ValueError(f"warm_start_std_factor must be in (0, 1]; got {warm_start_std_factor}")
        if max_resample_rounds < 0:
            raise ValueError(f"max_resample_rounds must be >= 0; got {max_resample_rounds}")
        self.num_samples = num_samples
        self.num_iterations = num_iterations
        self.action_repeat = action_repeat
        self.initial_std = _as_vector(initial_std, "initial_std")
        if (self.initial_std <= 0).any():
            raise ValueError(f"initial_std must be > 0; got {initial_std!r}")
        self.warm_start_std_factor = warm_start_std_factor
        self.action_low = _as_vector(action_low, "action_low")
        self.action_high = _as_vector(action_high, "action_high")
        if self.action_low is not None and self.action_high is not None and (self.action_low >= self.action_high).any():
            raise ValueError(f"action_low must be < action_high in every dimension; got {action_low!r} and {action_high!r}")
        self.inadmissible = inadmissible
        self.max_resample_rounds = max_resample_rounds
        self.min_std = min_std

    # ---- decision space -------------------------------------------------------------------
    def num_decisions(self, horizon: int) -> int:
        """``D = ceil(H / action_repeat)`` decision actions for ``H`` per-step actions."""
        return math.ceil(horizon / self.action_repeat)

    def expand(self, decisions: torch.Tensor, horizon: int) -> torch.Tensor:
        """``[..., D, A]`` decision actions -> ``[..., H, A]`` per-step actions (repeat, cut)."""
        return decisions.repeat_interleave(self.action_repeat, dim=-2)[..., :horizon, :]

    def _reduce_mean(self, per_step: torch.Tensor, horizon: int) -> torch.Tensor:
        """``[H, A]`` -> ``[D, A]``: the mean of each repeat block."""
        d = self.num_decisions(horizon)
        pad = d * self.action_repeat - horizon
        if pad:
            per_step = torch.cat([per_step, per_step[-1:].expand(pad, -1)], 0)
        return per_step.view(d, self.action_repeat, -1).mean(1)

    def _reduce_std(self, per_step: torch.Tensor, horizon: int) -> torch.Tensor:
        """``[H, A]`` -> ``[D, A]``: the largest std in each repeat block."""
        d = self.num_decisions(horizon)
        pad = d * self.action_repeat - horizon
        if pad:
            per_step = torch.cat([per_step, per_step[-1:].expand(pad, -1)], 0)
        return per_step.view(d, self.action_repeat, -1).amax(1)

    def _full_std(self, action_dim: int) -> torch.Tensor:
        std = self.initial_std
        if std.numel() not in (1, action_dim):
            raise ValueError(f"initial_std has {std.numel()} values; expected 1 or action_dim={action_dim}")
        return std.expand(action_dim).clone()

    # ---- warm start ------------------------------------------------------------------------
    def warm_start(self, previous: OptimizationResult, shift: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """First-iteration ``(mean, std)``, each ``[H, A]``, for the next replanning step.

        With ``action_repeat > 1`` and a shift of whole repeat blocks, the plan is shifted in
        decision space: mean = the previous best decisions without the executed ones, then 0;
        std = ``warm_start_std_factor * initial_std`` for the kept decisions, ``initial_std``
        for the new ones (at least the last), each repeated over its block.

        Args:
            previous: the result of the previous replanning step.
            shift: per-step actions executed since that plan was made.
        """
        plan = previous.best_actions
        full_std = self._full_std(plan.shape[-1]).to(plan)
        r = self.action_repeat
        if r > 1 and shift % r == 0:
            # Shift whole decisions (the paper's warm start over its 5 decisions x repeat 3): the
            # kept decisions keep their values at the reduced std and only the new last decision
            # starts at N(0, full std). Shifting the per-step plan instead would, whenever H is
            # not a multiple of the repeat (H = 13, repeat 3), merge the last kept decision's
            # remaining step with the padding: that decision came out at a third of its value
            # and with the full std.
            horizon = plan.shape[0]
            mean, std = shifted_warm_start(plan[::r], shift // r, full_std, self.warm_start_std_factor)
            return self.expand(mean, horizon), self.expand(std, horizon)
        # a shift within a repeat block (replan_every not a multiple of action_repeat): the
        # per-step plan shifted, each block of the new grid then taking its mean (optimize)
        return shifted_warm_start(plan, shift, full_std, self.warm_start_std_factor)

    # ---- admissible range ------------------------------------------------------------------
    def _bounds(self, action_dim: int, like: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        out = []
        for name, b in (("action_low", self.action_low), ("action_high", self.action_high)):
            if b is not None and b.numel() not in (1, action_dim):
                raise ValueError(f"{name} has {b.numel()} values; expected 1 or action_dim={action_dim}")
            out.append(None if b is None else b.to(like).expand(action_dim))
        return out[0], out[1]

    def _admissible(self, x: torch.Tensor, low: torch.Tensor | None, high: torch.Tensor | None) -> torch.Tensor:
        ok = torch.ones(x.shape[0], dtype=torch.bool, device=x.device)
        if low is not None:
            ok &= (x >= low).flatten(1).all(1)
        if high is not None:
            ok &= (x <= high).flatten(1).all(1)
        return ok

    def _draw(
        self, draw: Callable[[int], torch.Tensor], n: int, action_dim: int, elementwise: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` decision sequences ``[n, D, A]`` and the mask ``[n]`` of admissible ones.

        ``elementwise=True`` (diagonal Gaussians only) redraws just the out-of-range entries,
        which samples the exact truncated Gaussian; otherwise whole sequences are redrawn, which
        keeps whatever correlation the proposal has (samplers, coloured noise).
        """
        x = draw(n)
        low, high = self._bounds(action_dim, x)
        if low is None and high is None:
            return x, torch.ones(n, dtype=torch.bool, device=x.device)
        if self.inadmissible == "clip":
            return x.clamp(min=low, max=high), torch.ones(n, dtype=torch.bool, device=x.device)
        ok = self._admissible(x, low, high)
        if self.inadmissible == "resample":

            def redraw_entries(x: torch.Tensor) -> torch.Tensor:
                outside = torch.zeros_like(x, dtype=torch.bool)
                if low is not None:
                    outside |= x < low
                if high is not None:
                    outside |= x > high
                return torch.where(outside, draw(n), x)

            for _ in range(self.max_resample_rounds):
                bad = ~ok
                num_bad = int(bad.sum())
                if num_bad == 0:
                    break
                if elementwise:
                    x = redraw_entries(x)
                else:
                    x[bad] = draw(num_bad)
                ok = self._admissible(x, low, high)
            if not elementwise:
                # A proposal mean on the bound (elites pressed against the box) leaves whole
                # sequences admissible with a chance of ~2**-entries: redraw what is still
                # out entry by entry, the truncated proposal there (resampled, not clipped).
                for _ in range(self.max_resample_rounds):
                    if bool(ok.all()):
                        break
                    x = redraw_entries(x)  # admissible sequences have no entry outside
                    ok = self._admissible(x, low, high)
        return x, ok

    def _evaluate(
        self, objective: Objective, x: torch.Tensor, ok: torch.Tensor, horizon: int, require_finite: bool = True
    ) -> torch.Tensor:
        """Costs ``[n]`` of decision sequences ``x``; rejected ones cost ``+inf`` unevaluated.

        NaN costs count as ``+inf`` (never elites). ``require_finite``: raise when no evaluated
        sequence got a finite cost, since there is then nothing to rank or average (CEM would
        have no best sample, MPPI's weights would be NaN); MPPI scores its final mean without it.
        """
        costs = torch.full((x.shape[0],), math.inf, dtype=torch.float32, device=x.device)
        if not ok.any():
            where = (
                f"{x.shape[0]} sampled action sequences are outside the admissible range "
                f"(action_low={_format_bound(self.action_low)}, action_high={_format_bound(self.action_high)})"
            )
            if self.inadmissible == "reject":
                raise RuntimeError(
                    f"all {where} and inadmissible='reject' rejects them without resampling; widen the range, "
                    f"lower the std, or set inadmissible='resample' or 'clip'"
                )
            raise RuntimeError(
                f"all {where} after {self.max_resample_rounds} resampling rounds; widen the range, lower the std, "
                f"or set inadmissible='clip'"
            )
        actions = self.expand(x[ok], horizon)
        values = objective(actions)
        if not isinstance(values, torch.Tensor) or values.shape != (actions.shape[0],):
            got = tuple(values.shape) if isinstance(values, torch.Tensor) else type(values).__name__
            raise ValueError(f"objective must return a tensor of shape [{actions.shape[0]}]; got {got}")
        values = values.detach().to(costs)
        if require_finite and not bool(torch.isfinite(values).any()):
            raise RuntimeError(
                f"objective returned no finite cost for any of {x.shape[0]} sequences ({values.numel()} evaluated: "
                f"{int(values.isnan().sum())} NaN, {int((values == math.inf).sum())} +inf, "
                f"{int((values == -math.inf).sum())} -inf; {int((~ok).sum())} rejected as inadmissible); "
                f"the predictor or the cost produced non-finite values"
            )
        costs[ok] = torch.nan_to_num(values, nan=math.inf)
        return costs

    def _sample_first(
        self,
        sampler: Sampler | None,
        n: int,
        horizon: int,
        action_dim: int,
        state: torch.Tensor | None,
        generator: torch.Generator | None,
        gaussian: Callable[[int], torch.Tensor],
        elementwise: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        d = self.num_decisions(horizon)

        def from_sampler(k: int) -> torch.Tensor:
            out = sampler.sample(k, horizon, state=state, generator=generator)
            if out.shape != (k, horizon, action_dim):
                raise ValueError(
                    f"sampler {type(sampler).__name__}.sample({k}, {horizon}) returned shape "
                    f"{tuple(out.shape)}; expected [{k}, {horizon}, {action_dim}]"
                )
            # one decision per repeat block: the block's first per-step action
            return out[:, :: self.action_repeat].to(torch.float32)[:, :d]

        if sampler is not None:
            return self._draw(from_sampler, n, action_dim)
        return self._draw(gaussian, n, action_dim, elementwise)

    def _check_initial(self, initial_mean, initial_std, horizon, action_dim):
        for name, t in (("initial_mean", initial_mean), ("initial_std", initial_std)):
            if t is not None and tuple(t.shape) != (horizon, action_dim):
                raise ValueError(f"{name} must be [H={horizon}, A={action_dim}]; got {tuple(t.shape)}")


class CEM(SamplingOptimizer):
    """The cross-entropy method of the paper (Alg. 1): sample, score, refit to the elites.

    Iteration 0 draws from ``initial_mean/initial_std`` (a warm start) if given, else from the
    configured sampler (the data-collection distribution, paper §5), else from
    ``N(0, initial_std)``. Later iterations draw from the diagonal Gaussian fitted to the
    ``num_elites`` lowest-cost sequences of the previous iteration. The best sequence seen in
    any iteration is returned.

    Args:
        num_elites: ``K``, sequences the Gaussian is refitted to.
        tie_tolerance: costs within ``tie_tolerance * |median cost|`` of the best one count as
            ties; when more than ``K`` samples tie, the elites (and the returned best, in that
            iteration) are drawn uniformly among them instead of by the differences a learned
            model's residual noise makes. 0 (default) is the plain ranking. Measured reason:
            with the gripper far from the block every sample but the contacts was predicted
            within 0.1 % of the median, and that noise sent the elites away from the block
            replan after replan (benchmarks/planning_results.md, session 14).
        **kwargs: see :class:`SamplingOptimizer` (defaults: M=200, 3 iterations, repeat 3).
    """

    def __init__(self, num_elites: int = 10, tie_tolerance: float = 0.0, **kwargs) -> None:
        super().__init__(**kwargs)
        if not 1 <= num_elites <= self.num_samples:
            raise ValueError(f"num_elites must be in [1, num_samples={self.num_samples}]; got {num_elites}")
        if not (math.isfinite(tie_tolerance) and tie_tolerance >= 0):
            raise ValueError(f"tie_tolerance must be a finite number >= 0; got {tie_tolerance!r}")
        self.num_elites = num_elites
        self.tie_tolerance = float(tie_tolerance)

    def _rank(self, costs: torch.Tensor, k: int, median: float, generator: torch.Generator | None) -> torch.Tensor:
        """Indices of the samples by cost (``median``: of the finite ones), with
        ``tie_tolerance`` ties ahead in random order."""
        order = torch.argsort(costs)
        if self.tie_tolerance <= 0 or not math.isfinite(median):
            return order
        limit = float(costs[order[0]]) + self.tie_tolerance * abs(median)
        tied = int((costs[order] <= limit).sum())
        if tied <= k:
            return order
        shuffle = torch.randperm(tied, generator=generator, device=order.device)
        return torch.cat((order[:tied][shuffle], order[tied:]))

    #: resample out-of-range entries one by one (exact for the diagonal Gaussian)
    _elementwise = True

    def _population(self, iteration: int) -> int:
        return self.num_samples

    def _gaussian(self, mean: torch.Tensor, std: torch.Tensor, generator: torch.Generator | None) -> Callable[[int], torch.Tensor]:
        def draw(k: int) -> torch.Tensor:
            noise = torch.randn((k, *mean.shape), generator=generator, device=mean.device, dtype=mean.dtype)
            return mean + std * noise

        return draw

    def optimize(
        self,
        objective: Objective,
        horizon: int,
        action_dim: int,
        initial_mean: torch.Tensor | None = None,
        initial_std: torch.Tensor | None = None,
        sampler: Sampler | None = None,
        generator: torch.Generator | None = None,
        state: torch.Tensor | None = None,
    ) -> OptimizationResult:
        """Minimise ``objective([M, H, A]) -> [M]``.

        Args:
            objective: batched cost of per-step action sequences; lower is better.
            horizon: ``H`` per-step actions per sequence.
            action_dim: ``A``.
            initial_mean: ``[H, A]`` first-iteration mean (warm start), or ``None``.
            initial_std: ``[H, A]`` first-iteration std; defaults to ``initial_std`` config.
            sampler: first-iteration proposal when no ``initial_mean`` is given; called as
                ``sampler.sample(M, H, state, generator)``; the first action of every repeat
                block becomes that block's decision (exact when the sampler holds its draws
                for ``action_repeat`` steps, as the collection samplers do).
            generator: random stream (reproducible plans).
            state: ``[S]`` robot state passed to the sampler.

        Returns:
            The best per-step sequence ``[H, A]``, its cost, the final ``[H, A]`` mean and std.
        """
        self._check_initial(initial_mean, initial_std, horizon, action_dim)
        d = self.num_decisions(horizon)
        full_std = self._full_std(action_dim)
        if initial_mean is not None:
            mean = self._reduce_mean(initial_mean.float(), horizon)
            std = self._reduce_std(initial_std.float(), horizon) if initial_std is not None else full_std.expand(d, -1).clone()
        else:
            mean = torch.zeros(d, action_dim)
            std = self._reduce_std(initial_std.float(), horizon) if initial_std is not None else full_std.expand(d, -1).clone()
        best_x, best_cost = None, math.inf
        history: list[dict[str, float]] = []
        elites_prev: torch.Tensor | None = None
        for it in range(self.num_iterations):
            n = self._population(it)
            if it == 0 and initial_mean is None:
                x, ok = self._sample_first(sampler, n, horizon, action_dim, state, generator, self._noise(mean, std, generator), self._elementwise)
            else:
                x, ok = self._draw(self._noise(mean, std, generator), n, action_dim, self._elementwise)
            x, ok = self._augment(x, ok, elites_prev, mean, it)
            costs = self._evaluate(objective, x, ok, horizon)
            k = min(self.num_elites, int(ok.sum()))
            median = _median_finite(costs)
            order = self._rank(costs, k, median, generator)
            elites = x[order[:k]]
            # a later iteration's best replaces the kept one only if better by more than a tie
            margin = self.tie_tolerance * abs(median) if best_x is not None and math.isfinite(median) else 0.0
            if float(costs[order[0]]) < best_cost - margin:
                best_cost, best_x = float(costs[order[0]]), x[order[0]].clone()
            mean, std = self._refit(mean, std, elites)
            elites_prev = elites
            history.append(
                {
                    "iteration": float(it),
                    "num_samples": float(x.shape[0]),
                    "num_rejected": float((~ok).sum()),
                    "best_cost": float(costs.min()),
                    "elite_mean_cost": float(costs[order[:k]].mean()),
                    "median_cost": median,
                    "mean_std": float(std.mean()),
                }
            )
        return OptimizationResult(
            best_actions=self.expand(best_x, horizon),
            best_cost=best_cost,
            mean=self.expand(mean, horizon),
            std=self.expand(std, horizon),
            history=history,
        )

    # hooks iCEM overrides
    def _noise(self, mean, std, generator):
        return self._gaussian(mean, std, generator)

    def _augment(self, x, ok, elites_prev, mean, iteration):
        return x, ok

    def _refit(self, mean, std, elites):
        new_std = elites.std(0, unbiased=False) if elites.shape[0] > 1 else torch.zeros_like(std)
        return elites.mean(0), new_std.clamp_min(self.min_std)


class ICEM(CEM):
    """iCEM (Pinneri et al. 2020): CEM with coloured noise, elite reuse and population decay.

    Args:
        noise_beta: exponent ``beta`` of the coloured noise ``~1/f**beta`` along the horizon
            (0 = white noise as in CEM; 2-3 gives smooth action sequences).
        population_decay: ``gamma``; iteration ``i`` draws ``max(M * gamma**-i, 2K)`` samples.
        elite_fraction_kept: fraction of the previous iteration's elites added to the next
            population (re-evaluated, so the cost stays honest for stochastic objectives).
        momentum: ``alpha``; the refit is ``alpha * old + (1 - alpha) * elite statistics``.
        add_mean_last_iteration: evaluate the distribution mean itself in the last iteration.
        **kwargs: see :class:`CEM`.
    """

    def __init__(
        self,
        noise_beta: float = 2.0,
        population_decay: float = 1.25,
        elite_fraction_kept: float = 0.3,
        momentum: float = 0.1,
        add_mean_last_iteration: bool = True,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if noise_beta < 0:
            raise ValueError(f"noise_beta must be >= 0; got {noise_beta}")
        if population_decay < 1.0:
            raise ValueError(f"population_decay must be >= 1; got {population_decay}")
        if not 0.0 <= elite_fraction_kept <= 1.0:
            raise ValueError(f"elite_fraction_kept must be in [0, 1]; got {elite_fraction_kept}")
        if not 0.0 <= momentum < 1.0:
            raise ValueError(f"momentum must be in [0, 1); got {momentum}")
        self.noise_beta = noise_beta
        self.population_decay = population_decay
        self.elite_fraction_kept = elite_fraction_kept
        self.momentum = momentum
        self.add_mean_last_iteration = add_mean_last_iteration

    #: coloured noise is correlated over time: resample whole sequences
    _elementwise = False

    def _population(self, iteration: int) -> int:
        return max(int(self.num_samples * self.population_decay ** (-iteration)), 2 * self.num_elites)

    def _noise(self, mean, std, generator):
        def draw(k: int) -> torch.Tensor:
            noise = colored_noise(self.noise_beta, k, mean.shape[0], mean.shape[1], generator, mean.device, mean.dtype)
            return mean + std * noise

        return draw

    def _augment(self, x, ok, elites_prev, mean, iteration):
        extra = []
        if elites_prev is not None and self.elite_fraction_kept > 0:
            keep = int(round(self.elite_fraction_kept * elites_prev.shape[0]))
            if keep:
                extra.append(elites_prev[:keep])
        if self.add_mean_last_iteration and iteration == self.num_iterations - 1:
            extra.append(mean.unsqueeze(0))
        if not extra:
            return x, ok
        extra_x = torch.cat(extra, 0)
        low, high = self._bounds(x.shape[-1], x)
        if self.inadmissible == "clip" and (low is not None or high is not None):
            extra_x = extra_x.clamp(min=low, max=high)
        extra_ok = self._admissible(extra_x, low, high)
        return torch.cat([x, extra_x], 0), torch.cat([ok, extra_ok], 0)

    def _refit(self, mean, std, elites):
        new_mean, new_std = super()._refit(mean, std, elites)
        a = self.momentum
        return a * mean + (1 - a) * new_mean, (a * std + (1 - a) * new_std).clamp_min(self.min_std)


class MPPI(SamplingOptimizer):
    """Model-predictive path integral control (Williams et al. 2017) as a peer optimizer.

    Each iteration perturbs the current mean with ``N(0, std)`` noise (the first iteration
    uses the sampler instead when neither a warm start nor a sampler-free run is asked for),
    weights every sequence by ``softmax(-(cost - min cost) / temperature)`` and moves the
    mean to the weighted average. The returned plan is the final mean (scored with one extra
    objective call), or the best sample if that scored lower.

    As for CEM, ``optimize(initial_std=...)`` (a warm start's reduced std) is the std of the
    first iteration only: later iterations perturb with the configured ``initial_std``
    (``update_std=False``) or with the refitted spread (``update_std=True``).

    Args:
        temperature: ``lambda`` in cost units; smaller = greedier.
        update_std: also refit the std to the weighted spread of the samples.
        **kwargs: see :class:`SamplingOptimizer`.
    """

    def __init__(self, temperature: float = 1.0, update_std: bool = False, **kwargs) -> None:
        super().__init__(**kwargs)
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0; got {temperature}")
        self.temperature = temperature
        self.update_std = update_std

    def optimize(
        self,
        objective: Objective,
        horizon: int,
        action_dim: int,
        initial_mean: torch.Tensor | None = None,
        initial_std: torch.Tensor | None = None,
        sampler: Sampler | None = None,
        generator: torch.Generator | None = None,
        state: torch.Tensor | None = None,
    ) -> OptimizationResult:
        """Minimise ``objective([M, H, A]) -> [M]``; arguments as :meth:`CEM.optimize`."""
        self._check_initial(initial_mean, initial_std, horizon, action_dim)
        d = self.num_decisions(horizon)
        full_std = self._full_std(action_dim)
        mean = self._reduce_mean(initial_mean.float(), horizon) if initial_mean is not None else torch.zeros(d, action_dim)
        std = self._reduce_std(initial_std.float(), horizon) if initial_std is not None else full_std.expand(d, -1).clone()

        def gaussian(k: int) -> torch.Tensor:
            return mean + std * torch.randn((k, d, action_dim), generator=generator)

        best_x, best_cost = None, math.inf
        history: list[dict[str, float]] = []
        for it in range(self.num_iterations):
            if it == 0 and initial_mean is None:
                x, ok = self._sample_first(sampler, self.num_samples, horizon, action_dim, state, generator, gaussian)
            else:
                x, ok = self._draw(gaussian, self.num_samples, action_dim, elementwise=True)
            costs = self._evaluate(objective, x, ok, horizon)
            i_best = int(torch.argmin(costs))
            if float(costs[i_best]) < best_cost:
                best_cost, best_x = float(costs[i_best]), x[i_best].clone()
            weights = torch.softmax(-(costs - costs[i_best]) / self.temperature, 0)
            mean = torch.einsum("m,mda->da", weights, x.nan_to_num())
            if self.update_std:
                spread = torch.einsum("m,mda->da", weights, (x - mean).pow(2).nan_to_num())
                std = spread.sqrt().clamp_min(self.min_std)
            elif it == 0 and initial_std is not None:
                std = full_std.expand(d, -1).clone()  # a warm start's reduced std was iteration 0's
            history.append(
                {
                    "iteration": float(it),
                    "num_samples": float(x.shape[0]),
                    "num_rejected": float((~ok).sum()),
                    "best_cost": float(costs[i_best]),
                    "median_cost": _median_finite(costs),
                    "weighted_cost": float((weights * costs.nan_to_num(posinf=0.0)).sum()),
                    "mean_std": float(std.mean()),
                }
            )
        low, high = self._bounds(action_dim, mean)
        if low is not None or high is not None:
            mean = mean.clamp(min=low, max=high)  # a convex combination of admissible samples is admissible
        # the mean may score NaN where the samples did not: then the best sample is the plan
        mean_cost = float(self._evaluate(objective, mean.unsqueeze(0), torch.ones(1, dtype=torch.bool), horizon, require_finite=False)[0])
        plan, plan_cost = (mean, mean_cost) if mean_cost <= best_cost else (best_x, best_cost)
        return OptimizationResult(
            best_actions=self.expand(plan, horizon),
            best_cost=plan_cost,
            mean=self.expand(mean, horizon),
            std=self.expand(std, horizon),
            history=history,
        )
