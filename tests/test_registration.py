"""Registration network, UnFlow losses and the test-time API (locate, errors, λ weights)."""

import pytest
import torch
import torch.nn.functional as F

from vf_lightning.models.layers import warp
from vf_lightning.models.registration import (
    RegistrationNetwork,
    UnFlowLoss,
    census_loss,
    charbonnier,
    correlation,
    displacement_grid,
    forward_backward_occlusion,
    locate,
    photometric_errors,
    registration_weights,
    second_order_smoothness,
    track,
)

SMALL = {"down_channels": (8, 16, 32), "up_channels": (16, 8, 8)}


def textured_scene(size: int, seed: int, margin: int = 8) -> torch.Tensor:
    """A smooth random RGB texture ``[1, 3, size + 2 margin, size + 2 margin]``."""
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(1, 3, 12, 12, generator=g)
    big = F.interpolate(base, size=(size + 2 * margin,) * 2, mode="bicubic", align_corners=False)
    return big.clamp(0, 1)


def translated_pair(size: int, shift: tuple[int, int], seed: int = 0, margin: int = 8):
    """``(a, b)`` crops of one scene with ``b[r, c] = a[r + shift]``: a point ``d`` of ``a`` is at ``d - shift`` in ``b``."""
    big = textured_scene(size, seed, margin)
    a = big[:, :, margin : margin + size, margin : margin + size]
    b = big[:, :, margin + shift[0] : margin + shift[0] + size, margin + shift[1] : margin + shift[1] + size]
    return a.contiguous(), b.contiguous()


# ------------------------------------------------------------------------------------ network
@pytest.mark.parametrize("size", [(32, 32), (48, 64), (30, 44)])
def test_network_shapes_and_identity_init(size):
    net = RegistrationNetwork(**SMALL)
    x = torch.rand(3, 3, *size)
    flow = net(x, torch.rand(3, 3, *size))
    assert flow.shape == (3, 2, *size)
    assert torch.count_nonzero(flow) == 0  # zero-initialised last layer: identity registration
    assert net.register(x, x).requires_grad is False


def test_network_default_widths_are_the_papers():
    net = RegistrationNetwork()
    assert [b[0].out_channels for b in net.down] == [32, 64, 128]
    assert [b[0].out_channels for b in net.up] == [64, 32, 16]
    assert net.flow.kernel_size == (5, 5) and net.flow.out_channels == 2
    assert all(b[0].stride == (1, 1) for b in list(net.down) + list(net.up))
    assert RegistrationNetwork(**net.config).config == net.config


def test_network_bad_config_names_value():
    with pytest.raises(ValueError, match=r"\(8, 16\)"):
        RegistrationNetwork(down_channels=(8, 16))
    with pytest.raises(ValueError, match="'group'"):
        RegistrationNetwork(norm="group")
    with pytest.raises(ValueError, match="flow_kernel_size.*4"):
        RegistrationNetwork(flow_kernel_size=4)
    with pytest.raises(ValueError, match=r"\(2, 3, 8, 8\)"):
        RegistrationNetwork(**SMALL)(torch.rand(2, 3, 8, 8), torch.rand(2, 3, 8, 9))


@pytest.fixture
def one_thread():
    """The CPU is shared: one intra-op thread avoids oversubscription stalls."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_synthetic_translation_registered_within_one_pixel(one_thread):
    """Self-supervised training on a pair with a known translation finds it within 1 px."""
    torch.manual_seed(0)
    shift = (2, -3)
    a, b = translated_pair(32, shift)
    net = RegistrationNetwork(**SMALL)
    loss_fn = UnFlowLoss()
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    points = torch.tensor([[[16.0, 16.0], [10.0, 20.0], [22.0, 12.0]]])
    truth = points - torch.tensor(shift, dtype=torch.float32)
    assert (points - truth).norm(dim=-1).min() > 3.5  # identity is far off
    for _ in range(120):
        out = loss_fn(a, b, net(b, a), net(a, b))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    located = locate(points, net.register(b, a), window=2)
    error = (located - truth).norm(dim=-1)
    assert error.max() < 1.0, error


# ------------------------------------------------------------------------- correlation head
CORR = dict(SMALL, head="correlation", feature_channels=8)


def flat_square_pair(shift: int, size: int = 32):
    """``(a, b)``: a flat 6x6 square on a flat background, moved ``shift`` columns in ``b``."""
    a = torch.full((1, 3, size, size), 0.3)
    b = a.clone()
    a[:, 0, 12:18, 10:16], a[:, 1, 12:18, 10:16] = 0.9, 0.2
    b[:, 0, 12:18, 10 + shift : 16 + shift], b[:, 1, 12:18, 10 + shift : 16 + shift] = 0.9, 0.2
    return a, b


def test_correlation_volume_peaks_at_the_true_displacement():
    features = F.normalize(torch.randn(1, 8, 12, 14), dim=1)
    shifted = torch.roll(features, shifts=(2, -1), dims=(2, 3))  # shifted(x) = features(x - (2, -1))
    scores = correlation(features, shifted, radius=3)
    grid = displacement_grid(3)
    assert scores.shape == (1, 49, 12, 14) and grid.shape == (49, 2)
    best = grid[scores[0, :, 5, 6].argmax()]  # features(x) = shifted(x + (2, -1))
    assert best.tolist() == [2.0, -1.0]
    assert scores[0, :, 5, 6].max() == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("stride", [1, 2])
@pytest.mark.parametrize("size", [(32, 32), (30, 44)])
def test_correlation_head_outputs_a_distribution_and_its_mean(stride, size):
    net = RegistrationNetwork(**CORR, max_displacement=4, correlation_stride=stride)
    cur, ref = torch.rand(2, 3, *size), torch.rand(2, 3, *size)
    flow, probs = net.match(cur, ref)
    grid = (-(-size[0] // stride), -(-size[1] // stride))
    k = (2 * -(-4 // stride) + 1) ** 2
    assert flow.shape == (2, 2, *size) and probs.shape == (2, k, *grid)
    assert torch.allclose(probs.sum(1), torch.ones(2, *grid), atol=1e-5)
    # no mass on candidates outside the image: at the top-left cell, d_y < 0 or d_x < 0
    out = (net.displacements[:, 0] < 0) | (net.displacements[:, 1] < 0)
    assert probs[:, out, 0, 0].abs().max() == 0
    assert flow.abs().max() <= 4 + 1e-4
    assert torch.allclose(net(cur, ref), flow) and torch.allclose(net.register(cur, ref), flow)
    assert RegistrationNetwork(**net.config).config == net.config


def test_correlation_head_bad_config_names_value():
    with pytest.raises(ValueError, match="'cost'"):
        RegistrationNetwork(head="cost")
    with pytest.raises(ValueError, match="max_displacement"):
        RegistrationNetwork(head="correlation", max_displacement=0)
    with pytest.raises(ValueError, match="correlation_stride"):
        RegistrationNetwork(head="correlation", correlation_stride=0)
    with pytest.raises(ValueError, match="head='correlation'.*'flow'"):
        RegistrationNetwork(**SMALL).match(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8))


@pytest.mark.parametrize("stride", [1, 2])
def test_match_cost_is_lowest_at_the_true_displacement(stride):
    shift = (2, -4)  # b(x) = a(x + shift), so a(x) = b(x - shift)
    a, b = translated_pair(32, shift)
    loss = UnFlowLoss(match_weight=1.0, match_pixels=0)
    grid = displacement_grid(4)
    h = w = -(-32 // stride)

    def one_hot(d):
        probs = torch.zeros(1, len(grid), h, w)
        probs[:, int(((grid - torch.tensor(d)).abs().sum(1) == 0).nonzero())] = 1.0
        return probs

    true = [-s / stride for s in shift]
    true_cost = float(loss.match_cost(a, b, one_hot(true), grid, stride=stride))
    for d in ([0.0, 0.0], [1.0, 1.0], [-1.0, 0.0]):
        assert true_cost < float(loss.match_cost(a, b, one_hot(d), grid, stride=stride)), d
    with pytest.raises(ValueError, match=r"probs must be \[B, K, H, W\]"):
        loss.match_cost(a, b, torch.zeros(1, 3, h, w), grid, stride=stride)


def test_match_cost_over_all_pixels_is_the_change_weighted_mean():
    """match_pixels 0 (every pixel) takes the weighted mean of the expected cost, by hand here,
    which the sampled branch (pixels drawn by the weights, plain mean) estimates."""
    g = torch.Generator().manual_seed(0)
    b, h, w, r = 2, 4, 5, 1
    target, source = torch.rand(b, 3, h, w, generator=g), torch.rand(b, 3, h, w, generator=g)
    grid = displacement_grid(r)
    probs = torch.softmax(3 * torch.randn(b, len(grid), h, w, generator=g), dim=1)
    weights = torch.ones(b, 1, h, w)
    weights[0, :, 1:3, 2:] = 11.0  # change_weight 10 on a changed patch
    weights[1, :, 0, :2] = 4.0
    loss = UnFlowLoss(census_weight=0.0, match_weight=1.0, match_pixels=0)
    padded = F.pad(source, (r,) * 4)  # candidates outside the image compare with zeros
    expected = torch.zeros(b, h, w)
    for k, (dy, dx) in enumerate(grid.long().tolist()):
        shifted = padded[:, :, r + dy : r + dy + h, r + dx : r + dx + w]
        expected += probs[:, k] * charbonnier(target - shifted, loss.alpha, loss.epsilon).mean(1)
    by_hand = ((expected * weights[:, 0]).sum((1, 2)) / weights[:, 0].sum((1, 2))).mean()
    got = loss.match_cost(target, source, probs, grid, weights)
    torch.testing.assert_close(got, by_hand)
    assert float(got) != pytest.approx(float(expected.mean()), rel=1e-3)  # not the unweighted mean
    torch.testing.assert_close(loss.match_cost(target, source, probs, grid), expected.mean())
    torch.manual_seed(0)
    sampled = UnFlowLoss(census_weight=0.0, match_weight=1.0, match_pixels=h * w - 1)
    estimate = torch.stack([sampled.match_cost(target, source, probs, grid, weights) for _ in range(400)]).mean()
    assert float(estimate) == pytest.approx(float(by_hand), rel=0.02)


def test_correlation_features_are_pooled_unit_vectors():
    """At stride > 1 the features are normalised before the pooling (trained checkpoints depend
    on it): norm <= 1, not unit; the logits are scale times their dot products."""
    torch.manual_seed(0)
    net = RegistrationNetwork(**CORR, max_displacement=2, correlation_stride=2)
    a, b = torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16)
    features = net.features(torch.cat((a, b)))
    norms = features.norm(dim=1)
    assert features.shape[-2:] == (8, 8) and (norms <= 1 + 1e-5).all() and norms.min() < 0.999
    stride1 = RegistrationNetwork(**CORR, max_displacement=2, correlation_stride=1)
    torch.testing.assert_close(stride1.features(a).norm(dim=1), torch.ones(1, 16, 16))
    _, probs = net.match_features(features[:1], features[1:], (16, 16))
    logits = correlation(features[:1], features[1:], net.search_radius) * net.log_scale.exp()
    centre = len(net.displacements) // 2  # d = 0, always inside
    ratio = probs[:, centre] / probs[:, 0].clamp_min(1e-30)
    inside = probs[:, 0] > 0
    torch.testing.assert_close(ratio[inside].log(), (logits[:, centre] - logits[:, 0])[inside], atol=1e-4, rtol=1e-4)


def test_correlation_head_registers_a_flat_square_moved_its_own_width(one_thread):
    """A flat 6x6 square moved up to 6 px: free flows optimised on the warped-image loss from
    zero miss a 6 px shift by 4.4-5.0 px (benchmarks/registration_results.md, session 5). The
    matching term finds it within 1 px."""
    torch.manual_seed(0)
    net = RegistrationNetwork(**CORR, max_displacement=8, correlation_stride=2)
    loss_fn = UnFlowLoss(census_radius=2, scales=[1.0], smoothness_weight=0.1, match_weight=1.0, warp_weight=0.0, match_pixels=0)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    pairs = [flat_square_pair(s) for s in (2, 4, 6)]
    a, b = torch.cat([p[0] for p in pairs]), torch.cat([p[1] for p in pairs])
    for _ in range(150):
        flows, probs = net.match(torch.cat((b, a)), torch.cat((a, b)))
        out = loss_fn(a, b, *flows.chunk(2), *probs.chunk(2), net.displacements, net.correlation_stride)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    points = torch.tensor([[[14.5, 12.5]]]).repeat(3, 1, 1)
    truth = points + torch.tensor([[[0.0, 2.0]], [[0.0, 4.0]], [[0.0, 6.0]]])
    error = (locate(points, net.register(b, a), window=1) - truth).norm(dim=-1)
    assert error.max() < 1.0, error


def test_match_weight_needs_the_distribution_and_valid_settings():
    a, b = torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16)
    zero = torch.zeros(1, 2, 16, 16)
    with pytest.raises(ValueError, match="match_weight=1.0 needs probs_ab"):
        UnFlowLoss(match_weight=1.0)(a, b, zero, zero)
    with pytest.raises(ValueError, match="match_pixels.*-1"):
        UnFlowLoss(match_pixels=-1)
    with pytest.raises(ValueError, match="warp_weight.*-1"):
        UnFlowLoss(warp_weight=-1.0)
    # warp_weight 0 leaves only smoothness and matching: the warped data terms are not computed
    net = RegistrationNetwork(**CORR, max_displacement=2, correlation_stride=1)
    flows, probs = net.match(torch.cat((b, a)), torch.cat((a, b)))
    out = UnFlowLoss(match_weight=1.0, warp_weight=0.0)(a, b, *flows.chunk(2), *probs.chunk(2), net.displacements)
    assert out["photometric"] == 0 and out["census"] == 0 and out["match"] > 0
    assert out["loss"].item() == pytest.approx((out["smoothness"] + out["match"]).item())


# ------------------------------------------------------------------------------------ locate
def test_locate_adds_flow_median_over_window():
    flow = torch.zeros(1, 2, 10, 12)
    flow[:, 0] = 1.5
    flow[:, 1] = -2.0
    flow[0, :, 5, 6] = torch.tensor([40.0, 40.0])  # one outlier in the window: the median ignores it
    points = torch.tensor([[[5.2, 6.1], [0.0, 0.0]]])
    out = locate(points, flow, window=1)
    assert torch.allclose(out, points + torch.tensor([1.5, -2.0]))
    assert torch.allclose(locate(points[:, :1], flow, window=0), points[:, :1] + 40.0)


def test_locate_ignores_window_pixels_outside_image():
    flow = torch.zeros(1, 2, 6, 6)
    flow[:, :, :2, :2] = 3.0  # the in-image part of the corner window is mostly 3
    flow[:, :, 2, :] = -9.0
    out = locate(torch.tensor([[[0.0, 0.0]]]), flow, window=2)
    # in-image window = rows 0..2, cols 0..2: four 3's, three -9's, two 0's -> median 0
    assert torch.allclose(out, torch.zeros(1, 1, 2))
    out = locate(torch.tensor([[[0.0, 0.0]]]), flow, window=1)  # rows 0..1, cols 0..1: all 3
    assert torch.allclose(out, torch.full((1, 1, 2), 3.0))


def test_locate_bad_input_names_value():
    flow = torch.zeros(1, 2, 8, 8)
    with pytest.raises(ValueError, match=r"\[9.0, 2.0\]"):
        locate(torch.tensor([[[9.0, 2.0]]]), flow)
    with pytest.raises(ValueError, match=r"\[B, P, 2\]"):
        locate(torch.zeros(1, 2), flow)
    with pytest.raises(ValueError, match="window.*-1"):
        locate(torch.zeros(1, 1, 2), flow, window=-1)


# ------------------------------------------------------------------------------------ λ weights
def test_photometric_errors_at_points():
    ref = torch.zeros(1, 3, 8, 8)
    warped = ref.clone()
    warped[0, :, 2, 3] = torch.tensor([0.3, 0.4, 0.0])
    errors = photometric_errors(ref, warped, torch.tensor([[[2.0, 3.0], [6.0, 6.0]]]))
    assert torch.allclose(errors, torch.tensor([[0.5, 0.0]]))
    windowed = photometric_errors(ref, warped, torch.tensor([[[2.0, 3.0]]]), window=1)
    assert torch.allclose(windowed, torch.tensor([[0.5 / 9]]))


def test_registration_weights_sum_to_one_and_favour_lower_error():
    errors = torch.tensor([[[0.1, 0.4], [0.2, 0.05]]])  # [B=1, R=2 (start, goal), V=2]
    lam = registration_weights(errors, dim=(1, 2))
    assert torch.allclose(lam.sum(dim=(1, 2)), torch.ones(1))
    assert lam.argmax() == errors.argmin() and lam.argmin() == errors.argmax()
    inv = 1 / errors
    assert torch.allclose(lam, inv / inv.sum())  # eq. 4 exactly
    two_views = registration_weights(torch.tensor([0.5, 0.1]))
    assert torch.allclose(two_views.sum(), torch.tensor(1.0)) and two_views[1] > two_views[0]
    perfect = registration_weights(torch.tensor([0.0, 0.3]))
    assert perfect[0] > 0.999 and torch.isfinite(perfect).all()


def test_registration_weights_bad_input():
    with pytest.raises(ValueError, match="-0.5"):
        registration_weights(torch.tensor([0.1, -0.5]))
    with pytest.raises(ValueError, match="eps"):
        registration_weights(torch.tensor([0.1]), eps=0.0)


def test_track_weights_favour_the_reference_that_registers():
    """With an identity network, the reference equal to the current image gets the weight."""
    torch.manual_seed(0)
    net = RegistrationNetwork(**SMALL)  # zero flow
    current = torch.rand(2, 2, 3, 16, 16)  # [B, V, C, H, W]
    goal = torch.rand(2, 2, 3, 16, 16)
    references = torch.stack((current, goal), dim=1)  # start == current, goal differs
    points = torch.full((2, 2, 2, 3, 2), 7.0)  # [B, R, V, P, 2]
    result = track(net, current, references, points, window=1)
    assert result.points.shape == (2, 2, 2, 3, 2) and torch.allclose(result.points, points)
    assert result.errors.shape == result.weights.shape == (2, 2, 2, 3)
    assert torch.allclose(result.weights.sum(dim=(1, 2)), torch.ones(2, 3))
    assert (result.weights[:, 0] > 0.49).all() and (result.weights[:, 1] < 1e-3).all()
    assert result.flows.shape == (2, 2, 2, 2, 16, 16) and result.warped.shape == (2, 2, 2, 3, 16, 16)
    pooled = track(net, current, references, points, normalize_over_points=True)
    assert torch.allclose(pooled.weights.sum(dim=(1, 2, 3)), torch.ones(2))
    with pytest.raises(ValueError, match=r"\[B, R, V, P, 2\]"):
        track(net, current, references, points[:, :, :1])


# ------------------------------------------------------------------------------------ losses
def test_charbonnier_values():
    x = torch.tensor([0.0, 1.0])
    assert torch.allclose(charbonnier(x), torch.tensor([(1e-6) ** 0.45, (1 + 1e-6) ** 0.45]))


def test_census_is_brightness_invariant_and_sees_shifts():
    a, b = translated_pair(24, (1, 1))
    dim = 0.8 * a
    assert census_loss(a, a) < 1e-2
    assert census_loss(dim, dim + 0.15) < 1e-2  # an additive brightness change is invisible
    assert census_loss(a, b) > 0.5


def test_second_order_smoothness_is_zero_for_affine_flow():
    rows = torch.arange(12.0).view(12, 1).expand(12, 12)
    cols = torch.arange(12.0).view(1, 12).expand(12, 12)
    affine = torch.stack((0.3 * rows - 0.2 * cols + 1, 0.1 * rows + 0.5 * cols)).unsqueeze(0)
    base = charbonnier(torch.zeros(())).item()  # epsilon floor
    assert abs(second_order_smoothness(affine).item() - base) < 1e-5
    assert second_order_smoothness(affine + torch.randn_like(affine)) > 0.3


def test_forward_backward_occlusion():
    fw = torch.zeros(1, 2, 8, 8)
    fw[:, 1] = 2.0
    occluded, mismatch = forward_backward_occlusion(fw, -fw)
    assert occluded.sum() == 0 and mismatch.abs().max() < 1e-6
    occluded, _ = forward_backward_occlusion(fw, fw)  # backward flow goes the same way: inconsistent
    assert occluded.mean() == 1.0


def test_unflow_loss_terms_and_gradients():
    a, b = translated_pair(24, (0, 2))
    flow_ab = torch.zeros(1, 2, 24, 24, requires_grad=True)
    flow_ba = torch.zeros(1, 2, 24, 24, requires_grad=True)
    loss = UnFlowLoss(occlusion_masking=True, scales=(1.0, 0.5))
    out = loss(a, b, flow_ab, flow_ba)
    assert set(out) == {"loss", "photometric", "census", "smoothness", "match", "fb", "occluded"}
    assert out["match"] == 0  # match_weight 0: no matching term
    out["loss"].backward()
    assert flow_ab.grad.abs().sum() > 0 and flow_ba.grad.abs().sum() > 0
    # the true flows (warp(b, -shift) = a) give a lower loss than zero flows
    true_ab = torch.zeros(1, 2, 24, 24)
    true_ab[:, 1] = -2.0
    better = loss(a, b, true_ab, -true_ab)
    assert better["photometric"] < out["photometric"] and better["census"] < out["census"]
    assert torch.allclose(warp(b, true_ab)[..., 2:], a[..., 2:], atol=1e-5)


def test_unflow_loss_bad_weights_name_value():
    with pytest.raises(ValueError, match="census_weight.*-1"):
        UnFlowLoss(census_weight=-1.0)
    with pytest.raises(ValueError, match="photometric_weight and census_weight"):
        UnFlowLoss(photometric_weight=0.0, census_weight=0.0)
    with pytest.raises(ValueError, match="scales"):
        UnFlowLoss(scales=())


def moving_square_pair(size: int = 24, shift: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """A grey 4x4 square on a flat background at column 6 in ``a`` and ``6 + shift`` in ``b``."""
    a = torch.full((1, 3, size, size), 0.6)
    b = a.clone()
    a[..., 10:14, 6:10] = 0.2
    b[..., 10:14, 6 + shift : 10 + shift] = 0.2
    return a, b


def test_change_weights_cover_old_and_new_place_dilated():
    a, b = moving_square_pair()
    assert UnFlowLoss().change_weights(a, b) is None  # default: UnFlow's uniform weights
    w = UnFlowLoss(change_weight=9.0, change_radius=1).change_weights(a, b)
    assert w.shape == (1, 1, 24, 24)
    changed = torch.zeros(24, 24, dtype=torch.bool)
    changed[10:14, 6:9] = changed[10:14, 10:13] = True  # |a - b| > 0: the square minus the overlap
    dilated = F.max_pool2d(changed.float()[None, None], 3, stride=1, padding=1)[0, 0] > 0
    assert torch.equal(w[0, 0] == 10.0, dilated) and torch.equal(w[0, 0] == 1.0, ~dilated)


def test_change_weight_is_a_weighted_mean_of_the_data_terms():
    """With ``change_weight`` the photometric term is the mean of the Charbonnier errors under those weights."""
    a, b = moving_square_pair()
    flow = torch.zeros(1, 2, 24, 24)
    flow[:, 1] = 0.5  # some non-trivial flow in both directions
    loss = UnFlowLoss(census_weight=0.0, smoothness_weight=0.0, scales=(1.0,), mask_out_of_bounds=False, change_weight=4.0)
    w = loss.change_weights(a, b)
    expected = 0.5 * sum(
        float((charbonnier(t - warp(s, f)) * w).sum() / (w.sum() * 3))
        for t, s, f in ((a, b, flow), (b, a, -flow))
    )
    got = loss(a, b, flow, -flow)
    assert got["photometric"].item() == pytest.approx(expected, rel=1e-5)
    uniform = UnFlowLoss(census_weight=0.0, smoothness_weight=0.0, scales=(1.0,), mask_out_of_bounds=False)
    assert uniform(a, b, flow, -flow)["photometric"].item() < got["photometric"].item()  # the square's errors weigh more


def test_change_weight_bad_values_name_value():
    with pytest.raises(ValueError, match="change_weight.*-2"):
        UnFlowLoss(change_weight=-2.0)
    with pytest.raises(ValueError, match="change_threshold.*1.5"):
        UnFlowLoss(change_threshold=1.5)
    with pytest.raises(ValueError, match="change_radius.*-1"):
        UnFlowLoss(change_radius=-1)
