"""Reliable runs (issue 10): results never lost or contradicted, torn tails, locks, exit codes."""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fibrewrap.cli import main
from fibrewrap.results import store
from fibrewrap.results.tables import ORDER, read_table
from fibrewrap.run import RunSummary, run_scene
from fibrewrap.scene.schema import load_scene
from test_simulate import make_scene

PER_STEP = ["steps.csv", "nodes.csv", "segments.csv", "fibres.csv", "forces.csv"]


def fingerprint(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file of a results folder (its cache left out)."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file() and "cache" not in p.relative_to(folder).parts:
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def tables_without_time(folder: Path) -> dict[str, dict]:
    out = {}
    for name in PER_STEP:
        t = read_table(Path(folder) / name)
        t.pop("time_s", None)
        out[name] = t
    return out


def assert_same_tables(a: Path, b: Path) -> None:
    ta, tb = tables_without_time(a), tables_without_time(b)
    for name in PER_STEP:
        assert ta[name].keys() == tb[name].keys()
        for col in ta[name]:
            np.testing.assert_array_equal(ta[name][col], tb[name][col], err_msg=f"{name}:{col}")


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """An uninterrupted run of the small two-fibre scene (6 steps)."""
    tmp = tmp_path_factory.mktemp("full")
    scene = make_scene(tmp)
    out = tmp / "out"
    summary = run_scene(scene, out, quiet=True)
    sc = load_scene(scene)
    sizes = [(f.name, f.spheres) for f in sc.fibres]
    bodies = [b.name for b in sc.bodies]
    return scene, out, summary, sizes, bodies


def copy_run(src: Path, dst: Path) -> Path:
    """A copy of a results folder: tables copied, per-step binaries hard-linked."""
    dst.mkdir()
    for p in src.iterdir():
        if p.is_file():
            shutil.copy2(p, dst / p.name)
    for sub in ("vtk", "state"):
        (dst / sub).mkdir()
        for p in (src / sub).iterdir():
            os.link(p, dst / sub / p.name)
    return dst


def step_rows_start(path: Path, step: int) -> int:
    """Byte offset of the first row of ``step`` in a CSV table."""
    data = path.read_bytes()
    pos = data.index(b"\n") + 1
    while not data[pos:].startswith(f"{step},".encode()):
        pos = data.index(b"\n", pos) + 1
    return pos


def cut_positions(path: Path, step: int) -> list[int]:
    """Every byte of the last row, and every row boundary of the rows of ``step``."""
    data = path.read_bytes()
    last_row = data.rindex(b"\n", 0, len(data) - 1) + 1
    start = step_rows_start(path, step)
    bounds = [i + 1 for i in range(start, len(data) - 1) if data[i : i + 1] == b"\n"]
    return sorted(set(range(last_row, len(data))) | set(bounds) | {start})


# --- torn tails ---------------------------------------------------------------------


@pytest.mark.parametrize("name", PER_STEP)
def test_recover_finds_the_last_complete_step_at_every_cut(full, tmp_path, name):
    """A table cut anywhere in its last step: every file is cut back to step 4 exactly."""
    _, out, _, sizes, bodies = full
    reference = tmp_path / "ref"
    copy_run(out, reference)
    for other in PER_STEP:  # what the files hold after step 4
        path = reference / other
        os.truncate(path, step_rows_start(path, 5))
    positions = cut_positions(out / name, 5)
    assert len(positions) > 20
    for i, pos in enumerate(positions):
        work = copy_run(out, tmp_path / f"cut{i}")
        with open(work / name, "r+b") as fh:
            fh.truncate(pos)
        rec = store.recover(work, sizes, bodies)
        assert rec.n_steps == 5, (name, pos)
        for other in PER_STEP:
            assert (work / other).read_bytes() == (reference / other).read_bytes(), (name, pos)
        assert not (work / "vtk" / "step_0005.vtp").exists()
        assert not (work / "state" / "step_0005.npz").exists()
        shutil.rmtree(work)


@pytest.mark.parametrize("name", ["vtk/step_0005.vtp", "state/step_0005.npz"])
def test_recover_drops_a_torn_step_file(full, tmp_path, name):
    _, out, _, sizes, bodies = full
    size = (out / name).stat().st_size
    for i, pos in enumerate([0, 1, size // 3, size // 2, size - 1, None]):
        work = copy_run(out, tmp_path / f"cut{i}")
        (work / name).unlink()  # (a hard link: write a new file)
        if pos is not None:
            (work / name).write_bytes((out / name).read_bytes()[:pos])
        rec = store.recover(work, sizes, bodies)
        assert rec.n_steps == 5, (name, pos)
        assert len(read_table(work / "steps.csv")["step"]) == 5
        shutil.rmtree(work)


def _cut(out: Path, work: Path, name: str, pos: int) -> Path:
    copy_run(out, work)
    if name.endswith(".csv"):
        with open(work / name, "r+b") as fh:
            fh.truncate(pos)
    else:
        data = (work / name).read_bytes()
        (work / name).unlink()
        (work / name).write_bytes(data[:pos])
    for f in ("result.json", "report.html"):  # as a run killed in its last step leaves it
        (work / f).unlink()
    return work


@pytest.mark.parametrize("name", [*PER_STEP, "vtk/step_0005.vtp", "state/step_0005.npz"])
def test_resume_after_a_torn_tail_equals_the_uninterrupted_run(full, tmp_path, name):
    scene, out, summary, _, _ = full
    data = (out / name).read_bytes()
    if name.endswith(".csv"):
        last_row = data.rindex(b"\n", 0, len(data) - 1) + 1
        cuts = [last_row + (len(data) - last_row) // 2, step_rows_start(out / name, 5) + 1]
    else:
        cuts = [len(data) // 2]
    for i, pos in enumerate(cuts):
        work = _cut(out, tmp_path / f"w{i}", name, pos)
        resumed = run_scene(scene, work, quiet=True, resume=True)
        assert resumed.first_step == 5
        assert_same_tables(out, work)
        for k in range(6):
            vtp = f"vtk/step_{k:04d}.vtp"
            assert (work / vtp).read_bytes() == (out / vtp).read_bytes()
        assert resumed.totals.steps == 6 and resumed.totals == dataclasses.replace(
            summary.totals,
            solve_time_s=resumed.totals.solve_time_s,
            median_step_ms=resumed.totals.median_step_ms,
        )
        assert json.loads((work / "result.json").read_text())["totals"]["steps"] == 6


# --- never lose or contradict earlier results ----------------------------------------


def test_a_failed_rerun_keeps_the_earlier_results_whole(full, tmp_path, monkeypatch, capsys):
    """ENOSPC in the middle of a rerun: exit 3, one line, the earlier folder untouched."""
    scene, out_full, _, _, _ = full
    out = copy_run(out_full, tmp_path / "out")
    before = fingerprint(out)
    from fibrewrap.results.tables import StepTables

    original = StepTables.write

    def write(self, r, straight):
        if r.step == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(out / "nodes.csv"))
        return original(self, r, straight)

    monkeypatch.setattr(StepTables, "write", write)
    code = main(["run", str(scene), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 3
    assert "No space left on device" in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert fingerprint(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock", "out"]


def test_a_rerun_of_the_same_scene_replaces_its_results(full, tmp_path):
    scene, out_full, _, _, _ = full
    out = copy_run(out_full, tmp_path / "out")
    (out / "steps.csv").write_text("garbage")  # replaced, not appended to
    summary = run_scene(scene, out, quiet=True)
    assert summary.totals.steps == 6
    assert_same_tables(out_full, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock", "out"]


def test_out_with_something_else_is_refused_unless_force(full, tmp_path, capsys):
    scene, out_full, _, _, _ = full
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    assert main(["run", str(scene), "--out", str(other), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and len(err.strip().splitlines()) == 1
    assert (other / "thesis.tex").read_text() == "precious"
    # another scene's results
    elsewhere = tmp_path / "s2"
    elsewhere.mkdir()
    scene2 = make_scene(elsewhere)
    scene2.write_text(scene2.read_text().replace("radius = 0.6", "radius = 0.5"))
    res = copy_run(out_full, tmp_path / "res")
    before = fingerprint(res)
    assert main(["run", str(scene2), "--out", str(res), "--quiet"]) == 2
    assert "another scene" in capsys.readouterr().err
    assert fingerprint(res) == before
    # --force replaces
    assert main(["run", str(scene), "--out", str(other), "--quiet", "--force"]) == 0
    assert not (other / "thesis.tex").exists() and (other / "result.json").is_file()


@pytest.mark.parametrize("kind", ["file", "empty"])
def test_out_that_is_a_file_or_empty_is_bad_input(full, tmp_path, capsys, kind):
    scene = full[0]
    target = tmp_path / "a_file"
    target.write_text("x")
    out = str(target) if kind == "file" else ""
    assert main(["run", str(scene), "--out", out, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1
    assert target.read_text() == "x"


@pytest.mark.parametrize("what", ["scene", "motion", "out"])
def test_permission_denied_is_one_line_and_exit_3(full, tmp_path, monkeypatch, capsys, what):
    """EACCES (monkeypatched: the tests may run as root, who reads every file)."""
    scene = full[0]
    out = tmp_path / "new" / "out"
    denied = {"scene": scene, "motion": scene.parent / "motion.csv", "out": out.parent}[what]
    real_open, real_read, real_mkdir = open, Path.read_bytes, Path.mkdir

    def check(path):
        if Path(path).absolute() == Path(denied).absolute():
            raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(Path, "read_bytes", lambda self: (check(self), real_read(self))[1])
    monkeypatch.setattr(
        "builtins.open", lambda file, *a, **k: (check(file), real_open(file, *a, **k))[1]
    )
    monkeypatch.setattr(
        Path, "mkdir", lambda self, *a, **k: (check(self), real_mkdir(self, *a, **k))[1]
    )
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "Permission denied" in err and str(denied) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_second_run_into_a_locked_folder_exits_3_naming_the_holder(full, tmp_path):
    scene = full[0]
    out = tmp_path / "out"
    with open(tmp_path / ".out.lock", "w") as fh:  # what a running run holds
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        proc = subprocess.run(
            [sys.executable, "-m", "fibrewrap", "run", str(scene), "--out", str(out), "--quiet"],
            capture_output=True,
            text=True,
            check=False,
        )
    assert proc.returncode == 3, proc.stderr
    assert f"PID {os.getpid()}" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_two_runs_at_once_one_finishes_the_other_exits_3(tmp_path):
    scene = make_scene(tmp_path, steps=30)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fibrewrap", "run", str(scene), "--out", str(out), "--quiet"]
    first = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)  # 30 steps: a few s
    lock = tmp_path / ".out.lock"
    deadline = time.monotonic() + 60
    while not (lock.exists() and lock.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.05)
    second = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert first.wait(timeout=120) == 0, first.stderr.read()
    assert second.returncode == 3 and f"PID {first.pid}" in second.stderr, second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    assert json.loads((out / "result.json").read_text())["totals"]["steps_converged"] == 30
    assert len(read_table(out / "nodes.csv")["step"]) == 30 * 50


# --- exit codes and messages -----------------------------------------------------------


def test_a_bug_prints_one_line_and_saves_the_traceback(full, tmp_path, monkeypatch, capsys):
    import fibrewrap.run

    scene, out_full, _, _, _ = full
    out = copy_run(out_full, tmp_path / "out")
    before = fingerprint(out)

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(fibrewrap.run, "_finish", broken)
    code = main(["run", str(scene), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 4
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    log = Path(err.rsplit(" ", 1)[-1])
    assert "Traceback" in log.read_text() and "ZeroDivisionError: a bug" in log.read_text()
    log.unlink()
    assert fingerprint(out) == before


def test_failed_steps_exit_1_with_messages_on_their_own_lines(tmp_path):
    scene = make_scene(tmp_path, steps=3)
    scene.write_text(scene.read_text() + "\n[solver]\nmax_iterations = 1\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fibrewrap", "run", str(scene), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.split("\n") if "did not converge" in ln]
    assert len(lines) == 3
    for ln in lines:  # not glued onto a progress bar: alone after the bar's last \r
        assert ln.split("\r")[-1].startswith("fibrewrap: step "), repr(ln)
    quiet = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, check=False)
    assert quiet.returncode == 1
    assert "steps:" not in quiet.stderr and "|" not in quiet.stderr
    assert len(quiet.stderr.strip().splitlines()) == 3


def test_help_shows_example_exit_codes_and_demo_duration():
    run = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "run", "--help"], capture_output=True, text=True
    )
    assert run.returncode == 0
    assert "example:" in run.stdout and "docs/scene.md" in run.stdout
    for code in ("0  every step converged", "1  some steps", "2  bad input", "3  the env"):
        assert code in run.stdout
    demo = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "demo", "--help"], capture_output=True, text=True
    )
    assert "61 steps" in demo.stdout and "12 s on 2 cores" in demo.stdout
    assert "knee" in demo.stdout and "--no-animation" in demo.stdout
    top = subprocess.run(
        [sys.executable, "-m", "fibrewrap", "--help"], capture_output=True, text=True
    )
    assert "exit codes" in top.stdout


def test_import_and_cli_load_no_heavy_modules():
    code = (
        "import sys, fibrewrap, fibrewrap.cli; "
        "fibrewrap.cli.build_parser(); "
        "print(sorted(m for m in ('matplotlib', 'scipy', 'trimesh', 'numba', 'numpy') "
        "if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    exe = Path(sys.executable).parent / "fibrewrap"
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "fibrewrap"]
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--version"], capture_output=True, check=True)
    assert time.perf_counter() - t0 < 1.5  # 3.4 s when everything was imported eagerly
    import fibrewrap

    assert fibrewrap.Fibre.__name__ == "Fibre" and callable(fibrewrap.simulate)


# --- summary and in-memory drawing ------------------------------------------------------


def test_run_scene_returns_a_frozen_summary_that_is_result_json(full):
    _, out, summary, _, _ = full
    assert isinstance(summary, RunSummary)
    with pytest.raises(dataclasses.FrozenInstanceError):
        summary.figure_step = 0
    on_disk = json.loads((out / "result.json").read_text())
    assert on_disk == json.loads(summary.to_json())
    assert on_disk["totals"]["steps_converged"] == summary.totals.steps_converged == 6
    assert len(summary.steps) == 6 and summary.exit_code == 0


def test_figure_and_report_are_drawn_without_reading_the_tables(tmp_path, monkeypatch):
    import fibrewrap.results.store as store_module
    import fibrewrap.results.tables as tables

    def forbidden(path):
        raise AssertionError(f"read back {path}")

    monkeypatch.setattr(tables, "read_table", forbidden)
    monkeypatch.setattr(store_module, "read_table", forbidden)
    for name in ("fibrewrap.results.report", "fibrewrap.cli"):
        module = sys.modules.get(name)
        if module is not None and hasattr(module, "read_table"):
            monkeypatch.setattr(module, "read_table", forbidden)
    scene = make_scene(tmp_path, steps=2)
    summary = run_scene(scene, tmp_path / "out", quiet=True)
    assert summary.totals.steps == 2 and (tmp_path / "out" / "report.html").is_file()
    assert set(ORDER) <= {p.name for p in (tmp_path / "out").iterdir()}


def test_tables_hold_every_digit_of_the_results(full):
    """Floats are written with repr: the tables read back as the very doubles solved."""
    _, out, summary, sizes, _ = full
    nodes = read_table(out / "nodes.csv")
    xyz = np.column_stack([nodes[c] for c in "xyz"])
    solved = np.concatenate([np.concatenate(r.nodes) for r in summary.steps])
    np.testing.assert_array_equal(xyz, solved)
    forces = read_table(out / "forces.csv")
    solved_f = np.concatenate([r.body_forces for r in summary.steps])
    np.testing.assert_array_equal(forces["fx"], solved_f[:, 0])
    steps = read_table(out / "steps.csv")
    np.testing.assert_array_equal(steps["energy"], [r.energy for r in summary.steps])


@pytest.mark.parametrize("cut", ["steps header", "no tables"])
def test_resume_of_a_run_killed_before_its_first_row(full, tmp_path, cut):
    """Killed while writing a header, or before the tables were opened: starts from step 0."""
    scene, out, _, _, _ = full
    work = copy_run(out, tmp_path / "w")
    for f in ("result.json", "report.html"):
        (work / f).unlink()
    if cut == "steps header":
        with open(work / "steps.csv", "r+b") as fh:
            fh.truncate(5)
    else:
        for name in PER_STEP:
            (work / name).unlink()
    resumed = run_scene(scene, work, quiet=True, resume=True)
    assert resumed.first_step == 0 and resumed.totals.steps == 6
    assert_same_tables(out, work)


def test_a_mesh_that_cannot_be_read_is_one_line(tmp_path, monkeypatch, capsys):
    from test_scene_mesh import make_scene as make_mesh_scene

    scene = make_mesh_scene(tmp_path)
    mesh = tmp_path / "block.stl"
    real_open = open

    def guarded(file, *a, **k):
        if isinstance(file, str | os.PathLike) and Path(file).absolute() == mesh.absolute():
            raise PermissionError(errno.EACCES, "Permission denied", str(file))
        return real_open(file, *a, **k)

    monkeypatch.setattr("builtins.open", guarded)
    code = main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code in (2, 3)
    assert "block.stl" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()
