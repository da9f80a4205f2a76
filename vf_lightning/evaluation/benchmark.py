"""``python -m vf_lightning evaluate``: visual MPC on fixed, seeded task suites.

One run compares *rows* (random actions, the calibrated-camera scripted baseline, visual MPC
with each tracker, the simulator-as-model oracle, ...) on the same tasks of a *suite*
(``configs/benchmark/{push,multiobj,relative,multitask}.yaml``) and writes, under
``output_dir``:

* ``tasks/<row>/<index>.json`` — one file per finished (row, task), written atomically as
  soon as the task ends; a rerun skips what is there (resume) after checking that it was
  produced by the same configuration and the same checkpoint files (each result records
  their SHA-256, so an overwritten ``last.ckpt`` is not mixed into one table with the old);
* ``results.json`` and ``results.md`` — per-row success rate with its standard error, final
  distance, improvement, planning seconds per replan step (standard JSON: ``null`` where a
  figure is undefined, e.g. seconds per replan of a row that does not plan);
* ``gifs/<row>_<index>.gif`` — real vs predicted rollouts (with designated-pixel heat maps)
  for the first ``num_gifs`` tasks of each family in each MPC row; the configured loggers get them too
  (``<row>/rollout`` at step = task index: a TensorBoard video, or a film strip without
  moviepy; a W&B video), beside each task's metrics and the summary.

``--tasks 0:10`` runs a slice; ``--jobs n`` runs it in ``n`` worker processes that claim tasks
one at a time (``vf_lightning.evaluation.jobs``) and merges; ``--shard_index i --num_shards n``
runs every ``n``-th task of the selection (machines without a shared folder); ``--merge true`` (optionally ``--merge_from DIR ...``
for shards written elsewhere) combines the task files into the tables without running.
"""

from __future__ import annotations

import copy
import hashlib
import inspect
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from vf_lightning.evaluation.baselines import run_calibrated_camera, run_random_actions
from vf_lightning.planning.costs import uses_designated_pixels as _uses_designated_pixels

__all__ = [
    "BenchmarkConfig",
    "FamilyConfig",
    "ModelConfig",
    "PlannerConfig",
    "RegistrationConfig",
    "RowConfig",
    "SuiteConfig",
    "check_config",
    "checkpoint_identity",
    "main",
    "merge_results",
    "parse_task_range",
    "run_benchmark",
    "run_parallel",
    "summarize",
    "task_outcome",
    "validate_suite",
]


def goal_images_of(task) -> torch.Tensor | None:
    """The task's goal images ``[V, 3, H, W]`` float in [0, 1] (from ``[V, H, W, 3]`` uint8), or ``None``."""
    if task.goal_images is None:
        return None
    return torch.as_tensor(np.asarray(task.goal_images)).permute(0, 3, 1, 2).float() / 255.0


def goal_examples_of(task, goal_images: torch.Tensor | None) -> torch.Tensor | None:
    """The example-based goal costs' images of success ``[K, V, 3, H, W]`` float in [0, 1].

    The task's own ``goal_examples`` where it has them (``relative`` tasks: K rendered
    arrangements), otherwise its goal image alone (K = 1); ``None`` without either.
    """
    if task.goal_examples is not None:
        return torch.as_tensor(np.asarray(task.goal_examples)).permute(0, 1, 4, 2, 3).float() / 255.0
    return None if goal_images is None else goal_images.unsqueeze(0)


# ------------------------------------------------------------------------------ config
@dataclass
class FamilyConfig:
    """One task family of a suite.

    Attributes:
        name: task family of :mod:`vf_lightning.envs.tasks` (``push``, ``multiobj``,
            ``relative``, ``lift``, ``cloth_fold``).
        num_tasks: tasks of this family in the suite.
        options: keyword arguments of the family's task builder (e.g. goal distance).
        env: overrides of the suite's ``env`` settings for this family (e.g. the action
            space of grasping tasks).
    """

    name: str = "push"
    num_tasks: int = 50
    options: dict[str, Any] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=dict)


@dataclass
class SuiteConfig:
    """A fixed, seeded list of tasks.

    Attributes:
        name: the suite's name (used in tables and logs).
        families: the task families, in order; task indices run over them consecutively.
        seed: task ``i`` is built from seed ``seed + i``.
        max_steps: actions per episode (the paper's simulated benchmark: 120).
        outcome_tolerance: distance change (m) that counts in the outcome classes of failed
            tasks (:func:`task_outcome`): "untouched" when the goal distance never changed
            by this much, "wrong way" when it ended this much further than it started.
            Used in the summary only; results on disk do not depend on it.
    """

    name: str = "push"
    families: list[FamilyConfig] = field(default_factory=lambda: [FamilyConfig()])
    seed: int = 1000
    max_steps: int = 120
    outcome_tolerance: float = 0.01


@dataclass
class ModelConfig:
    """A trained video predictor.

    Attributes:
        checkpoint: ``.ckpt`` written by ``python -m vf_lightning fit`` (VideoPredictionModule),
            or a list of two or more: an ensemble (:class:`~vf_lightning.planning.predictor.EnsemblePredictor`)
            whose rollouts average the members' designated-pixel distributions and frames, so
            each sample's cost is the members' mean; planning takes the members' times summed.
        class_path: another LightningModule class that wrote the checkpoint(s), or ``None``.
        device: where it runs.
        chunk_size: evaluate the M samples in chunks of this size (``None`` = all at once).
        precision: ``"32"``, ``"bf16"`` (bfloat16 autocast; faster on AMX/AVX512-bf16 CPUs, several
            times slower on CPUs without) or ``"auto"`` (bf16 only where the device runs it
            natively; :mod:`vf_lightning.precision`).
        conv_backend: CPU convolution kernels of the rollouts: ``"onednn"`` (PyTorch's default),
            ``"native"`` (oneDNN off: 1.2x faster fp32 rollouts on an AVX2 CPU) or ``"auto"``
            (native for fp32 on a CPU with NNPACK; :func:`vf_lightning.precision.resolve_conv_backend`).
        adaptation: online adaptation during each episode, ``None`` (default) for none: the
            keyword arguments of :class:`~vf_lightning.planning.adaptation.AdaptivePredictor`
            (``steps`` gradient steps per replan on the episode's real frames and tracked pixels,
            ``lr``, ``window``, ``recon_weight``, ``track_weight``, ``max_grad_norm``,
            ``precision``); the trained weights come back at every task's start. One
            checkpoint only (not an ensemble).
    """

    checkpoint: str | list[str] | None = None
    class_path: str | None = None
    device: str = "cpu"
    chunk_size: int | None = None
    precision: Literal["32", "bf16", "auto"] = "32"
    conv_backend: Literal["auto", "onednn", "native"] = "onednn"
    adaptation: dict[str, Any] | None = None


@dataclass
class RegistrationConfig:
    """A trained registration network (for the ``registration`` tracker).

    Attributes:
        checkpoint: ``.ckpt`` of a RegistrationModule.
        class_path: another LightningModule class, or ``None``.
        window: half width of the flow-median window.
        error_window: half width of the photometric-error window.
        use_start: register to the start image.
        use_goal: register to the goal image.
        search_centre: where each registration searches: ``reference`` (paper: around the
            reference's designated pixel), ``tracked`` (around the previous estimate) or
            ``both`` (see :class:`~vf_lightning.planning.trackers.RegistrationTracker`).
        centre_step: the centred searches move in whole multiples of this many pixels.
        yaw_hypotheses: turns of the designated object (degrees about the vertical) to try,
            each reference image turned by it, picked by the two views' agreement; ``None`` (the
            paper) registers to the references as they are (see
            :class:`~vf_lightning.planning.trackers.RegistrationTracker`).
        yaw_prior_px: the pick's penalty (px) per 10 degrees of change from the previous pick.
        yaw_window_deg: register only the hypotheses within this many degrees of the previous
            pick; ``None`` registers all of them at every step.
        device: where it runs.
    """

    checkpoint: str | None = None
    class_path: str | None = None
    window: int = 2
    error_window: int = 0
    use_start: bool = True
    use_goal: bool = True
    search_centre: str = "reference"
    centre_step: int = 8
    yaw_hypotheses: list[float] | None = None
    yaw_prior_px: float = 0.2
    yaw_window_deg: float | None = None
    device: str = "cpu"


@dataclass
class PlannerConfig:
    """Visual MPC settings shared by the MPC rows.

    Attributes:
        horizon: per-step actions planned and frames predicted (13 = 15-frame sequences).
        replan_every: run the optimizer every this many steps.
        warm_start: warm-start each optimization from the shifted previous plan.
        pixel_sigma: std (pixels) of the distributions built from tracked points.
        optimizer: the optimizer plugin, ``{name: cem, ...}`` or ``{class_path, init_args}``.
        sampler: the first-iteration sampler plugin (the data-collection distribution), or
            ``None`` for ``N(0, initial_std)``.
        reflex: apply the sampler's grasp reflex to every candidate of every iteration and to
            the executed plan (:meth:`~vf_lightning.sampling.grasp_reflex.GraspReflexSampler.apply_reflex`:
            the gripper closes wherever the commanded height is below the threshold, as the
            original's autograsp controller); needs a sampler with ``apply_reflex``
            (``grasp_reflex``, ``cloth``). False: only the first iteration has the reflex.
        hold_within_px: hold still instead of replanning while the row's tracker puts every
            designated pixel within this many pixels (at the images' size) of its goal
            (:class:`~vf_lightning.planning.mpc.VisualMPC`); ``None``: plan to the end, as
            paper Alg. 1. The task result counts the held steps (``held_steps``).
        rest_action: the action that holds the robot still (default zeros).
        hold_release_ratio: once holding, plan again only beyond this times
            ``hold_within_px`` (hysteresis, >= 1).
        seed_offset: the MPC rows' planner random stream of task ``i`` is seeded with the
            task's seed plus this (0: the task's seed, as before the option existed). The
            tasks themselves (scene, goal) do not change, so two runs that differ only in it
            measure how much a row's per-task outcomes depend on the planner's sampling.
    """

    horizon: int = 13
    replan_every: int = 1
    warm_start: bool = True
    pixel_sigma: float = 0.0
    optimizer: dict[str, Any] = field(default_factory=lambda: {"name": "cem"})
    sampler: dict[str, Any] | None = field(default_factory=lambda: {"name": "gaussian"})
    reflex: bool = False
    hold_within_px: float | None = None
    rest_action: list[float] | None = None
    hold_release_ratio: float = 2.0
    seed_offset: int = 0


@dataclass
class RowConfig:
    """One row of the results table.

    Attributes:
        name: row label (also its folder name).
        mode: ``mpc`` (visual MPC), ``random`` (the sampler's actions), ``scripted`` (the
            calibrated-camera baseline of the environment).
        tracker: where the designated pixel is now: ``predictor``, ``registration``,
            ``opencv`` or ``ground_truth``.
        cost: the cost plugin, ``{name: pixel_distance, ...}``.
        model: ``predictor`` (the trained network) or ``simulator`` (oracle: MuJoCo itself).
        checkpoint: overrides ``predictor.checkpoint`` for this row (e.g. the DNA model); a
            list is an ensemble, as there.
        optimizer: keys merged into ``planner.optimizer`` for this row (e.g. fewer samples
            for the oracle).
        planner: overrides of other :class:`PlannerConfig` fields for this row.
        tracker_options: keyword arguments of the tracker.
    """

    name: str = "registration"
    mode: Literal["mpc", "random", "scripted"] = "mpc"
    tracker: Literal["predictor", "registration", "opencv", "ground_truth"] = "predictor"
    cost: dict[str, Any] = field(default_factory=lambda: {"name": "pixel_distance"})
    model: Literal["predictor", "simulator"] = "predictor"
    checkpoint: str | list[str] | None = None
    optimizer: dict[str, Any] = field(default_factory=dict)
    planner: dict[str, Any] = field(default_factory=dict)
    tracker_options: dict[str, Any] = field(default_factory=dict)


@dataclass
class BenchmarkConfig:
    """Everything ``evaluate`` needs (the YAML's top level)."""

    suite: SuiteConfig = field(default_factory=SuiteConfig)
    env: dict[str, Any] = field(default_factory=dict)
    predictor: ModelConfig = field(default_factory=ModelConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    rows: list[RowConfig] = field(default_factory=list)
    output_dir: str = "outputs/benchmark"
    num_gifs: int = 2
    loggers: list[dict[str, Any]] = field(default_factory=list)
    num_threads: int | None = None
    gif_fps: int = 4  # frames per second of the rollout GIFs and of the loggers' rollout videos


# ------------------------------------------------------------------------------ helpers
def parse_task_range(spec: str | None, num_tasks: int) -> list[int]:
    """``"0:10"`` -> ``[0..9]``; ``"3"`` -> ``[3]``; ``"0:10,20:25"`` (unions); ``None`` -> all.

    Raises:
        ValueError: a part that is not an index or ``start:stop`` (an empty part too), a
            negative index, an empty or reversed range (``"5:3"``, ``"4:4"``), an index outside
            the suite, or a suite without tasks; the message names the spec.
    """
    if spec is None or spec == "":
        if num_tasks < 1:
            raise ValueError(f"the suite has no tasks ({num_tasks}); nothing to select")
        return list(range(num_tasks))
    out: list[int] = []
    for part in str(spec).split(","):
        part = part.strip()
        try:
            if ":" in part:
                a, b = part.split(":", 1)
                lo = int(a) if a.strip() else 0
                hi = int(b) if b.strip() else num_tasks
            else:
                lo = int(part)
                hi = lo + 1
        except ValueError as exc:
            raise ValueError(f"--tasks {spec!r}: expected 'start:stop', an index, or a comma list of those") from exc
        if lo < 0 or hi < 0:
            raise ValueError(
                f"--tasks {spec!r}: {part!r} has a negative index; expected indices 0..{num_tasks - 1} "
                "(counting from the end is not supported)"
            )
        if lo >= hi:
            raise ValueError(f"--tasks {spec!r}: the range {part!r} is empty (start {lo} >= stop {hi}); expected start < stop")
        out.extend(range(lo, hi))
    bad = [i for i in out if not 0 <= i < num_tasks]
    if bad:
        raise ValueError(f"--tasks {spec!r} selects {bad[:5]} outside the suite's {num_tasks} tasks (0..{num_tasks - 1})")
    return sorted(set(out))


def shard(indices: Sequence[int], shard_index: int, num_shards: int) -> list[int]:
    """Every ``num_shards``-th index starting at ``shard_index`` (balanced across shards)."""
    if num_shards < 1 or not 0 <= shard_index < num_shards:
        raise ValueError(f"need 0 <= shard_index < num_shards; got shard_index={shard_index}, num_shards={num_shards}")
    return list(indices)[shard_index::num_shards]


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def validate_suite(suite: SuiteConfig) -> None:
    """Check a suite's settings before anything runs (or merges).

    Raises:
        ValueError: no families, a family whose ``num_tasks`` is not a whole number >= 1
            (it would silently hold no task), ``max_steps`` not a whole number >= 1, a seed
            that is not a whole number, or an ``outcome_tolerance`` that is not a positive
            distance; the message names the family and the value.
    """
    if not suite.families:
        raise ValueError(f"suite {suite.name!r} has no families (suite.families: {list(suite.families)!r}); expected at least one")
    for k, family in enumerate(suite.families):
        if not _whole(family.num_tasks) or family.num_tasks < 1:
            raise ValueError(
                f"suite.families[{k}] ({family.name!r}): num_tasks must be a whole number >= 1, got {family.num_tasks!r}"
            )
    if not _whole(suite.max_steps) or suite.max_steps < 1:
        raise ValueError(f"suite.max_steps must be a whole number >= 1 (actions per episode), got {suite.max_steps!r}")
    if not _whole(suite.seed):
        raise ValueError(f"suite.seed must be a whole number, got {suite.seed!r}")
    tol = suite.outcome_tolerance
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise ValueError(f"suite.outcome_tolerance must be a positive distance (m), got {tol!r}")


def _check_families(cfg: BenchmarkConfig) -> None:
    """Each family's name, builder options and env settings, checked without building a task.

    Raises:
        ValueError: an unknown family, an option its task builder does not take, or env
            settings that do not make a ``TabletopConfig``; each names the family.
    """
    from vf_lightning.envs import tasks as env_tasks

    builder = inspect.signature(env_tasks.make_task)
    fixed = ("family", "env", "seed")
    options = sorted(name for name in builder.parameters if name not in fixed)
    for k, family in enumerate(cfg.suite.families):
        where = f"suite.families[{k}] ({family.name!r})"
        if family.name not in env_tasks.FAMILIES:
            raise ValueError(f"{where}: unknown task family {family.name!r}; expected one of {list(env_tasks.FAMILIES)}")
        unknown = sorted(set(family.options) - set(options))
        if unknown:
            raise ValueError(f"{where}: the task builder does not take the option(s) {unknown}; its options are {options}")
        unused = sorted(set(family.options) - set(env_tasks.FAMILY_OPTIONS[family.name]))
        if unused:  # e.g. a displacement on relative tasks, or a success threshold there (relative success is the sector and band)
            raise ValueError(
                f"{where}: the option(s) {unused} do not apply to {family.name!r} tasks; "
                f"its options are {list(env_tasks.FAMILY_OPTIONS[family.name])}"
            )
        try:
            _env_config(cfg, family).validate()
        except TypeError as exc:
            raise ValueError(f"{where}: env settings {({**cfg.env, **family.env})!r}: {exc}") from exc
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc


def _fingerprint(cfg: BenchmarkConfig, row: RowConfig, index: int) -> str:
    """Hash of everything that determines the result of ``row`` on task ``index``.

    Guards resume and merge. The suite's size is not part of it, so a run can be extended
    (``--tasks 0:10`` now, all 50 later) without redoing the finished tasks.
    """
    family, _ = family_of(cfg.suite, index)
    relevant = {
        "task": {"family": asdict(family) | {"num_tasks": None}, "seed": cfg.suite.seed + index, "max_steps": cfg.suite.max_steps},
        "env": cfg.env,
        "predictor": _predictor_fingerprint(cfg.predictor),
        "registration": _registration_fingerprint(cfg.registration),
        "planner": _planner_fingerprint(cfg.planner),
        "row": asdict(row),
    }
    return hashlib.sha256(json.dumps(relevant, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _predictor_fingerprint(predictor: ModelConfig) -> dict[str, Any]:
    """The predictor's fields; ``adaptation`` only when set, so results from before it existed resume."""
    out = asdict(predictor)
    if out["adaptation"] is None:
        del out["adaptation"]
    return out


def _registration_fingerprint(registration: RegistrationConfig) -> dict[str, Any]:
    """The registration fields; ``search_centre`` and ``centre_step`` only when the search is
    not the paper's, the yaw fields only with hypotheses and ``yaw_window_deg`` only when set,
    so results from before they existed resume."""
    out = asdict(registration)
    if out["search_centre"] == "reference":
        del out["search_centre"], out["centre_step"]
    if out["yaw_hypotheses"] is None:
        del out["yaw_hypotheses"], out["yaw_prior_px"]
    if out["yaw_window_deg"] is None:
        del out["yaw_window_deg"]
    return out


def _planner_fingerprint(planner: PlannerConfig) -> dict[str, Any]:
    """The planner's fields; ``reflex`` only when on, the hold fields only when set and
    ``seed_offset`` only when not 0, so results from before they existed resume."""
    out = asdict(planner)
    if not out["reflex"]:
        del out["reflex"]
    if out["seed_offset"] == 0:
        del out["seed_offset"]
    if out["hold_within_px"] is None:
        for key in ("hold_within_px", "rest_action", "hold_release_ratio"):
            del out[key]
    return out


def _write_text(path: Path, text: str) -> None:
    """Write atomically: a reader (or a resumed run) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _write_json(path: Path, data: Any, strict: bool = False) -> None:
    """Write ``data`` as JSON atomically.

    ``strict`` (the tables: ``results.json``, the shards' summaries): standard JSON, every
    non-finite float (NaN for a row without replans, say) written as ``null``. Task results
    keep Python's ``NaN`` (the replay scripts read their traces as floats).
    """
    if strict:
        text = json.dumps(_finite_or_none(data), indent=2, sort_keys=True, default=_json_default, allow_nan=False)
    else:
        text = json.dumps(data, indent=2, sort_keys=True, default=_json_default)
    _write_text(path, text)


def _finite_or_none(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float (also NumPy's) replaced by ``None``."""
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    return obj


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, torch.Tensor):
        return obj.tolist()
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def _mean_se(values: Sequence[float]) -> tuple[float, float]:
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan")
    se = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(x.mean()), se


#: The outcome classes of :func:`task_outcome`, in table order.
OUTCOMES: tuple[str, ...] = ("success", "untouched", "wrong_way", "short")


def task_outcome(result: dict[str, Any], tolerance: float = 0.01) -> str:
    """What happened in one task: one of :data:`OUTCOMES`.

    ``success``; ``untouched``: the distance to the goal (m) never moved ``tolerance`` away
    from its start, at any replan of the ``trace`` or at the end (for a push, the block was
    not pushed; rows without a trace are judged by the final distance alone); ``wrong_way``:
    it ended more than ``tolerance`` further from the goal than it started; ``short``: the
    rest (moved, but not far enough or not the right way to end inside the threshold).
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"outcome tolerance must be a positive distance (m), got {tolerance!r}")
    if result["success"]:
        return "success"
    start, final = float(result["initial_distance"]), float(result["final_distance"])
    seen = [float(e["distance"]) for e in result.get("trace") or [] if "distance" in e] + [final]
    if max(abs(d - start) for d in seen) < tolerance:
        return "untouched"
    if final > start + tolerance:
        return "wrong_way"
    return "short"


def summarize(results: Sequence[dict[str, Any]], outcome_tolerance: float = 0.01) -> dict[str, Any]:
    """Per-row statistics of per-task results.

    Success rate ``p`` with binomial standard error ``sqrt(p (1 - p) / n)``; means of final
    distance, improvement (initial minus final distance) and pixel distances with the
    standard error of the mean; planning seconds per replan step (mean over all replans);
    ``cost_spread_relative``, the median over tasks of :func:`_cost_spread_summary`'s value
    (near 0: the first CEM iteration's best sample was no better than its median one), and
    ``predicted_pixel_motion``, the median over tasks of :func:`_motion_summary`'s value, and
    ``tracker_error``, the median over tasks of :func:`_tracker_summary`'s (px);
    ``outcomes``, the number of tasks of each :func:`task_outcome` class (when every result
    has its initial and final distance); ``families``, per task family of the results, its
    task count, successes (world and pixel criterion) and mean final distance.
    """
    n = len(results)
    if n == 0:
        return {"num_tasks": 0}
    p = float(np.mean([bool(r["success"]) for r in results]))
    out: dict[str, Any] = {
        "num_tasks": n,
        "success_rate": p,
        "success_rate_se": math.sqrt(p * (1 - p) / n),
    }
    if all("initial_distance" in r and "final_distance" in r for r in results):
        classes = [task_outcome(r, outcome_tolerance) for r in results]
        out["outcomes"] = {name: classes.count(name) for name in OUTCOMES}
    if all("success_pixels" in r for r in results):  # the paper's pixel criterion at 64-px width
        q = float(np.mean([bool(r["success_pixels"]) for r in results]))
        out["success_rate_pixels"], out["success_rate_pixels_se"] = q, math.sqrt(q * (1 - q) / n)
    for key in ("final_distance", "improvement", "final_pixel_distance", "pixel_improvement", "initial_distance"):
        m, se = _mean_se([r.get(key) for r in results])
        out[key], out[key + "_se"] = m, se
    for key in ("moved_pixel_improvement", "stationary_pixel_improvement", "moved_improvement", "stationary_improvement"):
        if any(key in r for r in results):
            out[key], out[key + "_se"] = _mean_se([r.get(key) for r in results])
    replans = sum(int(r.get("num_replans", 0)) for r in results)
    seconds = sum(float(r.get("planning_seconds", 0.0)) for r in results)
    out["num_replans"] = replans
    out["planning_seconds_per_replan"] = seconds / replans if replans else float("nan")
    # the same in CPU time, over the tasks that record it (results from before session 48 do not)
    timed = [r for r in results if "planning_cpu_seconds" in r]
    timed_replans = sum(int(r.get("num_replans", 0)) for r in timed)
    out["planning_cpu_seconds_per_replan"] = (
        sum(float(r["planning_cpu_seconds"]) for r in timed) / timed_replans if timed_replans else float("nan"))
    # planning diagnostics: median over the tasks that have them (NaN for rows that do not plan)
    for key in ("cost_spread_relative", "predicted_pixel_motion", "tracker_error"):
        values = [float(r[key]) for r in results if math.isfinite(float(r.get(key, float("nan"))))]
        out[key] = float(np.median(values)) if values else float("nan")
    out["wall_seconds"] = sum(float(r.get("wall_seconds", 0.0)) for r in results)
    names = list(dict.fromkeys(r["family"] for r in results if "family" in r))
    if names:
        out["families"] = {}
        for name in names:
            group = [r for r in results if r.get("family") == name]
            out["families"][name] = {
                "num_tasks": len(group),
                "successes": sum(bool(r["success"]) for r in group),
                "successes_pixels": sum(bool(r.get("success_pixels")) for r in group),
                "final_distance": _mean_se([r.get("final_distance") for r in group])[0],
            }
    return out


def _fmt(m: float, se: float, scale: float = 1.0, digits: int = 1) -> str:
    if m is None or not math.isfinite(m):
        return "–"
    if se is None or not math.isfinite(se):
        return f"{m * scale:.{digits}f}"
    return f"{m * scale:.{digits}f} ± {se * scale:.{digits}f}"


RESULTS_COLUMNS = (
    "row", "tasks", "success %", "success % (px)", "final dist (cm)", "improvement (cm)", "final dist (px@64)",
    "plan s / replan", "plan CPU s / replan", "tracker error (px)",
)


def results_cells(summary: dict[str, dict[str, Any]], expected: int | None = None) -> list[list[str]]:
    """The main results table's cells, one list per row in :data:`RESULTS_COLUMNS`' order (the
    Markdown table's and the W&B table's)."""
    out = []
    for row, s in summary.items():
        if not s.get("num_tasks"):
            out.append([row, "0"] + ["–"] * (len(RESULTS_COLUMNS) - 2))
            continue
        n = f"{s['num_tasks']}" + (f"/{expected}" if expected and s["num_tasks"] != expected else "")
        out.append([
            row, n, _fmt(s["success_rate"], s["success_rate_se"], 100),
            _fmt(s.get("success_rate_pixels", float("nan")), s.get("success_rate_pixels_se", float("nan")), 100),
            _fmt(s["final_distance"], s["final_distance_se"], 100), _fmt(s["improvement"], s["improvement_se"], 100),
            _fmt(s["final_pixel_distance"], s["final_pixel_distance_se"]),
            _fmt(s["planning_seconds_per_replan"], float("nan"), 1, 2),
            _fmt(s.get("planning_cpu_seconds_per_replan", float("nan")), float("nan"), 1, 2),
            _fmt(s.get("tracker_error", float("nan")), float("nan"), 1, 2),
        ])
    return out


def markdown_table(suite_name: str, summary: dict[str, dict[str, Any]], expected: int | None = None) -> str:
    """The results as a Markdown table (distances in cm and in pixels at 64-px width)."""
    lines = [
        f"## {suite_name}",
        "",
        "| " + " | ".join(RESULTS_COLUMNS) + " |",
        "|" + "---|" * len(RESULTS_COLUMNS),
    ]
    lines += ["| " + " | ".join(cells) + " |" for cells in results_cells(summary, expected)]
    split = {row: s for row, s in summary.items() if "moved_pixel_improvement" in s}
    if split:  # multi-objective tasks: paper Table 1
        lines += [
            "",
            "| row | moved improvement (px@64) | stationary improvement (px@64) |",
            "|---|---|---|",
        ]
        for row, s in split.items():
            lines.append(
                f"| {row} | {_fmt(s['moved_pixel_improvement'], s['moved_pixel_improvement_se'])} "
                f"| {_fmt(s['stationary_pixel_improvement'], s['stationary_pixel_improvement_se'])} |"
            )
    by_family = {row: s["families"] for row, s in summary.items() if s.get("families")}
    names = list(dict.fromkeys(name for fams in by_family.values() for name in fams))
    if len(names) < 2:
        by_family = {}
    if by_family:  # several task families (multitask): each skill on its own
        lines += ["", "| row | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for row, fams in by_family.items():
            cells = [
                f"{f['successes']}/{f['num_tasks']} (px {f['successes_pixels']}; {_fmt(f['final_distance'], float('nan'), 100)} cm)"
                if (f := fams.get(name)) else "–"
                for name in names
            ]
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
    counted = {row: s["outcomes"] for row, s in summary.items() if s.get("outcomes")}
    if counted:
        lines += ["", "| row | success | untouched | wrong way | short |", "|---|---|---|---|---|"]
        for row, c in counted.items():
            lines.append(f"| {row} | " + " | ".join(str(c.get(k, 0)) for k in OUTCOMES) + " |")
    lines += [
        "",
        "Success rate ± binomial standard error (world threshold; \"px\": the same threshold in first-camera "
        "pixels at 64-px width, the paper's criterion); distances ± standard error of the mean; tracker error: "
        "median over tasks of the mean distance (px) from the row's designated-pixel estimate to the simulator's. "
        "Outcomes of the tasks (counts): untouched = the goal distance never changed by the suite's outcome "
        "tolerance; wrong way = it ended that much further than it started; short = the other failures."
        + (" Per family: successes/tasks (pixel-criterion successes; mean final distance)." if by_family else ""),
    ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ tasks
def family_of(suite: SuiteConfig, index: int) -> tuple[FamilyConfig, int]:
    """The family of global task ``index`` and the index within that family."""
    start = 0
    for fam in suite.families:
        if index < start + fam.num_tasks:
            return fam, index - start
        start += fam.num_tasks
    raise IndexError(f"task {index} is outside the suite's {start} tasks")


def num_tasks(suite: SuiteConfig) -> int:
    return sum(f.num_tasks for f in suite.families)


def _env_config(cfg: BenchmarkConfig, family: FamilyConfig):
    from dataclasses import fields

    from vf_lightning.envs.config import TabletopConfig

    settings = {**cfg.env, **family.env}
    known = {f.name for f in fields(TabletopConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(f"unknown env settings {unknown}; TabletopConfig fields are {sorted(known)}")
    if "cameras" in settings:
        settings["cameras"] = tuple(settings["cameras"])
    for key in ("workspace_low", "workspace_high"):
        if key in settings:
            settings[key] = tuple(settings[key])
    return TabletopConfig(**settings)


def observation_of(env, timestep, with_ground_truth: bool = True):
    """The controller's :class:`~vf_lightning.planning.trackers.Observation` of a dm_env time step
    (images ``[V, 3, H, W]`` in [0, 1], the state, and the env's ground truth for oracles)."""
    from vf_lightning.planning.trackers import Observation

    images = torch.as_tensor(np.asarray(timestep.observation["images"])).permute(0, 3, 1, 2).float() / 255.0
    state = torch.as_tensor(np.asarray(timestep.observation["state"]), dtype=torch.float32)
    gt = env.ground_truth() if with_ground_truth else None
    mats = gt.camera_matrices if gt is not None else env.camera_matrices()
    return Observation(images, state, gt, torch.as_tensor(np.asarray(mats), dtype=torch.float32))


def training_scene_warnings(
    checkpoint: str | os.PathLike, cfg: BenchmarkConfig, images_only: bool = False, view: int | None = None
) -> list[str]:
    """Where the suite's scenes differ from the scene a checkpoint's training data came from.

    Reads the ``data_env`` that :class:`~vf_lightning.data.datamodule.PlayDataModule` (play
    data) and :class:`~vf_lightning.data.relative.RelativeTasksDataModule` (rendered relative
    arrangements) save in each checkpoint (a model trained on several data sets: the closest of
    its ``data_envs``); checkpoints written before they did yield one "not recorded" line.
    ``images_only``: compare only the :data:`~vf_lightning.envs.config.IMAGE_FIELDS` (a model of
    still images, the goal classifier or the DSAE of a cost), and camera placements only of the
    cameras the model saw: the suite's camera ``view`` (the cost's camera index), which must be
    the recorded ``view``, or else the cameras both render.
    """
    from vf_lightning.envs.config import IMAGE_FIELDS, SCENE_FIELDS, scene_differences

    try:
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a plugin's checkpoint of another format: nothing to check
        return [f"cannot read the scene of {checkpoint} ({type(exc).__name__}: {exc}); cannot check it"]
    values = ckpt.values() if isinstance(ckpt, dict) else ()
    saved = next((v for v in values if isinstance(v, dict) and "data_env" in v), None)
    if saved is None:
        return [f"{checkpoint} does not record the scene its training data came from; cannot check it"]
    trained_envs = saved.get("data_envs") or [saved["data_env"]]
    out = []
    for family in cfg.suite.families:
        used = _env_config(cfg, family)
        lines = []
        for env in trained_envs:  # a model trained on several data sets: the closest of their scenes
            if not images_only:
                lines.append(scene_differences(env, used, SCENE_FIELDS))
                continue
            seen = [c for c in used.cameras if c in env.get("cameras", used.cameras)]
            judged: list[str] = []
            if view is not None and "view" in env:
                name = used.cameras[view] if 0 <= view < len(used.cameras) else None
                seen = [name] if name is not None else []
                if name != env["view"]:
                    judged = [f"camera: trained={env['view']!r} used={name!r} (view {view} of {list(used.cameras)})"]
            lines.append(judged + scene_differences(env, used, IMAGE_FIELDS, seen))
        diffs = min(lines, key=len)
        if diffs:
            out.append(f"family {family.name!r} plans in another scene than {checkpoint} was trained on: " + "; ".join(diffs))
    return out


# ------------------------------------------------------------------------------ rows
@dataclass
class _RowSetup:
    """What a row is built from, checked (:func:`_row_setup`): its planner settings and plugins,
    and the checkpoint files it loads (each of them exists)."""

    planner: PlannerConfig
    sampler: Any = None
    optimizer: Any = None
    cost: Any = None
    uses_pixels: bool = True
    checkpoint: str | list[str] | None = None  # the trained predictor(s) of a ``model: predictor`` row
    registration_checkpoint: str | None = None  # set where the row tracks with the registration network
    checkpoints: list[str] = field(default_factory=list)  # every checkpoint file the row's results depend on


def _build_plugin(group: str, spec: Any, where: str, what: str) -> Any:
    """``registry.build(group, spec)``; an error names the row and the setting.

    A ``TypeError`` (the class is not a plugin of the group, an argument of the wrong kind) and
    an ``ImportError`` of a ``class_path`` are configuration errors here, so they become a
    ``ValueError``; the registry's own errors keep their class.
    """
    from vf_lightning import registry

    kept = (ValueError, FileNotFoundError, registry.UnknownPluginError, registry.PluginLoadError)
    try:
        return registry.build(group, spec)
    except kept as exc:
        if type(exc) not in kept:
            raise  # a subclass with its own constructor: keep it as it is
        raise type(exc)(f"{where}: {what}: {exc}") from exc
    except (TypeError, ImportError) as exc:
        raise ValueError(f"{where}: {what} {spec!r}: {type(exc).__name__}: {exc}") from exc


def _cost_checkpoint(spec: Any) -> str | None:
    """The ``checkpoint`` argument of a cost plugin spec (classifier, DSAE latent), or ``None``."""
    if not isinstance(spec, dict):
        return None
    value = spec.get("checkpoint", (spec.get("init_args") or {}).get("checkpoint"))
    return str(value) if isinstance(value, str | os.PathLike) else None


def _row_setup(cfg: BenchmarkConfig, row: RowConfig) -> _RowSetup:
    """Check a row and build its plugins (cheap: no predictor or registration network is loaded).

    Raises:
        ValueError: an unknown planner override, a bad ``seed_offset``, a mode or tracker
            without what it needs, a plugin spec its plugin does not take; each names the row.
        FileNotFoundError: a checkpoint file of the row does not exist.
        UnknownPluginError, PluginLoadError: a plugin name that is not installed or does not
            import (:mod:`vf_lightning.registry`).
    """
    where = f"row {row.name!r}"
    planner = copy.deepcopy(cfg.planner)
    for key, value in row.planner.items():
        if not hasattr(planner, key):
            raise ValueError(f"{where}: unknown planner override {key!r}; PlannerConfig fields are {sorted(asdict(planner))}")
        setattr(planner, key, value)
    if isinstance(planner.seed_offset, bool) or not isinstance(planner.seed_offset, int):
        raise ValueError(f"{where}: planner.seed_offset must be a whole number, got {planner.seed_offset!r}")
    setup = _RowSetup(planner, _build_plugin("samplers", planner.sampler, where, "planner.sampler") if planner.sampler else None)
    if row.mode == "random" and setup.sampler is None:
        raise ValueError(f"{where} (mode random) needs planner.sampler")
    if planner.reflex and not hasattr(setup.sampler, "apply_reflex"):
        raise ValueError(
            f"{where}: planner.reflex needs a sampler with a grasp reflex (grasp_reflex, cloth); "
            f"got {planner.sampler!r}"
        )
    _check_tracker_options(row, where)
    if row.mode != "mpc":
        return setup
    setup.optimizer = _build_plugin("optimizers", {**planner.optimizer, **row.optimizer}, where, "optimizer")
    sampler_repeat, optimizer_repeat = getattr(setup.sampler, "action_repeat", None), getattr(setup.optimizer, "action_repeat", None)
    if sampler_repeat is not None and optimizer_repeat is not None and int(sampler_repeat) != int(optimizer_repeat):
        # the first iteration keeps one action of each of the sampler's blocks per decision
        raise ValueError(
            f"{where}: planner.sampler.action_repeat={sampler_repeat} differs from the optimizer's "
            f"action_repeat={optimizer_repeat}; the first iteration takes one sampled action per decision, "
            f"so they must be equal"
        )
    setup.cost = _build_plugin("costs", row.cost, where, "cost")
    setup.uses_pixels = _uses_designated_pixels(setup.cost)
    if row.model == "predictor":
        checkpoint = row.checkpoint or cfg.predictor.checkpoint
        if checkpoint is None:
            raise ValueError(f"{where} plans with a trained predictor but no checkpoint is configured (predictor.checkpoint or rows[].checkpoint)")
        setup.checkpoints += _predictor_paths(cfg.predictor, checkpoint, where)
        setup.checkpoint = checkpoint
    elif row.tracker == "predictor" and setup.uses_pixels:
        raise ValueError(f"{where}: the 'predictor' tracker needs model: predictor")
    if row.tracker == "registration" and setup.uses_pixels:
        rc = cfg.registration
        if rc.checkpoint is None:
            raise ValueError(f"{where} uses the registration tracker but registration.checkpoint is not set")
        if not Path(rc.checkpoint).is_file():
            raise FileNotFoundError(f"{where}: registration.checkpoint {str(rc.checkpoint)!r} not found")
        from vf_lightning.planning.trackers import SEARCH_CENTRES

        if rc.search_centre not in SEARCH_CENTRES:
            raise ValueError(f"{where}: registration.search_centre must be one of {SEARCH_CENTRES}, got {rc.search_centre!r}")
        setup.registration_checkpoint = str(rc.checkpoint)
        setup.checkpoints.append(setup.registration_checkpoint)
    cost_checkpoint = _cost_checkpoint(row.cost)
    if cost_checkpoint is not None and Path(cost_checkpoint).is_file():
        setup.checkpoints.append(cost_checkpoint)
    return setup


def _check_tracker_options(row: RowConfig, where: str) -> None:
    """``rows[].tracker_options`` are keyword arguments of the row's tracker (or, for the
    scripted row, of the calibrated-camera baseline): a misspelt one fails before any task
    instead of as a ``TypeError`` at the row's first task."""
    import dataclasses

    from vf_lightning.planning import trackers

    if not row.tracker_options:
        return
    if row.mode == "scripted":
        from vf_lightning.envs.scripted import CalibratedCameraBaseline

        allowed = {"orientation"} | {f.name for f in dataclasses.fields(CalibratedCameraBaseline)} - {"config"}
        what = "the calibrated-camera baseline"
    elif row.mode == "random":
        raise ValueError(f"{where} (mode random) has no tracker; got tracker_options {sorted(row.tracker_options)}")
    else:
        if row.tracker not in trackers.TRACKERS:
            return  # an unknown tracker name is refused where the tracker is built
        allowed = trackers.tracker_option_names(row.tracker)
        what = f"the {row.tracker!r} tracker"
    unknown = sorted(set(row.tracker_options) - allowed)
    if unknown:
        raise ValueError(f"{where}: tracker_options {unknown} are not options of {what}; expected some of {sorted(allowed)}")


def check_config(cfg: BenchmarkConfig, only: Sequence[str] | None = None) -> dict[str, _RowSetup]:
    """Check everything of a run that is cheap to check, before any task runs.

    The suite (:func:`validate_suite`), each family's name, options and env settings, and each
    selected row (:func:`_row_setup`: planner overrides, plugin names and arguments, checkpoint
    files), so a bad row fails at once instead of when its first task starts. Returns each
    selected row's setup by name (the plugins built; the networks are loaded later, by the row).
    """
    validate_suite(cfg.suite)
    _check_families(cfg)
    if not _whole(cfg.gif_fps) or cfg.gif_fps < 1:
        raise ValueError(f"gif_fps must be a whole number of frames per second >= 1, got {cfg.gif_fps!r}")
    return {row.name: _row_setup(cfg, row) for row in _selected_rows(cfg, only)}


class _RowRunner:
    """Builds what a row needs once (models), then runs it task by task."""

    def __init__(self, cfg: BenchmarkConfig, row: RowConfig, setup: _RowSetup) -> None:
        self.cfg, self.row = cfg, row
        self.planner, self.sampler = setup.planner, setup.sampler
        self.optimizer, self.cost, self.uses_pixels = setup.optimizer, setup.cost, setup.uses_pixels
        # what this runner's results were made with (recorded in each task result)
        self.checkpoints = {path: checkpoint_identity(path) for path in setup.checkpoints}
        self.predictor = None
        self.registration = None
        if setup.checkpoint is not None:
            checkpoint = setup.checkpoint
            self.predictor = video_predictor(cfg.predictor, checkpoint, f"row {row.name!r}")
            paths = _checkpoint_paths(checkpoint)
            if len(paths) > 1:
                print(f"[evaluate] row {row.name}: plans with the ensemble of {len(paths)} predictors {paths}", flush=True)
            for path in paths:
                for line in training_scene_warnings(path, cfg):
                    print(f"[evaluate] warning: row {row.name}: {line}", flush=True)
        if setup.registration_checkpoint is not None:
            self.registration = registration_model(cfg)
            for line in training_scene_warnings(setup.registration_checkpoint, cfg):
                print(f"[evaluate] warning: row {row.name}: {line}", flush=True)
        cost_checkpoint = _cost_checkpoint(row.cost)
        if cost_checkpoint is not None and cost_checkpoint in setup.checkpoints:  # a goal classifier or DSAE: still images
            view = getattr(self.cost, "view", None)
            for line in training_scene_warnings(cost_checkpoint, cfg, images_only=True, view=view if isinstance(view, int) else None):
                print(f"[evaluate] warning: row {row.name}: cost: {line}", flush=True)

    def run(self, index: int, record_gif: bool) -> tuple[dict[str, Any], dict[str, Any] | None]:

        cfg, row = self.cfg, self.row
        family, _ = family_of(cfg.suite, index)
        seed = cfg.suite.seed + index
        env_config = _env_config(cfg, family)
        env, task = build_task(cfg, index)
        identity = task.identity()
        timestep = task.timestep
        initial = task.evaluate(env)
        executed = _record_actions(env)
        start = time.perf_counter()
        record: dict[str, Any] = {"real": [], "predicted": [], "distributions": []}
        planning_seconds, replans, diag = 0.0, 0, {"spreads": [], "motions": [], "trace": [], "held_steps": 0, "cpu_seconds": 0.0}
        if row.mode == "random":
            run_random_actions(env, timestep, self.sampler, cfg.suite.max_steps, seed)
        elif row.mode == "scripted":
            run_calibrated_camera(env, task, cfg.suite.max_steps, **row.tracker_options)
        else:
            planning_seconds, replans, diag = self._run_mpc(env, task, timestep, seed, env_config, record if record_gif else None)
        final = task.evaluate(env)
        env.close()
        result = {
            "row": row.name,
            "task_index": index,
            "family": family.name,
            "seed": seed,
            "task_identity": identity,
            "success": bool(final["success"]),
            "success_pixels": bool(final.get("success_pixels", final["success"])),
            "initial_success": bool(initial["success"]),
            **_arrangement_summary(task, initial, final),
            "initial_distance": float(initial["distance"]),
            "final_distance": float(final["distance"]),
            "improvement": float(initial["distance"] - final["distance"]),
            "initial_pixel_distance": float(initial.get("pixel_distance", float("nan"))),
            "final_pixel_distance": float(final.get("pixel_distance", float("nan"))),
            "pixel_improvement": float(initial.get("pixel_distance", float("nan")) - final.get("pixel_distance", float("nan"))),
            **_split_improvements(task, initial, final),
            "steps": cfg.suite.max_steps,
            "num_replans": replans,
            "held_steps": diag["held_steps"],
            "planning_seconds": planning_seconds,
            "planning_cpu_seconds": diag["cpu_seconds"],
            **_cost_spread_summary(diag["spreads"]),
            **_motion_summary(diag["motions"]),
            **_tracker_summary(diag["trace"]),
            "trace": diag["trace"],
            "actions": executed,
            "wall_seconds": time.perf_counter() - start,
        }
        return result, (record if record_gif and record["real"] else None)

    def _run_mpc(self, env, task, timestep, seed, env_config, record):
        from vf_lightning.envs.tabletop import TabletopEnv
        from vf_lightning.planning.mpc import VisualMPC
        from vf_lightning.planning.predictor import SimulatorPredictor
        from vf_lightning.planning.trackers import GroundTruthTracker, build_tracker

        row, planner = self.row, self.planner
        predictor = self.predictor
        sim_env = None
        if row.model == "simulator":
            sim_env = TabletopEnv(env_config, seed=seed)
            sim_env.reset(seed=seed)
            # image-only goal costs (classifier, DSAE, image MSE) score rendered futures
            predictor = SimulatorPredictor(sim_env, pixel_sigma=planner.pixel_sigma, render_images=not self.uses_pixels)
        uses_pixels = self.uses_pixels
        tracker = build_tracker(row.tracker, predictor, self.registration, list(task.designated_objects), **tracker_options(self.cfg, row)) if uses_pixels else None
        mpc = VisualMPC(
            predictor,
            self.cost,
            self.optimizer,
            tracker,
            action_dim=int(env.action_spec().shape[0]),
            horizon=planner.horizon,
            replan_every=planner.replan_every,
            warm_start=planner.warm_start,
            sampler=self.sampler,
            pixel_sigma=planner.pixel_sigma,
            record_predictions=record is not None,
            action_filter=self.sampler.apply_reflex if planner.reflex else None,
            hold_within_px=planner.hold_within_px,
            rest_action=planner.rest_action,
            hold_release_ratio=planner.hold_release_ratio,
        )
        obs = observation_of(env, timestep)
        goal_images = goal_images_of(task)
        mpc.reset(
            obs,
            torch.as_tensor(task.designated_pixels, dtype=torch.float32) if uses_pixels else None,
            torch.as_tensor(task.goal_pixels, dtype=torch.float32) if uses_pixels else None,
            goal_images,
            list(task.designated_objects),
            seed=seed + planner.seed_offset,
            goal_examples=goal_examples_of(task, goal_images),
        )
        planning_seconds, cpu_seconds, replans, held = 0.0, 0.0, 0, 0
        spreads: list[tuple[float, float]] = []  # (best, median) cost of each replan's first iteration
        motions: list[float] = []  # largest predicted designated-pixel motion of each first iteration (px)
        trace: list[dict[str, float]] = []  # one entry per replan (see _trace_entry)
        oracle = None
        if uses_pixels and obs.ground_truth is not None:  # the true pixels, to score the row's tracker
            oracle = GroundTruthTracker(list(task.designated_objects))
            oracle.reset(obs, torch.as_tensor(task.designated_pixels, dtype=torch.float32), None)
        predicted = None
        offset = 0
        for step in range(self.cfg.suite.max_steps):
            action, info = mpc.act(obs, env.get_sim_state() if sim_env is not None else None)
            held += int(info.held)
            if info.replanned:
                planning_seconds += info.planning_seconds
                cpu_seconds += info.planning_cpu_seconds
                replans += 1
                if info.max_pixel_motion:
                    motions.append(float(info.max_pixel_motion[0]))
                first = info.history[0] if info.history else {}
                if "median_cost" in first and "best_cost" in first:
                    spreads.append((float(first["best_cost"]), float(first["median_cost"])))
                trace.append(_trace_entry(step, task.evaluate(env), info, first, oracle.update(obs, None, None).pixels if oracle and step else None))
                if info.predicted is not None:
                    predicted, offset = info.predicted, 0
            timestep = env.step(action)
            obs = observation_of(env, timestep)
            if record is not None:
                record["real"].append(obs.images)
                if predicted is not None and predicted.images is not None:
                    k = min(offset, predicted.images.shape[1] - 1)
                    record["predicted"].append(predicted.images[0, k])
                    pd = predicted.pixel_distributions
                    record["distributions"].append(pd[0, k] if pd is not None else None)
                offset += 1
        if sim_env is not None:
            sim_env.close()
        return planning_seconds, replans, {"spreads": spreads, "motions": motions, "trace": trace, "held_steps": held,
                                           "cpu_seconds": cpu_seconds}


def _checkpoint_paths(checkpoint: str | os.PathLike | Sequence[str]) -> list[str]:
    """A ``checkpoint`` setting as a list of paths: one path, or an ensemble's list."""
    return [str(checkpoint)] if isinstance(checkpoint, str | os.PathLike) else [str(p) for p in checkpoint]


def _predictor_paths(mc: ModelConfig, checkpoint: str | Sequence[str], where: str) -> list[str]:
    """The paths of a ``checkpoint`` setting, checked: one path, or two or more distinct paths
    of an ensemble (without ``adaptation``), each an existing file."""
    paths = _checkpoint_paths(checkpoint)
    if not paths or (len(paths) == 1 and not isinstance(checkpoint, str | os.PathLike)):
        raise ValueError(f"{where}: an ensemble checkpoint list needs at least 2 paths; got {list(paths)!r} (give one path as a string)")
    repeated = sorted({p for p in paths if paths.count(p) > 1})
    if repeated:
        raise ValueError(f"{where}: the ensemble lists {repeated} more than once; each member must be another checkpoint")
    if len(paths) > 1 and mc.adaptation is not None:
        raise ValueError(f"{where}: predictor.adaptation adapts one checkpoint; got an ensemble of {len(paths)} (set adaptation: null)")
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"{where}: checkpoint file(s) {missing} not found")
    return paths


_IDENTITIES: dict[tuple[str, int, int, int], str] = {}  # (path, inode, size, mtime) -> sha256, per process


def checkpoint_identity(path: str | os.PathLike) -> str:
    """The SHA-256 of a checkpoint file's bytes (:func:`vf_lightning.checkpoints.sha256`).

    Each task result records it for every checkpoint its row loads (``checkpoints``: path ->
    hash), so a resume or a merge after the file was overwritten (``last.ckpt`` after more
    training) does not put two models in one table. Hashed once per process while the file's
    inode, size and modification time stay the same.
    """
    from vf_lightning.checkpoints import sha256

    st = os.stat(path)
    key = (os.path.abspath(path), st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _IDENTITIES:
        _IDENTITIES[key] = sha256(path)
    return _IDENTITIES[key]


def video_predictor(mc: ModelConfig, checkpoint: str | Sequence[str], where: str = "predictor.checkpoint"):
    """The planner's model from ``checkpoint``: one path, or a list of two or more distinct
    paths for an :class:`~vf_lightning.planning.predictor.EnsemblePredictor` of them, each
    loaded with ``mc``'s class path, device, chunk size, precision and convolution backend."""
    from vf_lightning.planning.predictor import EnsemblePredictor, VideoPredictor

    paths = _predictor_paths(mc, checkpoint, where)
    members = [
        VideoPredictor.from_checkpoint(p, mc.class_path, mc.device, mc.chunk_size, return_images=True,
                                       precision=mc.precision, conv_backend=mc.conv_backend)
        for p in paths
    ]
    if len(members) > 1:
        return EnsemblePredictor(members)
    from vf_lightning.planning.adaptation import build_adaptive

    return build_adaptive(members[0], mc.adaptation, "predictor.adaptation")


def registration_model(cfg: BenchmarkConfig, checkpoint: str | os.PathLike | None = None):
    """The registration network of ``cfg.registration`` (its window, error window and device),
    from ``checkpoint`` or else ``registration.checkpoint``."""
    from vf_lightning.planning.predictor import RegistrationModel

    rc = cfg.registration
    return RegistrationModel.from_checkpoint(checkpoint or rc.checkpoint, rc.class_path, rc.window, rc.error_window, rc.device)


def write_replay(path: str | os.PathLike, argv: Sequence[str], summary: Any, tasks: list[dict[str, Any]], **extra: Any) -> None:
    """A replay script's JSON: its command line, any ``extra`` fields, summary and per-task records."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({"argv": list(argv), **extra, "summary": summary, "tasks": tasks}, indent=1) + "\n")


def recorded_episodes(cfg: BenchmarkConfig, spec: str, tasks: str | None = None) -> dict[int, dict[str, Any]]:
    """A finished row's task results (``spec`` = ``DIR:ROW``, an ``evaluate`` output folder, or
    ``FILE.json:LABEL``, a row archive of ``benchmarks/archive_rows.py``) with their recorded
    actions, by task index, for replaying (``tasks``: a subset such as ``"0:25"``)."""
    from vf_lightning.evaluation import paired

    results = paired.load_spec(spec, "--row")
    if tasks is not None:
        keep = set(parse_task_range(tasks, num_tasks(cfg.suite)))
        results = {i: r for i, r in results.items() if i in keep}
    if not results:
        raise ValueError(f"--row {spec!r}: no finished tasks to replay")
    missing = [i for i, r in results.items() if "actions" not in r]
    if missing:
        raise ValueError(f"--row {spec!r}: tasks {missing} have no recorded actions (run before session 25)")
    return results


#: upper edges (degrees) of the bins in which the replay scripts split errors by an object's rotation
ROTATION_BINS: tuple[float, ...] = (5.0, 15.0, 30.0, 180.0)


def rotation_since(yaws: Sequence[float], objects: Sequence[int], yaws0: Sequence[float]) -> float:
    """The largest rotation about the vertical (degrees, 0-180) of the ``objects`` between the
    yaws ``yaws0`` (rad, one per object, e.g. at the start) and ``yaws`` (rad, all objects, a
    :class:`~vf_lightning.envs.tabletop.GroundTruth`'s ``object_yaws``)."""
    d = np.asarray(yaws, dtype=np.float64)[list(objects)] - np.asarray(yaws0, dtype=np.float64)
    return float(np.degrees(np.abs(np.arctan2(np.sin(d), np.cos(d)))).max())


def signed_rotation_since(yaws: Sequence[float], objects: Sequence[int], yaws0: Sequence[float]) -> float:
    """The first of ``objects``' yaw change since ``yaws0`` (degrees, -180..180, counter-clockwise
    seen from above positive: the sign of ``RegistrationTracker``'s ``yaw_hypotheses``);
    arguments as in :func:`rotation_since`."""
    d = float(np.asarray(yaws, dtype=np.float64)[objects[0]] - np.asarray(yaws0, dtype=np.float64)[0])
    return float(np.degrees(np.arctan2(np.sin(d), np.cos(d))))


#: the bins' labels, in order (``"0-5"``, ``"5-15"``, ...)
ROTATION_BIN_LABELS: tuple[str, ...] = tuple(f"{low:g}-{high:g}" for low, high in zip((0.0, *ROTATION_BINS[:-1]), ROTATION_BINS))


def rotation_bin(degrees: float) -> str:
    """The :data:`ROTATION_BIN_LABELS` entry of a rotation in degrees (0-180; 180 is in the last bin)."""
    index = next((k for k, high in enumerate(ROTATION_BINS) if degrees < high), len(ROTATION_BINS) - 1)
    return ROTATION_BIN_LABELS[index]


def replay_start(cfg: BenchmarkConfig, result: dict[str, Any]):
    """The environment, task and first observation of a recorded task result, rebuilt from its
    seed as ``evaluate`` built them (``(env, task, observation)``; close the env when done)."""
    index = int(result["task_index"])
    if int(result["seed"]) != cfg.suite.seed + index:
        raise ValueError(f"task {index}: the result's seed {result['seed']} is not the suite's {cfg.suite.seed + index} (another config?)")
    env, task = build_task(cfg, index)
    return env, task, observation_of(env, task.timestep)


def build_task(cfg: BenchmarkConfig, index: int):
    """``(env, task)``: task ``index`` of the suite built as ``evaluate`` builds it (its family's
    env, reset to the task's seed); close the env when done."""
    from vf_lightning.envs import tasks as env_tasks
    from vf_lightning.envs.tabletop import TabletopEnv

    family, _ = family_of(cfg.suite, index)
    seed = cfg.suite.seed + index
    env = TabletopEnv(_env_config(cfg, family), seed=seed)
    return env, env_tasks.make_task(family.name, env, seed, **family.options)


def task_identity(cfg: BenchmarkConfig, index: int) -> str:
    """:meth:`~vf_lightning.envs.tasks.TaskSpec.identity` of task ``index`` as built now."""
    env, task = build_task(cfg, index)
    try:
        return task.identity()
    finally:
        env.close()


def tracker_options(cfg: BenchmarkConfig, row: RowConfig) -> dict[str, Any]:
    """The keyword arguments of the row's tracker: ``registration.use_start``/``use_goal``/
    ``search_centre``/``centre_step``/``yaw_hypotheses``/``yaw_prior_px``/``yaw_window_deg`` for the registration
    tracker, then the row's ``tracker_options``."""
    reg = cfg.registration
    base = (
        {"use_start": reg.use_start, "use_goal": reg.use_goal, "search_centre": reg.search_centre, "centre_step": reg.centre_step,
         "yaw_hypotheses": reg.yaw_hypotheses, "yaw_prior_px": reg.yaw_prior_px, "yaw_window_deg": reg.yaw_window_deg}
        if row.tracker == "registration"
        else {}
    )
    return {**base, **row.tracker_options}


def _record_actions(env: Any) -> list[list[float]]:
    """From now on, every action ``env`` executes is appended to the returned list.

    The task result's ``actions`` (``[max_steps, A]``, what the simulator was given): an
    episode replays from its seed, e.g. the oracle's path in ``benchmarks/bench_cost_ranking.py
    --replay DIR:ROW``. The values are stored unrounded (a float32 action is exact as a JSON
    float), so the replay is bit-identical; rows run before session 26 stored 6 decimals,
    and contacts amplify that rounding to millimetres over an episode.
    """
    executed: list[list[float]] = []
    step = env.step

    def logged_step(action):
        executed.append([float(a) for a in np.asarray(action, dtype=np.float64).reshape(-1)])
        return step(action)

    env.step = logged_step
    return executed


def _trace_entry(step: int, scores: dict[str, Any], info: Any, first: dict[str, float], true_pixels: torch.Tensor | None) -> dict[str, float]:
    """One replan of a task's ``trace``: ``step``; ``distance`` (m, designated points to goal,
    before the step's action); ``best_cost`` of the plan and ``median_cost`` of the first
    iteration; ``max_pixel_motion`` (px, first iteration); ``tracker_error`` (px, mean over
    views and points of the row's tracker against the simulator's pixel, 0 at step 0 where
    both are the task's pixel; NaN where the row has no ground truth to compare with); and for
    a cost that reports its terms, over the first iteration's samples, ``std_<term>`` (each
    term's standard deviation) and ``rho_<term>`` (its rank correlation with the total cost):
    ``std_base``, ``rho_base``, ``std_pull``, ... (:func:`~vf_lightning.planning.predictor.term_statistics`)."""
    error = float("nan")
    if step == 0:
        error = 0.0
    elif true_pixels is not None and info.estimate is not None:
        error = tracker_error(info.estimate.pixels, true_pixels)
    return {
        "step": float(step),
        "distance": float(scores["distance"]),
        "best_cost": float(info.best_cost),
        "median_cost": float(first.get("median_cost", float("nan"))),
        "max_pixel_motion": float(info.max_pixel_motion[0]) if info.max_pixel_motion else float("nan"),
        "tracker_error": error,
        **{k: float(v) for k, v in (info.cost_terms[0] if info.cost_terms else {}).items()},
        **{f"adapt_{k}": float(v) for k, v in info.adaptation.items()},
    }


def tracker_error(estimated_pixels: torch.Tensor, true_pixels: torch.Tensor) -> float:
    """Mean px distance of a tracker's ``[V, R * P, 2]`` estimates from the simulator's ``[V, P, 2]``
    pixels (a task's ``trace`` ``tracker_error``): each of the ``R`` sources (source-major: entry
    ``s * P + p`` is source ``s``'s estimate of pixel ``p``) against its own pixel's true position,
    unweighted, averaged over views, sources and pixels (``benchmarks/replay_trackers.py``'s ``mean``)."""
    v, p, _ = true_pixels.shape
    estimated = estimated_pixels.float()
    if estimated.shape[0] != v or estimated.shape[1] % p:
        raise ValueError(f"estimated pixels {tuple(estimated.shape)} do not match the true pixels {tuple(true_pixels.shape)} ([V, R * P, 2] against [V, P, 2])")
    return float((estimated.reshape(v, -1, p, 2) - true_pixels.float().unsqueeze(1)).norm(dim=-1).mean())


def _tracker_summary(trace: list[dict[str, float]]) -> dict[str, float]:
    """``tracker_error``: mean over a task's replans after the first of the tracker's pixel
    error (px) against the simulator; ``tracker_error_max``: the largest. NaN without them."""
    errors = [e["tracker_error"] for e in trace[1:] if math.isfinite(e["tracker_error"])]
    if not errors:
        return {"tracker_error": float("nan"), "tracker_error_max": float("nan")}
    return {"tracker_error": float(np.mean(errors)), "tracker_error_max": float(np.max(errors))}


def _motion_summary(motions: list[float]) -> dict[str, float]:
    """``predicted_pixel_motion``: median over replans of the largest predicted displacement
    (px) of a designated pixel among the first CEM iteration's samples; ``..._max``: its
    maximum over replans. Near 0: no sample was predicted to move the designated object (no
    predicted contact), so the costs cannot rank the samples. NaN without designated pixels."""
    if not motions:
        return {"predicted_pixel_motion": float("nan"), "predicted_pixel_motion_max": float("nan")}
    return {"predicted_pixel_motion": float(np.median(motions)), "predicted_pixel_motion_max": float(np.max(motions))}


def _cost_spread_summary(spreads: list[tuple[float, float]]) -> dict[str, float]:
    """How much the objective told the samples apart at each replan's first CEM iteration.

    ``cost_spread``: median over replans of (median sample cost - best sample cost), in the
    cost's units; ``cost_spread_relative``: the same divided by the median cost. 0 means the
    best sample was no better than the median one: either the costs were flat (the model
    predicted the same outcome for every sample, e.g. no contact within the horizon) or most
    samples already did as well as possible (a finished task: with the simulator as the model
    it is exactly 0 once the block sits at its goal). Read it beside the improvement, and
    compare rows on the same tasks. NaN without replans (random/scripted rows).
    """
    gaps = [m - b for b, m in spreads if np.isfinite(b) and np.isfinite(m)]
    rel = [(m - b) / abs(m) for b, m in spreads if np.isfinite(b) and np.isfinite(m) and m != 0]
    return {
        "cost_spread": float(np.median(gaps)) if gaps else float("nan"),
        "cost_spread_relative": float(np.median(rel)) if rel else float("nan"),
    }


def _arrangement_summary(task, initial: dict[str, Any], final: dict[str, Any]) -> dict[str, Any]:
    """``relative`` tasks: the asked compass direction and, at the start and the end, the
    direction the pair is in and its distance (m); nothing for other families."""
    if task.family != "relative":
        return {}
    return {
        "direction": int(task.direction),
        "initial_direction_reached": int(initial["direction_reached"]),
        "final_direction_reached": int(final["direction_reached"]),
        "initial_pair_distance": float(initial["pair_distance"]),
        "final_pair_distance": float(final["pair_distance"]),
    }


def _split_improvements(task: Any, initial: dict[str, Any], final: dict[str, Any]) -> dict[str, float]:
    """Paper Table 1: improvement of the moved and of the stationary designated points (m, px@64)."""
    moving = np.asarray(getattr(task, "moving", []), dtype=bool)
    if moving.size == 0 or moving.all() or "distances" not in initial:
        return {}
    gain = np.asarray(initial["distances"]) - np.asarray(final["distances"])
    pix = np.asarray(initial["pixel_distances"])[0] - np.asarray(final["pixel_distances"])[0]
    return {
        "moved_improvement": float(gain[moving].mean()),
        "stationary_improvement": float(gain[~moving].mean()),
        "moved_pixel_improvement": float(pix[moving].mean()),
        "stationary_pixel_improvement": float(pix[~moving].mean()),
    }


def _write_gif(path: Path, record: dict[str, Any], fps: int) -> None:
    from vf_lightning.logging.video import _write_gif as write_gif
    from vf_lightning.logging.video import prediction_grid

    real = torch.stack(record["real"]).unsqueeze(0)
    if record["predicted"] and len(record["predicted"]) == len(record["real"]):
        predicted = torch.stack(record["predicted"]).unsqueeze(0)
        dists = record["distributions"]
        distributions = torch.stack(dists).unsqueeze(0) if all(d is not None for d in dists) else None
    else:  # the oracle predicts no images: show the real frames twice
        predicted, distributions = real, None
    path.parent.mkdir(parents=True, exist_ok=True)
    write_gif(path, prediction_grid(real, predicted, distributions), fps=fps)


# ------------------------------------------------------------------------------ run / merge
def _task_path(output_dir: Path, row: str, index: int) -> Path:
    return output_dir / "tasks" / row / f"{index:04d}.json"


def _load_done(path: Path, fingerprint: str) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # a torn write from a killed run: redo it
    if data.get("fingerprint") != fingerprint:
        raise RuntimeError(
            f"{path} was written by a different configuration (fingerprint {data.get('fingerprint')} != "
            f"{fingerprint}); use another output_dir, or delete {path.parent} to rerun that row"
        )
    return data


def _check_identity(path: Path, recorded: dict[str, str], reference: dict[str, tuple[str, str]]) -> None:
    """Raise when a task result was made with another version of a checkpoint than ``reference``
    (checkpoint path -> (sha256, where that hash comes from)) names."""
    for ckpt, sha in recorded.items():
        if ckpt in reference and reference[ckpt][0] != sha:
            expected, source = reference[ckpt]
            raise RuntimeError(
                f"{path} was made with checkpoint {ckpt!r} of sha256 {sha}, but {source} has sha256 {expected}: "
                "the file was overwritten (more training?), and one table would mix two models; restore that "
                f"checkpoint, use another output_dir, or delete {path.parent} to rerun that row"
            )


def _warn_unrecorded(row: str, count: int, checkpoints: Sequence[str] | None) -> None:
    if count:
        which = f" {list(checkpoints)}" if checkpoints else ""
        print(
            f"[evaluate] warning: row {row}: {count} finished task(s) do not record which checkpoint{which} they were made "
            "with (written before evaluate recorded it); they are taken as made with the checkpoint as it is now",
            flush=True,
        )


def _may_use_checkpoints(cfg: BenchmarkConfig, row: RowConfig) -> bool:
    """Whether a row's results can depend on a checkpoint file (from its config alone)."""
    return row.mode == "mpc" and (
        row.model == "predictor" or row.tracker == "registration" or _cost_checkpoint(row.cost) is not None
    )


def _loggers(cfg: BenchmarkConfig) -> list[Any]:
    out = []
    for spec in cfg.loggers:
        if "class_path" not in spec:
            raise ValueError(f"loggers entries need class_path (e.g. lightning.pytorch.loggers.TensorBoardLogger); got {spec}")
        from vf_lightning.registry import import_class_path

        out.append(import_class_path(spec["class_path"])(**dict(spec.get("init_args") or {})))
    return out


def _selected_rows(cfg: BenchmarkConfig, only: Sequence[str] | None) -> list[RowConfig]:
    if not cfg.rows:
        raise ValueError("the config has no rows to evaluate")
    names = [r.name for r in cfg.rows]
    if len(set(names)) != len(names):
        raise ValueError(f"row names must be unique; got {names}")
    if not only:
        return list(cfg.rows)
    unknown = sorted(set(only) - set(names))
    if unknown:
        raise ValueError(f"--only {unknown}: no such rows; the config has {names}")
    return [r for r in cfg.rows if r.name in only]


def _todo(
    cfg: BenchmarkConfig,
    setups: dict[str, _RowSetup],
    tasks: str | None,
    shard_index: int,
    num_shards: int,
    only: Sequence[str] | None,
    report: bool = True,
) -> tuple[list[RowConfig], dict[str, list[int]]]:
    """The selected rows and, per row, the selected tasks without a finished result.

    Checks the finished results' fingerprints (a file of another configuration is an error)
    and the checkpoints they were made with (``setups``, :func:`check_config`: a result made
    with another version of a checkpoint file is an error; one that does not record it is
    accepted with a warning).
    """
    rows = _selected_rows(cfg, only)
    indices = shard(parse_task_range(tasks, num_tasks(cfg.suite)), shard_index, num_shards)
    output_dir = Path(cfg.output_dir)
    out = {}
    built: dict[int, str] = {}  # task identities as built now, shared by the rows
    for row in rows:
        paths = setups[row.name].checkpoints
        reference = {p: (checkpoint_identity(p), f"the file {p} now") for p in paths}
        todo, unrecorded, no_identity = [], 0, 0
        for i in indices:
            path = _task_path(output_dir, row.name, i)
            data = _load_done(path, _fingerprint(cfg, row, i))
            if data is None:
                todo.append(i)
                continue
            if "checkpoints" in data:
                _check_identity(path, data["checkpoints"], reference)
            else:
                unrecorded += bool(paths)
            if not report:  # a --jobs worker: the process that started it has checked
                continue
            if "task_identity" not in data:
                no_identity += 1
                continue
            if i not in built:
                built[i] = task_identity(cfg, i)
            if data["task_identity"] != built[i]:
                raise ValueError(
                    f"{path} was made on another task {i}: its task identity is {data['task_identity']}, the task "
                    f"built now is {built[i]} (the code or settings that build the suite's scenes changed since); "
                    "use another output_dir, or delete the row's results to redo them"
                )
        if report:
            _warn_unrecorded(row.name, unrecorded, paths)
            if no_identity:
                print(
                    f"[evaluate] warning: row {row.name}: {no_identity} finished task(s) do not record their task identity "
                    "(made before it was recorded), so they cannot be checked against the tasks as built now",
                    flush=True,
                )
            print(f"[evaluate] row {row.name}: {len(indices) - len(todo)} of {len(indices)} tasks already done, {len(todo)} to run", flush=True)
        out[row.name] = todo
    return rows, out


def _log_finished_before(
    loggers: Sequence[Any], cfg: BenchmarkConfig, rows: Sequence[RowConfig], todo: dict[str, list[int]], tasks: str | None, shard_index: int, num_shards: int
) -> None:
    """Log the selected tasks that an earlier run finished (a resume), so that each run's
    loggers show every task of its selection, not only the ones it ran itself."""
    if not loggers:
        return
    indices = shard(parse_task_range(tasks, num_tasks(cfg.suite)), shard_index, num_shards)
    output_dir = Path(cfg.output_dir)
    for row in rows:
        pending = set(todo[row.name])
        for i in indices:
            if i in pending:
                continue
            result = json.loads(_task_path(output_dir, row.name, i).read_text())
            gif = _gif_path(output_dir, row.name, i)
            _log_task(loggers, row.name, i, result, gif if _records_gif(cfg, row, i) and gif.is_file() else None, cfg.gif_fps)


def _gif_path(output_dir: Path, row: str, index: int) -> Path:
    return output_dir / "gifs" / f"{row}_{index:04d}.gif"


def _records_gif(cfg: BenchmarkConfig, row: RowConfig, index: int) -> bool:
    """The first ``num_gifs`` tasks of every family (a multitask suite shows each skill)."""
    return row.mode == "mpc" and family_of(cfg.suite, index)[1] < cfg.num_gifs


#: a task result's scalars sent to the loggers (``<row>/<key>`` at step = task index), where present and finite
LOGGED_TASK_KEYS = (
    "success", "final_distance", "improvement", "success_pixels", "final_pixel_distance", "num_replans",
    "planning_seconds", "planning_cpu_seconds", "cost_spread", "cost_spread_relative", "predicted_pixel_motion", "predicted_pixel_motion_max",
    "tracker_error", "tracker_error_max",
)


def _finite_scalars(values: dict[str, Any], keys: Sequence[str] | None = None) -> dict[str, float]:
    out = {}
    for k in values if keys is None else keys:
        v = values.get(k)
        if isinstance(v, (bool, int, float)) and math.isfinite(float(v)):
            out[k] = float(v)
    return out


def _log_task(loggers: Sequence[Any], row: str, index: int, result: dict[str, Any], gif: Path | None, fps: int) -> None:
    """A finished task's metrics (:data:`LOGGED_TASK_KEYS`: outcome, planning time, the cost's
    spread, the predicted motion and the tracker's error), and its real-vs-predicted rollout
    (``<row>/rollout``), at step = task index."""
    metrics = {f"{row}/{k}": v for k, v in _finite_scalars(result, LOGGED_TASK_KEYS).items()}
    for logger in loggers:
        logger.log_metrics(metrics, step=index)
    if loggers and gif is not None and gif.is_file():
        from vf_lightning.logging.video import read_gif, send_video

        send_video(loggers, f"{row}/rollout", read_gif(gif), step=index, fps=fps, gif_path=gif)


def _log_summary(loggers: Sequence[Any], summary: dict[str, Any]) -> None:
    """Every row's summary figures (``summary/<row>/<figure>``: rates and their standard errors,
    distances, seconds per replan, tracker and cost medians) and the Markdown results table
    (TensorBoard text ``summary/results``; W&B table ``summary/results``)."""
    table = markdown_table(summary.get("suite", ""), summary["rows"], summary.get("num_tasks"))
    for logger in loggers:
        for row, s in summary["rows"].items():
            if s.get("num_tasks"):
                logger.log_metrics({f"summary/{row}/{k}": v for k, v in _finite_scalars(s).items()}, step=0)
        name = type(logger).__name__
        if name == "TensorBoardLogger":
            logger.experiment.add_text("summary/results", table, global_step=0)
        elif name == "WandbLogger":
            logger.log_text(key="summary/results", columns=list(RESULTS_COLUMNS), data=results_cells(summary["rows"], summary.get("num_tasks")))
        if hasattr(logger, "finalize"):
            logger.finalize("success")


def _finish(cfg: BenchmarkConfig, shard_index: int, num_shards: int) -> dict[str, Any]:
    summary = merge_results(cfg, [Path(cfg.output_dir)], write=num_shards == 1, warn=False)  # _todo warned
    if num_shards > 1:
        _write_json(Path(cfg.output_dir) / f"results.shard{shard_index}of{num_shards}.json", summary, strict=True)
    return summary


def run_benchmark(
    cfg: BenchmarkConfig,
    tasks: str | None = None,
    shard_index: int = 0,
    num_shards: int = 1,
    only: Sequence[str] | None = None,
    claim_tasks: bool = False,
) -> dict[str, Any]:
    """Run the selected (row, task) pairs that are not finished yet; return the summary.

    With ``claim_tasks`` this process is one of several workers on the same ``output_dir``
    (``vf_lightning.evaluation.jobs``): it runs only the tasks whose claim it wins, logs
    nothing and writes no tables (the process that started the workers merges).
    """
    from vf_lightning.evaluation import jobs

    setups = check_config(cfg, only)
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    rows, todo = _todo(cfg, setups, tasks, shard_index, num_shards, only, report=not claim_tasks)
    output_dir = Path(cfg.output_dir)
    loggers = [] if claim_tasks else _loggers(cfg)
    _log_finished_before(loggers, cfg, rows, todo, tasks, shard_index, num_shards)
    for row in rows:
        runner = None  # built on the first task this process runs (a worker may win none of the row's)
        for i in todo[row.name]:
            path, fingerprint = _task_path(output_dir, row.name, i), _fingerprint(cfg, row, i)
            if claim_tasks and not jobs.try_claim(path):
                continue
            try:
                if claim_tasks and _load_done(path, fingerprint) is not None:
                    continue  # another worker finished it after this one listed it
                if runner is None:
                    runner = _RowRunner(cfg, row, setups[row.name])
                result, record = runner.run(i, record_gif=_records_gif(cfg, row, i))
                result["fingerprint"] = fingerprint
                result["checkpoints"] = dict(runner.checkpoints)
                gif = _gif_path(output_dir, row.name, i) if record is not None else None
                if gif is not None:
                    _write_gif(gif, record, cfg.gif_fps)  # before the result: whoever sees the result finds its GIF whole
                _write_json(path, result)
            finally:
                if claim_tasks:
                    jobs.release(path)
            _log_task(loggers, row.name, i, result, gif, cfg.gif_fps)
            print(
                f"[evaluate] {row.name} task {i}: success={result['success']} final={result['final_distance']:.3f} m "
                f"improvement={result['improvement']:+.3f} m replans={result['num_replans']} "
                f"plan={result['planning_seconds'] / max(result['num_replans'], 1):.2f} s/replan "
                f"(CPU {result.get('planning_cpu_seconds', float('nan')) / max(result['num_replans'], 1):.2f} s) "
                f"cost spread={result.get('cost_spread_relative', float('nan')):.3g} "
                f"predicted pixel motion={result.get('predicted_pixel_motion', float('nan')):.2f} px",
                flush=True,
            )
    if claim_tasks:
        return merge_results(cfg, [output_dir], write=False, warn=False)
    summary = _finish(cfg, shard_index, num_shards)
    _log_summary(loggers, summary)
    return summary


def run_parallel(
    cfg: BenchmarkConfig,
    argv: Sequence[str],
    jobs: int,
    tasks: str | None = None,
    shard_index: int = 0,
    num_shards: int = 1,
    only: Sequence[str] | None = None,
) -> tuple[dict[str, Any], list[int]]:
    """``--jobs N``: check the selection, clear stale claims, run up to N workers, merge.

    Returns the summary and the workers' exit codes. The workers log nothing: this process
    logs each task to the configured loggers once, as its result file appears.
    """
    from vf_lightning.evaluation import jobs as job_tools

    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1; got {jobs}")
    setups = check_config(cfg, only)  # a bad row fails here, not in every worker
    rows, todo = _todo(cfg, setups, tasks, shard_index, num_shards, only)
    output_dir = Path(cfg.output_dir)
    for path in job_tools.clear_stale_claims(output_dir):
        print(f"[evaluate] removed a stale claim of a finished or killed run: {path}", flush=True)
    pending = sum(not job_tools.claim_path(_task_path(output_dir, row, i)).exists() for row, v in todo.items() for i in v)
    loggers = _loggers(cfg)
    _log_finished_before(loggers, cfg, rows, todo, tasks, shard_index, num_shards)
    logged: set[tuple[str, int]] = set()

    def log_finished() -> None:  # the tasks the workers have finished since the last call
        for row in rows:
            for i in todo[row.name]:
                path = _task_path(output_dir, row.name, i)
                if (row.name, i) in logged or not path.is_file():
                    continue
                try:
                    result = json.loads(path.read_text())
                except json.JSONDecodeError:
                    continue  # a torn file of a killed worker: it is redone, and logged, later
                gif = _gif_path(output_dir, row.name, i) if _records_gif(cfg, row, i) else None
                _log_task(loggers, row.name, i, result, gif, cfg.gif_fps)
                logged.add((row.name, i))

    codes = job_tools.run_workers(argv, min(jobs, pending), poll=log_finished if loggers else None) if pending else []
    summary = _finish(cfg, shard_index, num_shards)
    _log_summary(loggers, summary)
    return summary, codes


def merge_results(cfg: BenchmarkConfig, sources: Sequence[Path], write: bool = True, warn: bool = True) -> dict[str, Any]:
    """Combine per-task files from ``sources`` into ``results.json`` / ``results.md`` in ``output_dir``.

    Task files of the current configuration found in any source are copied into
    ``output_dir/tasks`` (so later merges and resumes see them); a file from another
    configuration is an error, and so is a file made with another version of a checkpoint
    than the other files of its row, or than the checkpoint file as it is here (where it
    exists). Rows with missing tasks are reported as incomplete. ``warn``: print a warning for
    rows whose task files do not record their checkpoints.

    Raises:
        FileNotFoundError: a source other than ``output_dir`` that does not exist or has no
            ``tasks`` folder (a misspelled ``--merge_from``); the message names it.
        RuntimeError: a task file of another configuration or checkpoint, or of another
            version of its task than another file of that task (``task_identity``).
    """
    validate_suite(cfg.suite)
    output_dir = Path(cfg.output_dir)
    for src in map(Path, sources):
        if src.resolve() == output_dir.resolve():
            continue  # the run's own folder: it may hold nothing yet
        if not src.is_dir():
            raise FileNotFoundError(f"merge source (--merge_from) {str(src)!r} does not exist")
        if not (src / "tasks").is_dir():
            raise FileNotFoundError(
                f"merge source (--merge_from) {str(src)!r} has no tasks folder: it is not an evaluate output_dir "
                f"(expected {str(src / 'tasks')}/<row>/<index>.json)"
            )
    total = num_tasks(cfg.suite)
    per_row: dict[str, list[dict[str, Any]]] = {}
    missing: dict[str, list[int]] = {}
    copies: dict[Path, dict[str, Any]] = {}  # written once every file is checked: a refused merge writes nothing
    identities: dict[int, tuple[str, Path]] = {}  # task index -> (task identity, the first file that records it)
    for row in cfg.rows:
        found: dict[int, dict[str, Any]] = {}
        reference: dict[str, tuple[str, str]] = {}  # checkpoint path -> (sha256, where it was seen)
        unrecorded = 0
        for src in sources:
            folder = Path(src) / "tasks" / row.name
            if not folder.is_dir():
                continue
            for path in sorted(folder.glob("*.json")):
                try:
                    index = int(path.stem)
                except ValueError:
                    continue
                if not 0 <= index < total:
                    continue  # a task beyond this suite's size
                data = _load_done(path, _fingerprint(cfg, row, index))
                if data is None:
                    continue
                recorded = data.get("checkpoints")
                if recorded is None:
                    unrecorded += _may_use_checkpoints(cfg, row)
                else:
                    for ckpt in recorded:
                        if ckpt not in reference and Path(ckpt).is_file():
                            reference[ckpt] = (checkpoint_identity(ckpt), f"the file {ckpt} now")
                    _check_identity(path, recorded, reference)
                    for ckpt, sha in recorded.items():
                        reference.setdefault(ckpt, (sha, str(path)))
                if "task_identity" in data:  # every row and source must have seen the same task
                    first = identities.setdefault(index, (data["task_identity"], path))
                    if first[0] != data["task_identity"]:
                        raise RuntimeError(
                            f"{path} and {first[1]} were made on different versions of task {index} (task identity "
                            f"{data['task_identity']} against {first[0]}): the scenes changed between the runs; "
                            "merge only results of one version"
                        )
                found.setdefault(int(data["task_index"]), data)
                target = _task_path(output_dir, row.name, int(data["task_index"]))
                if write and not target.exists():
                    copies.setdefault(target, data)
        if warn:
            _warn_unrecorded(row.name, unrecorded, None)
        per_row[row.name] = [found[i] for i in sorted(found)]
        missing[row.name] = [i for i in range(total) if i not in found]
    summary = {
        "suite": cfg.suite.name,
        "num_tasks": total,
        "rows": {name: summarize(res, cfg.suite.outcome_tolerance) for name, res in per_row.items()},
        "missing_tasks": {name: (m if len(m) <= 20 else f"{len(m)} tasks") for name, m in missing.items() if m},
    }
    if write:
        for target, data in copies.items():
            _write_json(target, data)
        _write_json(output_dir / "results.json", summary, strict=True)
        _write_text(output_dir / "results.md", markdown_table(cfg.suite.name, summary["rows"], total))
    return summary


# ------------------------------------------------------------------------------ CLI
def _parser():
    from jsonargparse import ActionConfigFile, ArgumentParser

    parser = ArgumentParser(
        prog="python -m vf_lightning evaluate",
        description="Run visual MPC on a benchmark suite (results.json, results.md, GIFs).",
        default_env=False,
    )
    parser.add_argument("--config", action=ActionConfigFile, help="benchmark YAML, e.g. configs/benchmark/push.yaml")
    parser.add_class_arguments(BenchmarkConfig, nested_key=None, as_group=False)
    parser.add_argument("--tasks", type=str | None, default=None, help="task subset, e.g. '0:10' or '0:5,20:25' (default: all)")
    parser.add_argument("--only", type=list[str] | None, default=None, help="run only these rows")
    parser.add_argument("--shard_index", type=int, default=0, help="this process's shard (0-based)")
    parser.add_argument("--num_shards", type=int, default=1, help="split the selected tasks over this many shards")
    parser.add_argument(
        "--jobs", type=int, default=1,
        help="worker processes on this machine; they claim tasks one at a time (jobs x num_threads <= cores)",
    )
    parser.add_argument(
        "--claim_tasks", type=bool, default=False,
        help="run as one of several workers on one output_dir (set by --jobs; by hand for machines sharing a folder)",
    )
    parser.add_argument("--merge", type=bool, default=False, help="only combine finished task files into results.json/results.md")
    parser.add_argument("--merge_from", type=str, nargs="+", default=[], help="other output folders (shards run elsewhere) to merge in")
    return parser


def parse_config(argv: Sequence[str]) -> tuple[BenchmarkConfig, Any]:
    """``(config, parsed arguments)`` of ``evaluate`` arguments (``--config FILE``, overrides)."""
    parser = _parser()
    args = parser.parse_args(list(argv))
    init = parser.instantiate(args) if hasattr(parser, "instantiate") else parser.instantiate_classes(args)
    cfg_dict = {k: init[k] for k in ("suite", "env", "predictor", "registration", "planner", "rows", "output_dir", "num_gifs", "loggers", "num_threads", "gif_fps")}
    return BenchmarkConfig(**cfg_dict), args


def main(argv: Sequence[str]) -> int:
    """Entry point of ``python -m vf_lightning evaluate``."""
    from vf_lightning.registry import PluginLoadError, UnknownPluginError

    cfg, args = parse_config(argv)
    codes: list[int] = []
    try:
        if args.merge:
            sources = [Path(cfg.output_dir), *map(Path, args.merge_from)]
            summary = merge_results(cfg, sources)
        elif args.jobs != 1 and not args.claim_tasks:
            summary, codes = run_parallel(cfg, argv, args.jobs, args.tasks, args.shard_index, args.num_shards, args.only)
        else:
            summary = run_benchmark(cfg, args.tasks, args.shard_index, args.num_shards, args.only, args.claim_tasks)
    except (ValueError, FileNotFoundError, RuntimeError, UnknownPluginError, PluginLoadError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the finished tasks are kept; rerun the same command to resume", file=sys.stderr)
        return 130
    except SystemExit as exc:
        if exc.code == 143:  # SIGTERM to a --jobs parent (jobs.run_workers stopped its workers)
            print("terminated: the finished tasks are kept; rerun the same command to resume", file=sys.stderr)
        raise
    if args.claim_tasks:
        return 0  # a worker: the process that started it prints the tables
    print(markdown_table(cfg.suite.name, summary["rows"], summary["num_tasks"]))
    if summary.get("missing_tasks"):
        print(f"incomplete rows (missing tasks): {summary['missing_tasks']}")
    failed = [(i, c) for i, c in enumerate(codes) if c != 0]
    if failed:
        print(
            f"error: workers exited with codes {dict(failed)} (worker index: code); their finished tasks are kept, "
            "rerun the same command to resume",
            file=sys.stderr,
        )
        return 1
    return 0
