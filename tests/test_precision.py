"""bf16 only where native: the planner's ``precision: auto`` and the training CLI's fallback."""

from __future__ import annotations

import warnings

import pytest
import torch

from vf_lightning import precision as prec
from vf_lightning.cli import bf16_fallback_precision
from vf_lightning.models.sna import SNAPredictor
from vf_lightning.planning.predictor import VideoPredictor


def test_native_bf16_asks_onednn_on_cpu():
    expected = torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    assert prec.native_bf16("cpu") is bool(expected)
    assert prec.native_bf16("meta") is False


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
