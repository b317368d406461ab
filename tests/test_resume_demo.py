"""A resumed demo run repeats the uninterrupted one (nodes, forces and steps to 1e-9)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from fibrewrap.cli import demo_scene
from fibrewrap.results.tables import read_table
from fibrewrap.run import run_scene

pytest.importorskip("myo_sim")


@pytest.fixture(scope="session")
def demo_full(tmp_path_factory, demo_trees):
    """One uninterrupted demo run, shared by every cut."""
    out = tmp_path_factory.mktemp("demo") / "full"
    summary = run_scene(demo_scene(), out, quiet=True, cache_dir=demo_trees)
    return out, summary


def cut_after(full: Path, work: Path, step: int) -> Path:
    """The folder a run killed right after ``step`` leaves (tables, vtp and state to ``step``)."""
    work.mkdir()
    shutil.copy2(full / "run.json", work / "run.json")
    for name in ("steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv"):
        lines = (full / name).read_text().splitlines(keepends=True)
        kept = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= step]
        (work / name).write_text("".join(kept))
    for sub, suffix in (("vtk", "vtp"), ("state", "npz")):
        (work / sub).mkdir()
        for k in range(step + 1):
            src = full / sub / f"step_{k:04d}.{suffix}"
            if src.exists():
                os.link(src, work / sub / src.name)
    return work


@pytest.mark.parametrize("step", [0, 1, 20, 59])
def test_resumed_demo_equals_the_uninterrupted_run(demo_full, demo_trees, tmp_path, step):
    full, summary = demo_full
    assert summary.totals.steps == 61
    work = cut_after(full, tmp_path / "cut", step)
    resumed = run_scene(demo_scene(), work, quiet=True, resume=True, cache_dir=demo_trees)
    assert resumed.first_step == step + 1
    assert resumed.totals.steps_converged == summary.totals.steps_converged
    for name, tol in (("nodes.csv", 1e-9), ("forces.csv", 1e-9), ("steps.csv", 1e-9)):
        a, b = read_table(full / name), read_table(work / name)
        assert a.keys() == b.keys()
        for col in a:
            if col == "time_s":
                continue
            if a[col].dtype.kind in "US":
                np.testing.assert_array_equal(a[col], b[col], err_msg=f"{name}:{col}")
            else:
                np.testing.assert_allclose(
                    b[col], a[col], rtol=0, atol=tol, err_msg=f"{name}:{col}"
                )
