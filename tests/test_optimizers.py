"""CEM / iCEM / MPPI: convergence on a known quadratic, warm start, admissible range."""

from __future__ import annotations

import pytest
import torch

from vf_lightning import registry
from vf_lightning.base import OptimizationResult, Sampler
from vf_lightning.planning.optimizers import CEM, ICEM, MPPI, colored_noise, shifted_warm_start


def quadratic(target: torch.Tensor, calls: list | None = None):
    """Objective ``sum (a - target)^2`` over [M, H, A]; records every batch it is given."""

    def objective(actions: torch.Tensor) -> torch.Tensor:
        if calls is not None:
            calls.append(actions.clone())
        return (actions - target).pow(2).sum((1, 2))

    return objective


class ConstantSampler(Sampler):
    """A sampler whose every proposal is one fixed decision sequence (to see where iteration 0 comes from)."""

    action_dim = 2

    def __init__(self, value: float) -> None:
        self.value = value
        self.calls: list[tuple[int, int]] = []

    def reset(self, seed=None):
        pass

    def act(self, state):
        raise NotImplementedError("planning-only test sampler")

    def sample(self, num_samples, horizon, state=None, generator=None):
        self.calls.append((num_samples, horizon))
        return torch.full((num_samples, horizon, self.action_dim), self.value)


def test_cem_finds_quadratic_minimum_in_a_few_iterations():
    g = torch.Generator().manual_seed(0)
    target = torch.randn(5, 2, generator=g)
    cem = CEM(num_samples=200, num_iterations=6, num_elites=10, action_repeat=1, initial_std=1.0)
    res = cem.optimize(quadratic(target), horizon=5, action_dim=2, generator=g)
    assert res.best_actions.shape == (5, 2)
    assert torch.allclose(res.best_actions, target, atol=0.15), (res.best_actions, target)
    assert res.best_cost < 0.05
    # elites improve from iteration to iteration
    elite_costs = [h["elite_mean_cost"] for h in res.history]
    assert all(b < a for a, b in zip(elite_costs, elite_costs[1:])), elite_costs
    # the initial cost (mean zero) is much larger
    assert float(quadratic(target)(torch.zeros(1, 5, 2))) > 20 * res.best_cost


def test_cem_refits_to_the_k_elites_with_the_biased_std_clamped_at_min_std():
    """One iteration: the returned mean and std are the K lowest-cost samples' mean and biased
    (1/K) std, floored at min_std (chosen between the smallest and the largest elite std, so
    some entries are floored and some are not)."""
    calls: list[torch.Tensor] = []
    target = torch.tensor([[0.3, -0.2], [0.1, 0.4], [-0.5, 0.0]])
    kw = dict(num_samples=40, num_iterations=1, num_elites=6, action_repeat=1, initial_std=0.5)
    unclamped = CEM(min_std=1e-6, **kw).optimize(quadratic(target, calls), 3, 2, generator=torch.Generator().manual_seed(4))
    (x,) = calls
    elites = x[torch.argsort(quadratic(target)(x))[:6]]
    assert torch.allclose(unclamped.mean, elites.mean(0), atol=1e-6)
    biased = elites.std(0, unbiased=False)
    assert torch.allclose(unclamped.std, biased, atol=1e-6)
    assert not torch.allclose(unclamped.std, elites.std(0, unbiased=True), atol=1e-3)  # not Bessel-corrected
    floor = float(biased.median())
    clamped = CEM(min_std=floor, **kw).optimize(quadratic(target), 3, 2, generator=torch.Generator().manual_seed(4))
    assert torch.allclose(clamped.mean, elites.mean(0), atol=1e-6)
    assert torch.allclose(clamped.std, biased.clamp_min(floor), atol=1e-6)
    assert (biased < floor).any() and (biased > floor).any()


def test_cem_returns_the_best_sample_over_all_iterations():
    """An objective that gets 100 worse after its first call: the returned plan and cost are the
    first iteration's best sample, not the last iteration's (nor the last refit's mean)."""
    calls: list[torch.Tensor] = []
    target = torch.full((3, 2), 0.2)

    def worsening(actions: torch.Tensor) -> torch.Tensor:
        calls.append(actions.clone())
        return quadratic(target)(actions) + (100.0 if len(calls) > 1 else 0.0)

    res = CEM(num_samples=30, num_iterations=3, num_elites=5, action_repeat=1, initial_std=0.5).optimize(
        worsening, 3, 2, generator=torch.Generator().manual_seed(2))
    assert len(calls) == 3
    first_costs = quadratic(target)(calls[0])
    i = int(torch.argmin(first_costs))
    assert res.best_cost == pytest.approx(float(first_costs[i]), abs=1e-6)
    assert torch.equal(res.best_actions, calls[0][i])
    # the later iterations' best (without the +100) is better: "best" really is over all calls
    assert float(quadratic(target)(calls[-1]).min()) < float(first_costs.min())


def test_cem_with_action_repeat_searches_decisions_and_returns_per_step_plan():
    g = torch.Generator().manual_seed(1)
    decisions = torch.tensor([[0.5, -0.5], [1.0, 0.0], [-1.0, 0.3], [0.2, 0.2], [0.0, -0.8]])
    target = decisions.repeat_interleave(3, 0)[:13]  # H=13 -> 5 decisions, last one 1 step
    calls: list[torch.Tensor] = []
    cem = CEM(num_samples=200, num_iterations=8, num_elites=10, action_repeat=3)
    res = cem.optimize(quadratic(target, calls), horizon=13, action_dim=2, generator=g)
    assert all(c.shape == (200, 13, 2) for c in calls)
    # every evaluated sequence is piecewise constant over the repeat blocks
    blocks = calls[0][:, :12].view(200, 4, 3, 2)
    assert torch.equal(blocks, blocks[:, :, :1].expand_as(blocks))
    assert torch.allclose(res.best_actions, target, atol=0.2)
    assert res.mean.shape == res.std.shape == (13, 2)


def test_first_iteration_comes_from_the_sampler_then_from_the_refit_gaussian():
    calls: list[torch.Tensor] = []
    sampler = ConstantSampler(0.25)
    cem = CEM(num_samples=20, num_iterations=2, num_elites=5, action_repeat=3)
    cem.optimize(quadratic(torch.zeros(7, 2), calls), 7, 2, sampler=sampler, generator=torch.Generator().manual_seed(0))
    assert sampler.calls == [(20, 7)]  # M samples of H per-step actions
    assert torch.all(calls[0] == 0.25)
    # iteration 1 samples around the refit mean 0.25 with the std floor (all elites equal)
    assert torch.allclose(calls[1], torch.full_like(calls[1], 0.25), atol=1e-3)


def test_sampler_with_wrong_shape_is_reported():
    class Bad(ConstantSampler):
        def sample(self, num_samples, horizon, state=None, generator=None):
            return torch.zeros(num_samples, horizon + 1, 2)

    with pytest.raises(ValueError, match=r"returned shape \(10, 7, 2\); expected \[10, 6, 2\]"):
        CEM(num_samples=10, num_elites=2, action_repeat=3).optimize(quadratic(torch.zeros(6, 2)), 6, 2, sampler=Bad(0.0))


def test_shifted_warm_start_shifts_and_keeps_full_variance_on_last_step():
    plan = torch.arange(10.0).view(5, 2)
    full = torch.tensor([0.4, 0.8])
    mean, std = shifted_warm_start(plan, 1, full, 0.25)
    assert torch.equal(mean[:4], plan[1:])
    assert torch.equal(mean[4], torch.zeros(2))
    assert torch.allclose(std[:4], 0.25 * full.expand(4, 2))
    assert torch.equal(std[4], full)
    mean2, std2 = shifted_warm_start(plan, 2, full, 0.25)
    assert torch.equal(mean2[:3], plan[2:]) and torch.equal(std2[3:], full.expand(2, 2))


def test_cem_warm_start_first_iteration_samples_the_shifted_reduced_distribution():
    cem = CEM(num_samples=4000, num_iterations=1, num_elites=10, action_repeat=1, initial_std=[0.4, 0.8], warm_start_std_factor=0.25)
    previous = OptimizationResult(best_actions=torch.arange(10.0).view(5, 2) / 10, best_cost=0.0, mean=torch.zeros(5, 2), std=torch.ones(5, 2))
    mean, std = cem.warm_start(previous, shift=1)
    calls: list[torch.Tensor] = []
    sampler = ConstantSampler(9.0)
    cem.optimize(quadratic(torch.zeros(5, 2), calls), 5, 2, initial_mean=mean, initial_std=std, sampler=sampler, generator=torch.Generator().manual_seed(0))
    assert sampler.calls == []  # a warm start replaces the sampler in iteration 0
    first = calls[0]
    assert torch.allclose(first.mean(0)[:4], previous.best_actions[1:], atol=0.05)
    assert torch.allclose(first.mean(0)[4], torch.zeros(2), atol=0.05)
    emp_std = first.std(0)
    assert torch.allclose(emp_std[:4], torch.tensor([0.1, 0.2]).expand(4, 2), rtol=0.1)
    assert torch.allclose(emp_std[4], torch.tensor([0.4, 0.8]), rtol=0.1)


def test_warm_start_with_action_repeat_keeps_last_decision_at_full_std():
    cem = CEM(num_samples=10, num_elites=2, action_repeat=3, initial_std=1.0, warm_start_std_factor=0.5)
    plan = torch.tensor([[1.0], [1.0], [1.0], [2.0], [2.0], [2.0]])
    mean, std = cem.warm_start(OptimizationResult(plan, 0.0, plan, plan), shift=3)
    # shifting by a whole block is exact in decision space
    assert torch.equal(cem._reduce_mean(mean, 6), torch.tensor([[2.0], [0.0]]))
    assert torch.equal(cem._reduce_std(std, 6), torch.tensor([[0.5], [1.0]]))


def test_warm_start_shifts_whole_decisions_when_the_horizon_cuts_the_last_block():
    """push_cpu's H = 13 with 5 decisions x repeat 3 (the last decision covers one step):
    replanning after 3 steps keeps decisions 2-5 at their values with the reduced std, and only
    the new fifth starts at N(0, full std), as the paper's appendix says."""
    cem = CEM(num_samples=10, num_elites=2, action_repeat=3, initial_std=[1.0, 2.0], warm_start_std_factor=0.5)
    decisions = torch.tensor([[1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [4.0, -4.0], [5.0, -5.0]])
    plan = cem.expand(decisions, 13)
    mean, std = cem.warm_start(OptimizationResult(plan, 0.0, plan, plan), shift=3)
    assert mean.shape == std.shape == (13, 2)
    assert torch.equal(cem._reduce_mean(mean, 13), torch.tensor([[2.0, -2.0], [3.0, -3.0], [4.0, -4.0], [5.0, -5.0], [0.0, 0.0]]))
    assert torch.equal(cem._reduce_std(std, 13), torch.tensor([[0.5, 1.0]] * 4 + [[1.0, 2.0]]))
    # two blocks executed: two new decisions at full std
    mean, std = cem.warm_start(OptimizationResult(plan, 0.0, plan, plan), shift=6)
    assert torch.equal(cem._reduce_mean(mean, 13)[:3], decisions[2:])
    assert torch.equal(cem._reduce_std(std, 13), torch.tensor([[0.5, 1.0]] * 3 + [[1.0, 2.0]] * 2))
    # a shift inside a block stays the per-step shift
    mean, std = cem.warm_start(OptimizationResult(plan, 0.0, plan, plan), shift=1)
    assert torch.equal(mean[:12], plan[1:]) and torch.equal(std[-1], torch.tensor([1.0, 2.0]))


@pytest.mark.parametrize("policy", ["resample", "reject"])
def test_inadmissible_samples_are_never_evaluated_or_clipped(policy):
    calls: list[torch.Tensor] = []
    cem = CEM(num_samples=100, num_iterations=2, num_elites=5, action_repeat=1, initial_std=1.0,
              action_low=[-0.5, -1.0], action_high=[0.5, 1.0], inadmissible=policy)
    res = cem.optimize(quadratic(torch.full((3, 2), 2.0), calls), 3, 2, generator=torch.Generator().manual_seed(0))
    for c in calls:
        assert (c[..., 0].abs() <= 0.5).all() and (c[..., 1].abs() <= 1.0).all()
        assert not (c[..., 0].abs() == 0.5).any()  # nothing was clipped onto the bound
    if policy == "reject":
        assert calls[0].shape[0] < 100 and res.history[0]["num_rejected"] == 100 - calls[0].shape[0]
    else:
        assert calls[0].shape[0] == 100


def test_clip_only_when_configured():
    calls: list[torch.Tensor] = []
    cem = CEM(num_samples=100, num_iterations=1, num_elites=5, action_repeat=1, action_low=-0.1, action_high=0.1, inadmissible="clip")
    cem.optimize(quadratic(torch.zeros(3, 2), calls), 3, 2, generator=torch.Generator().manual_seed(0))
    assert calls[0].shape[0] == 100 and (calls[0].abs() <= 0.1).all() and (calls[0].abs() == 0.1).any()


def test_all_rejected_raises_with_the_range():
    cem = CEM(num_samples=10, num_elites=2, action_repeat=1, initial_std=1.0, action_low=5.0, action_high=5.1, inadmissible="reject")
    with pytest.raises(RuntimeError, match="admissible range"):
        cem.optimize(quadratic(torch.zeros(3, 1)), 3, 1)


def test_reproducible_under_a_seed():
    target = torch.ones(4, 2)
    r1 = CEM(num_samples=30, num_elites=5).optimize(quadratic(target), 4, 2, generator=torch.Generator().manual_seed(3))
    r2 = CEM(num_samples=30, num_elites=5).optimize(quadratic(target), 4, 2, generator=torch.Generator().manual_seed(3))
    assert torch.equal(r1.best_actions, r2.best_actions)
    r3 = CEM(num_samples=30, num_elites=5).optimize(quadratic(target), 4, 2, generator=torch.Generator().manual_seed(4))
    assert not torch.equal(r1.best_actions, r3.best_actions)  # the samples come from the generator given


def test_objective_with_wrong_shape_and_nan_costs():
    cem = CEM(num_samples=10, num_elites=2, action_repeat=1)
    with pytest.raises(ValueError, match=r"shape \[10\]; got \(10, 1\)"):
        cem.optimize(lambda a: a.sum((1, 2)).unsqueeze(1), 3, 1)
    # NaN costs count as +inf, never as elites
    res = cem.optimize(lambda a: torch.where(a[:, 0, 0] > 0, torch.nan, a[:, 0, 0]), 3, 1, generator=torch.Generator().manual_seed(0))
    assert res.best_actions[0, 0] <= 0


def tilted_flat(actions: torch.Tensor) -> torch.Tensor:
    """A flat cost of 100 with a tilt a thousand times below 1 % of it (a model's residual noise)."""
    return 100.0 + 1e-4 * actions[:, 0, 0]


def test_tie_tolerance_ignores_differences_below_it_and_keeps_real_ones():
    kw = dict(num_samples=200, num_elites=20, num_iterations=3, action_repeat=1, initial_std=1.0)
    plain = CEM(**kw).optimize(tilted_flat, 3, 2, generator=torch.Generator().manual_seed(0))
    tied = CEM(tie_tolerance=0.01, **kw).optimize(tilted_flat, 3, 2, generator=torch.Generator().manual_seed(0))
    # plain ranking follows the tilt: the elites' first action goes far negative ...
    assert float(plain.mean[0, 0]) < -1.5 and float(plain.best_actions[0, 0]) < -2.0
    # ... within the tolerance every sample ties, so elites and plan are drawn among all of them
    assert abs(float(tied.mean[0, 0])) < 0.6, tied.mean[0]
    assert abs(float(tied.best_actions[0, 0])) < 2.0
    # costs that differ by more than the tolerance still rank: the quadratic minimum is found
    g = torch.Generator().manual_seed(0)
    target = torch.randn(5, 2, generator=g)
    res = CEM(tie_tolerance=0.01, num_samples=200, num_iterations=6, num_elites=10, action_repeat=1, initial_std=1.0).optimize(
        quadratic(target), horizon=5, action_dim=2, generator=g
    )
    assert torch.allclose(res.best_actions, target, atol=0.2), (res.best_actions, target)
    # iCEM takes it too
    assert ICEM(tie_tolerance=0.01, num_samples=50, num_elites=5).tie_tolerance == 0.01


def test_history_reports_the_median_cost_beside_the_best():
    """median - best separates an objective that ranks the samples from a flat one."""
    cem = CEM(num_samples=20, num_elites=4, action_repeat=1, num_iterations=1)
    gen = torch.Generator().manual_seed(0)
    ranked = cem.optimize(lambda a: a.pow(2).sum((1, 2)), 3, 1, generator=gen).history[0]
    flat = cem.optimize(lambda a: torch.full((a.shape[0],), 7.0), 3, 1, generator=gen).history[0]
    assert ranked["median_cost"] > ranked["best_cost"]
    assert flat["median_cost"] == flat["best_cost"] == 7.0
    mppi = MPPI(num_samples=20, num_iterations=1).optimize(lambda a: a.pow(2).sum((1, 2)), 3, 1, generator=gen)
    assert mppi.history[0]["median_cost"] > mppi.history[0]["best_cost"]


@pytest.mark.parametrize(
    "cls, kwargs, message",
    [
        (CEM, {"num_elites": 0}, "num_elites must be in"),
        (CEM, {"num_samples": 0}, "num_samples must be >= 1; got 0"),
        (CEM, {"inadmissible": "wrap"}, "got 'wrap'"),
        (CEM, {"action_low": 1.0, "action_high": 0.0}, "action_low must be < action_high"),
        (CEM, {"warm_start_std_factor": 0.0}, r"warm_start_std_factor must be in \(0, 1\]; got 0.0"),
        (CEM, {"initial_std": -1.0}, "initial_std must be > 0"),
        (CEM, {"tie_tolerance": -0.1}, "tie_tolerance must be a finite number >= 0; got -0.1"),
        (CEM, {"tie_tolerance": float("nan")}, "tie_tolerance must be a finite number >= 0; got nan"),
        (ICEM, {"noise_beta": -1.0}, r"noise_beta must be >= 0; got -1.0"),
        (ICEM, {"population_decay": 0.5}, r"population_decay must be >= 1; got 0.5"),
        (ICEM, {"elite_fraction_kept": 1.5}, r"elite_fraction_kept must be in \[0, 1\]; got 1.5"),
        (ICEM, {"momentum": 1.0}, r"momentum must be in \[0, 1\); got 1.0"),
        (ICEM, {"momentum": -0.1}, r"momentum must be in \[0, 1\); got -0.1"),
        (MPPI, {"temperature": 0.0}, r"temperature must be > 0; got 0.0"),
        (MPPI, {"temperature": -1.0}, r"temperature must be > 0; got -1.0"),
    ],
)
def test_bad_config_names_the_value(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)


def test_colored_noise_statistics():
    g = torch.Generator().manual_seed(0)
    white = colored_noise(0.0, 4000, 16, 1, g)
    pink = colored_noise(2.0, 4000, 16, 1, g)
    for x in (white, pink):
        assert x.shape == (4000, 16, 1)
        assert abs(float(x.std()) - 1.0) < 0.05 and abs(float(x.mean())) < 0.05

    def lag1(x):
        return float((x[:, 1:] * x[:, :-1]).mean() / x.var())

    assert abs(lag1(white)) < 0.05 and lag1(pink) > 0.6
    odd = colored_noise(2.5, 4000, 5, 2, g)
    assert abs(float(odd.std()) - 1.0) < 0.05


def test_icem_converges_decays_population_and_reuses_elites():
    calls: list[torch.Tensor] = []
    g = torch.Generator().manual_seed(0)
    target = torch.randn(6, 2, generator=g).cumsum(0) * 0.3  # smooth target
    icem = ICEM(num_samples=200, num_iterations=6, num_elites=10, action_repeat=1, initial_std=0.5,
                noise_beta=2.0, population_decay=1.5, elite_fraction_kept=0.3)
    res = icem.optimize(quadratic(target, calls), 6, 2, generator=g)
    assert res.best_cost < 0.15 * float(quadratic(target)(torch.zeros(1, 6, 2)))
    sizes = [c.shape[0] for c in calls]
    assert sizes[0] == 200 and sizes[1] == int(200 / 1.5) + 3 and sizes[-1] == max(int(200 / 1.5**5), 20) + 3 + 1
    # replay the refits from the recorded batches (action_repeat 1: decisions are the actions)
    mean, elites = torch.zeros(6, 2), None
    for k, x in enumerate(calls):
        fresh = max(int(200 / 1.5**k), 20)
        if k > 0:
            # the best round(0.3 * K) = 3 elites of the previous call, best first, follow the fresh samples
            assert torch.equal(x[fresh : fresh + 3], elites[:3]), k
        if k == len(calls) - 1:
            # the last iteration also scores the distribution's mean itself, as the final row
            assert x.shape[0] == fresh + 4 and torch.allclose(x[-1], mean, atol=1e-6)
        else:
            assert x.shape[0] == fresh + (3 if k else 0)
        elites = x[torch.argsort(quadratic(target)(x))[:10]]
        mean = 0.1 * mean + 0.9 * elites.mean(0)  # momentum 0.1 (the default)
    assert torch.allclose(res.mean, mean, atol=1e-5)


def test_icem_samples_coloured_noise_along_the_horizon():
    """noise_beta 2: the first iteration's samples are smooth in time (lag-1 autocorrelation
    above 0.5); beta 0 is white noise (near 0), with the same marginal std."""

    def lag1(x: torch.Tensor) -> float:
        x = x - x.mean(0)
        return float((x[:, 1:] * x[:, :-1]).mean() / x.var())

    first = {}
    for beta in (0.0, 2.0):
        calls: list[torch.Tensor] = []
        ICEM(num_samples=2000, num_iterations=1, num_elites=10, action_repeat=1, initial_std=0.5, noise_beta=beta,
             add_mean_last_iteration=False).optimize(quadratic(torch.zeros(16, 2), calls), 16, 2, generator=torch.Generator().manual_seed(0))
        (first[beta],) = calls
        assert first[beta].shape == (2000, 16, 2)
        assert abs(float(first[beta].std()) - 0.5) < 0.03
    assert lag1(first[2.0]) > 0.5, lag1(first[2.0])
    assert abs(lag1(first[0.0])) < 0.05, lag1(first[0.0])


def test_mppi_converges_on_quadratic():
    g = torch.Generator().manual_seed(0)
    target = torch.randn(4, 2, generator=g) * 0.5
    mppi = MPPI(num_samples=300, num_iterations=8, temperature=0.5, action_repeat=1, initial_std=0.5)
    res = mppi.optimize(quadratic(target), 4, 2, generator=g)
    assert res.best_cost < 0.15 and torch.allclose(res.best_actions, target, atol=0.3)


def test_first_iteration_with_the_collection_gaussian_sampler():
    from vf_lightning.sampling.gaussian import GaussianSampler

    sampler = GaussianSampler(std=[0.05, 0.15], action_repeat=3)
    calls: list[torch.Tensor] = []
    CEM(num_samples=2000, num_iterations=1, num_elites=5, action_repeat=3).optimize(
        quadratic(torch.zeros(13, 2), calls), 13, 2, sampler=sampler, generator=torch.Generator().manual_seed(0))
    first = calls[0]
    assert torch.allclose(first.std((0, 1)), torch.tensor([0.05, 0.15]), rtol=0.05)
    blocks = first[:, :12].view(2000, 4, 3, 2)
    assert torch.equal(blocks, blocks[:, :, :1].expand_as(blocks))


def test_registry_builds_each_optimizer_by_name():
    cem = registry.build("optimizers", {"name": "cem", "num_samples": 50, "num_elites": 5})
    icem = registry.build("optimizers", {"name": "icem", "noise_beta": 3.0})
    mppi = registry.build("optimizers", {"name": "mppi", "temperature": 2.0})
    assert isinstance(cem, CEM) and isinstance(icem, ICEM) and isinstance(mppi, MPPI)
    assert (cem.num_samples, cem.num_elites, icem.noise_beta, mppi.temperature) == (50, 5, 3.0, 2.0)


@pytest.mark.parametrize("name", ["cem", "icem"])
def test_a_mean_on_the_bound_with_a_tiny_std_still_gives_admissible_samples(name):
    """Elites pressed against the box (a best plan at full speed) put the refitted mean on the
    bound with a std near its floor: a whole 15-step sequence is then admissible with a chance
    of about 2**-15, and whole-sequence redraws alone leave every sample out (session 23: a
    relative task stopped with "all 50 sampled action sequences are outside"). What is still
    out after the whole-sequence rounds is redrawn entry by entry: resampled, never clipped."""
    calls: list[torch.Tensor] = []
    opt = registry.build("optimizers", {"name": name, "num_samples": 50, "num_elites": 5, "num_iterations": 2,
                                        "action_repeat": 1, "action_low": -0.05, "action_high": 0.05})
    mean = torch.full((15, 2), 0.05)
    res = opt.optimize(quadratic(torch.full((15, 2), 0.05), calls), 15, 2, initial_mean=mean,
                       initial_std=torch.full((15, 2), 1e-4), generator=torch.Generator().manual_seed(0))
    assert calls and all(c.shape[0] > 0 and (c.abs() <= 0.05).all() for c in calls)
    assert not any((c.abs() == 0.05).any() for c in calls)  # nothing clipped onto the bound
    assert (res.best_actions - 0.05).abs().max() < 1e-3


def all_nan(actions: torch.Tensor) -> torch.Tensor:
    return torch.full((actions.shape[0],), float("nan"))


@pytest.mark.parametrize(
    "make",
    [
        lambda: CEM(num_samples=10, num_elites=2, action_repeat=1),
        lambda: ICEM(num_samples=10, num_elites=2, action_repeat=1),
        lambda: MPPI(num_samples=10, num_iterations=2),
        lambda: MPPI(num_samples=10, num_iterations=2, action_low=-1.0, action_high=1.0),
    ],
    ids=["cem", "icem", "mppi", "mppi_bounded"],
)
def test_an_objective_with_no_finite_cost_is_named_not_a_crash_or_a_nan_plan(make):
    """All NaN (a broken predictor): CEM/iCEM used to fail on a missing best sample, MPPI to
    return an all-NaN plan, or with bounds to blame the admissible range."""
    with pytest.raises(RuntimeError, match=r"objective returned no finite cost for any of 10 sequences \(10 evaluated: 10 NaN, 0 \+inf, 0 -inf; 0 rejected"):
        make().optimize(all_nan, 3, 1, generator=torch.Generator().manual_seed(0))
    # one finite cost among NaN and inf is enough: it is the plan (MPPI's final mean, scored
    # alone and NaN here, falls back to the best sample instead of raising)
    def one_finite(actions):
        out = torch.full((actions.shape[0],), float("nan"))
        if actions.shape[0] > 1:
            out[1::2] = float("inf")
            out[4] = 3.0
        return out

    res = make().optimize(one_finite, 3, 1, generator=torch.Generator().manual_seed(0))
    assert res.best_cost == 3.0 and torch.isfinite(res.best_actions).all()


def test_no_finite_cost_counts_the_rejected_sequences_apart():
    cem = CEM(num_samples=50, num_elites=2, action_repeat=1, initial_std=0.5, action_low=-0.5, action_high=0.5, inadmissible="reject")
    with pytest.raises(RuntimeError, match=r"no finite cost for any of 50 sequences \((\d+) evaluated: \1 NaN, 0 \+inf, 0 -inf; [1-9]\d* rejected as inadmissible\)"):
        cem.optimize(all_nan, 1, 1, generator=torch.Generator().manual_seed(0))


def test_all_rejected_without_resampling_says_so():
    cem = CEM(num_samples=10, num_elites=2, action_repeat=1, initial_std=1.0, action_low=5.0, action_high=5.1, inadmissible="reject")
    with pytest.raises(RuntimeError, match=r"all 10 sampled action sequences are outside the admissible range \(action_low=\[5\], action_high=\[5.1\]\)") as info:
        cem.optimize(quadratic(torch.zeros(3, 1)), 3, 1)
    assert "inadmissible='reject'" in str(info.value) and "resampling rounds" not in str(info.value)
    resample = CEM(num_samples=10, num_elites=2, action_repeat=1, initial_std=1.0, action_low=5.0, action_high=5.1, max_resample_rounds=3)
    with pytest.raises(RuntimeError, match="after 3 resampling rounds"):
        resample.optimize(quadratic(torch.zeros(3, 1)), 3, 1)


@pytest.mark.parametrize("policy", ["resample", "reject", "clip"])
def test_mppi_keeps_to_the_admissible_range(policy):
    calls: list[torch.Tensor] = []
    mppi = MPPI(num_samples=100, num_iterations=2, temperature=0.5, action_repeat=1, initial_std=0.3,
                action_low=[-0.5, -1.0], action_high=[0.5, 1.0], inadmissible=policy)
    res = mppi.optimize(quadratic(torch.full((3, 2), 2.0), calls), 3, 2, generator=torch.Generator().manual_seed(0))
    for c in calls:
        assert (c[..., 0].abs() <= 0.5).all() and (c[..., 1].abs() <= 1.0).all()
    assert (res.best_actions[..., 0].abs() <= 0.5).all() and (res.best_actions[..., 1].abs() <= 1.0).all()
    on_bound = any((c[..., 0].abs() == 0.5).any() for c in calls[:-1])  # the last call scores the mean
    if policy == "clip":
        assert calls[0].shape[0] == 100 and on_bound
    elif policy == "reject":
        assert calls[0].shape[0] < 100 and res.history[0]["num_rejected"] == 100 - calls[0].shape[0] and not on_bound
    else:
        assert calls[0].shape[0] == 100 and res.history[0]["num_rejected"] == 0 and not on_bound


def test_mppi_warm_start_std_is_for_the_first_iteration_only():
    """Without update_std the reduced warm-start std is iteration 0's; iteration 1 explores
    with the configured initial_std again (as CEM/iCEM refit after iteration 0)."""
    calls: list[torch.Tensor] = []
    mppi = MPPI(num_samples=4000, num_iterations=2, action_repeat=1, initial_std=0.4, warm_start_std_factor=0.25)
    previous = OptimizationResult(best_actions=torch.zeros(4, 1), best_cost=0.0, mean=torch.zeros(4, 1), std=torch.ones(4, 1))
    mean, std = mppi.warm_start(previous, shift=1)

    def recording(actions):
        calls.append(actions.clone())
        return torch.zeros(actions.shape[0])

    res = mppi.optimize(recording, 4, 1, initial_mean=mean, initial_std=std, generator=torch.Generator().manual_seed(0))
    assert len(calls) == 3  # two iterations, then the final mean
    assert torch.allclose(calls[0].std(0)[:3, 0], torch.full((3,), 0.1), rtol=0.1)
    assert torch.allclose(calls[1].std(0)[:, 0], torch.full((4,), 0.4), rtol=0.1)
    assert torch.allclose(res.std, torch.full((4, 1), 0.4))
    # update_std refits instead (the weighted spread), as before
    refit = MPPI(num_samples=4000, num_iterations=2, action_repeat=1, initial_std=0.4, warm_start_std_factor=0.25, update_std=True)
    assert not torch.allclose(refit.optimize(recording, 4, 1, initial_mean=mean, initial_std=std, generator=torch.Generator().manual_seed(0)).std, res.std)


def test_icem_momentum_slows_the_mean():
    """momentum alpha: mean_1 = alpha * mean_0 + (1 - alpha) * elite mean; from a zero mean and
    the same draws, 0.9 moves it exactly a tenth as far as 0."""
    target = torch.full((4, 2), 1.0)
    kw = dict(num_samples=50, num_elites=5, num_iterations=1, action_repeat=1, initial_std=0.5, add_mean_last_iteration=False)
    plain = ICEM(momentum=0.0, **kw).optimize(quadratic(target), 4, 2, generator=torch.Generator().manual_seed(0))
    slow = ICEM(momentum=0.9, **kw).optimize(quadratic(target), 4, 2, generator=torch.Generator().manual_seed(0))
    assert float(plain.mean.abs().mean()) > 0.1
    assert torch.allclose(slow.mean, 0.1 * plain.mean, atol=1e-6)
    assert float(slow.mean.abs().mean()) < 0.2 * float(plain.mean.abs().mean())
