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
    assert set(out) == {"loss", "photometric", "census", "smoothness", "fb", "occluded"}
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
