r"""CAML few-shot goal classifier: meta-training speed and few-shot accuracy on held-out tasks.

Usage (single-threaded by default, the machine is shared)::

    # time meta-training and evaluate what it learned in that budget
    python benchmarks/bench_caml.py --config configs/caml.yaml --train_steps 20
    # evaluate a checkpoint written by `python -m vf_lightning fit --config configs/caml.yaml`
    python benchmarks/bench_caml.py --config configs/caml.yaml --checkpoint path/to/last.ckpt \
        --dsae_steps 200

Data and model settings come from the config's ``data`` / ``model`` init args (the data set
is rendered on first use). Evaluation uses the validation split (held-out objects by
default): every task is adapted from its ``K`` support positives and scored on its query
positives and negatives (balanced, so chance accuracy is 0.5). Printed per method:
accuracy at p = 0.5 (classifier only) and the ranking AUC (probability that a positive scores
better than a negative — what a planning cost needs), next to two training-free baselines
that use the same support examples: pixel distance (−min MSE to a support image) and DSAE
latent distance (−min feature-point distance; the DSAE is trained here on the training
split for ``--dsae_steps`` batches).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
import yaml


def auc(pos: torch.Tensor, neg: torch.Tensor) -> float:
    """P(score of a positive > score of a negative), ties count half."""
    diff = pos[:, None] - neg[None, :]
    return float((diff > 0).float().mean() + 0.5 * (diff == 0).float().mean())


def evaluate(caml, loader, steps_list: list[int], dsae=None) -> dict[str, float]:
    """Accuracy/AUC before and after adaptation, pixel-distance and DSAE AUCs, over all tasks."""
    caml.eval()
    sums: dict[str, float] = {}
    n = 0
    for batch in loader:
        support, query, labels = batch["support"], batch["query"], batch["query_labels"]
        for t in range(support.shape[0]):
            pos, neg = labels[t] == 1, labels[t] == 0
            rows: dict[str, float] = {}
            with torch.no_grad():
                before = caml.predict(query[t])
            rows["acc_before"] = float(((before > 0) == pos).float().mean())
            rows["auc_before"] = auc(before[pos], before[neg])
            for steps in steps_list:
                fast = caml.adapt(support[t], num_steps=steps)
                with torch.no_grad():
                    logits = caml.predict(query[t], fast)
                rows[f"acc_after_{steps}"] = float(((logits > 0) == pos).float().mean())
                rows[f"auc_after_{steps}"] = auc(logits[pos], logits[neg])
            mse = ((query[t][:, None] - support[t][None]) ** 2).mean((-3, -2, -1)).min(1).values
            rows["auc_pixel_distance"] = auc(-mse[pos], -mse[neg])
            if dsae is not None:
                with torch.no_grad():
                    dist = torch.cdist(dsae.feature_points(query[t]), dsae.feature_points(support[t])).min(1).values
                rows["auc_dsae"] = auc(-dist[pos], -dist[neg])
            for k, v in rows.items():
                sums[k] = sums.get(k, 0.0) + v
            n += 1
    return {k: v / n for k, v in sums.items()} | {"tasks": n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default="configs/caml.yaml")
    parser.add_argument("--checkpoint", default=None, help="evaluate this CAMLModule checkpoint")
    parser.add_argument("--train_steps", type=int, default=20, help="meta-steps to time (no checkpoint)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--data_dir", default=None, help="override data.init_args.data_dir")
    parser.add_argument("--eval_split", choices=["val", "train"], default="val",
                        help="val: held-out tasks (held-out objects by default); train: the meta-training pairs")
    parser.add_argument("--dsae_steps", type=int, default=0, help="train the DSAE baseline this many batches (0: skip)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    from vf_lightning.data.relative import RelativeTasksDataModule
    from vf_lightning.models.caml_module import CAMLModule

    cfg = yaml.safe_load(Path(args.config).read_text())
    data_args = dict(cfg["data"]["init_args"])
    if args.data_dir:
        data_args["data_dir"] = args.data_dir
    dm = RelativeTasksDataModule(**data_args)
    t0 = time.perf_counter()
    dm.prepare_data()
    prep_s = time.perf_counter() - t0
    dm.setup("fit")
    print(f"torch threads: {torch.get_num_threads()} (set with --threads; the machine is shared)")
    print(f"data: {dm.data_dir} ready in {prep_s:.1f} s; train tasks {len(dm.train_set.tasks)}, "
          f"held-out tasks {len(dm.val_set.tasks)} (objects: {dm.specs['val'].object_split})")

    if args.checkpoint:
        module = CAMLModule.load_from_checkpoint(args.checkpoint, map_location="cpu")
        print(f"model: {args.checkpoint}")
    else:
        module = CAMLModule(**cfg["model"]["init_args"])
        opt = module.configure_optimizers()
        module.train()
        times = []
        it = iter(dm.train_dataloader())
        for _ in range(args.train_steps):
            try:
                batch = next(it)
            except StopIteration:
                it = iter(dm.train_dataloader())
                batch = next(it)
            t = time.perf_counter()
            out = module.caml.meta_loss(batch["support"], batch["query"], batch["query_labels"])
            opt.zero_grad()
            out["loss"].backward()
            opt.step()
            times.append(time.perf_counter() - t)
        steady = times[1:] or times
        print(f"meta-train: {args.train_steps} steps of {dm.meta_batch_size} tasks "
              f"({dm.support_size} support + {dm.query_positives}+{dm.query_negatives} query, "
              f"{data_args.get('image_height', 48)}x{data_args.get('image_width', 64)}): "
              f"{sum(steady) / len(steady):.2f} s/step (median {sorted(steady)[len(steady) // 2]:.2f}), "
              f"first step {times[0]:.2f} s")
        print(f"  -> the config's {cfg['trainer'].get('max_epochs', '?')} epochs x "
              f"{dm.tasks_per_epoch // dm.meta_batch_size} steps would take "
              f"{sum(steady) / len(steady) * cfg['trainer'].get('max_epochs', 1) * dm.tasks_per_epoch / dm.meta_batch_size / 60:.1f} min "
              "(+ validation)")

    dsae = None
    if args.dsae_steps > 0:
        from vf_lightning.models.dsae import DSAEModule

        dsae_module = DSAEModule()
        opt = dsae_module.configure_optimizers()
        it = iter(dm.train_dataloader())
        t = time.perf_counter()
        for _ in range(args.dsae_steps):
            try:
                batch = next(it)
            except StopIteration:
                it = iter(dm.train_dataloader())
                batch = next(it)
            loss = dsae_module._loss(DSAEModule.images_of(batch))
            opt.zero_grad()
            loss.backward()
            opt.step()
        print(f"DSAE baseline: {args.dsae_steps} batches in {time.perf_counter() - t:.1f} s, "
              f"final reconstruction MSE {loss.item():.4f}")
        dsae = dsae_module.dsae.eval()

    steps_list = sorted({1, module.caml.train_inner_steps, module.caml.test_inner_steps})
    t = time.perf_counter()
    if args.eval_split == "val":
        loader = dm.val_dataloader()
    else:
        from torch.utils.data import DataLoader

        train_fixed = dm._dataset("train", random=False, num_tasks=None)
        loader = DataLoader(train_fixed, batch_size=dm.meta_batch_size)
    res = evaluate(module.caml, loader, steps_list, dsae)
    eval_s = time.perf_counter() - t
    print(f"{args.eval_split} evaluation: {res['tasks']} tasks in {eval_s:.1f} s; chance accuracy 0.500, chance AUC 0.500")
    print(f"{'method':<34}{'accuracy':>10}{'AUC':>8}")
    print(f"{'classifier, no adaptation':<34}{res['acc_before']:>10.3f}{res['auc_before']:>8.3f}")
    for s in steps_list:
        print(f"{f'classifier, {s} inner step(s)':<34}{res[f'acc_after_{s}']:>10.3f}{res[f'auc_after_{s}']:>8.3f}")
    print(f"{'pixel distance to support':<34}{'-':>10}{res['auc_pixel_distance']:>8.3f}")
    if "auc_dsae" in res:
        print(f"{'DSAE latent distance to support':<34}{'-':>10}{res['auc_dsae']:>8.3f}")


if __name__ == "__main__":
    main()
