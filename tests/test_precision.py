"""bf16 only where native: the planner's ``precision: auto`` and the training CLI's fallback."""

from __future__ import annotations

import warnings

import pytest
import torch

from vf_lightning import precision as prec
from vf_lightning.cli import bf16_fallback_precision
from vf_lightning.models.sna import SNAPredictor
from vf_lightning.planning.predictor import VideoPredictor


@pytest.mark.parametrize("available, supported", [(True, True), (True, False), (False, True)])
def test_native_bf16_asks_onednn_on_cpu(monkeypatch, available, supported):
    monkeypatch.setattr(torch.backends.mkldnn, "is_available", lambda: available)
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: supported)
    assert prec.native_bf16("cpu") is (available and supported)
    assert prec.native_bf16("meta") is False


@pytest.mark.parametrize("available, supported", [(True, True), (True, False), (False, True)])
def test_native_bf16_asks_cuda_on_a_gpu(monkeypatch, available, supported):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: available)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: supported)
    assert prec.native_bf16("cuda") is (available and supported)
    assert prec.native_bf16("cuda:0") is (available and supported)


@pytest.mark.parametrize("native, expected", [(True, "bf16"), (False, "32")])
def test_auto_picks_bf16_only_where_native(monkeypatch, native, expected):
    monkeypatch.setattr(prec, "native_bf16", lambda device="cpu": native)
    assert prec.resolve_precision("auto", "cpu") == expected
    assert prec.resolve_precision("32", "cpu") == "32"


def test_explicit_bf16_is_kept_but_warns_without_native_bf16(monkeypatch):
    monkeypatch.setattr(prec, "native_bf16", lambda device="cpu": False)
    with pytest.warns(UserWarning, match="no native bfloat16"):
        assert prec.resolve_precision("bf16", "cpu") == "bf16"
    monkeypatch.setattr(prec, "native_bf16", lambda device="cpu": True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert prec.resolve_precision("bf16", "cpu") == "bf16"


def test_bad_precision_names_the_value():
    with pytest.raises(ValueError, match=r"'16'.*"):
        prec.resolve_precision("16")
    with pytest.raises(ValueError, match="'fp16'"):
        VideoPredictor(SNAPredictor(action_dim=2, ngf=4), precision="fp16")


def test_video_predictor_resolves_auto():
    predictor = VideoPredictor(SNAPredictor(action_dim=2, ngf=4), precision="auto")
    assert predictor.precision == ("bf16" if prec.native_bf16("cpu") else "32")


@pytest.mark.parametrize(
    "precision, accelerator, fallback, native, expected, warns",
    [
        ("bf16-mixed", "cpu", True, False, "32-true", "training in '32-true'"),
        ("bf16-true", "cpu", True, False, "32-true", "training in '32-true'"),
        ("bf16-mixed", "cpu", False, False, "bf16-mixed", "bf16_fallback: false"),
        ("bf16-mixed", "cpu", True, True, "bf16-mixed", None),
        ("32-true", "cpu", True, False, "32-true", None),
        ("bf16-mixed", "gpu", True, False, "bf16-mixed", None),
    ],
)
def test_training_precision_fallback(precision, accelerator, fallback, native, expected, warns):
    got, message = bf16_fallback_precision(precision, accelerator, fallback, native=native)
    assert got == expected
    if warns is None:
        assert message is None
    else:
        assert warns in message and repr(precision) in message


def test_auto_accelerator_counts_as_cpu_without_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert bf16_fallback_precision("bf16-mixed", "auto", True, native=False)[0] == "32-true"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert bf16_fallback_precision("bf16-mixed", "auto", True, native=False)[0] == "bf16-mixed"


@pytest.mark.parametrize(
    "backend, precision, device, nnpack, expected",
    [
        ("auto", "32", "cpu", True, "native"),
        ("auto", "32", "cpu", False, "onednn"),  # no NNPACK: native convs would be slower
        ("auto", "bf16", "cpu", True, "onednn"),  # bf16 convolutions need oneDNN
        ("auto", "32", "cuda", True, "onednn"),
        ("native", "bf16", "cpu", False, "native"),  # explicit values are kept
        ("onednn", "32", "cpu", True, "onednn"),
    ],
)
def test_resolve_conv_backend(monkeypatch, backend, precision, device, nnpack, expected):
    monkeypatch.setattr(torch.backends.nnpack, "is_available", lambda: nnpack)
    assert prec.resolve_conv_backend(backend, precision, device) == expected


def test_bad_conv_backend_names_the_value():
    with pytest.raises(ValueError, match=r"conv_backend must be one of \['auto', 'onednn', 'native'\]; got 'mkl'"):
        prec.resolve_conv_backend("mkl", "32")
    with pytest.raises(ValueError, match="'mkl'"):
        VideoPredictor(SNAPredictor(action_dim=2, ngf=4), conv_backend="mkl")
    with pytest.raises(ValueError, match="resolved backend 'onednn' or 'native'; got 'auto'"):
        prec.use_conv_backend("auto")


def test_use_conv_backend_restores_the_onednn_flag_also_after_an_error():
    before = torch.backends.mkldnn.enabled
    with prec.use_conv_backend("native"):
        assert torch.backends.mkldnn.enabled is False
    assert torch.backends.mkldnn.enabled == before
    with pytest.raises(RuntimeError, match="boom"), prec.use_conv_backend("native"):
        raise RuntimeError("boom")
    assert torch.backends.mkldnn.enabled == before
    with prec.use_conv_backend("onednn"):
        assert torch.backends.mkldnn.enabled == before


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch build has no oneDNN to turn off")
def test_native_rollouts_skip_onednn_and_match_it():
    """The native backend really runs other conv kernels (no oneDNN op in the profile) and
    predicts the same frames and designated-pixel maps as oneDNN, to float rounding."""
    from torch.profiler import ProfilerActivity, profile

    from vf_lightning.planning.pixels import points_to_distributions
    from vf_lightning.planning.predictor import PlanningContext

    torch.manual_seed(0)
    net = SNAPredictor(action_dim=2, ngf=4, channels_last=True)
    ctx = PlanningContext(images=torch.rand(2, 2, 3, 48, 64, generator=torch.Generator().manual_seed(0)))
    pd = points_to_distributions(torch.tensor([[[20.0, 30.0]], [[10.0, 40.0]]]), 48, 64, sigma=2.0)
    actions = torch.randn(5, 4, 2, generator=torch.Generator().manual_seed(1)) * 0.03
    ops = {}
    outs = {}
    for backend in ("onednn", "native"):
        predictor = VideoPredictor(net, conv_backend=backend)
        assert predictor.conv_backend == backend
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            outs[backend] = predictor.rollout(ctx, actions, pd)
        ops[backend] = {e.key for e in prof.key_averages()}
    assert "aten::mkldnn_convolution" in ops["onednn"]
    assert "aten::mkldnn_convolution" not in ops["native"]
    assert torch.backends.mkldnn.enabled is True
    torch.testing.assert_close(outs["native"].images, outs["onednn"].images, atol=1e-4, rtol=0)
    torch.testing.assert_close(outs["native"].pixel_distributions, outs["onednn"].pixel_distributions, atol=1e-5, rtol=0)
