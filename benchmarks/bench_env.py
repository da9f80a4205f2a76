"""Tabletop environment benchmark (issue 3): throughput vs a bare MuJoCo loop, grasp success.

Prints:

1. env ``step`` (physics substeps + rendering every camera into the observation) per second at
   48x64 with two cameras, against a bare loop on the *same compiled scene in the same
   process*: ``mj_step`` x substeps + ``mujoco.Renderer`` update/render of both cameras. The
   ratio env/bare is the issue's >= 50% target. Render-only and physics-only costs are shown
   too.
2. grasp check: the scripted calibrated-camera baseline (ground-truth calibration and yaw)
   lifts a block by > 5 cm in N seeded trials (target >= 90% of 20).
3. optionally (``--tasks N``) the scripted baseline's success per task family.

Usage::

    python benchmarks/bench_env.py [--steps 100] [--trials 20] [--tasks 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import vf_lightning  # noqa: F401  (MUJOCO_GL before mujoco)
from vf_lightning.envs import make_env  # (loads triton before dm_control: see cameras.prepare_gl)

import mujoco  # noqa: E402  isort: skip


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def throughput(steps: int, action_space: str, repeats: int = 15) -> dict[str, float]:
    env = make_env(num_objects=2, action_space=action_space, seed=0)
    env.reset()
    spec = env.action_spec()
    rng = np.random.RandomState(0)
    actions = rng.uniform(spec.minimum, spec.maximum, size=(steps, spec.shape[0]))
    m, d = env.physics.model.ptr, env.physics.data.ptr
    cfg = env.config

    def env_loop():
        for a in actions:
            env.step(a)

    renderer = mujoco.Renderer(m, cfg.image_height, cfg.image_width)
    cams = [m.camera(name).id for name in cfg.cameras]
    out = np.empty((len(cams), cfg.image_height, cfg.image_width, 3), dtype=np.uint8)
    ctrl = d.ctrl.copy()

    def bare_loop():
        for _ in range(steps):
            d.ctrl[:] = ctrl
            mujoco.mj_step(m, d, cfg.substeps)
            for v, cam in enumerate(cams):
                renderer.update_scene(d, camera=cam)
                renderer.render(out=out[v])

    def bare_render():
        for _ in range(steps):
            for v, cam in enumerate(cams):
                renderer.update_scene(d, camera=cam)
                renderer.render(out=out[v])

    def bare_physics():
        for _ in range(steps):
            mujoco.mj_step(m, d, cfg.substeps)

    saved = env.get_sim_state()
    env_loop()  # warm-up (GL context, caches)
    bare_loop()
    # Interleave env and bare runs and keep each one's fastest, so load from other processes
    # on this shared machine hits both alike.
    t_env = t_bare = t_render = t_phys = float("inf")
    for _ in range(repeats):
        t_env = min(t_env, _timed(lambda: (env.set_sim_state(saved), env_loop())))
        t_bare = min(t_bare, _timed(lambda: (env.set_sim_state(saved), bare_loop())))
        t_render = min(t_render, _timed(bare_render))
        t_phys = min(t_phys, _timed(lambda: (env.set_sim_state(saved), bare_physics())))
    renderer.close()
    env.close()
    return {
        "env_steps_per_s": steps / t_env,
        "bare_steps_per_s": steps / t_bare,
        "ratio": t_bare / t_env,
        "env_ms": 1e3 * t_env / steps,
        "bare_ms": 1e3 * t_bare / steps,
        "render_ms": 1e3 * t_render / steps,
        "physics_ms": 1e3 * t_phys / steps,
    }


def grasp_check(trials: int) -> tuple[int, list[float]]:
    from vf_lightning.envs.scripted import CalibratedCameraBaseline

    env = make_env(num_objects=1, action_space="xyz_yaw_grasp", seed=0)
    baseline = CalibratedCameraBaseline(env.config)
    heights = []
    for seed in range(trials):
        env.reset(seed=seed)
        gt = env.ground_truth()
        z0 = gt.object_positions[0, 2]
        pix = gt.object_pixels[0][:1]
        actions = baseline.plan(
            env.physics.targets, pix, pix, gt.camera_matrices[:1], gt.object_yaws[0], 0.12
        )
        closed = np.flatnonzero(actions[:, -1] > 0)
        for a in actions[: closed[-1] + 1]:
            env.step(a)
        for _ in range(5):  # hold it up for 5 more steps
            env.step(np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
        heights.append(float(env.ground_truth().object_positions[0, 2] - z0))
    env.close()
    return sum(h > 0.05 for h in heights), heights


def task_baselines(num_tasks: int) -> dict[str, tuple[float, float]]:
    from vf_lightning.envs import tasks

    setups = {
        "push": dict(num_objects=1, action_space="xyz_yaw_grasp"),
        "push (xy pusher)": dict(num_objects=1, action_space="xy"),
        "multiobj": dict(num_objects=2, action_space="xyz_yaw_grasp"),
        "relative": dict(num_objects=2, action_space="xyz_yaw_grasp"),
        "lift": dict(num_objects=1, action_space="xyz_yaw_grasp"),
        "cloth_fold": dict(num_objects=0, cloth=True, action_space="xyz_yaw_grasp"),
    }
    out = {}
    for name, kw in setups.items():
        family = name.split(" ")[0]
        env = make_env(seed=0, **kw)
        wins, wins_fixed = 0, 0
        for seed in range(num_tasks):
            for orientation in ("ground_truth", "fixed"):
                spec = tasks.make_task(family, env, seed=seed)
                tasks.scripted_baseline(env, spec, max_steps=60, orientation=orientation)
                ok = spec.evaluate(env)["success"]
                if orientation == "ground_truth":
                    wins += ok
                else:
                    wins_fixed += ok
        env.close()
        out[name] = (wins / num_tasks, wins_fixed / num_tasks)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100, help="env steps per timing run")
    parser.add_argument("--trials", type=int, default=20, help="seeded grasp trials")
    parser.add_argument("--tasks", type=int, default=0, help="tasks per family for the baseline")
    args = parser.parse_args()

    for space in ("xy", "xyz_yaw_grasp"):
        r = throughput(args.steps, space)
        print(
            f"[throughput] action_space={space}, 48x64, 2 cameras, {args.steps} steps: "
            f"env {r['env_steps_per_s']:.0f} steps/s ({r['env_ms']:.2f} ms/step) | bare "
            f"mj_step+Renderer {r['bare_steps_per_s']:.0f} steps/s ({r['bare_ms']:.2f} ms) | "
            f"ratio env/bare = {r['ratio']:.2f} (target >= 0.50) | bare render "
            f"{r['render_ms']:.2f} ms, bare physics {r['physics_ms']:.2f} ms per step"
        )
    lifted, heights = grasp_check(args.trials) if args.trials else (0, [0.0])
    print(
        f"[grasp] scripted baseline lifted the block > 5 cm in {lifted}/{args.trials} seeded "
        f"trials ({100 * lifted / args.trials:.0f}%, target >= 90%); lift heights (m): "
        f"min {min(heights):.3f}, median {np.median(heights):.3f}"
    )
    if args.tasks:
        for name, (gt_rate, fixed_rate) in task_baselines(args.tasks).items():
            print(
                f"[baseline] {name:18s} success {gt_rate:.0%} with ground-truth yaw, "
                f"{fixed_rate:.0%} with fixed yaw ({args.tasks} tasks)"
            )


if __name__ == "__main__":
    main()
