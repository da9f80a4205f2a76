"""Parallel ``evaluate`` on one machine: worker processes that claim (row, task) pairs.

``evaluate --jobs N`` starts N worker processes of the same command. Each worker walks the
same to-do list and takes a task only after creating its claim file
(``tasks/<row>/<index>.claim``, ``O_CREAT | O_EXCL``: exactly one worker wins), so the work
balances itself however long each task takes, and a resumed run splits whatever is left.
That is what fixed shards (``--shard_index/--num_shards``) cannot do: a strided split fixed at
the start leaves one process idle while the other still has its slow tasks.

A claim names its host and process id. A worker that dies leaves its claim behind; the next
``--jobs`` run on the same host removes claims whose process is gone before it starts. Claims
from other hosts (several machines on one shared folder, each with ``--claim_tasks true``)
are left alone.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["claim_path", "clear_stale_claims", "release", "run_workers", "try_claim"]


def claim_path(task_path: Path) -> Path:
    """The claim file beside a task's result file."""
    return Path(task_path).with_suffix(".claim")


def try_claim(task_path: Path) -> bool:
    """Create the task's claim for this process; False when another process holds it."""
    path = claim_path(task_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as fh:
        fh.write(f"{socket.gethostname()} {os.getpid()}\n")
    return True


def release(task_path: Path) -> None:
    """Remove this process's claim (missing is fine: the claim was cleared as stale)."""
    claim_path(task_path).unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def clear_stale_claims(output_dir: Path) -> list[Path]:
    """Remove claims left by dead processes of this host; return the removed paths."""
    removed = []
    host = socket.gethostname()
    for path in sorted(Path(output_dir).glob("tasks/*/*.claim")):
        try:
            owner, pid_text = path.read_text().split()
            pid = int(pid_text)
        except (OSError, ValueError):
            owner, pid = host, -1  # unreadable or torn: its writer died mid-write
        if owner == host and (pid <= 0 or not _alive(pid)):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def run_workers(
    argv: Sequence[str], jobs: int, poll: Callable[[], None] | None = None, poll_seconds: float = 5.0
) -> list[int]:
    """Run ``jobs`` workers of ``python -m vf_lightning evaluate ARGV --claim_tasks true``.

    The workers share this process's stdout and stderr (each line names its row and task).
    ``poll`` is called every ``poll_seconds`` while they run and once after (the caller logs
    the tasks finished so far). Returns their exit codes. On Ctrl-C, or a SIGTERM to this
    process (a job scheduler's stop, ``kill PID``), every worker is terminated before the
    interrupt propagates (SIGTERM: ``SystemExit(143)``, the shell's code for it); a claim left
    behind is stale and the next run clears it.
    """
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1; got {jobs}")
    command = [sys.executable, "-m", "vf_lightning", "evaluate", *argv, "--jobs", "1", "--claim_tasks", "true"]
    procs: list[subprocess.Popen] = []
    # SIGTERM's default action ends this process at once and leaves the workers running:
    # raise instead, so the cleanup below runs (signal handlers can only be set in the main thread)
    handles = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if handles else None
    if handles:
        signal.signal(signal.SIGTERM, _raise_on_sigterm)
    try:
        for _ in range(jobs):
            procs.append(subprocess.Popen(command))
        print(f"[evaluate] {jobs} worker{'s' if jobs != 1 else ''} started (pids {', '.join(str(p.pid) for p in procs)})", flush=True)
        while any(p.poll() is None for p in procs):
            time.sleep(poll_seconds)
            if poll is not None:
                poll()
        if poll is not None:
            poll()
        return [p.returncode for p in procs]
    except BaseException:
        if handles:  # a second SIGTERM must not cut the cleanup short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        raise
    finally:
        if handles:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def _raise_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # 143: what a shell reports for a process ended by SIGTERM
