"""Does a planning model rank action sequences the way the simulator does?

CEM never needs exact predictions. It needs the model to order the sampled action
sequences of one replan as the real world would: the sequences that push the designated
object toward its goal must cost less than those that miss it. Closed-loop success rates
measure this only indirectly, slowly and noisily (a 50-task row takes hours on a CPU).
Held-out prediction error (PSNR, designated-pixel error on play data) measures it not at
all: a model can track recorded pushes and still predict no contact for the samples that
reach the block.

:func:`probe` measures it directly at one state. The same ``M`` sampled sequences (the first
CEM iteration's proposal) go through the model and through the simulator (the oracle
predictor), both scored with the planner's own cost. It reports:

* ``spearman``: rank correlation of the model's costs with the simulator's (1: the same
  order; 0: unrelated; NaN when the simulator's costs are all equal, i.e. nothing to rank);
* ``pick_quality``: how good the model's best sample is in the simulator,
  ``(median - true cost of the model's pick) / (median - best true cost)`` (1: the model
  picks the simulator's best; 0: no better than a typical sample; < 0: worse);
* ``elite_quality``: the same for the mean true cost of the model's ``num_elites`` best
  samples (what CEM refits its Gaussian to) against the simulator's ``num_elites`` best;
* ``displacement_correlation``: the correlation, across the contact samples, of the
  model's and the simulator's displacement of the designated pixels (mean removed: does
  the model know which sample pushes where, not just the average push);
* ``contact_fraction``: share of samples that move a designated pixel by more than
  ``contact_px`` in the simulator (samples that reach the object);
* ``contact_auc``: the model's predicted motion as a detector of those samples (0.5: chance;
  NaN when all or none make contact);
* ``elite_progress_model`` / ``elite_progress_true``: how far (px, along the direction to
  the goal, mean over views and pixels) the model's ``num_elites`` best samples move the
  designated pixels in the model and in the simulator: what the model promises CEM and
  what it gets (the simulator's own is its best case);
* the mean predicted motion (px) of contact and no-contact samples, in the model and in the
  simulator, and ``direction_cosine``, the mean cosine between the model's and the
  simulator's displacement of the designated pixels for the contact samples (1: pushed the
  right way; 0: unrelated).

:func:`probe_task` walks one task's states along the calibrated-camera baseline's
open-loop push (so that the gripper passes from far away, to touching, to pushing the
block) and probes every ``probe_every`` steps. ``benchmarks/bench_cost_ranking.py`` runs it
over a suite for one or more checkpoints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from vf_lightning.base import Goal, Rollout
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
from vf_lightning.planning.predictor import PlanningContext, Predictor

__all__ = ["auc", "displacement_correlation", "elite_quality", "pick_quality", "WALKS", "mirrored_goal_task", "probe", "probe_task", "rankdata", "reference_scores", "spearman", "summarize_probes"]


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks (1-based) with ties given their average rank."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    sorted_x = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and sorted_x[j + 1] == sorted_x[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation; NaN when either input is constant."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"spearman needs two 1-D arrays of one length; got {a.shape} and {b.shape}")
    ra, rb = rankdata(a), rankdata(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denom = np.sqrt((ra**2).sum() * (rb**2).sum())
    return float((ra * rb).sum() / denom) if denom > 0 else float("nan")


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for boolean ``labels`` (ties count 1/2); NaN for one class."""
    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels, dtype=bool)
    pos, neg = scores[labels], scores[~labels]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(pos) * len(neg)))


def pick_quality(model_costs: np.ndarray, true_costs: np.ndarray) -> float:
    """``(median - true[argmin model]) / (median - min)`` of the true costs.

    NaN if the true costs are all equal (nothing to pick) or the model's are (no preference).
    """
    return elite_quality(model_costs, true_costs, 1)


def elite_quality(model_costs: np.ndarray, true_costs: np.ndarray, num_elites: int) -> float:
    """:func:`pick_quality` of CEM's refit set: the true mean cost of the model's ``num_elites`` best samples.

    ``(median - mean true cost of the model's elites) / (median - mean of the true elites)``;
    NaN when the true elites cost no less than the median, or the model's costs are all equal.
    """
    model_costs, true_costs = np.asarray(model_costs, dtype=np.float64), np.asarray(true_costs, dtype=np.float64)
    if not 1 <= num_elites <= len(true_costs):
        raise ValueError(f"num_elites must be in [1, {len(true_costs)}]; got {num_elites}")
    median = float(np.median(true_costs))
    best = float(np.sort(true_costs)[:num_elites].mean())
    if median - best <= 0 or np.ptp(model_costs) == 0:
        return float("nan")
    picked = float(true_costs[np.argsort(model_costs, kind="stable")[:num_elites]].mean())
    return (median - picked) / (median - best)


def _displacement(rollout: Rollout, start: torch.Tensor) -> torch.Tensor:
    """``[M, V, P, 2]`` displacement (px) of each designated pixel's expected position at the last frame."""
    final = distribution_mean(rollout.pixel_distributions[:, -1].float())
    return (final - start.to(final.device)).cpu()


def _motion(displacement: torch.Tensor) -> np.ndarray:
    """``[M]`` the largest displacement length over views and pixels."""
    return displacement.norm(dim=-1).flatten(1).amax(1).numpy()


def _direction_cosine(model: torch.Tensor, true: torch.Tensor, contact: np.ndarray) -> float:
    """Mean cosine between predicted and true displacements of the contact samples (views, pixels pooled)."""
    if not contact.any():
        return float("nan")
    m, t = model[torch.as_tensor(contact)].flatten(0, 2), true[torch.as_tensor(contact)].flatten(0, 2)
    keep = (t.norm(dim=-1) > 1e-6) & (m.norm(dim=-1) > 1e-6)
    if not keep.any():
        return float("nan")
    return float(torch.nn.functional.cosine_similarity(m[keep], t[keep], dim=-1).mean())


def displacement_correlation(model: torch.Tensor, true: torch.Tensor, contact: np.ndarray) -> float:
    """Does the model know *which* sample pushes *where*? Pearson correlation, across the
    contact samples, of the model's and the simulator's displacement of each (view, pixel,
    coordinate), averaged over those with variance in both; NaN with fewer than 3 contact
    samples or no variance. Unlike :func:`_direction_cosine` it removes the mean displacement,
    so a model that predicts the same push for every sample scores 0 (or NaN), not 1.

    Args:
        model: ``[M, V, P, 2]`` predicted displacements (px).
        true: ``[M, V, P, 2]`` simulator displacements (px).
        contact: ``[M]`` booleans, the samples that make contact.
    """
    if int(np.sum(contact)) < 3:
        return float("nan")
    keep = torch.as_tensor(np.asarray(contact, dtype=bool))
    m = model[keep].flatten(1).double()
    t = true[keep].flatten(1).double()
    m, t = m - m.mean(0), t - t.mean(0)
    sm, st = m.norm(dim=0), t.norm(dim=0)
    ok = (sm > 1e-6) & (st > 1e-6)
    if not ok.any():
        return float("nan")
    return float(((m * t).sum(0)[ok] / (sm[ok] * st[ok])).mean())


def _unit(v: torch.Tensor) -> np.ndarray:
    v = v.float().cpu().numpy()
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def probe(
    model: Predictor,
    oracle: Predictor,
    cost: Callable[[Rollout, Goal], torch.Tensor],
    model_context: PlanningContext,
    oracle_context: PlanningContext,
    pixel_distributions: torch.Tensor,
    goal: Goal,
    actions: torch.Tensor,
    contact_px: float = 1.0,
    num_elites: int = 5,
    extra_costs: Mapping[str, Callable[[Rollout, Goal], torch.Tensor]] | None = None,
    keep_samples: bool = False,
) -> dict[str, Any]:
    """Score the same ``actions [M, H, A]`` with the model and the simulator (see the module doc).

    Args:
        pixel_distributions: ``[V, P, Hh, Ww]`` the designated pixels' distributions now.
        contact_px: a sample "makes contact" when the simulator moves a designated pixel by
            more than this (px).
        num_elites: ``K`` of :func:`elite_quality` (the planner's CEM elites).
        extra_costs: other costs to compare on the very same two rollouts; each adds
            ``"{name}:spearman"``, ``"{name}:pick_quality"`` and ``"{name}:elite_quality"``
            (each cost scores both the model's and the simulator's rollout).
        keep_samples: also return ``"samples"``: per sample, the model's and the simulator's
            cost and the designated pixels' final displacement ``[V, P, 2]`` (px), and the
            action sequence, with the unit direction to each goal, to see which samples the
            model prefers and why.
    """
    if actions.dim() != 3 or actions.shape[0] < 2:
        raise ValueError(f"actions must be [M >= 2, H, A]; got {tuple(actions.shape)}")
    start = distribution_mean(pixel_distributions.float())  # [V, P, 2]
    with torch.inference_mode():
        model_rollout = model.rollout(model_context, actions, pixel_distributions)
        oracle_rollout = oracle.rollout(oracle_context, actions, pixel_distributions)
        model_costs = cost(model_rollout, goal).float().cpu().numpy()
        true_costs = cost(oracle_rollout, goal).float().cpu().numpy()
    model_disp, true_disp = _displacement(model_rollout, start), _displacement(oracle_rollout, start)
    model_motion, true_motion = _motion(model_disp), _motion(true_disp)
    contact = true_motion > contact_px

    def mean(x: np.ndarray) -> float:
        return float(x.mean()) if len(x) else float("nan")

    k = min(num_elites, len(true_costs))
    toward = torch.as_tensor(_unit(goal.goal_pixels.to(start) - start)) if goal.goal_pixels is not None else None
    elites = np.argsort(model_costs, kind="stable")[:k]

    def progress(disp: torch.Tensor) -> float:  # mean px toward the goal of the model's elites
        return float("nan") if toward is None else float((disp[elites] * toward).sum(-1).mean())

    compared: dict[str, float] = {}
    for name, extra in (extra_costs or {}).items():
        with torch.inference_mode():
            m, t = extra(model_rollout, goal).float().cpu().numpy(), extra(oracle_rollout, goal).float().cpu().numpy()
        compared.update({f"{name}:spearman": spearman(m, t), f"{name}:pick_quality": pick_quality(m, t), f"{name}:elite_quality": elite_quality(m, t, k)})
    samples = {}
    if keep_samples:
        samples = {"samples": {
            "model_cost": model_costs.tolist(), "true_cost": true_costs.tolist(),
            "model_displacement": model_disp.cpu().numpy().round(3).tolist(), "true_displacement": true_disp.cpu().numpy().round(3).tolist(),
            "actions": actions.cpu().numpy().round(5).tolist(),
            "goal_direction": None if toward is None else toward.numpy().tolist(),  # [V, P, 2] unit vectors
        }}
    return compared | samples | {
        "spearman": spearman(model_costs, true_costs),
        "pick_quality": pick_quality(model_costs, true_costs),
        "elite_quality": elite_quality(model_costs, true_costs, k),
        "contact_fraction": float(contact.mean()),
        "contact_auc": auc(model_motion, contact),
        "direction_cosine": _direction_cosine(model_disp, true_disp, contact),
        "displacement_correlation": displacement_correlation(model_disp, true_disp, contact),
        "model_motion_contact": mean(model_motion[contact]),
        "model_motion_free": mean(model_motion[~contact]),
        "true_motion_contact": mean(true_motion[contact]),
        "elite_progress_model": progress(model_disp),
        "elite_progress_true": progress(true_disp),
        "true_cost_spread": float(np.median(true_costs) - true_costs.min()),
        "model_cost_spread": float(np.median(model_costs) - model_costs.min()),
    }


WALKS = ("push", "reverse", "replay")


def mirrored_goal_task(task: Any, env: Any) -> Any:
    """``task`` with every view's goal pixel mirrored through the designated pixel (clipped to the image).

    The calibrated-camera push toward this goal approaches the block from the real goal's
    side and pushes it away from the real goal (:func:`probe_task`'s ``walk="reverse"``).
    """
    import dataclasses

    h, w = env.config.image_height, env.config.image_width
    mirrored = 2.0 * np.asarray(task.designated_pixels, dtype=np.float64) - np.asarray(task.goal_pixels, dtype=np.float64)
    mirrored[..., 0] = mirrored[..., 0].clip(0.0, h - 1.0)
    mirrored[..., 1] = mirrored[..., 1].clip(0.0, w - 1.0)
    return dataclasses.replace(task, goal_pixels=mirrored)


def probe_task(
    model: Predictor,
    cost: Callable[[Rollout, Goal], torch.Tensor],
    sampler: Any,
    env: Any,
    task: Any,
    oracle_env: Any,
    horizon: int,
    num_samples: int,
    max_steps: int,
    probe_every: int,
    seed: int,
    contact_px: float = 1.0,
    pixel_sigma: float = 0.0,
    num_elites: int = 5,
    walk: str = "push",
    extra_costs: Mapping[str, Callable[[Rollout, Goal], torch.Tensor]] | None = None,
    keep_samples: bool = False,
    replay_actions: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Probe one task (freshly built, env at its start) every ``probe_every`` steps of a walk.

    Args:
        env: the task's :class:`~vf_lightning.envs.tabletop.TabletopEnv`, at the task's start.
        task: its :class:`~vf_lightning.envs.tasks.TaskSpec`.
        oracle_env: a second env of the same config (the simulator-as-model's scratch copy).
        sampler: the planner's first-iteration sampler (``sample(M, H, state, generator)``).
        max_steps: steps of the scripted push to walk (the suite's episode length).
        walk: ``"push"`` walks the calibrated-camera push toward the goal (the gripper comes
            from behind the block); ``"reverse"`` walks the push toward the goal mirrored
            through the block (:func:`mirrored_goal_task`), so the gripper reaches the block
            from the goal side and pushes it away, while every probe still scores the real
            goal. There, the samples that move the gripper toward the goal pull away from the
            block and must not move it: a model that drags the block along with the gripper
            ranks them best (``model_motion_free`` high, ``elite_quality`` < 0).
            ``"replay"`` walks ``replay_actions``, a recorded episode (a benchmark task
            result's ``actions``, e.g. the simulator oracle's successful path), and adds its
            next ``horizon`` actions to every probe's samples as a *reference* plan (sample
            0; zeros past the episode's end). :func:`reference_scores` says how the model and
            the simulator rank it among the ``M`` samples: if the model ranks the plan that
            solved the task among its elites, the planner's samples, not the model, are what
            failed (see ``benchmarks/bench_cost_ranking.py --replay``).
        extra_costs, keep_samples: passed to :func:`probe`.
        replay_actions: ``[max_steps, A]`` the episode to walk (``walk="replay"`` only).

    Returns one :func:`probe` dict per probed state, with ``step`` and the gripper's distance
    to the designated object (``gripper_distance``, m) added, and for ``"replay"`` the
    :func:`reference_scores` keys.
    """
    from vf_lightning.envs.tasks import scripted_plan
    from vf_lightning.evaluation.benchmark import observation_of
    from vf_lightning.planning.predictor import SimulatorPredictor
    from vf_lightning.planning.trackers import GroundTruthTracker

    if probe_every < 1:
        raise ValueError(f"probe_every must be >= 1; got {probe_every}")
    if walk not in WALKS:
        raise ValueError(f"walk must be one of {WALKS}; got {walk!r}")
    oracle = SimulatorPredictor(oracle_env, pixel_sigma=pixel_sigma)
    objects = list(task.designated_objects)
    tracker = GroundTruthTracker(objects)
    if (walk == "replay") != (replay_actions is not None):
        raise ValueError(f"replay_actions is given exactly when walk is 'replay'; got walk {walk!r} and replay_actions {'set' if replay_actions is not None else 'None'}")
    if walk == "replay":
        plan = np.asarray(replay_actions, dtype=np.float64)
        expected_dim = int(env.action_spec().shape[0])
        if plan.ndim != 2 or plan.shape[1] != expected_dim or len(plan) < max_steps:
            raise ValueError(f"replay_actions must be [>= {max_steps} steps, {expected_dim}] (the task's episode); got {plan.shape}")
    else:
        plan = scripted_plan(env, task if walk == "push" else mirrored_goal_task(task, env), max_steps=max_steps)
    action_dim = plan.shape[1]
    generator = torch.Generator().manual_seed(int(seed))
    goal_pixels = torch.as_tensor(task.goal_pixels, dtype=torch.float32)

    obs = observation_of(env, task.timestep)
    estimate = tracker.reset(obs, torch.as_tensor(task.designated_pixels, dtype=torch.float32), goal_pixels)
    frames, states, executed = [obs.images], [obs.state], []
    start_images = obs.images
    out: list[dict[str, float]] = []
    for step in range(max_steps):
        if step % probe_every == 0:
            sim_state = env.get_sim_state()
            h, w = obs.images.shape[-2:]
            dists = points_to_distributions(estimate.pixels, h, w, pixel_sigma)
            goal = Goal(goal_pixels=goal_pixels, designated_pixels=estimate.pixels, start_images=start_images)
            tc = int(getattr(model, "context_frames", 1))
            model_ctx = PlanningContext.from_history(frames, states, executed, tc, action_dim, sim_state, objects, obs.camera_matrices)
            oracle_ctx = PlanningContext.from_history(frames, states, executed, 1, action_dim, sim_state, objects, obs.camera_matrices)
            actions = sampler.sample(num_samples, horizon, state=obs.state, generator=generator)
            if walk == "replay":
                reference = torch.zeros(1, horizon, action_dim, dtype=actions.dtype)
                future = torch.as_tensor(plan[step : step + horizon], dtype=actions.dtype)
                reference[0, : len(future)] = future
                actions = torch.cat((reference, actions))
                result = probe(model, oracle, cost, model_ctx, oracle_ctx, dists, goal, actions, contact_px, num_elites, extra_costs, True)
                result.update(reference_scores(result["samples"], num_elites))
                if not keep_samples:
                    del result["samples"]
            else:
                result = probe(model, oracle, cost, model_ctx, oracle_ctx, dists, goal, actions, contact_px, num_elites, extra_costs, keep_samples)
            gt = obs.ground_truth
            result["gripper_distance"] = float(np.linalg.norm(gt.gripper[:2] - gt.object_positions[objects[0], :2]))
            result["step"] = step
            out.append(result)
        timestep = env.step(plan[step])
        executed.append(torch.as_tensor(plan[step], dtype=torch.float32))
        obs = observation_of(env, timestep)
        estimate = tracker.update(obs, None, None)
        frames.append(obs.images)
        states.append(obs.state)
    return out


REFERENCE_KEYS = (
    "reference_model_rank", "reference_true_rank", "reference_model_elite", "reference_model_quality",
    "reference_true_quality", "reference_progress_model", "reference_progress_true",
)


def reference_scores(samples: Mapping[str, Any], num_elites: int = 5) -> dict[str, float]:
    """How the model and the simulator rank sample 0 (a reference plan) among the others.

    ``samples`` is :func:`probe`'s ``keep_samples`` output, with the reference first. Keys:

    * ``reference_model_rank`` / ``reference_true_rank``: share of the other samples that the
      model / the simulator scores strictly better than the reference (0: it is the best);
    * ``reference_model_elite``: 1.0 when fewer than ``num_elites`` samples beat it in the
      model, i.e. CEM would refit to it had it been sampled;
    * ``reference_model_quality`` / ``reference_true_quality``: ``(median - reference) /
      (median - best)`` of the other samples' costs, in each one's own costs (1: as good as
      the best sample; 0: a typical sample; > 1: better than every sample; NaN when the
      samples' costs are all equal);
    * ``reference_progress_model`` / ``reference_progress_true``: px toward the goal that the
      reference moves the designated pixels (mean over views and pixels) in the model and in
      the simulator.
    """
    model_costs = np.asarray(samples["model_cost"], dtype=np.float64)
    true_costs = np.asarray(samples["true_cost"], dtype=np.float64)
    if len(model_costs) < 2:
        raise ValueError(f"reference_scores needs the reference and at least one sample; got {len(model_costs)} costs")

    def quality(costs: np.ndarray) -> float:
        rest = costs[1:]
        spread = float(np.median(rest) - rest.min())
        return float((np.median(rest) - costs[0]) / spread) if spread > 0 else float("nan")

    out = {
        "reference_model_rank": float((model_costs[1:] < model_costs[0]).mean()),
        "reference_true_rank": float((true_costs[1:] < true_costs[0]).mean()),
        "reference_model_elite": float(int((model_costs[1:] < model_costs[0]).sum()) < num_elites),
        "reference_model_quality": quality(model_costs),
        "reference_true_quality": quality(true_costs),
    }
    direction = samples.get("goal_direction")
    for key, name in (("model_displacement", "reference_progress_model"), ("true_displacement", "reference_progress_true")):
        if direction is None:
            out[name] = float("nan")
        else:
            disp = np.asarray(samples[key][0], dtype=np.float64)  # [V, P, 2]
            out[name] = float((disp * np.asarray(direction, dtype=np.float64)).sum(-1).mean())
    return out


def summarize_probes(results: Sequence[dict[str, float]], reference_push_px: float = 1.0) -> dict[str, float]:
    """Means over probes (NaNs skipped): ``all/...`` probes and ``contact/...``, those where some sample makes contact.

    Probes with a reference plan (``walk="replay"``) add ``reference_push/...``: those where
    the reference really moves the designated pixels more than ``reference_push_px`` toward
    the goal (the replayed episode's pushes, where the model must see the progress).

    Each mean ``k`` comes with ``k_n``, the number of probes it averages (a NaN, e.g. a
    Spearman correlation over equal true costs, does not count). The pick and elite
    qualities also get ``_median`` and ``_better``, the share of probes where the model's
    choice beats the median sample in the simulator. The compared costs' keys
    (``"{name}:spearman"`` etc., :func:`probe`'s ``extra_costs``) are summarised alike.
    """
    extra = sorted({k for r in results for k in r if ":" in k})
    results = [{k: v for k, v in r.items() if k != "samples"} for r in results]

    def agg(rows: Sequence[dict[str, float]]) -> dict[str, float]:
        keys = ["spearman", "pick_quality", "elite_quality", "contact_fraction", "contact_auc", "direction_cosine", "displacement_correlation", "model_motion_contact", "model_motion_free", "true_motion_contact", "elite_progress_model", "elite_progress_true", *extra]
        keys += [k for k in REFERENCE_KEYS if any(k in r for r in rows)]
        out: dict[str, float] = {"probes": float(len(rows))}
        for k in keys:
            vals = np.array([r.get(k, float("nan")) for r in rows], dtype=np.float64)
            vals = vals[np.isfinite(vals)]
            out[k] = float(vals.mean()) if len(vals) else float("nan")
            out[f"{k}_n"] = float(len(vals))
            if k.split(":")[-1] in ("pick_quality", "elite_quality", "reference_model_quality", "reference_true_quality"):  # ratios with small denominators: a few probes dominate the mean
                out[f"{k}_median"] = float(np.median(vals)) if len(vals) else float("nan")
                out[f"{k}_better"] = float((vals > 0).mean()) if len(vals) else float("nan")
        return out

    summary = {f"all/{k}": v for k, v in agg(results).items()}
    summary.update({f"contact/{k}": v for k, v in agg([r for r in results if r["contact_fraction"] > 0]).items()})
    if any("reference_progress_true" in r for r in results):
        pushing = [r for r in results if r.get("reference_progress_true", float("nan")) > reference_push_px]
        summary.update({f"reference_push/{k}": v for k, v in agg(pushing).items()})
    return summary
