"""SNA/DNA predictor: layers, shapes, masks, pixel-distribution advection, rollout."""

from __future__ import annotations

import pytest
import torch

from vf_lightning.models.layers import (
    ConvLSTMCell,
    ConvNormReLU,
    Downsample,
    Upsample,
    tile_concat,
    warp,
)
from vf_lightning.models.sna import SNAPredictor, blend, composite, normalize_distributions

torch.set_num_threads(1)


def tiny(variant: str = "sna", **kw) -> SNAPredictor:
    torch.manual_seed(0)
    return SNAPredictor(action_dim=4, ngf=4, variant=variant, **kw)


def one_hot(
    b: int, v: int, pixels: list[tuple[int, int]], h: int = 32, w: int = 32
) -> torch.Tensor:
    maps = torch.zeros(b, v, len(pixels), h, w)
    for i, (r, c) in enumerate(pixels):
        maps[:, :, i, r, c] = 1.0
    return maps


def test_layers_shapes_and_norms():
    x = torch.randn(2, 5, 16, 16)
    a = torch.randn(2, 3)
    assert tile_concat(x, a).shape == (2, 8, 16, 16)
    assert torch.equal(tile_concat(x, a)[:, 5:, 7, 3], a)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        tile_concat(x, torch.randn(3, 3))
    y = ConvNormReLU(5, 6, 3)(x)
    assert y.shape == (2, 6, 16, 16) and (y >= 0).all()
    assert Downsample()(x).shape == (2, 5, 8, 8)
    assert torch.allclose(Downsample()(x)[0, 0, 0, 0], x[0, 0, :2, :2].mean())
    with pytest.raises(ValueError, match=r"\(15, 16\)"):
        Downsample()(torch.randn(1, 1, 15, 16))
    assert Upsample()(x).shape == (2, 5, 32, 32)
    with pytest.raises(ValueError, match="kernel_size must be odd.*got 4"):
        ConvNormReLU(5, 6, 4)


def test_conv_lstm_cell_state_and_instance_norm():
    cell = ConvLSTMCell(3, 4, kernel_size=5)
    x = torch.randn(2, 3, 8, 8)
    h, (h2, c) = cell(x)
    assert h.shape == c.shape == (2, 4, 8, 8) and h is h2
    # the cell state is instance-normalised per channel (zero mean over space, affine at init)
    assert torch.allclose(c.mean(dim=(-2, -1)), torch.zeros(2, 4), atol=1e-5)
    h_next, _ = cell(x, (h, c))
    assert not torch.allclose(h_next, h)  # the state is used
    assert (h.abs() <= 1).all()


def test_forward_shapes_and_masks_normalised():
    for variant, num_masks in (("sna", 10), ("dna", 8)):
        net = tiny(variant)
        images = torch.rand(2, 5, 2, 3, 32, 32)
        out = net(
            images, torch.randn(2, 4, 4), pixel_distributions=one_hot(2, 2, [(5, 5), (20, 9)])
        )
        assert out.images.shape == (2, 4, 2, 3, 32, 32)
        assert out.masks.shape == (2, 4, 2, num_masks, 32, 32)
        assert out.flows.shape == (2, 4, 2, 8, 2, 32, 32)
        assert out.pixel_distributions.shape == (2, 4, 2, 2, 32, 32)
        assert torch.allclose(out.masks.sum(dim=3), torch.ones(2, 4, 2, 32, 32), atol=1e-5)
        assert (out.masks >= 0).all()
        assert torch.allclose(
            out.pixel_distributions.sum(dim=(-2, -1)), torch.ones(2, 4, 2, 2), atol=1e-5
        )
        assert (out.pixel_distributions >= 0).all()


def test_input_validation_names_bad_values():
    net = tiny()
    with pytest.raises(ValueError, match=r"\(2, 3, 4\)"):
        net(torch.rand(2, 4, 1, 3, 32, 32), torch.randn(2, 3, 3))
    with pytest.raises(ValueError, match=r"\(30, 32\)"):
        net(torch.rand(2, 4, 1, 3, 30, 32), torch.randn(2, 3, 4))
    with pytest.raises(ValueError, match="'cdna'"):
        SNAPredictor(variant="cdna")
    with pytest.raises(ValueError, match="got 3"):
        SNAPredictor(last_frames=3)
    with pytest.raises(ValueError, match="state_dim=0"):
        SNAPredictor(use_state=True)
    with pytest.raises(ValueError, match="M=3"):
        net.rollout(torch.rand(2, 2, 1, 3, 32, 32), None, torch.randn(3, 5, 4))
    with pytest.raises(ValueError, match="Tc=3"):
        net.rollout(torch.rand(1, 3, 1, 3, 32, 32), None, torch.randn(3, 5, 4))


def test_composite_and_normalisation():
    candidates = torch.rand(2, 3, 3, 4, 4)
    masks = torch.softmax(torch.randn(2, 3, 4, 4), dim=1)
    dists = normalize_distributions(torch.rand(2, 3, 2, 4, 4))
    image, p = composite(candidates, masks, dists)
    assert torch.allclose(image, (masks[:, :, None] * candidates).sum(1))
    assert torch.allclose(p.sum(dim=(-2, -1)), torch.ones(2, 2))
    assert torch.equal(normalize_distributions(torch.zeros(1, 4, 4)), torch.zeros(1, 4, 4))


def test_blend_takes_views_and_matches_the_stacked_sum():
    base = torch.rand(2, 3, 4, 5, 6)  # candidates as strided views of one tensor, K = 3 along dim 2
    candidates = [base[:, :, k] for k in range(3)]
    masks = torch.softmax(torch.randn(2, 3, 5, 6), dim=1)
    expected = (masks[:, :, None] * torch.stack(candidates, dim=1)).sum(1)
    assert torch.allclose(blend(candidates, masks), expected, atol=1e-6)
    with pytest.raises(ValueError, match="2 candidates for 3 masks"):
        blend(candidates[:2], masks)


@pytest.mark.parametrize("channels_last", [False, True])
def test_step_blends_each_warped_candidate_with_its_mask(channels_last):
    """The step's image and distribution are the masks' blend of every source warped by its
    own flow (recomputed here one candidate at a time with ``warp``), and the dependent mask
    head sees the candidates in the order it was built for."""
    net = tiny("sna", channels_last=channels_last)
    with torch.no_grad():  # flows of a few pixels, different per candidate
        net.flow_head.bias.normal_(0.0, 2.0)
    n, c, h, w = 3, 3, 32, 32
    image, previous, first = torch.rand(3, n, c, h, w)
    dist = normalize_distributions(torch.rand(n, 2, h, w))
    prev_dist, first_dist = normalize_distributions(torch.rand(2, n, 2, h, w))
    cond = torch.randn(n, 4)
    out, out_dist, masks, flows, _ = net.step(
        image, previous, first, cond, [None] * net.num_lstm, dist, prev_dist, first_dist
    )
    nf = net.num_transformed_images
    cands, dcands = [], []
    for i, (src, dsrc) in enumerate([(image, dist), (previous, prev_dist)][: net.last_frames]):
        for f in range(nf):
            cands.append(warp(src, flows[:, i * nf + f]))
            dcands.append(warp(dsrc, flows[:, i * nf + f], padding_mode="zeros"))
    cands += [image, first]
    dcands += [dist, first_dist]
    expected = (masks[:, :, None] * torch.stack(cands, 1)).sum(1)
    assert torch.allclose(out, expected, atol=1e-5)
    expected_dist = normalize_distributions((masks[:, :, None] * torch.stack(dcands, 1)).sum(1))
    assert torch.allclose(out_dist, expected_dist, atol=1e-6)
    # the mask head: candidates stacked (k, c) after the mask features, as in the paper's net
    mask_h = torch.randn(n, net.mask_head.in_channels - net.num_masks * c, h, w)
    warped = torch.rand(n, net.last_frames, c, nf, h, w)  # [N, L, C, F, H, W]
    extra = [image, first]
    stacked = [warped[:, i, :, f] for i in range(net.last_frames) for f in range(nf)] + extra
    reference = net.mask_head(torch.cat([mask_h, torch.cat(stacked, dim=1)], dim=1))
    assert torch.allclose(net._dependent_mask_logits(mask_h, warped, extra), reference, atol=1e-5)


def _force_translation(net: SNAPredictor, dy: float, dx: float, mask_index: int) -> None:
    """Make every flow a constant (dy, dx) and put (numerically) all mask weight on one candidate."""
    with torch.no_grad():
        net.flow_head.weight.zero_()
        net.flow_head.bias.view(-1, 2)[:, 0] = dy
        net.flow_head.bias.view(-1, 2)[:, 1] = dx
        net.mask_head.weight.zero_()
        net.mask_head.bias.fill_(-60.0)
        net.mask_head.bias[mask_index] = 60.0


@pytest.mark.parametrize("variant", ["sna", "dna"])
def test_pixel_distribution_follows_known_translation_exactly(variant):
    """A synthetic flow of (-1, +2) px (backward warp) moves P by (+1, -2) px per step."""
    net = tiny(variant)
    _force_translation(net, dy=-1.0, dx=2.0, mask_index=0)  # candidate 0: I_t warped by flow 0
    pixels = [(5, 20), (10, 12)]
    ctx = torch.rand(1, 2, 2, 3, 32, 32)
    rollout = net.rollout(ctx, None, torch.randn(3, 4, 4), one_hot(1, 2, pixels))
    p = rollout.pixel_distributions  # [M, H, V, P, H, W]
    for step in range(4):
        for i, (r, c) in enumerate(pixels):
            expected = torch.zeros(32, 32)
            expected[r + step + 1, c - 2 * (step + 1)] = 1.0
            assert torch.allclose(p[:, step, :, i], expected.expand(3, 2, 32, 32), atol=1e-6), (
                step,
                i,
            )
    # the image moves the same way (interior pixels, away from the clamped border)
    shifted = ctx[:, 1, :, :, :-1, 2:]
    assert torch.allclose(
        rollout.images[:, 0, :, :, 1:, :-2], shifted.expand(3, -1, -1, -1, -1), atol=1e-5
    )


def test_first_frame_mask_carries_p0():
    """With all mask weight on the SNA first-frame candidate, P stays P0 and the image is I_0."""
    net = tiny("sna")
    _force_translation(net, dy=3.0, dx=3.0, mask_index=net.num_masks - 1)
    ctx = torch.rand(1, 2, 1, 3, 32, 32)
    p0 = one_hot(1, 1, [(7, 9)])
    out = net.rollout(ctx, None, torch.randn(2, 5, 4), p0)
    assert torch.allclose(
        out.pixel_distributions, p0[:, None].expand(2, 5, -1, -1, -1, -1), atol=1e-6
    )
    assert torch.allclose(out.images, ctx[:, :1].expand(2, 5, -1, -1, -1, -1), atol=1e-5)


def test_distributions_stay_normalised_through_borders():
    """Mass pushed out of the image is dropped and the rest renormalised (no NaN)."""
    net = tiny("dna")
    _force_translation(net, dy=0.5, dx=-0.5, mask_index=3)
    out = net.rollout(
        torch.rand(1, 2, 1, 3, 32, 32),
        None,
        torch.randn(1, 6, 4),
        normalize_distributions(torch.rand(1, 1, 2, 32, 32)),
    )
    sums = out.pixel_distributions.sum(dim=(-2, -1))
    assert torch.allclose(sums, torch.ones_like(sums), atol=1e-5)
    assert torch.isfinite(out.pixel_distributions).all()


def test_dna_vs_sna_switch_changes_graph():
    sna, dna = tiny("sna"), tiny("dna")
    assert sna.mask_head.out_channels == 10 and dna.mask_head.out_channels == 8
    assert sum(p.numel() for p in sna.parameters()) > sum(p.numel() for p in dna.parameters())
    # only SNA reads the untransformed first frame at a step
    for net, uses_first in ((sna, True), (dna, False)):
        image, prev = torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32)
        first = torch.rand(1, 3, 32, 32, requires_grad=True)
        pred, *_ = net.step(image, prev, first, torch.randn(1, 4), [None] * net.num_lstm)
        pred.sum().backward()
        assert (first.grad is not None and first.grad.abs().sum() > 0) == uses_first


def test_rollout_shared_context_matches_per_sample_and_forward():
    net = tiny("sna").eval()
    ctx = torch.rand(1, 2, 2, 3, 32, 32)
    p = one_hot(1, 2, [(16, 16)])
    actions = torch.randn(3, 4, 4)
    past = torch.randn(1, 1, 4)
    shared = net.rollout(ctx, None, actions, p, context_actions=past)
    each = net.rollout(
        ctx.expand(3, -1, -1, -1, -1, -1),
        None,
        actions,
        p.expand(3, -1, -1, -1, -1),
        context_actions=past.expand(3, -1, -1),
    )
    assert shared.images.shape == (3, 4, 2, 3, 32, 32)
    assert torch.allclose(shared.images, each.images, atol=1e-5)
    assert torch.allclose(shared.pixel_distributions, each.pixel_distributions, atol=1e-6)
    assert not shared.images.requires_grad
    for j in range(3):
        images = torch.cat((ctx, torch.zeros(1, 4, 2, 3, 32, 32)), dim=1)
        fwd = net(images, torch.cat((past, actions[j : j + 1]), dim=1), pixel_distributions=p)
        assert torch.allclose(fwd.images[:, 1:].clamp(0, 1), shared.images[j : j + 1], atol=1e-5)


def test_scheduled_sampling_mask_feeds_ground_truth():
    net = tiny("sna")
    images = torch.rand(1, 5, 1, 3, 32, 32)
    actions = torch.randn(1, 4, 4)
    free = net(images, actions)
    forced = net(images, actions, ground_truth_mask=torch.ones(1, 4, dtype=torch.bool))
    # outputs up to frame 2 see only real context either way; later ones differ
    assert torch.allclose(free.images[:, :2], forced.images[:, :2])
    assert not torch.allclose(free.images[:, 2:], forced.images[:, 2:])
    # teacher forcing reads the real frame 2 as input; open loop never does
    changed = images.clone()
    changed[:, 2] = 0.0
    forced_changed = net(changed, actions, ground_truth_mask=torch.ones(1, 4, dtype=torch.bool))
    free_changed = net(changed, actions)
    assert not torch.allclose(forced_changed.images[:, 2], forced.images[:, 2])
    assert torch.allclose(free_changed.images, free.images)


def test_state_conditioning_predicts_states():
    net = SNAPredictor(action_dim=4, state_dim=5, use_state=True, ngf=4)
    out = net(torch.rand(2, 4, 1, 3, 32, 32), torch.randn(2, 3, 4), torch.randn(2, 4, 5))
    assert out.states.shape == (2, 3, 5)
    roll = net.rollout(torch.rand(1, 2, 1, 3, 32, 32), torch.randn(1, 2, 5), torch.randn(4, 3, 4))
    assert roll.states.shape == (4, 3, 5)
    with pytest.raises(ValueError, match="S=5"):
        net.rollout(torch.rand(1, 2, 1, 3, 32, 32), None, torch.randn(4, 3, 4))


def test_context_states_condition_the_images_and_the_state_head_starts_as_identity():
    torch.manual_seed(0)
    net = SNAPredictor(action_dim=4, state_dim=5, use_state=True, ngf=4)  # context_frames=2
    images, actions, states = torch.rand(2, 4, 1, 3, 32, 32), torch.randn(2, 3, 4), torch.randn(2, 4, 5)
    out = net(images, actions, states)
    # the state is tiled into every layer: other context states, other predicted images
    moved = states.clone()
    moved[:, :2] += 1.0
    assert (net(images, actions, moved).images - out.images).abs().max() > 1e-4
    # states after the context are not read (open loop)
    later = states.clone()
    later[:, 2:] += 1.0
    assert torch.equal(net(images, actions, later).images, out.images)
    # the residual state head is zero-initialised: each step predicts its input state, and
    # after the context the last context state is carried forward unchanged
    assert torch.count_nonzero(net.state_head.weight) == 0 and torch.count_nonzero(net.state_head.bias) == 0
    torch.testing.assert_close(out.states, states[:, [0, 1, 1]], rtol=0, atol=0)
    context_states = torch.randn(1, 2, 5)
    roll = net.rollout(images[:1, :2], context_states, torch.randn(4, 3, 4))
    torch.testing.assert_close(roll.states, context_states[:, -1:].expand(4, 3, 5), rtol=0, atol=0)
    roll_actions = torch.randn(4, 3, 4)
    a = net.rollout(images[:1, :2], context_states, roll_actions).images
    b = net.rollout(images[:1, :2], context_states + 1.0, roll_actions).images
    assert (a - b).abs().max() > 1e-4


def test_warp_signature_unchanged():
    image = torch.rand(1, 2, 8, 8)
    flow = torch.zeros(1, 2, 8, 8)
    assert torch.allclose(warp(image, flow), image, atol=1e-6)


def test_channels_last_same_predictions():
    plain = tiny("sna")
    fast = SNAPredictor(action_dim=4, ngf=4, channels_last=True)
    fast.load_state_dict(plain.state_dict())
    assert fast.flow_head.weight.is_contiguous(memory_format=torch.channels_last)
    images, actions = torch.rand(1, 4, 2, 3, 32, 32), torch.randn(1, 3, 4)
    p = one_hot(1, 2, [(9, 9)])
    a, b = plain(images, actions, pixel_distributions=p), fast(images, actions, pixel_distributions=p)
    assert torch.allclose(a.images, b.images, atol=1e-5)
    assert torch.allclose(a.pixel_distributions, b.pixel_distributions, atol=1e-6)


def test_per_dimension_action_scale():
    scalar = tiny("sna", action_scale=20.0)
    vector = tiny("sna", action_scale=[20.0, 20.0, 20.0, 20.0])
    other = tiny("sna", action_scale=[20.0, 20.0, 20.0, 1.0])
    images, actions = torch.rand(1, 4, 1, 3, 32, 32), torch.randn(1, 3, 4)
    a, b, c = scalar(images, actions), vector(images, actions), other(images, actions)
    assert torch.allclose(a.images, b.images)
    assert not torch.allclose(a.images, c.images)
    assert vector.init_kwargs["action_scale"] == [20.0, 20.0, 20.0, 20.0]
    with pytest.raises(ValueError, match=r"action_scale has 2 values \[1.0, 2.0\].*action_dim=4"):
        tiny("sna", action_scale=[1.0, 2.0])


def test_instance_norm_attenuates_a_tiled_action_and_film_restores_it():
    """Why ``action_film`` exists: conv over [features, tiled action] -> instance norm removes
    the action's per-channel constant; only the zero-padded border and the statistics it
    shifts carry the action on. FiLM after the norm keeps it."""
    torch.manual_seed(0)
    x = torch.randn(2, 5, 48, 48)
    a, b = torch.randn(2, 3), torch.randn(2, 3)
    plain = ConvNormReLU(5 + 3, 6, 3)
    interior = (slice(None), slice(None), slice(1, -1), slice(1, -1))
    pre_a, pre_b = plain.conv(tile_concat(x, a)), plain.conv(tile_concat(x, b))
    before = ((pre_a - pre_b)[interior].abs().mean() / pre_a[interior].std()).item()
    after = (plain.norm(pre_a) - plain.norm(pre_b))[interior].abs().mean().item()  # unit std
    assert before > 0.3 and after < 0.1 * before, (before, after)  # measured: 0.55 -> 0.023
    film = ConvNormReLU(5 + 3, 6, 3, film_dim=3)
    film.load_state_dict(plain.state_dict(), strict=False)
    # zero-initialised: a fresh FiLM layer is the paper's layer
    torch.testing.assert_close(film(tile_concat(x, a), a), plain(tile_concat(x, a)))
    torch.nn.init.normal_(film.film.linear.weight)
    diff = (film(tile_concat(x, a), a)[interior] - film(tile_concat(x, b), b)[interior]).abs()
    assert diff.mean() > 0.1
    with pytest.raises(ValueError, match="has FiLM .*pass cond"):
        film(tile_concat(x, a))
    cell = ConvLSTMCell(5, 4, 3, film_dim=3)
    h, (h2, c) = cell(x, None, a)
    assert h.shape == (2, 4, 48, 48) and torch.equal(h, h2)
    with pytest.raises(ValueError, match="has FiLM .*pass cond"):
        cell(x)


def test_action_film_predictor_starts_as_the_paper_network_and_learns_to_use_actions():
    torch.manual_seed(0)
    paper = tiny()
    film = tiny(action_film=True)
    missing, unexpected = film.load_state_dict(paper.state_dict(), strict=False)
    assert not unexpected and missing and all(".film." in k for k in missing)
    images = torch.rand(2, 4, 2, 3, 32, 32)
    actions = torch.randn(2, 3, 4)
    with torch.no_grad():
        torch.testing.assert_close(film(images, actions).images, paper(images, actions).images)
    assert film.init_kwargs["action_film"] is True
    rebuilt = SNAPredictor(**film.init_kwargs)
    rebuilt.load_state_dict(film.state_dict())  # checkpoints rebuild the FiLM layers
    # the FiLM layers get gradients from the prediction loss
    loss = film(images, actions).images.mean()
    loss.backward()
    grads = [p.grad for n, p in film.named_parameters() if ".film." in n]
    assert grads and all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
