"""The benchmark scripts' own documentation: what ``--help`` prints is the command as written."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_docstring_keeps_its_line_continuations(script):
    """A ``\\`` at the end of a line in a plain (non-raw) docstring joins the lines, so the
    multi-line example commands that ``--help`` prints would collapse into one run-on line."""
    tree = ast.parse(script.read_text())
    doc = ast.get_docstring(tree, clean=False)
    assert doc is not None, f"{script.name} has no module docstring"
    node = tree.body[0].value
    source = ast.get_source_segment(script.read_text(), node)
    literal = source[source.index('"""') + 3:source.rindex('"""')]
    assert doc == literal or not source.startswith('"""'), (
        f"{script.name}: its docstring reads differently from its source (an escape such as a trailing "
        "backslash is interpreted); make it a raw string (r\"\"\")")


def test_help_prints_the_archive_example_one_option_a_line():
    script = next(s for s in SCRIPTS if s.name == "archive_rows.py")
    run = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "    python benchmarks/archive_rows.py \\\n        --row gt_seed2=" in run.stdout
