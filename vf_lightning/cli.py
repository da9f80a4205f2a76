"""Command line: ``python -m vf_lightning <command> ...`` (also the ``vf-lightning`` script).

``fit | validate | test | predict`` go to :class:`VFLightningCLI` (a LightningCLI in subclass
mode). Its parser is jsonargparse's ``omegaconf+`` mode with absolute key paths: ``${...}``
interpolations are resolved once, on the config merged from every ``--config`` and every
command-line override. So a config names its run folder once (``trainer.default_root_dir``),
its logger and checkpoints write under ``${trainer.default_root_dir}``, and a later config or
``--trainer.default_root_dir DIR`` moves all of them together. ``collect``, ``evaluate`` and
``plugins`` are jsonargparse commands chosen *before* LightningCLI is built, because
LightningCLI subcommands always expect a model.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

LIGHTNING_COMMANDS = {
    "fit": "train a model (SNA/DNA predictor, registration network, ...)",
    "validate": "run one validation epoch of a model",
    "test": "run one test epoch of a model",
    "predict": "run prediction with a model",
}

#: command -> (module, function, one-line description). Each function takes ``argv``.
OTHER_COMMANDS = {
    "collect": ("vf_lightning.data.collect", "main", "gather unsupervised play data in the simulator"),
    "evaluate": ("vf_lightning.evaluation.benchmark", "main", "run visual MPC on a benchmark suite"),
    "plugins": ("vf_lightning.cli", "plugins_main", "list registered costs, samplers and optimizers"),
}


def _usage() -> str:
    lines = ["usage: python -m vf_lightning <command> [options]", "", "commands:"]
    for name, desc in LIGHTNING_COMMANDS.items():
        lines.append(f"  {name:<10} {desc}")
    for name, (_m, _f, desc) in OTHER_COMMANDS.items():
        lines.append(f"  {name:<10} {desc}")
    lines += ["", "Run 'python -m vf_lightning <command> --help' for a command's options."]
    return "\n".join(lines)


def _time_budget_check():
    """A callback that stops a resumed fit whose ``trainer.max_time`` the checkpoint already used up.

    Lightning's ``Timer`` restores the training time of the checkpoint, so without this a
    resumed run past ``max_time`` in total stops after one batch with exit status 0.
    """
    from datetime import timedelta

    from lightning.pytorch.callbacks import Callback, Timer

    class TimeBudgetCheck(Callback):
        def on_fit_start(self, trainer, pl_module) -> None:  # after the checkpoint's state is restored
            for timer in trainer.callbacks:
                if not isinstance(timer, Timer):
                    continue
                remaining = timer.time_remaining()
                if remaining is not None and remaining <= 0:
                    trained = timedelta(seconds=int(timer.time_elapsed()))
                    budget = timedelta(seconds=int(timer.time_elapsed() + remaining))
                    raise ValueError(
                        f"trainer.max_time {budget} is already used up: the checkpoint "
                        f"{trainer.ckpt_path} has trained for {trained}. Resume with a larger "
                        "--trainer.max_time (it counts the checkpoint's training time too)."
                    )

    return TimeBudgetCheck()


def bf16_fallback_precision(precision, accelerator, fallback: bool = True, native: bool | None = None):
    """The training precision to use, and a warning (or ``None``), for a CPU without native bf16.

    Args:
        precision: ``trainer.precision`` as configured (e.g. ``"bf16-mixed"``, ``"32-true"``).
        accelerator: ``trainer.accelerator`` (``"cpu"``, ``"auto"``, ``"gpu"``, ...).
        fallback: replace a bf16 precision by ``"32-true"`` when training runs on such a CPU
            (``bf16_fallback``); false keeps it and only warns.
        native: whether the CPU runs bf16 natively; ``None`` asks
            :func:`vf_lightning.precision.native_bf16`.

    Returns ``(precision, message)``. Training is on the CPU when ``accelerator`` is ``"cpu"``,
    or ``"auto"`` without a CUDA device.
    """
    import torch

    from vf_lightning.precision import SLOW_BF16_MESSAGE, native_bf16

    if precision is None or "bf16" not in str(precision):
        return precision, None
    acc = str(accelerator if accelerator is not None else "auto").lower()
    on_cpu = acc == "cpu" or (acc == "auto" and not torch.cuda.is_available())
    if not on_cpu:
        return precision, None
    if native is None:
        native = native_bf16("cpu")
    if native:
        return precision, None
    if fallback:
        return "32-true", (
            f"trainer.precision={precision!r} on the CPU: {SLOW_BF16_MESSAGE}; training in "
            "'32-true' instead (bf16_fallback: true; set it false to keep bf16)"
        )
    return precision, f"trainer.precision={precision!r} on the CPU: {SLOW_BF16_MESSAGE} (bf16_fallback: false)"


def _plain(value):
    """Tuples as lists, recursively, so saved and parsed settings compare by value."""
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _lightning_cli_class():
    from lightning.pytorch.cli import LightningCLI

    class VFLightningCLI(LightningCLI):
        """LightningCLI with the project's defaults (DESIGN.md §3).

        Adds ``bf16_fallback`` (top-level config key, default true): see
        :func:`bf16_fallback_precision`.
        """

        def add_arguments_to_parser(self, parser) -> None:
            parser.add_argument(
                "--bf16_fallback",
                type=bool,
                default=True,
                help=(
                    "When trainer.precision is a bf16 one and training runs on a CPU without "
                    "native bfloat16 (no AVX512-bf16/AMX), train in 32-true instead, with a "
                    "warning: bf16 is emulated there (5.3x slower measured). false keeps bf16."
                ),
            )

        def before_instantiate_classes(self) -> None:
            config = self.config[self.subcommand] if self.subcommand else self.config
            trainer = config.get("trainer")
            if trainer is None:
                return
            precision, message = bf16_fallback_precision(
                trainer.get("precision"), trainer.get("accelerator"), bool(config.get("bf16_fallback", True))
            )
            if message:
                warnings.warn(message, stacklevel=1)
            trainer["precision"] = precision

        def before_fit(self) -> None:
            self.trainer.callbacks.append(_time_budget_check())

        def _parse_ckpt_path(self) -> None:
            """Resume with the settings given, not the checkpoint's.

            Lightning's default parses the checkpoint's saved model hyperparameters over the
            config and the command line, so ``fit --ckpt_path X --model.init_args.track_weight
            0.003`` silently kept the old weight (found in session 12: three planning runs had
            trained with other loss weights than their commands said). Here the config wins,
            as everywhere else in the project, and each model setting that differs from the
            checkpoint's is named in a warning.
            """
            sub = self.config.get("subcommand")
            if not sub:
                return
            config = self.config[sub]
            ckpt_path = config.get("ckpt_path")
            if not ckpt_path or not Path(ckpt_path).is_file():
                return
            import torch

            saved = torch.load(ckpt_path, weights_only=True, map_location="cpu").get("hyper_parameters", {})
            model = config.get("model")
            init = model.get("init_args") if model is not None and hasattr(model, "get") else None
            given = init.as_dict() if hasattr(init, "as_dict") else dict(init or {})
            differ = [
                f"{k}: checkpoint {_plain(saved[k])!r}, config {_plain(given[k])!r}"
                for k in sorted(set(saved) & set(given))
                if not k.startswith("_") and k != "net" and _plain(saved[k]) != _plain(given[k])
            ]
            if differ:
                warnings.warn(
                    f"resuming from {ckpt_path} with model settings that differ from the checkpoint's; "
                    f"the config's are used: " + "; ".join(differ),
                    stacklevel=1,
                )

    return VFLightningCLI


def run_lightning(argv: list[str] | None):
    """Build and run the LightningCLI on ``argv`` (the command first, e.g. ``['fit', ...]``).

    ``None`` lets LightningCLI read ``sys.argv`` itself (passing a copy of it as ``args``
    makes Lightning warn that both were given).
    """
    from jsonargparse import set_parsing_settings
    from lightning.pytorch import LightningDataModule, LightningModule

    # ${trainer.default_root_dir} in a config means the key from the root of the fit
    # command's config (omegaconf+ would otherwise want it relative to the subcommand).
    set_parsing_settings(omegaconf_absolute_to_relative_paths=True)
    cli_class = _lightning_cli_class()
    return cli_class(
        LightningModule,
        LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        seed_everything_default=0,
        save_config_kwargs={"overwrite": True},
        parser_kwargs={"parser_mode": "omegaconf+"},
        args=argv,
    )


def plugins_main(argv: Sequence[str]) -> int:
    """``python -m vf_lightning plugins [--group G]``: a table of registered plugins."""
    from jsonargparse import ArgumentParser

    from vf_lightning.registry import GROUPS, format_table, list_plugins

    parser = ArgumentParser(prog="python -m vf_lightning plugins", description=OTHER_COMMANDS["plugins"][2])
    parser.add_argument("--group", type=str | None, default=None, help=f"only this group, one of {sorted(GROUPS)}")
    cfg = parser.parse_args(list(argv))
    if cfg.group is not None and cfg.group not in GROUPS and cfg.group not in {g for g, _ in GROUPS.values()}:
        parser.error(f"unknown group {cfg.group!r}; expected one of {sorted(GROUPS)}")
    print(format_table(list_plugins(cfg.group)))
    return 0


def main(args: Sequence[str] | None = None) -> int | None:
    """Entry point. ``args`` defaults to ``sys.argv[1:]``; tests pass a list."""
    argv = list(sys.argv[1:] if args is None else args)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command = argv[0]
    if command in LIGHTNING_COMMANDS:
        run_lightning(None if args is None else argv)
        return 0
    if command in OTHER_COMMANDS:
        module_name, func_name, _desc = OTHER_COMMANDS[command]
        module = importlib.import_module(module_name)
        rc = getattr(module, func_name)(argv[1:])
        if args is None:
            sys.exit(rc or 0)
        return rc
    import difflib

    known = list(LIGHTNING_COMMANDS) + list(OTHER_COMMANDS)
    close = difflib.get_close_matches(command, known, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    print(f"error: unknown command {command!r}; expected one of {', '.join(known)}.{hint}\n", file=sys.stderr)
    print(_usage(), file=sys.stderr)
    if args is None:
        sys.exit(2)
    return 2
