"""Released checkpoints: a ``fit`` checkpoint without its training state, for planning and sharing.

A Lightning checkpoint of the planning DNA is 4.6 MB, two thirds of it Adam's moments and the
loops' state that only ``--ckpt_path`` resumes need. :func:`release_checkpoint` keeps what
loading for planning reads (the weights, the saved hyper-parameters that rebuild the network,
the data set's scene that ``evaluate`` checks the suite against, the step) and records where
it came from, so the result is a third of the size and loads wherever the checkpoint does
(``VideoPredictionModule`` / ``RegistrationModule`` checkpoints alike)::

    python -m vf_lightning.checkpoints outputs/dna_finetune/checkpoints/last.ckpt outputs/released/dna_finetune.ckpt
"""

from __future__ import annotations

import argparse
import hashlib
import os
from pathlib import Path
from typing import Any

import torch

__all__ = ["INSTANTIATOR", "TRAINING_STATE", "instantiable_spec", "release_checkpoint", "sha256"]

#: checkpoint entries only a resumed fit reads
TRAINING_STATE = ("optimizer_states", "lr_schedulers", "loops", "callbacks")


#: the ``hparams["_instantiator"]`` that makes ``load_from_checkpoint`` rebuild the parts below
INSTANTIATOR = "lightning.pytorch.cli.instantiate_module"


def instantiable_spec(part: Any, init_args_attribute: str) -> dict[str, Any]:
    """``{"class_path", "init_args"}`` of a module's part (a network, a loss), its init arguments
    read from ``part.<init_args_attribute>``: how a LightningModule saves a part in its hparams,
    never pickled, so ``load_from_checkpoint`` (``weights_only``) rebuilds it through
    :data:`INSTANTIATOR`."""
    return {
        "class_path": f"{type(part).__module__}.{type(part).__qualname__}",
        "init_args": dict(getattr(part, init_args_attribute, {})),
    }


def sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def release_checkpoint(source: str | os.PathLike, destination: str | os.PathLike) -> dict[str, Any]:
    """Write ``source`` without :data:`TRAINING_STATE` to ``destination``; returns what was written.

    The result records ``released_from``: the source's path, its SHA-256 and its optimizer step.
    Raises ``FileNotFoundError`` for a missing source, ``ValueError`` for a file that is not a
    Lightning checkpoint (no ``state_dict``) or a destination equal to the source (nothing is
    written then), and never leaves a half-written destination.
    """
    src, dst = Path(source), Path(destination)
    if not src.is_file():
        raise FileNotFoundError(f"checkpoint {str(src)!r} does not exist")
    if dst.exists() and dst.resolve() == src.resolve():
        raise ValueError(f"destination {str(dst)!r} is the source checkpoint; give another path")
    blob = torch.load(src, map_location="cpu", weights_only=False)
    if not isinstance(blob, dict) or not isinstance(blob.get("state_dict"), dict):
        raise ValueError(f"{str(src)!r} is not a Lightning checkpoint (expected a dict with a 'state_dict')")
    released = {k: v for k, v in blob.items() if k not in TRAINING_STATE}
    released["released_from"] = {"path": str(source), "sha256": sha256(src), "global_step": int(blob.get("global_step", 0))}
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + f".tmp{os.getpid()}")
    torch.save(released, tmp)
    os.replace(tmp, dst)
    return released


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vf_lightning.checkpoints", description=__doc__.split("\n\n")[0])
    parser.add_argument("source", help="a .ckpt written by `python -m vf_lightning fit`")
    parser.add_argument("destination", help="where to write the released checkpoint")
    args = parser.parse_args(argv)
    try:
        released = release_checkpoint(args.source, args.destination)
    except (FileNotFoundError, ValueError) as exc:
        parser.exit(2, f"error: {exc}\n")
    size = Path(args.destination).stat().st_size
    print(f"{args.destination}: step {released['released_from']['global_step']}, {size / 1e6:.2f} MB, sha256 {sha256(args.destination)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
