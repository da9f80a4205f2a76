r"""Rules for picking a yaw hypothesis, compared offline on recorded probes.

``rotated_reference_probe.py --turn yaw`` registers every replan's frame to the start image
turned by each of a list of yaws and records, per angle and view, the registered pixel, with
the true pixel and the calibrated cameras. Every pick rule below sees what the tracker sees
(each angle's pixels, hence the two views' plane-point residual of
``RegistrationTracker(yaw_hypotheses=...)``, and its own earlier picks) and is scored by the
error of the pixels it returns, so a rule can be judged before it goes into the tracker:

* ``unrotated``: 0 degrees (the paper's tracker); ``oracle``: the angle with the least error;
* ``greedy``: the tracker's rule, least residual plus ``prior`` px per 10 degrees from the last
  pick, optionally only within ``window`` degrees of it (``yaw_window_deg``);
* ``filter``: a forward (HMM) filter over the angles, a Gaussian turn of ``sigma`` degrees per
  replan and a likelihood ``exp(-residual / tau)``, picking the most probable angle;
* ``soft``: no pick, the mean of every angle's pixels weighted by ``exp(-score / tau)`` (score
  as ``greedy``'s);
* ``photometric``: the least photometric error of the registration (the mean over views of
  what eq. 4's lambda weighs), and ``residual x photometric``: the least product of the two
  (``greedy``'s score times the photometric error: neither's units matter to the argmin).

Per rule: the mean and median error (px, the mean over views) over the replans after the
first, and the median where the object had turned 15 degrees or more and more than 30.

    python benchmarks/yaw_pick_offline.py --probe Y_SEED2.json Y_SEED1.json Y_RETRAIN.json \
        --output benchmarks/results/yaw_pick_offline_s44.json

where each ``Y_*.json`` is ``rotated_reference_probe.py --turn yaw --angles -60 -50 ... 60`` on one
registration row (session 44: ``benchmarks/planning_results.md``; the probes, 4 MB each, are
not archived). ``--angles`` restricts the rules to a subset of the probed angles.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vf_lightning.envs.cameras import plane_point_fit


def load_probe(path: str, keep: list[float] | None) -> tuple[np.ndarray, list[list[dict]]]:
    """The probe's angles (those in ``keep``) and, per episode and replan, each angle's pixels
    ``[A, V, 2]``, its two-view residual ``[A]`` (px), its photometric error ``[A]`` (the mean
    over views), the true pixels and the object's rotation."""
    data = json.loads(Path(path).read_text())
    argv = data["argv"]
    if "--turn" not in argv or argv[argv.index("--turn") + 1] != "yaw":
        raise ValueError(f"--probe {path}: not a rotated_reference_probe.py --turn yaw output (argv {argv})")
    tasks = data["tasks"]
    count = len(tasks[0]["steps"][0]["points"])
    angles = np.array([float(a) for a in argv[argv.index("--angles") + 1:argv.index("--angles") + 1 + count]])
    chosen = np.ones(count, bool) if keep is None else np.isin(angles, keep)
    if keep is not None and chosen.sum() != len(set(keep)):
        raise ValueError(f"--angles {keep}: {path} probed {angles.tolist()}")
    episodes = []
    for t in tasks:
        matrices = np.asarray(t["camera_matrices"], dtype=np.float64)
        height = float(np.asarray(t["designated_point"], dtype=np.float64).reshape(-1, 3)[0, 2])
        steps = []
        for s in t["steps"]:
            points = np.asarray(s["points"], dtype=np.float64)[chosen]
            residual = np.array([plane_point_fit(p, matrices, height)[1].mean() for p in points])
            photometric = np.asarray(s["photometric_errors"], dtype=np.float64)[chosen].mean(axis=1)
            steps.append({"points": points, "residual": residual, "photometric": photometric,
                          "true": np.asarray(s["true_pixel"], dtype=np.float64),
                          "rotation_deg": abs(float(s["rotation_deg"]))})
        episodes.append(steps)
    return angles[chosen], episodes


def error(pixels: np.ndarray, true: np.ndarray) -> float:
    return float(np.linalg.norm(pixels - true, axis=-1).mean())


def greedy_score(angles: np.ndarray, step: dict, last: float | None, prior: float) -> np.ndarray:
    """The tracker's score per angle: the two-view residual plus ``prior`` px per 10 degrees
    from the last pick (0 at the start)."""
    return step["residual"] + prior * np.abs(angles - (0.0 if last is None else last)) / 10.0


def greedy(prior: float, window: float | None = None):
    def pick(angles, step, last):
        last = 0.0 if last is None else last
        score = greedy_score(angles, step, last, prior)
        if window is not None:
            score = np.where(np.abs(angles - last) <= window + 1e-6, score, np.inf)
        j = int(score.argmin())
        return step["points"][j], float(angles[j])
    return pick


def forward_filter(sigma: float, tau: float):
    def pick(angles, step, belief):
        if belief is None:
            belief = (angles == 0).astype(float) if (angles == 0).any() else np.ones(len(angles))
        turn = np.exp(-0.5 * ((angles[:, None] - angles[None, :]) / sigma) ** 2)
        belief = (turn / turn.sum(0, keepdims=True)) @ (belief / belief.sum())
        belief = belief * np.exp(-(step["residual"] - step["residual"].min()) / tau)
        return step["points"][int(belief.argmax())], belief
    return pick


def soft(tau: float, prior: float):
    def pick(angles, step, last):
        score = greedy_score(angles, step, last, prior)
        w = np.exp(-(score - score.min()) / tau)
        w /= w.sum()
        return (w[:, None, None] * step["points"]).sum(0), float((w * angles).sum())
    return pick


def photometric(prior: float, times_residual: bool):
    def pick(angles, step, last):
        score = step["photometric"] * (greedy_score(angles, step, last, prior) if times_residual else 1.0)
        j = int(score.argmin())
        return step["points"][j], float(angles[j])
    return pick


def rules() -> dict:
    out = {"unrotated": lambda a, s, st: (s["points"][int(np.abs(a).argmin())], None),
           "oracle": lambda a, s, st: (s["points"][int(np.argmin([error(p, s["true"]) for p in s["points"]]))], None)}
    for prior in (0.0, 0.2):
        out[f"greedy prior {prior:g}"] = greedy(prior)
    out["greedy prior 0.2 window 20"] = greedy(0.2, 20.0)
    for sigma, tau in ((10.0, 0.1), (20.0, 0.4)):
        out[f"filter sigma {sigma:g} tau {tau:g}"] = forward_filter(sigma, tau)
    for tau, prior in ((0.1, 0.0), (0.2, 0.0), (0.2, 0.2)):
        out[f"soft tau {tau:g} prior {prior:g}"] = soft(tau, prior)
    out["photometric"] = photometric(0.0, False)
    for prior in (0.0, 0.2):
        out[f"residual x photometric, prior {prior:g}"] = photometric(prior, True)
    return out


def score(probes: list[tuple[np.ndarray, list[list[dict]]]]) -> dict:
    result = {}
    for name, rule in rules().items():
        errors, turned = [], []
        for angles, episodes in probes:
            for steps in episodes:
                state = None
                for i, step in enumerate(steps):
                    pixels, state = rule(angles, step, state)
                    if i > 0:  # the first replan is the start itself
                        errors.append(error(pixels, step["true"]))
                        turned.append(step["rotation_deg"])
        e, r = np.array(errors), np.array(turned)
        result[name] = {"replans": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
                        "median_turned_15": float(np.median(e[r >= 15.0])) if (r >= 15.0).any() else None,
                        "median_turned_30": float(np.median(e[r > 30.0])) if (r > 30.0).any() else None}
    return result


def markdown(result: dict) -> str:
    def f(x):
        return "-" if x is None else f"{x:.2f}"
    lines = ["| rule | replans | mean (px) | median | median, turned >= 15 deg | median, turned > 30 deg |", "|---|---|---|---|---|---|"]
    for name, s in result.items():
        lines.append(f"| {name} | {s['replans']} | {s['mean']:.2f} | {s['median']:.2f} | {f(s['median_turned_15'])} | {f(s['median_turned_30'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--probe", nargs="+", required=True, help="rotated_reference_probe.py --turn yaw JSON outputs (pooled)")
    p.add_argument("--angles", type=float, nargs="+", default=None, help="the hypotheses the rules may pick (default: every probed angle)")
    p.add_argument("--output", default=None, help="write the table as JSON here")
    args = p.parse_args(argv)
    try:
        probes = [load_probe(f, args.angles) for f in args.probe]
    except (ValueError, FileNotFoundError, KeyError) as exc:
        p.error(str(exc))
    result = score(probes)
    print(markdown(result))
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"argv": list(argv if argv is not None else sys.argv[1:]), "rules": result}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
