r"""Does the block's rotation explain the registration tracker's error? Rotate the reference.

The registration network searches over translations, and both of its references (the start
image and the push goal image) show the designated object at its start yaw. When a push turns
the block, the tracked point drifts (``replay_trackers.py`` splits the error by the rotation).
This probe replays recorded episodes of a row (``OUTPUT_DIR:ROW`` or a row archive's
``FILE.json:LABEL``) and, at the chosen steps (default: every replanning step), registers the
current frame to the *start* image rotated in the image plane about its designated pixel by
each of ``--angles`` degrees.
Per view it prints the error (px) against the simulator's pixel at each angle, and two
candidate ways of choosing an angle without the simulator:

* ``photometric``: the angle with the smallest photometric error (what eq. 4's lambda weighs);
* ``two-view``: the pair of angles (one per view) whose estimates, deprojected with the
  calibrated cameras onto the horizontal plane of the designated point (its height
  triangulated from the two designated pixels at the start), lie closest together; and the
  same with one angle for both views (what ``--turn yaw`` is for).

``--turn yaw`` turns the table plane instead, about the vertical through the designated point,
and maps the turn into each view with its calibrated camera (a homography, as
``RegistrationTracker(yaw_hypotheses=...)`` does): one hypothesis is then one yaw for both views.

    python benchmarks/rotated_reference_probe.py --row benchmarks/results/rows_push_seed1_s39.json:registration_seed1 \
        --registration_checkpoint runs/registration/tensorboard/version_0/checkpoints/last.ckpt \
        --tasks 5:6 --steps 0 12 18 24 30 36 --output benchmarks/results/rotated_reference_seed1_task5_s41.json

Over many episodes (``--tasks 0:50``, every replan) it prints, per bin of the object's rotation
since the start, the mean error of the unrotated reference, of the best angle (what a perfect
selector would reach) and of the two selectors. It is a diagnostic, not a tracker: no angle is
chosen for the controller.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import replay_cli


def rotate_about(images: torch.Tensor, centres: torch.Tensor, degrees: float) -> torch.Tensor:
    """``images [V, C, H, W]`` rotated in the image plane by ``degrees`` about ``centres [V, 2]``
    (row, col): the output at ``x`` samples the input at ``c + R(degrees) (x - c)`` (bilinear;
    outside the frame the border repeats), i.e. a clockwise turn on screen
    (:func:`~vf_lightning.models.registration_module.rotate_about_centres` by ``-degrees``)."""
    from vf_lightning.models.registration_module import rotate_about_centres

    v = images.shape[0]
    return rotate_about_centres(images.float(), torch.full((v,), -float(degrees)), centres.float())


def two_view_gaps(points: np.ndarray, matrices: np.ndarray, z: float) -> np.ndarray:
    """``points [A, 2, 2]`` (angle, view, row/col) -> ``[A, A]``: the distance (m) on the plane
    at height ``z`` between view 0's estimate at angle ``i`` and view 1's at angle ``j``, both
    deprojected with the calibrated cameras. The two-view pick is its argmin."""
    from vf_lightning.envs.cameras import deproject_to_plane

    xy = np.array([[deproject_to_plane(points[a, v], matrices[v], z)[:2] for v in range(2)] for a in range(points.shape[0])])
    return np.linalg.norm(xy[:, None, 0] - xy[None, :, 1], axis=-1)


def main(argv: list[str] | None = None) -> int:
    p = replay_cli.replay_parser(__doc__, output_help="write the per-step errors as JSON here",
                                 default_config=("configs/benchmark/push_cpu.yaml", "configs/benchmark/overlays/search_both.yaml"),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--registration_checkpoint", required=True, help="registration .ckpt")
    p.add_argument("--steps", type=int, nargs="+", default=None,
                   help="environment steps at which to probe (0 = the start; default: every replanning step)")
    p.add_argument("--quiet", action="store_true", help="print only the summary, not every probed step")
    p.add_argument("--angles", type=float, nargs="+", default=[-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 40.0],
                   help="image-plane rotations of the start image (degrees); must include 0")
    p.add_argument("--turn", choices=("image", "yaw"), default="image",
                   help="image: turn the start image in the image plane about the designated pixel, by the same "
                        "angle in every view; yaw: turn the table plane through the designated point about the "
                        "vertical, mapped into each view by its calibrated camera (a homography)")
    args = p.parse_args(argv)
    try:
        if 0.0 not in args.angles:
            raise ValueError(f"--angles must include 0 (the paper's unrotated reference), got {args.angles}")
        cfg, results = replay_cli.load_row(args)
        if args.steps is not None:
            last = min(len(r["actions"]) for r in results.values())
            bad = [s for s in args.steps if not 0 <= s < last]
            if bad:
                raise ValueError(f"--steps {bad}: the episodes have steps 0..{last - 1}")
        registration = bm.registration_model(cfg, args.registration_checkpoint)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        p.error(str(exc))
    steps = set(args.steps) if args.steps is not None else None
    tasks = []
    for index in sorted(results):
        try:
            records = probe_task(cfg, results[index], registration, args.angles, steps, quiet=args.quiet, turn=args.turn)
        except ValueError as exc:
            p.error(str(exc))
        tasks.append({"task_index": index, "success": bool(results[index]["success"]), **records})
    summary = summarize(tasks)
    print(markdown(summary))
    replay_cli.write_output(args, argv, summary, tasks, angles=args.angles)
    return 0


#: the per-view errors the summary compares
KINDS = ("unrotated", "best", "photometric_pick_error", "two_view_pick_error", "same_angle_pick_error")


def summarize(tasks: list[dict]) -> dict:
    """Per bin of ``benchmark.ROTATION_BINS`` (the rotation since the start, over the probed steps
    after step 0): the number of probes and the mean of each of :data:`KINDS` over them."""
    binned: dict[str, list[dict]] = {}
    for r in (r for t in tasks for r in t["steps"] if r["step"] > 0):
        binned.setdefault(bm.rotation_bin(r["rotation_deg"]), []).append(r)
    return {span: {"probes": len(binned[span]), **{k: float(np.mean([r[k] for r in binned[span]])) for k in KINDS}}
            for span in bm.ROTATION_BIN_LABELS if span in binned}


def markdown(summary: dict) -> str:
    lines = ["| object's rotation since the start (deg) | probes | error (px, mean over views): unrotated | best angle | photometric pick "
             "| two-view pick | two-view pick, one angle for both views |",
             "|---|---|---|---|---|---|---|"]
    for span, s in summary.items():
        lines.append(f"| {span} | {s['probes']} | {s['unrotated']:.2f} | {s['best']:.2f} | {s['photometric_pick_error']:.2f} "
                     f"| {s['two_view_pick_error']:.2f} | {s['same_angle_pick_error']:.2f} |")
    return "\n".join(lines)


def yaw_references(start: torch.Tensor, designated: torch.Tensor, matrices: np.ndarray, angles: list[float]):
    """The start images ``[V, C, H, W]`` with the table plane through the (first) designated
    point turned by each of ``angles`` (degrees, yaw), and that pixel moved with it:
    ``[A, V, C, H, W]``, ``[A, V, 1, 2]`` (``planning.trackers.turn_about_points``)."""
    from vf_lightning.planning.trackers import turn_about_points

    turned = [turn_about_points(start, designated[:, :1], matrices, a) for a in angles]
    return torch.stack([t[0][0] for t in turned]), torch.stack([t[1][0].unsqueeze(1) for t in turned])


def probe_task(cfg, result: dict, registration, angles: list[float], steps: set[int] | None, quiet: bool = False,
               turn: str = "image") -> dict:
    """The probes of one recorded episode at ``steps`` (``None``: every replanning step):
    ``{"camera_matrices", "designated_point" (triangulated at the start), "steps": [...]}``."""
    from vf_lightning.envs.cameras import triangulate
    from vf_lightning.planning.trackers import GroundTruthTracker

    env, task, obs = bm.replay_start(cfg, result)
    objects = list(task.designated_objects)
    designated = torch.as_tensor(task.designated_pixels, dtype=torch.float32)  # [V, P, 2]
    if designated.shape[0] != 2:
        env.close()
        raise ValueError(f"the two-view pick needs 2 views; task {result['task_index']} has {designated.shape[0]}")
    start = obs.images.float()
    truth = GroundTruthTracker(objects)
    true_pixels = truth.reset(obs, designated, designated).pixels
    matrices = np.asarray(obs.ground_truth.camera_matrices)
    centre = triangulate(designated[:, 0].numpy(), matrices)
    height = float(centre[2])
    yaw0 = np.asarray(obs.ground_truth.object_yaws, dtype=np.float64)[objects]
    zero = angles.index(0.0)
    if turn == "image":
        references = torch.stack([rotate_about(start, designated[:, 0], a) for a in angles])  # [A, V, C, H, W]
        reference_points = designated.unsqueeze(0).expand(len(angles), -1, -1, -1)  # [A, V, P, 2]
    else:  # the table plane turned about the designated point, seen by each calibrated camera
        references, reference_points = yaw_references(start, designated, matrices, angles)
    records = []
    for step, action in enumerate(np.asarray(result["actions"], dtype=np.float64)):
        if (step in steps) if steps is not None else step % cfg.planner.replan_every == 0:
            located, photometric_errors = registration.track(obs.images.float(), references, reference_points)
            points = located[:, :, 0]  # [A, V, 2]
            errors = (points - true_pixels[:, 0].unsqueeze(0)).norm(dim=-1)  # [A, V]
            photometric = photometric_errors[:, :, 0].argmin(dim=0)  # [V]
            gaps = two_view_gaps(points.numpy(), matrices, height)
            a0, a1 = (int(i) for i in np.unravel_index(int(gaps.argmin()), gaps.shape))
            same = int(np.diag(gaps).argmin())  # one angle for both views
            record = {
                "step": step, "rotation_deg": bm.rotation_since(obs.ground_truth.object_yaws, objects, yaw0),
                "error_by_angle": errors.T.tolist(),  # [V][A]
                "unrotated": float(errors[zero].mean()), "best": float(errors.min(dim=0).values.mean()),
                "best_angle": [angles[int(i)] for i in errors.argmin(dim=0)],
                "photometric_pick": [angles[int(i)] for i in photometric],
                "photometric_pick_error": float(np.mean([float(errors[int(photometric[v]), v]) for v in range(errors.shape[1])])),
                "two_view_pick": [angles[a0], angles[a1]],
                "two_view_pick_error": float((errors[a0, 0] + errors[a1, 1]) / 2), "two_view_gap_m": float(gaps[a0, a1]),
                "unrotated_two_view_gap_m": float(gaps[zero, zero]),
                "same_angle_pick": angles[same], "same_angle_pick_error": float(errors[same].mean()),
                "same_angle_gaps_m": np.diag(gaps).tolist(),  # [A]
                "points": points.tolist(), "true_pixel": true_pixels[:, 0].tolist(),  # [A][V][2], [V][2]
                "photometric_errors": photometric_errors[:, :, 0].tolist(),  # [A][V]
                "signed_rotation_deg": bm.signed_rotation_since(obs.ground_truth.object_yaws, objects, yaw0),
            }
            records.append(record)
            if not quiet:
                print(f"task {result['task_index']} step {step} (object turned {record['rotation_deg']:.1f} deg)")
                for v in range(errors.shape[1]):
                    print(f"  view {v}: error by angle " + " ".join(f"{a:+g}:{e:.1f}" for a, e in zip(angles, errors[:, v].tolist()))
                          + f" | best at {record['best_angle'][v]:+g}, photometric pick {record['photometric_pick'][v]:+g}, "
                          + f"two-view pick {record['two_view_pick'][v]:+g}")
        obs = bm.observation_of(env, env.step(action))
        true_pixels = truth.update(obs, None, None).pixels
    env.close()
    return {"camera_matrices": matrices.tolist(), "designated_point": centre.tolist(), "steps": records}


if __name__ == "__main__":
    sys.exit(main())
