"""bfloat16 only where the hardware runs it natively.

bf16 autocast is a speed-up on CPUs whose oneDNN kernels have bf16 instructions
(AVX512-bf16 / AMX; on the Intel Xeon of sessions 1-7: training 1.8x and M=200 rollouts
2.0x faster than fp32) and on CUDA GPUs that support it. On a CPU without them (an AVX2-only
AMD EPYC, session 8) oneDNN emulates bf16: a training step of ``configs/sna.yaml`` took
17 s in ``bf16-mixed`` against 3.2 s in ``32-true`` (5.3x slower; benchmarks/planning_results.md,
session 8). So the project's configs ask for ``"auto"`` (planning) or let the CLI fall back
(training, ``bf16_fallback``), and an explicit ``"bf16"`` on such a CPU warns.
"""

from __future__ import annotations

import warnings

import torch

__all__ = [
    "CONV_BACKENDS",
    "SLOW_BF16_MESSAGE",
    "use_conv_backend",
    "native_bf16",
    "resolve_conv_backend",
    "resolve_precision",
]

CONV_BACKENDS = ("auto", "onednn", "native")

SLOW_BF16_MESSAGE = (
    "this CPU has no native bfloat16 (no AVX512-bf16/AMX: oneDNN emulates it), so bf16 is "
    "several times slower than fp32 here (5.3x measured for an SNA training step)"
)


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` runs bfloat16 convolutions and matmuls natively (fast)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if dev.type == "cpu":
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def resolve_precision(precision: str, device: str | torch.device = "cpu") -> str:
    """The planner's precision: ``"32"``, ``"bf16"`` or ``"auto"`` -> ``"32"`` or ``"bf16"``.

    ``"auto"`` is ``"bf16"`` where :func:`native_bf16` holds and ``"32"`` elsewhere; an explicit
    ``"bf16"`` on a CPU without native bf16 is kept but warns (it is slow, not wrong).
    """
    if precision not in ("32", "bf16", "auto"):
        raise ValueError(f"precision must be '32', 'bf16' or 'auto'; got {precision!r}")
    if precision == "auto":
        return "bf16" if native_bf16(device) else "32"
    if precision == "bf16" and torch.device(device).type == "cpu" and not native_bf16(device):
        warnings.warn(f"precision 'bf16' on {device}: {SLOW_BF16_MESSAGE}; use '32' or 'auto'", stacklevel=2)
    return precision


def resolve_conv_backend(backend: str, precision: str, device: str | torch.device = "cpu") -> str:
    """Which CPU convolution kernels the planner's rollouts use: ``"onednn"`` or ``"native"``.

    ``"onednn"`` is PyTorch's default on CPU (oneDNN, formerly MKL-DNN). ``"native"`` turns
    oneDNN off around the rollout, so fp32 convolutions go to PyTorch's own CPU kernels
    (NNPACK where it applies). On the AVX2-only AMD EPYC of sessions 8-11 an M = 50 rollout
    of the planning SNA took 9.5 s against 11.5 s (1.2x, 1 thread); the designated pixels
    moved by < 0.001 px (benchmarks/planning_results.md, session 11). Training keeps oneDNN:
    there the native backward was 1.6x slower. ``"auto"`` is ``"native"`` for fp32 on a CPU
    where NNPACK is built in, else ``"onednn"`` (bf16 convolutions need oneDNN; on a GPU the
    flag does nothing).
    """
    if backend not in CONV_BACKENDS:
        raise ValueError(f"conv_backend must be one of {list(CONV_BACKENDS)}; got {backend!r}")
    if backend != "auto":
        return backend
    cpu = torch.device(device).type == "cpu"
    return "native" if cpu and precision == "32" and torch.backends.nnpack.is_available() else "onednn"


class use_conv_backend:  # noqa: N801 - used like torch's own context managers
    """Context manager: oneDNN convolutions off inside when ``backend == "native"``.

    The previous ``torch.backends.mkldnn.enabled`` comes back on exit, also after an error.
    """

    def __init__(self, backend: str) -> None:
        if backend not in ("onednn", "native"):
            raise ValueError(f"conv_backend needs a resolved backend 'onednn' or 'native'; got {backend!r}")
        self.backend = backend
        self._previous: bool | None = None

    def __enter__(self) -> use_conv_backend:
        self._previous = torch.backends.mkldnn.enabled
        if self.backend == "native":
            torch.backends.mkldnn.enabled = False
        return self

    def __exit__(self, *exc) -> None:
        torch.backends.mkldnn.enabled = self._previous
