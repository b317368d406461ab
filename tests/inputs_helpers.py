"""Shared by the input tests and the fuzzer: a tiny valid scene and the CLI run in-process."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from fibrewrap.cli import main

TINY = """\
units = "mm"

[[body]]
name = "ball"
sphere = { center = [0.0, 0.0, 0.0], radius = 3.0 }

[[body]]
name = "base"
sphere = { center = [0.0, -40.0, 0.0], radius = 1.0 }

[[fibre]]
name = "f1"
origin = { body = "base", point = [-6.0, 36.0, 0.0] }
insertion = { body = "base", point = [6.0, 36.0, 0.0] }
spheres = 6
radius = 0.5
material = { law = "funk", A = 1.0, B = 10.0 }
reference_strain = 0.02
"""

MOTION = "step,body,tx,ty,tz,rx,ry,rz\n0,ball,0,0,0,0,0,0\n1,ball,0,0.5,0,0,0,0.1\n"


def run_cli(scene: Path, out: Path) -> tuple[int, str, str]:
    """``fibrewrap run SCENE --out OUT --quiet`` in this process: (exit code, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(["run", str(scene), "--out", str(out), "--quiet"])
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, stdout.getvalue(), stderr.getvalue()


def assert_refused(code: int, err: str, out: Path, *fields: str) -> str:
    """Exit 2, one line on stderr naming ``fields``, no traceback, nothing in ``out``."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for f in fields:
        assert f in lines[0], lines[0]
    assert not out.exists()
    return lines[0]
