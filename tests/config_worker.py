"""A long-lived ``python -m vf_lightning ...`` (or ``python benchmarks/SCRIPT.py ...``) for tests.

``fit ... --print_config`` in a fresh process costs ~7 s on the 2-core CI machine, nearly all
of it importing torch, Lightning and jsonargparse; the config tests resolve ~40 stacks. One
worker process per test session pays the imports once and answers each request with the
CLI's own entry point (``vf_lightning.cli.main``) under the request's environment and working
directory, so what a test reads is what the command line prints.

The benchmark scripts' tests call them ~55 times (each start imports torch and dm_control, ~4 s);
``run_script`` runs them the same way. Measured (session 48, 2 cores): tests/test_fit_cli.py's
config tests 280 s -> 45 s; the six script-test files 250 s -> 67 s.

Protocol: one JSON request per line on stdin (``{"argv": [...], "env": {...}, "cwd": "...",
"script": null or a path}``),
one JSON reply per line on stdout (``{"rc": int, "stdout": str, "stderr": str}``).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import os
import runpy
import subprocess
import sys
import threading
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def serve() -> None:
    """The worker's loop (run as ``python tests/config_worker.py``)."""
    # the replies get their own copy of stdout; anything written to fd 1 outside a request's
    # redirect (a library's handler bound to the original stream) goes to stderr instead
    channel = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    from vf_lightning.cli import main

    for line in sys.stdin:
        request = json.loads(line)
        saved_env, saved_cwd, saved_argv, saved_path = dict(os.environ), os.getcwd(), list(sys.argv), list(sys.path)
        torch = sys.modules.get("torch")
        saved_threads = torch.get_num_threads() if torch is not None else None
        out, err, rc = io.StringIO(), io.StringIO(), 0
        try:
            os.environ.clear()
            os.environ.update(request["env"])
            os.chdir(request["cwd"])
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                if request.get("script"):  # as ``python SCRIPT ARGV``: its __main__ block, its sys.exit
                    sys.argv = [request["script"], *request["argv"]]
                    sys.path.insert(0, os.path.dirname(request["script"]))  # as python puts the script's folder first
                    runpy.run_path(request["script"], run_name="__main__")
                else:  # as ``python -m vf_lightning ARGV``: argv[0] is the package's __main__.py
                    sys.argv = [str(REPO / "vf_lightning" / "__main__.py"), *request["argv"]]
                    rc = main(request["argv"]) or 0
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if not isinstance(exc.code, (int, type(None))):
                err.write(str(exc.code))
        except Exception:  # reported to the test like a crashed process's traceback
            rc = 1
            err.write(traceback.format_exc())
        finally:
            os.environ.clear()
            os.environ.update(saved_env)
            os.chdir(saved_cwd)
            sys.argv[:], sys.path[:] = saved_argv, saved_path
            if saved_threads is not None:  # a script's torch.set_num_threads stays with it
                torch.set_num_threads(saved_threads)
        channel.write(json.dumps({"rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue()}) + "\n")
        channel.flush()


class _Client:
    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self._log = None
        atexit.register(self.close)  # the worker ends with the test session

    def run(self, argv: list[str], env: dict[str, str], cwd: Path | str, timeout: float, script: str | None = None) -> subprocess.CompletedProcess:
        with self._lock:
            if self._proc is None or self._proc.poll() is not None:
                import tempfile

                self._log = tempfile.TemporaryFile(mode="w+")  # the worker's own stderr, for a crash report
                self._proc = subprocess.Popen(
                    [sys.executable, str(Path(__file__).resolve())], cwd=REPO, text=True, stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, stderr=self._log, env=dict(os.environ, PYTHONPATH=str(REPO)),
                )
            self._proc.stdin.write(json.dumps({"argv": list(argv), "env": dict(env), "cwd": str(cwd), "script": script}) + "\n")
            self._proc.stdin.flush()
            timer = threading.Timer(timeout, self._proc.kill)
            timer.start()
            try:
                line = self._proc.stdout.readline()
            finally:
                timer.cancel()
            if not line:
                self._log.seek(0)
                raise RuntimeError(f"the config worker died or passed the {timeout} s timeout (rc {self._proc.wait()}) "
                                   f"on {argv}:\n{self._log.read()[-4000:]}")
            reply = json.loads(line)
            return subprocess.CompletedProcess(argv, reply["rc"], reply["stdout"], reply["stderr"])

    def close(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.stdin.close()
            self._proc.wait(timeout=30)


_CLIENT = _Client()


def run_cli(argv: list[str], env: dict[str, str] | None = None, cwd: Path | str = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m vf_lightning ARGV`` as the shared worker runs it: rc, stdout and stderr.

    For commands that only resolve and print (``--print_config``): a command that trains would
    run inside the worker and share its process with later requests."""
    return _CLIENT.run(argv, dict(os.environ) if env is None else env, cwd, timeout)


def run_script(script: str | Path, argv: list[str], env: dict[str, str] | None = None, cwd: Path | str = REPO,
               timeout: float = 300) -> subprocess.CompletedProcess:
    """``python SCRIPT ARGV`` (a benchmarks/ script) run by the shared worker: its ``__main__``
    block with that ``sys.argv``, its exit code, stdout and stderr. The worker's imports (torch,
    the package) are cached, the script's own module code runs afresh each time."""
    return _CLIENT.run(argv, dict(os.environ) if env is None else env, cwd, timeout, script=str(Path(REPO, script)))


def run_python(cmd: list[str], cwd: Path | str | None = None, env: dict[str, str] | None = None,
               timeout: float = 300) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True)`` for ``cmd = [sys.executable,
    SCRIPT, *ARGS]``, run by the shared worker (``run_script``) in ``cwd`` (default: here)."""
    if len(cmd) < 2 or cmd[0] != sys.executable or str(cmd[1]).startswith("-"):
        raise ValueError(f"run_python runs [sys.executable, SCRIPT, *ARGS], got {cmd[:3]}")
    return run_script(cmd[1], [str(a) for a in cmd[2:]], env, os.getcwd() if cwd is None else cwd, timeout)


if __name__ == "__main__":
    serve()
