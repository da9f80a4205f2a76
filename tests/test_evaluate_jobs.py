"""``evaluate --jobs N``: worker processes that claim tasks, on real tasks (fast rows only)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest
from evaluate_helpers import FAST_ROWS, write_config

from vf_lightning.evaluation import jobs
from vf_lightning.evaluation.benchmark import main


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_claim_is_won_once_until_released(tmp_path):
    task = tmp_path / "tasks" / "random" / "0003.json"
    assert jobs.try_claim(task)
    assert not jobs.try_claim(task)
    assert jobs.claim_path(task).read_text().split() == [socket.gethostname(), str(__import__("os").getpid())]
    jobs.release(task)
    assert jobs.try_claim(task)


def test_only_dead_local_claims_are_stale(tmp_path):
    folder = tmp_path / "tasks" / "random"
    folder.mkdir(parents=True)
    (folder / "0000.claim").write_text(f"{socket.gethostname()} {_dead_pid()}\n")
    (folder / "0001.claim").write_text("another-host 1\n")  # cannot be checked from here: kept
    (folder / "0002.claim").write_text(f"{socket.gethostname()} {__import__('os').getpid()}\n")  # alive: kept
    (folder / "0003.claim").write_text("")  # torn by a writer that died mid-write
    removed = jobs.clear_stale_claims(tmp_path)
    assert sorted(p.name for p in removed) == ["0000.claim", "0003.claim"]
    assert sorted(p.name for p in folder.iterdir()) == ["0001.claim", "0002.claim"]


def test_jobs_run_each_task_once_and_equal_a_single_run(tmp_path, capsys):
    single = write_config(tmp_path / "single.yaml", tmp_path / "single", FAST_ROWS, num_tasks=3)
    assert main(["--config", str(single)]) == 0
    expected = json.loads((tmp_path / "single" / "results.json").read_text())

    out = tmp_path / "par"
    config = write_config(tmp_path / "par.yaml", out, FAST_ROWS, num_tasks=3)
    (out / "tasks" / "random").mkdir(parents=True)
    (out / "tasks" / "random" / "0001.claim").write_text(f"{socket.gethostname()} {_dead_pid()}\n")  # a killed run's
    capsys.readouterr()
    proc = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--jobs", "2"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 workers started" in proc.stdout
    assert "removed a stale claim" in proc.stdout and "0001.claim" in proc.stdout
    for row in ("random", "oracle"):
        # every task ran in exactly one worker: one result line each
        assert sorted(int(line.split(" task ")[1].split(":")[0]) for line in proc.stdout.splitlines()
                      if line.startswith(f"[evaluate] {row} task ")) == [0, 1, 2]
        assert sorted(p.name for p in (out / "tasks" / row).iterdir()) == ["0000.json", "0001.json", "0002.json"]
    result = json.loads((out / "results.json").read_text())
    assert result["missing_tasks"] == {}
    for row in ("random", "oracle"):
        for key in ("num_tasks", "success_rate", "final_distance", "improvement"):
            assert result["rows"][row][key] == pytest.approx(expected["rows"][row][key]), (row, key)
    assert "| oracle | 3 |" in proc.stdout
    # a rerun finds everything done and starts no worker
    again = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--jobs", "2", "--only", "[random]"],
        capture_output=True, text=True, timeout=300,
    )
    assert again.returncode == 0 and "workers started" not in again.stdout
    assert "row random: 3 of 3 tasks already done, 0 to run" in again.stdout


def test_a_task_claimed_by_a_live_worker_elsewhere_is_left_to_it(tmp_path, capsys):
    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[:1], num_tasks=2)
    (out / "tasks" / "random").mkdir(parents=True)
    (out / "tasks" / "random" / "0000.claim").write_text("another-host 12345\n")
    assert main(["--config", str(config), "--jobs", "2"]) == 0
    log = capsys.readouterr().out
    assert "1 worker started" in log  # never more workers than tasks
    assert not (out / "tasks" / "random" / "0000.json").exists() and (out / "tasks" / "random" / "0001.json").is_file()
    assert "incomplete rows (missing tasks): {'random': [0]}" in log


def test_bad_jobs_and_failing_workers_are_reported(tmp_path, capsys):
    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[:1], num_tasks=2)
    assert main(["--config", str(config), "--jobs", "0"]) == 2
    assert "--jobs must be >= 1; got 0" in capsys.readouterr().err
    # a row that needs a predictor checkpoint that is not configured: refused before any worker starts
    rows = [*FAST_ROWS[:1], {"name": "learned", "tracker": "ground_truth"}]
    config = write_config(tmp_path / "c2.yaml", out, rows, num_tasks=2)
    assert main(["--config", str(config), "--jobs", "2"]) == 2
    captured = capsys.readouterr()
    assert "error: row 'learned' plans with a trained predictor but no checkpoint is configured" in captured.err
    assert "workers started" not in captured.out and not (out / "tasks").exists()
    # a checkpoint file that exists but does not load: each worker fails on it when the row starts
    broken = tmp_path / "broken.ckpt"
    broken.write_text("not a checkpoint\n")
    config = write_config(tmp_path / "c3.yaml", out, rows, checkpoint=broken, num_tasks=2)
    assert main(["--config", str(config), "--jobs", "2"]) == 1
    err = capsys.readouterr().err
    assert "workers exited with codes {0: 1, 1: 1}" in err and "rerun the same command to resume" in err
    # the rows before the failing one are done and kept; no claim is left behind
    assert sorted(p.name for p in (out / "tasks" / "random").iterdir()) == ["0000.json", "0001.json"]
    assert not list(out.glob("tasks/*/*.claim"))


def test_ctrl_c_stops_every_worker_and_a_rerun_finishes_the_rest(tmp_path):
    import os
    import signal
    import time

    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[1:], num_tasks=6, max_steps=6)
    command = [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--jobs", "2"]
    # A terminal's Ctrl-C reaches a process whose SIGINT is at its default. A test run started in
    # the background of a non-interactive shell (`cmd &`) inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler, so the run would finish with 0 (session 22): restore it.
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 300
    while not list(out.glob("tasks/oracle/*.json")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: parent and workers
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted: the finished tasks are kept" in err
    finished = {p.name: p.read_text() for p in (out / "tasks" / "oracle").glob("*.json")}
    assert 1 <= len(finished) < 6
    for text in finished.values():
        json.loads(text)  # whole files only
    rerun = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert f"row oracle: {len(finished)} of 6 tasks already done, {6 - len(finished)} to run" in rerun.stdout
    assert all((out / "tasks" / "oracle" / name).read_text() == text for name, text in finished.items())
    assert json.loads((out / "results.json").read_text())["missing_tasks"] == {}
    assert not list(out.glob("tasks/*/*.claim"))


def test_the_parent_polls_while_its_workers_run(tmp_path):
    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[1:], num_tasks=2)
    seen = []
    codes = jobs.run_workers(["--config", str(config)], 1, poll=lambda: seen.append(len(list(out.glob("tasks/oracle/*.json")))), poll_seconds=0.5)
    assert codes == [0]
    # several calls while the worker started and ran (it imports torch and dm_control first), one after
    assert len(seen) >= 3 and seen[0] == 0 and seen[-1] == 2


def test_sigterm_to_the_parent_stops_every_worker(tmp_path):
    """``kill PID`` (a scheduler's stop) of a --jobs parent: it terminates its workers before it
    exits with 143, instead of dying alone and leaving them running."""
    import os
    import signal
    import time

    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[1:], num_tasks=6, max_steps=6)
    proc = subprocess.Popen([sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = ""
        while "workers started" not in line and proc.poll() is None:
            line = proc.stdout.readline()
        pids = [int(p) for p in line.split("(pids ")[1].rstrip(")\n").split(", ")]
        assert len(pids) == 2
        time.sleep(0.5)
        os.kill(proc.pid, signal.SIGTERM)  # the parent only, not its process group
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 143, err[-3000:]
        assert "terminated: the finished tasks are kept" in err

        def alive(pid: int) -> bool:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return False
            return True

        deadline = time.time() + 10
        while any(alive(p) for p in pids) and time.time() < deadline:
            time.sleep(0.1)
        assert not any(alive(p) for p in pids), f"workers {pids} still run after their parent was stopped"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of the run (its workers share its group)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
