r"""How far a pushed block slides on after the gripper stops, by push speed and friction.

The push suite's failures with the approach cost (benchmarks/planning_results.md, session 49)
were overshoots in which the block went on sliding after the gripper had stopped. This probe
measures that in the push suite's own scene, with nothing learned: one block at the arena's
centre, the gripper ``--gap`` m behind it, pushing straight at it with a constant action for
``--travel`` m of commanded motion, then the rest action for ``--settle`` steps; ``--repeats``
pushes per setting, each another scene seed (block size) and block yaw.
For each friction (the table's and the blocks' sliding coefficient, set together) and each
action size it reports the block's travel while the gripper pushed, its slide after the last
push action (the distance it moved during the rest steps; mean and largest over the
repeats) and how far the gripper itself went on (its position controller lags its target).

    python benchmarks/push_slide.py --friction 0.6 1.0 1.5 --step 0.01 0.02 0.03 0.05 \
        --output benchmarks/results/push_slide_s49.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def probe(env_config, friction: float, step: float, gap: float, travel: float, settle: int, seed: int, yaw: float = 0.0) -> dict:
    """One push: ``step`` m per action toward a block ``gap`` m ahead (turned ``yaw`` rad), ``travel`` m in all."""
    from dataclasses import replace

    from vf_lightning.envs.tabletop import TabletopEnv

    table = (friction, *env_config.table_friction[1:])
    block = (friction, *env_config.object_friction[1:])
    cfg = replace(env_config, num_objects=1, num_distractors=0, table_friction=table, object_friction=block)
    env = TabletopEnv(cfg, seed=seed)
    try:
        env.reset()
        physics, task = env.physics, env.task
        task.set_object_pose(physics, 0, [0.0, 0.0], yaw=yaw)
        physics.set_gripper(np.array([-gap, 0.0, cfg.push_height]), 0.0, True)
        physics.forward()
        start = env.ground_truth().point_positions[0, :2].copy()
        action = np.zeros(env.action_spec().shape)
        action[0] = step
        pushes = max(1, math.ceil(travel / step - 1e-9))
        for _ in range(pushes):
            env.step(action)
        pushed = env.ground_truth().point_positions[0, :2].copy()
        gripper_at_stop = physics.gripper_state()[:2].copy()
        gripper_speed = float(np.linalg.norm(physics.data.qvel[0:2]))
        rest = np.zeros_like(action)
        for _ in range(settle):
            env.step(rest)
        end = env.ground_truth().point_positions[0, :2].copy()
        gripper_end = physics.gripper_state()[:2].copy()
    finally:
        env.close()
    return {
        "friction": friction,
        "step_m": step,
        "seed": seed,
        "yaw": yaw,
        "commanded_speed_m_s": step / cfg.control_timestep,
        "gripper_speed_at_stop_m_s": gripper_speed,
        "push_actions": pushes,
        "travel_while_pushed_m": float(np.linalg.norm(pushed - start)),
        "slide_after_stop_m": float(np.linalg.norm(end - pushed)),
        "gripper_after_stop_m": float(np.linalg.norm(gripper_end - gripper_at_stop)),
        "total_m": float(np.linalg.norm(end - start)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", nargs="+", default=["configs/benchmark/push_cpu.yaml"], help="benchmark config(s) whose push scene to probe")
    p.add_argument("--friction", type=float, nargs="+", default=[0.6, 1.0, 1.5], help="sliding friction of the table and the blocks")
    p.add_argument("--step", type=float, nargs="+", default=[0.01, 0.02, 0.03, 0.05], help="action size (m per control step)")
    p.add_argument("--gap", type=float, default=0.06, help="gripper start behind the block's reference point (m)")
    p.add_argument("--travel", type=float, default=0.12, help="commanded gripper travel (m)")
    p.add_argument("--settle", type=int, default=30, help="rest steps after the last push action")
    p.add_argument("--seed", type=int, default=0, help="first scene seed (block size and colour)")
    p.add_argument("--repeats", type=int, default=4, help="pushes per setting: scene seeds seed, seed+1, ... and block yaws k*pi/(2*repeats)")
    p.add_argument("--output", default=None, help="write the rows as JSON here")
    args = p.parse_args(argv)
    for name in ("friction", "step"):
        bad = [v for v in getattr(args, name) if not (math.isfinite(v) and v > 0)]
        if bad:
            p.error(f"--{name} values must be positive; got {bad}")
    if not (args.gap > 0 and args.travel > 0 and args.settle >= 1 and args.repeats >= 1):
        p.error(f"--gap and --travel must be > 0, --settle and --repeats >= 1; got {args.gap}, {args.travel}, {args.settle}, {args.repeats}")

    from vf_lightning.evaluation import benchmark as bm
    from vf_lightning.evaluation import replay_cli

    cfg = replay_cli.config_from(args.config)
    family, _ = bm.family_of(cfg.suite, 0)
    if family.name != "push":
        p.error(f"the config's first task family must be push; got {family.name!r}")
    env_config = bm._env_config(cfg, family)
    rows = [
        probe(env_config, f, s, args.gap, args.travel, args.settle, args.seed + k, k * math.pi / (2 * args.repeats))
        for f in args.friction for s in args.step for k in range(args.repeats)
    ]
    summary = []
    print("| friction | action (m/step) | commanded speed (m/s) | block travel while pushed (cm) | block after stop (cm), mean | max | gripper after stop (cm) |")
    print("|---|---|---|---|---|---|---|")
    for f in args.friction:
        for s in args.step:
            group = [r for r in rows if r["friction"] == f and r["step_m"] == s]
            slide = [r["slide_after_stop_m"] for r in group]
            summary.append({
                "friction": f, "step_m": s, "pushes": len(group),
                "travel_while_pushed_m": float(np.mean([r["travel_while_pushed_m"] for r in group])),
                "slide_after_stop_mean_m": float(np.mean(slide)), "slide_after_stop_max_m": float(np.max(slide)),
                "gripper_after_stop_m": float(np.mean([r["gripper_after_stop_m"] for r in group])),
            })
            q = summary[-1]
            print(f"| {f:g} | {s:g} | {group[0]['commanded_speed_m_s']:.2f} | {100 * q['travel_while_pushed_m']:.1f} | "
                  f"{100 * q['slide_after_stop_mean_m']:.1f} | {100 * q['slide_after_stop_max_m']:.1f} | {100 * q['gripper_after_stop_m']:.1f} |")
    if args.output:
        with open(args.output, "w") as f:
            json.dump({"command": " ".join(sys.argv), "gap_m": args.gap, "travel_m": args.travel, "settle_steps": args.settle, "repeats": args.repeats, "summary": summary, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
