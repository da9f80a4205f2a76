"""CAML goal classifier: network shapes, the inner loop, second-order meta-gradients,
meta-training on tiny synthetic tasks, and the classifier planning cost."""

from __future__ import annotations

import math

import pytest
import torch

from vf_lightning.base import Goal, Rollout
from vf_lightning.models.caml import CAML, GoalClassifier, SpatialSoftArgmax, check_images
from vf_lightning.models.caml_module import CAMLModule
from vf_lightning.planning.classifier_cost import ClassifierCost, load_support_images


def dot_tasks(n: int, k: int, q: int, gen: torch.Generator, size: int = 12):
    """Tiny synthetic few-shot tasks: task ``d`` = one bright dot in compass sector ``d``
    around the image centre. Returns support ``[n, k, 3, s, s]``, query ``[n, 2q, 3, s, s]``
    (``q`` positives then ``q`` negatives from other sectors), labels ``[n, 2q]`` and the
    task directions ``[n]``."""
    total = k + 2 * q
    images = torch.full((n, total, 3, size, size), 0.2)
    labels = torch.zeros(n, total)
    dirs = torch.zeros(n, dtype=torch.long)
    c = (size - 1) / 2
    for t in range(n):
        d = int(torch.randint(8, (1,), generator=gen))
        dirs[t] = d
        for i in range(total):
            pos = i < k + q
            dd = d if pos else (d + 1 + int(torch.randint(7, (1,), generator=gen))) % 8
            ang = dd * math.pi / 4 + (float(torch.rand(1, generator=gen)) - 0.5) * 0.6
            r = c * (0.45 + 0.45 * float(torch.rand(1, generator=gen)))
            row, col = round(c - r * math.sin(ang)), round(c + r * math.cos(ang))
            images[t, i, :, row, col] = 1.0
            labels[t, i] = float(pos)
    return images[:, :k], images[:, k:], labels[:, k:], dirs


def tiny_caml(**kw) -> CAML:
    torch.manual_seed(0)
    net = GoalClassifier(conv_channels=(8, 8, 8), strides=(1, 1, 1), fc_widths=(16,))
    return CAML(net, **kw)


# ---------------------------------------------------------------------- network
def test_classifier_shapes_and_feature_points():
    net = GoalClassifier(conv_channels=(4, 6, 5), strides=(2, 1, 1), fc_widths=(7, 3))
    x = torch.rand(3, 3, 32, 32)
    assert net(x).shape == (3,)
    assert net.feature_points(x).shape == (3, 10)
    # 3 conv layers each LayerNorm (GroupNorm with one group) + ReLU, then 3 linear layers
    assert sum(isinstance(m, torch.nn.Conv2d) for m in net.convs) == 3
    assert sum(isinstance(m, torch.nn.GroupNorm) and m.num_groups == 1 for m in net.convs) == 3
    assert sum(isinstance(m, torch.nn.Linear) for m in net.fc) == 3


def test_spatial_soft_argmax_finds_the_peak():
    sa = SpatialSoftArgmax(temperature=0.01, learn_temperature=False)
    f = torch.zeros(1, 2, 9, 17)
    f[0, 0, 0, 16] = 10.0  # top-right
    f[0, 1, 8, 0] = 10.0  # bottom-left
    pts = sa(f)
    assert torch.allclose(pts, torch.tensor([[1.0, -1.0, -1.0, 1.0]]), atol=1e-3)


# ---------------------------------------------------------------------- inner loop
def test_adapt_changes_weights_and_fits_the_positives():
    caml = tiny_caml(inner_lr=0.5)
    caml.eval()
    support = dot_tasks(1, 5, 1, torch.Generator().manual_seed(0))[0][0]
    theta = {n: p.detach().clone() for n, p in caml.classifier.named_parameters()}
    fast = caml.adapt(support, num_steps=3)
    assert set(fast) == set(theta)
    assert any(not torch.equal(fast[n], theta[n]) for n in theta)
    # the parameters of the module are untouched (functional update)
    assert all(torch.equal(p, theta[n]) for n, p in caml.classifier.named_parameters())
    before = caml.inner_loss(support, theta).item()
    after = caml.inner_loss(support, fast).item()
    assert after < before
    assert (caml.predict(support, fast) > caml.predict(support)).all()


def test_outer_gradient_is_second_order_and_matches_finite_differences():
    torch.manual_seed(0)
    net = GoalClassifier(conv_channels=(2, 2, 2), strides=(1, 1, 1), fc_widths=(4,), zero_init_output=False).double()
    support, query, labels, _ = dot_tasks(2, 3, 2, torch.Generator().manual_seed(1), size=6)
    support, query, labels = support.double(), query.double(), labels.double()

    def meta_grad(first_order: bool) -> list[torch.Tensor]:
        caml = CAML(net, inner_lr=0.7, first_order=first_order).train()
        net.zero_grad()
        caml.meta_loss(support, query, labels)["loss"].backward()
        return [p.grad.clone() for p in net.parameters()]

    second, first = meta_grad(False), meta_grad(True)
    assert all(torch.isfinite(g).all() for g in second)
    assert sum((a - b).abs().sum() for a, b in zip(second, first)) > 1e-6

    # directional derivative of the meta-loss along a random direction v
    caml = CAML(net, inner_lr=0.7).train()
    v = [torch.randn_like(p) for p in net.parameters()]
    eps = 1e-5

    def loss_at(sign: float) -> float:
        with torch.no_grad():
            for p, d in zip(net.parameters(), v):
                p.add_(sign * eps * d)
        value = caml.meta_loss(support, query, labels)["loss"].item()
        with torch.no_grad():
            for p, d in zip(net.parameters(), v):
                p.sub_(sign * eps * d)
        return value

    numeric = (loss_at(1.0) - loss_at(-1.0)) / (2 * eps)
    analytic_2nd = sum((g * d).sum() for g, d in zip(second, v)).item()
    analytic_1st = sum((g * d).sum() for g, d in zip(first, v)).item()
    assert abs(analytic_2nd - numeric) < 1e-6 * max(1.0, abs(numeric))
    assert abs(analytic_1st - numeric) > 1e-4 * max(1.0, abs(numeric))


def test_learned_inner_lr_gets_a_gradient():
    caml = tiny_caml(learn_inner_lr=True).train()
    support, query, labels, _ = dot_tasks(2, 5, 2, torch.Generator().manual_seed(0))
    caml.meta_loss(support, query, labels)["loss"].backward()
    assert caml.log_inner_lrs.grad is not None and caml.log_inner_lrs.grad.abs().sum() > 0


def test_distance_head_step_moves_the_centre_to_the_examples_and_raises_their_logits():
    torch.manual_seed(0)
    net = GoalClassifier(conv_channels=(4, 4, 4), strides=(1, 1, 1), fc_widths=(6,), head="distance")
    caml = CAML(net, inner_lr=0.5).eval()
    support = dot_tasks(1, 5, 1, torch.Generator().manual_seed(0))[0][0]
    with torch.no_grad():
        hidden = net.fc[:-1](net.feature_points(support))  # [K, 6] features the head sees
    fast = caml.adapt(support, num_steps=1)
    centre0, centre1 = net.fc[-1].centre.detach(), fast["fc.1.centre"]
    # the positives' gradient points the centre at their mean feature
    step = centre1 - centre0
    to_mean = hidden.mean(0) - centre0
    assert torch.nn.functional.cosine_similarity(step, to_mean, dim=0) > 0.9
    assert (caml.predict(support, fast) > caml.predict(support)).all()
    with pytest.raises(ValueError, match="head must be 'linear' or 'distance'"):
        GoalClassifier(head="cosine")


def test_fc_inner_parameters_adapt_only_the_fully_connected_layers():
    caml = tiny_caml(inner_parameters="fc", learn_inner_lr=True)
    support, query, labels, _ = dot_tasks(2, 5, 2, torch.Generator().manual_seed(0))
    theta = dict(caml.classifier.named_parameters())
    for mode in ("eval", "train"):
        getattr(caml, mode)()
        fast = caml.adapt(support[0], num_steps=2)
        assert set(fast) == set(theta)
        for n in theta:
            changed = not torch.equal(fast[n].detach(), theta[n].detach())
            assert changed == n.startswith("fc."), n
    # meta-gradients still reach the (unadapted) convolutions through the features
    caml.train().meta_loss(support, query, labels)["loss"].backward()
    assert caml.classifier.convs[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="inner_parameters must be 'all' or 'fc', got 'conv'"):
        tiny_caml(inner_parameters="conv")


# ---------------------------------------------------------------------- meta-training
@pytest.fixture(scope="module")
def trained() -> CAML:
    """A tiny CAML meta-trained for 60 steps on synthetic dot tasks (~30 s on one core)."""
    torch.manual_seed(0)
    caml = tiny_caml(learn_inner_lr=True).train()
    opt = torch.optim.Adam(caml.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(60):
        support, query, labels, _ = dot_tasks(4, 5, 5, gen)
        out = caml.meta_loss(support, query, labels)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    return caml.eval()


def test_meta_training_makes_adaptation_beat_no_adaptation(trained: CAML):
    support, query, labels, _ = dot_tasks(32, 5, 5, torch.Generator().manual_seed(123))
    out = trained.meta_loss(support, query, labels, num_steps=1)
    assert out["accuracy_before"].item() == pytest.approx(0.5, abs=0.1)
    assert out["accuracy"].item() > out["accuracy_before"].item() + 0.1
    assert out["loss"].item() < out["loss_before"].item()


def _rollout_from_finals(finals: torch.Tensor, horizon: int = 3, views: int = 2) -> Rollout:
    m = finals.shape[0]
    images = torch.rand(m, horizon, views, *finals.shape[1:]) * 0.2
    images[:, -1, 1] = finals  # the classifier looks at view 1
    return Rollout(actions=torch.zeros(m, horizon, 2), images=images)


@pytest.mark.parametrize("mode", ["threshold", "neg_log"])
def test_cost_ranks_goal_arrangement_first(trained: CAML, mode: str):
    support, query, labels, _ = dot_tasks(6, 5, 5, torch.Generator().manual_seed(7))
    for t in range(6):
        cost = ClassifierCost(model=trained, support_images=support[t], view=1, mode=mode, num_steps=1)
        # two candidates: the first ends in the goal arrangement, the second does not
        pos, neg = query[t, labels[t] == 1], query[t, labels[t] == 0]
        c = cost(_rollout_from_finals(torch.stack([pos[0], neg[0]])), Goal())
        assert c.shape == (2,)
        ranked_right = c[0] < c[1] or (mode == "threshold" and c[0] == c[1] == 1.0)
        # over the whole query set positives cost less on average
        c_all = cost(_rollout_from_finals(torch.cat([pos, neg])), Goal())
        assert c_all[: len(pos)].mean() < c_all[len(pos) :].mean()
        if t < 3:
            assert ranked_right


@pytest.mark.parametrize("mode", ["threshold", "neg_log"])
def test_cost_values_follow_the_documented_formula(trained: CAML, mode: str):
    """threshold: ``1 - where(p >= thr, p, 0)``; neg_log: ``-log sigmoid(logit)``, with the
    logits recomputed independently of the cost (adapt once, predict the final view-1 frame)."""
    support, query, _, _ = dot_tasks(1, 5, 5, torch.Generator().manual_seed(11))
    rollout = _rollout_from_finals(query[0])
    fast = trained.adapt(support[0], num_steps=1)
    with torch.no_grad():
        logits = trained.predict(rollout.images[:, -1, 1].clamp(0, 1), fast)
    p = torch.sigmoid(logits)
    threshold = float(p.median())
    cost = ClassifierCost(model=trained, support_images=support[0], view=1, mode=mode, num_steps=1, threshold=threshold)
    c = cost(rollout, Goal())
    if mode == "neg_log":
        expected = -torch.log(torch.sigmoid(logits.double())).float()
    else:
        above = p >= threshold
        assert above.any() and (~above).any()  # values on both sides of the threshold
        expected = torch.where(above, 1.0 - p, torch.ones_like(p))
        assert torch.equal(c[~above], torch.ones(int((~above).sum())))
    torch.testing.assert_close(c, expected, rtol=1e-5, atol=1e-6)


def test_cost_takes_examples_from_goal_and_caches_adaptation(trained: CAML):
    support, query, labels, _ = dot_tasks(1, 5, 2, torch.Generator().manual_seed(3))
    cost = ClassifierCost(model=trained, view=1, mode="neg_log")
    examples = torch.stack([support[0], support[0]], dim=1)  # [K, V=2, C, H, W]
    rollout = _rollout_from_finals(query[0])
    c1 = cost(rollout, Goal(goal_examples=examples))
    fast = cost._cached_weights
    with torch.inference_mode():  # the planner calls costs in inference mode
        c2 = cost(rollout, Goal(goal_examples=examples))
    assert cost._cached_weights is fast
    assert torch.allclose(c1, c2)
    cost_b = ClassifierCost(model=trained, support_images=support[0], view=1, mode="neg_log")
    assert torch.allclose(cost_b(rollout, Goal()), c1)


def test_cost_readapts_when_the_goal_examples_change(trained: CAML):
    """The benchmark reuses one cost across tasks: new goal examples must not hit the cache."""
    support, query, _, dirs = dot_tasks(8, 5, 2, torch.Generator().manual_seed(5))
    a = 0
    b = next(t for t in range(1, 8) if dirs[t] != dirs[a])
    ex_a = torch.stack([support[a], support[a]], dim=1)  # [K, V=2, C, H, W]
    ex_b = torch.stack([support[b], support[b]], dim=1)
    rollout = _rollout_from_finals(torch.cat([query[a], query[b]]))
    cost = ClassifierCost(model=trained, view=1, mode="neg_log")
    c_a = cost(rollout, Goal(goal_examples=ex_a))
    weights_a = cost._cached_weights
    with torch.inference_mode():
        c_b = cost(rollout, Goal(goal_examples=ex_b))
    assert cost._cached_weights is not weights_a
    fresh_b = ClassifierCost(model=trained, view=1, mode="neg_log")(rollout, Goal(goal_examples=ex_b))
    torch.testing.assert_close(c_b, fresh_b)
    assert (c_b - c_a).abs().max() > 1e-3
    # and back to A: the A cost again, not B's cached weights
    torch.testing.assert_close(cost(rollout, Goal(goal_examples=ex_a)), c_a)


def test_module_checkpoint_round_trip_feeds_the_cost(tmp_path):
    module = CAMLModule(conv_channels=(4, 4, 4), fc_widths=(8,), test_inner_steps=2)
    import lightning.pytorch as pl

    trainer = pl.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(module)
    ckpt = tmp_path / "caml.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = CAMLModule.load_from_checkpoint(ckpt)
    assert loaded.hparams.conv_channels == (4, 4, 4) and loaded.caml.test_inner_steps == 2
    support = torch.rand(5, 3, 16, 16)
    cost = ClassifierCost(checkpoint=str(ckpt), support_images=support, view=0)
    rollout = Rollout(actions=torch.zeros(3, 2, 2), images=torch.rand(3, 2, 1, 3, 16, 16))
    c = cost(rollout, Goal())
    assert c.shape == (3,)
    # the checkpoint carries the weights: same cost as the in-memory model ...
    in_memory = ClassifierCost(model=module.caml, support_images=support, view=0)
    torch.testing.assert_close(c, in_memory(rollout, Goal()))
    # ... which a differently initialised classifier would not give
    torch.manual_seed(1)
    other = CAMLModule(conv_channels=(4, 4, 4), fc_widths=(8,), test_inner_steps=2)
    assert not torch.allclose(ClassifierCost(model=other.caml, support_images=support, view=0)(rollout, Goal()), c)


# ---------------------------------------------------------------------- bad input
def test_bad_images_are_named():
    with pytest.raises(TypeError, match="uint8"):
        check_images("images", torch.zeros(1, 3, 8, 8, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"\(3, 8, 8\)"):
        check_images("images", torch.zeros(3, 8, 8))
    with pytest.raises(ValueError, match="4 channels"):
        check_images("images", torch.zeros(1, 4, 8, 8), channels=3)
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\], got values in \[255, 255\]"):
        check_images("support_positives", torch.full((1, 3, 8, 8), 255.0))
    caml = tiny_caml()
    with pytest.raises(ValueError, match="support_positives"):
        caml.adapt(torch.zeros(5, 3, 8))
    with pytest.raises(RuntimeError, match="inference_mode"), torch.inference_mode():
        caml.adapt(torch.zeros(5, 3, 8, 8))
    with pytest.raises(ValueError, match="strides"):
        GoalClassifier(conv_channels=(4, 4, 4), strides=(1, 1))
    with pytest.raises(ValueError, match="inner_reduction must be 'sum' or 'mean', got 'max'"):
        CAML(GoalClassifier(), inner_reduction="max")
    with pytest.raises(ValueError, match="inner_lr must be > 0, got -1"):
        CAML(GoalClassifier(), inner_lr=-1)


def test_bad_cost_inputs_are_named(trained: CAML, tmp_path):
    with pytest.raises(ValueError, match="exactly one of checkpoint"):
        ClassifierCost()
    with pytest.raises(ValueError, match="'probability'"):
        ClassifierCost(model=trained, mode="probability")
    with pytest.raises(FileNotFoundError, match="missing.ckpt"):
        ClassifierCost(checkpoint="missing.ckpt")
    cost = ClassifierCost(model=trained, view=1)
    rollout = _rollout_from_finals(torch.rand(2, 3, 12, 12))
    with pytest.raises(ValueError, match="goal_examples"):
        cost(rollout, Goal())
    with pytest.raises(ValueError, match="view=1 is out of range"):
        cost(rollout, Goal(goal_examples=torch.rand(5, 1, 3, 12, 12)))
    with pytest.raises(ValueError, match=r"rollout.images must be \[M, H, V, C, Hh, Ww\], got shape \(2, 3, 12, 12\)"):
        cost(Rollout(actions=torch.zeros(2, 1, 2), images=torch.rand(2, 3, 12, 12)), Goal(goal_examples=torch.rand(5, 2, 3, 12, 12)))
    with pytest.raises(ValueError, match=r"\(16, 16\)"):
        cost(_rollout_from_finals(torch.rand(2, 3, 16, 16)), Goal(goal_examples=torch.rand(5, 2, 3, 12, 12)))
    with pytest.raises(ValueError, match=r"got shape \(5, 12, 12\)"):
        load_support_images(torch.rand(5, 12, 12))
    u8 = torch.randint(0, 256, (5, 12, 16, 3), dtype=torch.uint8)  # [K, H, W, C] as rendered, not square
    expected = u8.permute(0, 3, 1, 2).float() / 255.0
    assert torch.equal(load_support_images(u8), expected) and load_support_images(u8).shape == (5, 3, 12, 16)
    import numpy as np

    np.save(tmp_path / "support.npy", u8.numpy())
    torch.save(expected, tmp_path / "support.pt")
    assert torch.equal(load_support_images(tmp_path / "support.npy"), expected)
    assert torch.equal(load_support_images(str(tmp_path / "support.pt")), expected)
    with pytest.raises(FileNotFoundError, match="support_images file '.*nowhere.npy' does not exist"):
        load_support_images(tmp_path / "nowhere.npy")
    (tmp_path / "support.png").write_bytes(b"")
    with pytest.raises(ValueError, match="must end in .npy or .pt"):
        load_support_images(tmp_path / "support.png")


def test_costs_build_through_the_registry(trained: CAML):
    from vf_lightning import registry
    from vf_lightning.planning.latent_cost import LatentDistanceCost

    support = torch.rand(5, 3, 12, 12)
    cost = registry.build("costs", {"name": "classifier", "model": trained, "support_images": support, "mode": "neg_log"})
    assert isinstance(cost, ClassifierCost) and cost.mode == "neg_log"
    from vf_lightning.models.dsae import DeepSpatialAutoencoder

    latent = registry.build(
        "costs",
        {
            "class_path": "vf_lightning.planning.latent_cost.LatentDistanceCost",
            "init_args": {"model": DeepSpatialAutoencoder(conv_channels=(4, 4, 2), kernel_sizes=(3, 3, 3))},
        },
    )
    assert isinstance(latent, LatentDistanceCost)
