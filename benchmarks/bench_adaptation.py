r"""Does adapting on an episode's past predict its future better? (online adaptation, issue 7)

Replays the episodes a benchmark row executed (``DIR:ROW``, each task result's ``actions``)
in the simulator. At every replanning step the :class:`AdaptivePredictor` takes its gradient
steps on the frames seen so far, with the simulator's designated pixel as the track (as in
the ground-truth-tracking row), cumulatively, as the controller does. Every ``--probe_every``
replans, the base and the adapted network predict the episode's *next* ``horizon`` executed
actions from the current frame, and each prediction's designated pixel is scored against
where the simulator put it:

* ``track_px``: mean distance (px) over the horizon's frames, views and pixels;
* ``motion_pred`` / ``motion_true``: how far the pixel moves by the horizon's end;
* the same split into probes where the real block stays put (``true motion < --still_px``:
  a predicted motion there is a phantom push) and where it moves.

No planning, so it takes a minute a task where a closed-loop row takes several; it does not
say how a planner fares with the adapted model (the executed actions were chosen by the
base model), only whether adaptation learns what the episode shows.

    python benchmarks/bench_adaptation.py --checkpoint outputs/dna_finetune/checkpoints/last.ckpt \
        --replay outputs/benchmark/push_cpu_s28_ground_truth_registration:ground_truth_registration \
        --tasks 0:12 --steps 3 --lr 1e-4 --output benchmarks/results/adaptation_probe.json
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
from vf_lightning.evaluation import benchmark as bm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cost_ranking import load_replays  # noqa: E402


def _future(predictor, frames, states, executed, cams, start_pixels, future_actions):
    """``[H, V, P, 2]`` the predicted designated pixel over the next ``H`` actions."""
    from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
    from vf_lightning.planning.predictor import PlanningContext

    ctx = PlanningContext.from_history(frames, states, executed, predictor.context_frames, future_actions.shape[-1], camera_matrices=cams)
    h, w = frames[0].shape[-2:]
    out = predictor.rollout(ctx, future_actions.unsqueeze(0), points_to_distributions(start_pixels, h, w))
    return distribution_mean(out.pixel_distributions[0].float())


def run_task(cfg, base, adaptive, index: int, actions: np.ndarray, probe_every: int, still_px: float) -> list[dict]:
    from vf_lightning.envs import tasks as env_tasks
    from vf_lightning.envs.tabletop import TabletopEnv
    from vf_lightning.planning.adaptation import stack_history
    from vf_lightning.planning.trackers import GroundTruthTracker

    family, _ = bm.family_of(cfg.suite, index)
    seed = cfg.suite.seed + index
    env = TabletopEnv(bm._env_config(cfg, family), seed=seed)
    task = env_tasks.make_task(family.name, env, seed, **family.options)
    obs = bm.observation_of(env, task.timestep)
    gt = GroundTruthTracker(list(task.designated_objects))
    pixels = [gt.reset(obs, torch.as_tensor(task.designated_pixels, dtype=torch.float32), None).pixels.float()]
    frames, states, cams = [obs.images.float()], [obs.state], obs.camera_matrices
    acts = torch.as_tensor(actions, dtype=torch.float32)
    for a in acts:  # the whole episode first: the future is needed at every probe
        obs = bm.observation_of(env, env.step(a.numpy()))
        frames.append(obs.images.float())
        states.append(obs.state)
        pixels.append(gt.update(obs, None, None).pixels.float())
    env.close()
    horizon, every = cfg.planner.horizon, cfg.planner.replan_every
    adaptive.reset_episode()
    out = []
    for k, s in enumerate(range(0, len(acts) - horizon + 1, every)):
        adapt = adaptive.adapt(stack_history(frames[: s + 1], list(acts[:s]), states[: s + 1], pixels[: s + 1], cams)) if s else {}
        if k % probe_every or s == 0:
            continue
        future = acts[s : s + horizon]
        true = torch.stack(pixels[s + 1 : s + 1 + horizon])  # [H, V, P, 2]
        args = (frames[: s + 1], states[: s + 1], list(acts[:s]), cams, pixels[s], future)
        row = {"task_index": index, "step": s, "motion_true": float((true[-1] - pixels[s]).norm(dim=-1).mean()), "adapt_seconds": adapt.get("seconds", 0.0)}
        for name, model in (("base", base), ("adapted", adaptive)):
            pred = _future(model, *args)
            row[f"{name}_track_px"] = float((pred - true).norm(dim=-1).mean())
            row[f"{name}_final_px"] = float((pred[-1] - true[-1]).norm(dim=-1).mean())
            row[f"{name}_motion_pred"] = float((pred[-1] - pixels[s]).norm(dim=-1).mean())
        row["still"] = row["motion_true"] < still_px
        out.append(row)
    return out


def summarize(rows: list[dict]) -> dict:
    out: dict[str, float] = {}
    for scope, sel in (("all", rows), ("still", [r for r in rows if r["still"]]), ("moving", [r for r in rows if not r["still"]])):
        out[f"{scope}/probes"] = len(sel)
        for key in ("base_track_px", "adapted_track_px", "base_final_px", "adapted_final_px", "base_motion_pred", "adapted_motion_pred", "motion_true"):
            out[f"{scope}/{key}"] = float(np.mean([r[key] for r in sel])) if sel else float("nan")
        if sel:
            diff = np.array([r["adapted_track_px"] - r["base_track_px"] for r in sel])
            out[f"{scope}/track_px_change"] = float(diff.mean())
            out[f"{scope}/track_px_change_se"] = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
            out[f"{scope}/adapted_better"] = float((diff < 0).mean())
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/benchmark/push_cpu.yaml")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--replay", required=True, metavar="DIR:ROW", help="the row whose executed episodes are replayed")
    p.add_argument("--tasks", default="0:12")
    p.add_argument("--probe_every", type=int, default=2, help="probe every this many replans")
    p.add_argument("--still_px", type=float, default=0.5, help="true motion (px) below which the block counts as still")
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--window", type=int, default=15)
    p.add_argument("--recon_weight", type=float, default=1.0)
    p.add_argument("--track_weight", type=float, default=0.01)
    p.add_argument("--num_threads", type=int, default=1)
    p.add_argument("--output", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.num_threads)
    from vf_lightning.planning.adaptation import AdaptivePredictor
    from vf_lightning.planning.predictor import VideoPredictor

    try:
        cfg, _ = bm.parse_config(["--config", args.config])
        tasks = bm.parse_task_range(args.tasks, bm.num_tasks(cfg.suite))
        replays = load_replays(args.replay, tasks, False)
        mc = cfg.predictor
        load = lambda: VideoPredictor.from_checkpoint(args.checkpoint, mc.class_path, mc.device, mc.chunk_size, precision=mc.precision, conv_backend=mc.conv_backend)  # noqa: E731
        base = load()
        adaptive = AdaptivePredictor(load(), steps=args.steps, lr=args.lr, window=args.window, recon_weight=args.recon_weight, track_weight=args.track_weight)
    except (ValueError, FileNotFoundError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows, start = [], time.perf_counter()
    for index in sorted(replays):
        task_rows = run_task(cfg, base, adaptive, index, replays[index], args.probe_every, args.still_px)
        for r in task_rows:
            print(f"[adaptation] task {index} step {r['step']:2d} true motion {r['motion_true']:5.2f} px  predicted base/adapted {r['base_motion_pred']:5.2f}/{r['adapted_motion_pred']:5.2f}  "
                  f"track error base/adapted {r['base_track_px']:5.2f}/{r['adapted_track_px']:5.2f} px  ({r['adapt_seconds']:.1f} s)", flush=True)
        rows.extend(task_rows)
    summary = summarize(rows)
    print(f"\n{args.checkpoint}, steps {args.steps}, lr {args.lr} ({time.perf_counter() - start:.0f} s)")
    for scope in ("all", "still", "moving"):
        if summary[f"{scope}/probes"]:
            print(f"  {scope:6s} ({summary[f'{scope}/probes']} probes): track error base {summary[f'{scope}/base_track_px']:.2f} -> adapted {summary[f'{scope}/adapted_track_px']:.2f} px "
                  f"(change {summary[f'{scope}/track_px_change']:+.2f} +- {summary[f'{scope}/track_px_change_se']:.2f}, better in {100 * summary[f'{scope}/adapted_better']:.0f} %); "
                  f"motion predicted base/adapted {summary[f'{scope}/base_motion_pred']:.2f}/{summary[f'{scope}/adapted_motion_pred']:.2f}, true {summary[f'{scope}/motion_true']:.2f} px")
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"args": vars(args), "summary": summary, "probes": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
