r"""Planning-readiness of a predictor: does it rank CEM's samples as the simulator does?

For each task of a benchmark suite, walks the calibrated-camera baseline's scripted push
(gripper far -> touching -> pushing) and, every ``--probe_every`` steps, scores the same
``M`` first-iteration samples with the checkpoint and with the simulator, both through the
row's own cost (``vf_lightning.evaluation.ranking``: rank correlation, pick quality, contact
detection AUC). Minutes per checkpoint where a closed-loop row takes hours, and it measures
the failure that the closed-loop rows show (no predicted contact, nothing to rank).

    python benchmarks/bench_cost_ranking.py --config configs/benchmark/push_cpu.yaml \
        --checkpoint outputs/sna_planning/checkpoints/last.ckpt --tasks 0:5
    python benchmarks/bench_cost_ranking.py --config configs/benchmark/push_cpu.yaml \
        --checkpoint simulator --tasks 0:2          # the oracle against itself: spearman 1
    python benchmarks/bench_cost_ranking.py --config configs/benchmark/push_cpu.yaml \
        --checkpoint CKPT --tasks 0:2 --walk reverse # gripper on the goal side: does pulling move the block?
    python benchmarks/bench_cost_ranking.py --config configs/benchmark/push_cpu.yaml \
        --checkpoint CKPT --tasks 0:50 --probe_every 3 \
        --replay outputs/benchmark/push_cpu:simulator_oracle --replay_successes
        # walk the oracle's own episodes; does the model rank the oracle's next actions among its elites?
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning import registry
from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import paired
from vf_lightning.evaluation.ranking import WALKS, probe_task, summarize_probes


def load_replays(spec: str, tasks: list[int], successes_only: bool) -> dict[int, np.ndarray]:
    """``DIR:ROW`` -> the executed ``actions`` of each task result in ``DIR/tasks/ROW`` (``evaluate``'s layout).

    With ``successes_only``, tasks the row failed are left out. A task without a result, or a
    result without ``actions`` (written before they were recorded), is an error that names it.
    """
    folder, row = paired.parse_row_spec(spec, "--replay")
    out: dict[int, np.ndarray] = {}
    for index in tasks:
        path = bm._task_path(folder, row, index)
        if not path.exists():
            raise FileNotFoundError(f"--replay {spec!r}: no result for task {index} ({path}); run that row on these tasks first")
        result = json.loads(path.read_text())
        if "actions" not in result:
            raise ValueError(f"--replay {spec!r}: {path} has no 'actions' (written before evaluate recorded them); rerun the row")
        if successes_only and not result.get("success"):
            continue
        out[index] = np.asarray(result["actions"], dtype=np.float64)
    return out


def run(cfg: bm.BenchmarkConfig, checkpoint: str, row_name: str, tasks: list[int], probe_every: int, num_samples: int | None, contact_px: float, walk: str = "push", compare_costs: dict[str, dict] | None = None, keep_samples: bool = False, replays: dict[int, np.ndarray] | None = None) -> dict:
    from vf_lightning.envs import tasks as env_tasks
    from vf_lightning.envs.tabletop import TabletopEnv
    from vf_lightning.planning.predictor import SimulatorPredictor, VideoPredictor

    rows = {r.name: r for r in cfg.rows}
    if row_name not in rows:
        raise ValueError(f"--row {row_name!r} is not a row of the config; rows: {sorted(rows)}")
    cost = registry.build("costs", rows[row_name].cost)
    extra_costs = {name: registry.build("costs", spec) for name, spec in (compare_costs or {}).items()}
    sampler = registry.build("samplers", cfg.planner.sampler)
    m = int(num_samples or cfg.planner.optimizer.get("num_samples", 200))
    elites = min(int(cfg.planner.optimizer.get("num_elites", 10)), m)
    model = None
    if checkpoint != "simulator":
        model = VideoPredictor.from_checkpoint(checkpoint, cfg.predictor.class_path, cfg.predictor.device, cfg.predictor.chunk_size, precision=cfg.predictor.precision,
                                             conv_backend=cfg.predictor.conv_backend)
    probes, start = [], time.perf_counter()
    for index in tasks:
        family, _ = bm.family_of(cfg.suite, index)
        seed = cfg.suite.seed + index
        env_config = bm._env_config(cfg, family)
        env = TabletopEnv(env_config, seed=seed)
        task = env_tasks.make_task(family.name, env, seed, **family.options)
        oracle_env = TabletopEnv(env_config, seed=seed)
        oracle_env.reset(seed=seed)
        model_env = None
        task_model = model
        if model is None:
            model_env = TabletopEnv(env_config, seed=seed)
            model_env.reset(seed=seed)
            task_model = SimulatorPredictor(model_env, pixel_sigma=cfg.planner.pixel_sigma)
        results = probe_task(
            task_model, cost, sampler, env, task, oracle_env, cfg.planner.horizon, m, cfg.suite.max_steps, probe_every, seed, contact_px, cfg.planner.pixel_sigma, elites, walk, extra_costs, keep_samples,
            replay_actions=None if replays is None else replays[index],
        )
        for r in results:
            r["task_index"] = index
            print(
                f"[ranking] task {index} step {r['step']:2d} gripper {100 * r['gripper_distance']:5.1f} cm  contact {r['contact_fraction']:.2f}  "
                f"spearman {r['spearman']:+.2f}  pick {r['pick_quality']:+.2f}  elites {r['elite_quality']:+.2f}  auc {r['contact_auc']:.2f}  cos {r['direction_cosine']:+.2f}  corr {r['displacement_correlation']:+.2f}  "
                f"motion model/true (contact) {r['model_motion_contact']:.2f}/{r['true_motion_contact']:.2f} px"
                + (f"  reference rank model/true {r['reference_model_rank']:.2f}/{r['reference_true_rank']:.2f}  progress model/true {r['reference_progress_model']:+.2f}/{r['reference_progress_true']:+.2f} px" if "reference_model_rank" in r else ""),
                flush=True,
            )
        probes.extend(results)
        for e in (env, oracle_env, model_env):
            if e is not None:
                e.close()
    return {
        "checkpoint": checkpoint,
        "row": row_name,
        "walk": walk,
        "compare_costs": compare_costs or {},
        "tasks": tasks,
        "num_samples": m,
        "num_elites": elites,
        "probe_every": probe_every,
        "contact_px": contact_px,
        "seconds": time.perf_counter() - start,
        "summary": summarize_probes(probes),
        "probes": probes,
    }


def parse_compare_costs(items: list[str]) -> dict[str, dict]:
    """``["name={json}", ...]`` -> ``{name: cost spec}``; a clear error for a malformed item."""
    out: dict[str, dict] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        if not sep or not name or ":" in name:
            raise ValueError(f"--compare_cost {item!r}: expected NAME=JSON with a NAME without ':', e.g. 'median={{\"name\": \"pixel_distance\", \"quantile\": 0.5}}'")
        try:
            parsed = json.loads(spec)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--compare_cost {item!r}: the spec is not JSON ({exc})") from None
        if not isinstance(parsed, dict) or "name" not in parsed:
            raise ValueError(f"--compare_cost {item!r}: the spec must be a JSON object with a 'name' (a vf_lightning.costs plugin)")
        out[name] = parsed
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/benchmark/push_cpu.yaml", help="benchmark YAML (suite, env, planner, rows)")
    p.add_argument("--checkpoint", action="append", required=True, help="predictor .ckpt, or 'simulator'; repeat to compare")
    p.add_argument("--row", default="predictor_propagation", help="the row whose cost scores the rollouts")
    p.add_argument("--tasks", default="0:5", help="task subset, e.g. '0:5'")
    p.add_argument("--probe_every", type=int, default=5, help="probe every this many steps of the scripted push")
    p.add_argument("--num_samples", type=int, default=None, help="M (default: the config's optimizer num_samples)")
    p.add_argument("--contact_px", type=float, default=1.0, help="simulator motion (px) that counts as contact")
    p.add_argument("--walk", choices=WALKS, default="push", help="states probed: the scripted push toward the goal ('push'), or the push away from it, the gripper arriving from the goal side ('reverse': pulling toward the goal must not move the block)")
    p.add_argument("--compare_cost", action="append", default=[], metavar="NAME=JSON",
                   help="another cost scored on the same rollouts, e.g. 'median={\"name\": \"pixel_distance\", \"quantile\": 0.5}'; repeatable")
    p.add_argument("--replay", default=None, metavar="DIR:ROW",
                   help="walk the episodes a benchmark row executed (its task results' 'actions') and score their next actions as a reference plan among the samples (sets --walk replay)")
    p.add_argument("--replay_successes", action="store_true", help="with --replay: only the tasks that row solved")
    p.add_argument("--keep_samples", action="store_true", help="also write every sample's model/simulator cost, displacement and actions to the JSON")
    p.add_argument("--num_threads", type=int, default=1)
    p.add_argument("--output", default=None, help="write the results as JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.num_threads)
    try:
        compare = parse_compare_costs(args.compare_cost)
        cfg, _ = bm.parse_config(["--config", args.config])
        tasks = bm.parse_task_range(args.tasks, bm.num_tasks(cfg.suite))
        replays, walk = None, args.walk
        if args.replay is not None:
            replays, walk = load_replays(args.replay, tasks, args.replay_successes), "replay"
            tasks = sorted(replays)
            if not tasks:
                raise ValueError(f"--replay {args.replay!r}: the row solved none of the tasks {args.tasks}")
        elif args.walk == "replay" or args.replay_successes:
            raise ValueError("--walk replay and --replay_successes need --replay DIR:ROW")
        out = [run(cfg, c, args.row, tasks, args.probe_every, args.num_samples, args.contact_px, walk, compare, args.keep_samples, replays) for c in args.checkpoint]
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for res in out:
        s = res["summary"]
        print(f"\n{res['checkpoint']} ({res['seconds']:.0f} s)")
        for scope in ("all", "contact"):
            print(
                f"  {scope:7s}: probes {s[f'{scope}/probes']:.0f}  spearman {s[f'{scope}/spearman']:+.3f} (n={s[f'{scope}/spearman_n']:.0f})  "
                f"pick {s[f'{scope}/pick_quality']:+.3f}  elites {s[f'{scope}/elite_quality']:+.3f} (median {s[f'{scope}/elite_quality_median']:+.2f}, "
                f"better than the median sample in {100 * s[f'{scope}/elite_quality_better']:.0f} %)  contact {s[f'{scope}/contact_fraction']:.3f}  auc {s[f'{scope}/contact_auc']:.3f}  direction cos {s[f'{scope}/direction_cosine']:+.2f}  displacement corr {s[f'{scope}/displacement_correlation']:+.2f}  "
                f"motion model contact/free {s[f'{scope}/model_motion_contact']:.2f}/{s[f'{scope}/model_motion_free']:.2f} px, true {s[f'{scope}/true_motion_contact']:.2f} px  "
                f"elites' progress to the goal, model/true {s[f'{scope}/elite_progress_model']:+.2f}/{s[f'{scope}/elite_progress_true']:+.2f} px"
            )
        for scope in ("all", "reference_push"):
            if f"{scope}/reference_model_rank" not in s or not s[f"{scope}/probes"]:
                continue
            print(
                f"  reference (the replayed row's next actions), {'all probes' if scope == 'all' else 'probes where it pushes toward the goal'} ({s[f'{scope}/probes']:.0f}): "
                f"rank among the samples, model {s[f'{scope}/reference_model_rank']:.3f} / simulator {s[f'{scope}/reference_true_rank']:.3f}  "
                f"within the model's {res['num_elites']} elites in {100 * s[f'{scope}/reference_model_elite']:.0f} % of probes  "
                f"quality model {s[f'{scope}/reference_model_quality_median']:+.2f} / simulator {s[f'{scope}/reference_true_quality_median']:+.2f} (medians)  "
                f"progress to the goal model/true {s[f'{scope}/reference_progress_model']:+.2f}/{s[f'{scope}/reference_progress_true']:+.2f} px"
            )
        for name in compare:
            print(
                f"  {name} cost: spearman {s[f'all/{name}:spearman']:+.3f}  pick {s[f'all/{name}:pick_quality']:+.3f}  elites {s[f'all/{name}:elite_quality']:+.3f} "
                f"(median {s[f'all/{name}:elite_quality_median']:+.2f}, better than the median sample in {100 * s[f'all/{name}:elite_quality_better']:.0f} %)"
            )
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps(out, indent=1, default=lambda o: float(o) if isinstance(o, np.floating) else str(o)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
