"""The command line that the replay scripts in ``benchmarks/`` share.

Each of them (``push_sides.py``, ``replay_trackers.py``, ``view_fusion_offline.py``,
``hold_counterfactual.py``, ``rotated_reference_probe.py``) takes a finished ``evaluate`` row,
rebuilds its episodes from their seeds and recorded actions, and measures something the row
did not log. They take the same four arguments, defined here once so that they read and fail
alike:

* ``--config``: the benchmark YAML(s) the row ran with, layered in order as ``evaluate``'s
  repeated ``--config`` (the scene, cameras and planner settings come from them);
* ``--row``: ``DIR:ROW`` (an ``evaluate`` output folder and a row name) or ``FILE.json:LABEL``
  (a row archive of ``benchmarks/archive_rows.py``);
* ``--tasks``: a subset of the finished tasks (``"0:20"``, ``"3,5,7"``), default all of them;
* ``--output``: where to write the JSON (the command line, the summary, the per-task records).

Scripts add their own arguments to the parser :func:`replay_parser` returns, check them, and
call :func:`load_row`, which raises :class:`ValueError` or :class:`FileNotFoundError` naming
the bad value (the scripts turn it into ``parser.error``: exit status 2, nothing written).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["config_from", "load_row", "replay_parser", "write_output"]

#: the benchmark config a replay script reads when ``--config`` is not given
DEFAULT_CONFIG = "configs/benchmark/push_cpu.yaml"


def replay_parser(description: str, *, output_help: str = "write the per-task records and the summary as JSON here",
                  num_threads: bool = False, default_config: Sequence[str] = (DEFAULT_CONFIG,),
                  **parser_options: Any) -> argparse.ArgumentParser:
    """An :class:`argparse.ArgumentParser` (``parser_options`` passed on) with ``--config``
    (default ``default_config``), ``--row``, ``--tasks`` and ``--output`` (and ``--num_threads``
    for the scripts that run a network)."""
    p = argparse.ArgumentParser(description=description, **parser_options)
    p.add_argument("--config", nargs="+", default=list(default_config),
                   help="the benchmark YAML(s) the row ran with, layered in order as evaluate's repeated --config")
    p.add_argument("--row", required=True, metavar="DIR:ROW",
                   help="the finished row whose episodes are replayed: an evaluate output folder and a row name "
                        "(DIR:ROW), or a row archive of benchmarks/archive_rows.py (FILE.json:LABEL)")
    p.add_argument("--tasks", default=None, help="task subset, e.g. '0:20' or '3,5,7' (default: every finished task)")
    if num_threads:
        p.add_argument("--num_threads", type=int, default=1, help="torch threads for the networks the replay runs")
    p.add_argument("--output", default=None, help=output_help)
    return p


def config_from(paths: Sequence[str]):
    """The :class:`~vf_lightning.evaluation.benchmark.BenchmarkConfig` of ``paths`` layered in
    order, as ``evaluate --config A --config B`` reads them."""
    from vf_lightning.evaluation import benchmark as bm

    cfg, _ = bm.parse_config([a for c in paths for a in ("--config", c)])
    return cfg


def load_row(args: argparse.Namespace) -> tuple[Any, dict[int, dict[str, Any]]]:
    """``(config, results)`` of a parsed replay command line: the layered config and the row's
    finished task results with their recorded actions, by task index (``--tasks`` applied).
    Raises :class:`ValueError` / :class:`FileNotFoundError` naming a bad ``--row`` or ``--tasks``."""
    from vf_lightning.evaluation import benchmark as bm

    if getattr(args, "num_threads", None) is not None:
        if args.num_threads < 1:
            raise ValueError(f"--num_threads must be >= 1, got {args.num_threads}")
        import torch

        torch.set_num_threads(args.num_threads)
    cfg = config_from(args.config)
    return cfg, bm.recorded_episodes(cfg, args.row, args.tasks)


def write_output(args: argparse.Namespace, argv: Sequence[str] | None, summary: Any, tasks: list[dict[str, Any]],
                 **extra: Any) -> None:
    """Write ``--output`` (when given): the command line (``argv``, or the process's own when
    None), ``extra`` fields, the summary and the per-task records."""
    if not args.output:
        return
    from vf_lightning.evaluation import benchmark as bm

    bm.write_replay(args.output, list(argv) if argv is not None else sys.argv[1:], summary, tasks, **extra)
