"""Parameter sweeps on Dask (issue 15): samples equal runs alone, lost workers, bad designs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import fibrewrap  # noqa: E402
from fibrewrap.cli import main  # noqa: E402
from fibrewrap.results.tables import read_table  # noqa: E402
from fibrewrap.scene.schema import load_scene  # noqa: E402
from inputs_helpers import assert_refused  # noqa: E402
from test_simulate import make_scene  # noqa: E402

STEPS = 5
DESIGN = """\
samples = 8
seed = 7
method = "latin-hypercube"

[[vary]]
path = "fibre.*.origin.point"
distribution = "normal"
sd = [0.4, 0.4, 0.2]

[[vary]]
path = "fibre.over.material.B"
distribution = "uniform"
low = 15.0
high = 25.0

[report]
coordinate = { body = "ball", axis = "y" }
"""
TOL = 1e-9


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 single-threaded worker processes, as ``fibrewrap sweep`` starts it."""
    from distributed import Client

    from fibrewrap.sweeps.engine import local_cluster

    with local_cluster(2) as cluster, Client(cluster) as c:
        yield c


def _inputs(tmp: Path, design: str = DESIGN, steps: int = STEPS) -> tuple[Path, Path]:
    tmp.mkdir(parents=True, exist_ok=True)
    scene = make_scene(tmp, steps=steps)
    (tmp / "design.toml").write_text(design)
    return scene, tmp / "design.toml"


@pytest.fixture(scope="module")
def swept(tmp_path_factory, client):
    """The 8-sample sweep of the small two-fibre scene (5 steps), uninterrupted."""
    tmp = tmp_path_factory.mktemp("swept")
    scene, design = _inputs(tmp)
    result = fibrewrap.sweep(scene, design, client=client, out=tmp / "out")
    return tmp, scene, design, tmp / "out", result


def _sample_rows(table, k: int):
    return table[table["sample"] == k].reset_index(drop=True)


def test_each_sample_equals_its_scene_run_alone(swept):
    """8 samples on 2 workers; each one's rows are those of `fibrewrap run` of its scene file."""
    tmp, _, _, out, result = swept
    samples = result.samples
    assert list(samples["status"]) == ["ok"] * 8
    assert samples["worker"].nunique() == 2  # both workers took samples
    fibres = pd.read_parquet(out / "fibres.parquet")
    bodies = pd.read_parquet(out / "bodies.parquet")
    pd.testing.assert_frame_equal(fibres, result.fibres)
    pd.testing.assert_frame_equal(bodies, result.bodies)
    assert len(fibres) == 8 * STEPS * 2 and len(bodies) == 8 * STEPS * 2
    for k in range(8):
        path = out / "scenes" / f"sample_{k:04d}.toml"
        alone = tmp / f"alone{k}"
        assert main(["run", str(path), "--out", str(alone), "--quiet"]) == 0
        f, b = _sample_rows(fibres, k), _sample_rows(bodies, k)
        run_f, run_b = read_table(alone / "fibres.csv"), read_table(alone / "forces.csv")
        assert list(f["fibre"]) == list(run_f["fibre"]) and list(f["step"]) == list(run_f["step"])
        for c in ("length", "straight_length", "max_force"):
            np.testing.assert_allclose(f[c], run_f[c], rtol=0, atol=TOL, err_msg=f"{k} {c}")
        for c in ("fx", "fy", "fz", "mx", "my", "mz"):
            np.testing.assert_allclose(b[c], run_b[c], rtol=0, atol=TOL, err_msg=f"{k} {c}")
        steps = read_table(alone / "steps.csv")
        per_step = f.groupby("step").first()
        for c in ("energy", "max_penetration", "kkt_residual", "min_curvature"):
            np.testing.assert_allclose(per_step[c], steps[c], rtol=0, atol=TOL)
    # the samples are different scenes: the sampled values are in them, the forces differ
    last = fibres[(fibres["step"] == STEPS - 1) & (fibres["fibre"] == "over")]["max_force"]
    assert np.ptp(last) > 0.1
    for k in (0, 5):
        scene = load_scene(out / "scenes" / f"sample_{k:04d}.toml")
        row = samples.iloc[k]
        for f in scene.fibres:
            point = [row[f"fibre.{f.name}.origin.point.{a}"] for a in "xyz"]
            np.testing.assert_array_equal(f.origin_point, point)
        assert scene.fibres[0].material.B == row["fibre.over.material.B"]


def test_samples_csv_holds_every_digit_of_the_sampled_values(swept):
    _, _, _, out, result = swept
    csv = pd.read_csv(out / "samples.csv", keep_default_na=False, na_values=[""])
    for c in result.samples.columns:
        if c.startswith("fibre."):
            np.testing.assert_array_equal(csv[c].to_numpy(), result.samples[c].to_numpy())
            values = result.fibres.groupby("sample")[c].first().to_numpy()
            np.testing.assert_array_equal(values, result.samples[c].to_numpy())
    summary = json.loads((out / "result.json").read_text())
    assert summary["status"]["ok"] == 8 and summary["this_run"]["solved"] == list(range(8))
    assert summary["scene"]["units"] == "mm"
    import pyarrow.parquet as pq

    assert pq.read_schema(out / "fibres.parquet").metadata[b"units"] == b"mm"


def test_the_report_has_bands_and_rank_correlations(swept):
    _, _, _, out, result = swept
    page = (out / "sweep.html").read_text()
    assert page.count("data:image/png;base64,") == 1 + 2  # the bands, a scatter row a fibre
    assert "ball translation along y (mm)" in page or "Bands" in page
    assert "fibre.over.material.B" in page and "rho" not in page.split("<h2>")[0]
    from fibrewrap.sweeps.report import band, rank_correlation

    lo, mid, hi = band(result.fibres, "over", "max_force", STEPS)
    at = result.fibres[(result.fibres["fibre"] == "over") & (result.fibres["step"] == 3)]
    np.testing.assert_allclose([lo[3], mid[3], hi[3]], np.percentile(at["max_force"], [5, 50, 95]))
    from scipy.stats import spearmanr

    rng = np.random.default_rng(0)
    x, y = rng.integers(0, 5, 40).astype(float), rng.normal(size=40)
    assert rank_correlation(x, y) == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)
    assert np.isnan(rank_correlation(np.ones(5), y[:5]))


def _executing(dask_worker) -> list[str]:
    """The keys a worker is executing (run on the worker by ``client.run``)."""
    return [str(ts.key) for ts in dask_worker.state.executing]


def _kill_a_busy_worker(client, prefix: str, killed: dict, stop: threading.Event) -> None:
    """Kill (SIGKILL) a worker in the middle of a sample: executing it in two polls running."""
    pids = client.run(os.getpid)
    before: dict = {}
    while not stop.is_set():
        now = client.run(_executing)
        for address, keys in now.items():
            samples = [k for k in keys if k.startswith(prefix) and k.rsplit("-", 1)[1].isdigit()]
            if samples and samples[0] in before.get(address, ()):
                if address not in pids:  # a worker started since (a nanny's restart)
                    pids = client.run(os.getpid)
                os.kill(pids[address], signal.SIGKILL)
                killed.update(address=address, pid=pids[address], key=samples[0])
                return
        before = now
        time.sleep(0.01)


KILL_ATTEMPTS = 3
"""A kill can land just after its sample finished (a loaded machine): then it is tried again."""


def _sweep_killing_a_worker(client, scene, design, out: Path) -> tuple:
    """A sweep into ``out`` during which a worker is killed in the middle of a sample."""
    from fibrewrap.sweeps.runner import _check, _Engine

    digest = _check(scene, design, _Engine(client), out, False, False).digest
    killed: dict = {}
    stop = threading.Event()
    killer = threading.Thread(
        target=_kill_a_busy_worker, args=(client, f"fibrewrap-sweep-{digest[:12]}", killed, stop)
    )
    killer.start()
    try:
        result = fibrewrap.sweep(scene, design, client=client, out=out)
    finally:
        stop.set()
        killer.join()
    assert killed, "no worker was killed"
    return result, killed


def test_a_worker_killed_mid_sweep_still_yields_every_sample(swept, client, tmp_path):
    """SIGKILL of a worker running a sample: the scheduler runs it again; all 8 are there."""
    _, scene, design, _, reference = swept
    for attempt in range(KILL_ATTEMPTS):
        result, killed = _sweep_killing_a_worker(client, scene, design, tmp_path / f"out{attempt}")
        assert list(result.samples["status"]) == ["ok"] * 8
        pd.testing.assert_frame_equal(result.fibres, reference.fibres)
        pd.testing.assert_frame_equal(result.bodies, reference.bodies)
        story = [s[1:4] for s in client.story(killed["key"]) if s[0] == "scheduler"]
        if (killed["key"], "processing", "released") in story:  # it ran on the killed worker
            break
    cut = story.index((killed["key"], "processing", "released"))
    assert (killed["key"], "waiting", "processing") in story[cut:]  # and once more elsewhere
    assert (killed["key"], "processing", "memory") in story[cut:]
    deadline = time.monotonic() + 30
    while len(client.run(os.getpid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)  # the nanny restarts the worker
    assert killed["pid"] not in client.run(os.getpid).values()


BAD_DESIGNS = [
    ("colour = 1\n[[vary]]\npath = 'fibre.over.radius'\n", "colour", "known keys"),
    ("samples = 4\nmethod = 'sobol'\n[[vary]]\npath = 'fibre.over.radius'\n", "method", "'grid'"),
    ("samples = 4\n[[vary]]\npath = 'fibre.nope.origin.point'\ndistribution = 'normal'\n"
     "sd = 1.0\n", "vary[0].path", "over, beside"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.spheres'\ndistribution = 'normal'\nsd = 1.0\n",
     "vary[0].path", "leaves the sphere trees"),
    ("samples = 4\n[[vary]]\npath = 'fibre.beside.material.B'\ndistribution = 'normal'\n"
     "sd = 1.0\n", "vary[0].path", "stiffness"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'normal'\nsd = -1.0\n",
     "vary[0].sd", ">= 0"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.origin.point'\ndistribution = 'normal'\n"
     "sd = [1.0, 1.0]\n", "vary[0].sd", "list of 3"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'uniform'\nlow = 0.7\n"
     "high = 0.5\n", "vary[0].high", "above low"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'normal'\n",
     "vary[0].sd", "required"),
    ("[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'normal'\nsd = 0.1\n",
     "samples", "required"),
    ("samples = 3\nmethod = 'grid'\n[[vary]]\npath = 'fibre.over.radius'\nvalues = [0.5, 0.6]\n",
     "samples", "product"),
    ("method = 'grid'\n[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'normal'\n"
     "values = [0.5]\n", "vary[0].distribution", "method = 'grid'"),
    ("method = 'grid'\n[[vary]]\npath = 'fibre.over.material.B'\nvalues = [20.0, 2000.0]\n",
     "vary[0].values[1]", "fibre[0].material.B"),
    ("samples = 4\n[[vary]]\npath = 'fibre.over.origin.point'\ndistribution = 'normal'\n"
     "mean = [0.0, 1.0, 0.0]\nsd = 0.1\n", "vary[0].mean", "inside body 'ball'"),
    ("samples = 4\n[[vary]]\npath = 'fibre.*.radius'\ndistribution = 'normal'\nsd = 0.01\n"
     "[[vary]]\npath = 'fibre.over.radius'\ndistribution = 'normal'\nsd = 0.01\n",
     "vary[1].path", "no other [[vary]]"),
    ("samples = 4\n[[vary]]\npath = 'fibre.*.origin.point'\ndistribution = 'normal'\nsd = 0.1\n"
     "shared = true\n", "vary[0].mean", "shared = true"),
    ("samples = 4\n[[vary]]\npath = 'body.ball.placement.translation'\ndistribution = 'normal'\n"
     "sd = 0.1\napply = 'divide'\n", "vary[0].apply", "'multiply'"),
    ("samples = 4\n[[vary]]\npath = 'solver.attachment_clearance'\ndistribution = 'normal'\n"
     "sd = 0.1\n", "vary[0].mean", "gives no solver.attachment_clearance"),
    ("samples = 4\n[report]\ncoordinate = { body = 'ball', axis = 'w' }\n[[vary]]\n"
     "path = 'fibre.over.radius'\ndistribution = 'normal'\nsd = 0.01\n",
     "report.coordinate.axis", "'x'"),
    ("samples = [\n", "design.toml", "a TOML file"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "field", "expected"),
    BAD_DESIGNS,
    ids=[f"{i}-{d[1]}" for i, d in enumerate(BAD_DESIGNS)],
)
def test_a_bad_design_is_one_line_and_exit_2(tmp_path, capsys, text, field, expected):
    """Refused before anything is written: one line naming the file, the field, what was wanted."""
    scene, design = _inputs(tmp_path / "in", text)
    out = tmp_path / "out"
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--quiet"])
    line = assert_refused(code, capsys.readouterr().err, out, "design.toml", field, expected)
    assert "expected" in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # no lock file either


def test_options_and_folders_are_checked_before_anything_is_written(swept, tmp_path, capsys):
    _, scene, design, done, _ = swept
    cases = [
        (["--workers", "0"], tmp_path / "a", "--workers"),
        (["--scheduler", "localhost"], tmp_path / "b", "--scheduler"),
        (["--resume"], tmp_path / "c", "--resume"),
        (["--resume", "--force"], tmp_path / "d", "--resume, --force"),
    ]
    for extra, out, field in cases:
        code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--quiet",
                     *extra])  # fmt: skip
        assert_refused(code, capsys.readouterr().err, out, field)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code = main(["sweep", str(scene), "--design", str(design), "--out", str(other), "--quiet"])
    assert code == 2 and "--force" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    # another design over finished results: refused, the results untouched
    (tmp_path / "d2.toml").write_text(DESIGN.replace("seed = 7", "seed = 8"))
    before = {p: p.stat().st_mtime_ns for p in done.rglob("*") if p.is_file()}
    code = main(["sweep", str(scene), "--design", str(tmp_path / "d2.toml"), "--out", str(done)])
    assert code == 2 and "another sweep's results" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in done.rglob("*") if p.is_file()} == before


def test_a_folder_in_use_and_a_scheduler_out_of_reach_are_exit_3(swept, tmp_path, capsys,
                                                                 monkeypatch):  # fmt: skip
    _, scene, design, _, _ = swept
    from fibrewrap.results import store
    from fibrewrap.sweeps import engine

    out = tmp_path / "busy"
    with store.FolderLock(out):
        code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 3 and f"PID {os.getpid()}" in err and len(err.strip().splitlines()) == 1
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1)
    code = main(["sweep", str(scene), "--design", str(design), "--out", str(tmp_path / "far"),
                 "--quiet", "--scheduler", "tcp://127.0.0.1:9"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3 and "cannot reach the scheduler" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in "ZX"
    except OSError:
        return False


def _finished_parts(out: Path) -> list[int]:
    """The samples whose status file is in place (not a ``.tmp.json`` being written)."""
    names = [p.name for p in out.glob("parts/sample_*.json") if ".tmp" not in p.name]
    return sorted(int(n.split("_")[1].split(".")[0]) for n in names)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_resume_after_a_cut_redoes_only_the_missing_samples(swept, tmp_path):
    """kill -9 of `fibrewrap sweep` mid-sweep; --resume solves what is missing, nothing else."""
    _, scene, design, _, reference = swept
    out = tmp_path / "cut"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    command = [sys.executable, "-m", "fibrewrap", "sweep", str(scene), "--design", str(design),
               "--out", str(out), "--workers", "2", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(command, env=env, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while len(_finished_parts(out)) < 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        workers = [c for c in _children(proc.pid) if _alive(c)]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    kept = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.glob("parts/*")}
    done = _finished_parts(out)  # a part half-written by the kill is not finished
    assert 2 <= len(done) < 8, done
    assert not (out / "result.json").exists()
    deadline = time.monotonic() + 15
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "worker processes outlived the sweep"

    code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--resume",
                 "--workers", "2", "--quiet"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "result.json").read_text())
    assert summary["this_run"]["solved"] == [k for k in range(8) if k not in done]
    for name, stamp in kept.items():  # the finished samples' parts were not written again
        if name.endswith(".json") and int(name.split("_")[1].split(".")[0]) in done:
            assert (out / "parts" / name).stat().st_ino == stamp[0]
            assert (out / "parts" / name).stat().st_mtime_ns == stamp[1]
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]  # what the cut left is gone
    result_f = pd.read_parquet(out / "fibres.parquet")
    pd.testing.assert_frame_equal(result_f, reference.fibres)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "bodies.parquet"), reference.bodies)


def test_failed_samples_are_recorded_and_the_sweep_goes_on(tmp_path, client, capsys):
    """A sample that does not converge, sampled scenes that are refused: recorded with reasons."""
    grid = "method = 'grid'\n[[vary]]\npath = 'solver.tolerance'\nvalues = [1e-8, 1e-30]\n"
    scene, design = _inputs(tmp_path / "a", grid, steps=2)
    result = fibrewrap.sweep(scene, design, client=client, out=tmp_path / "a" / "out")
    assert list(result.samples["status"]) == ["ok", "not converged"]
    # a tolerance of 1e-30 cannot be met: the solver stops on its iteration limit or when
    # no step lowers the barrier function any more (which one depends on round-off)
    reason = result.samples["reason"][1]
    assert "maximum number of iterations" in reason or "no acceptable step" in reason, reason
    assert not result.fibres[result.fibres["sample"] == 1]["converged"].any()
    part = json.loads((tmp_path / "a" / "out" / "parts" / "sample_0001.json").read_text())
    assert part["status"] == "not converged" and part["steps"] == 2

    normal = ("samples = 6\nseed = 2\n[[vary]]\npath = 'fibre.over.radius'\n"
              "distribution = 'normal'\nsd = 0.6\n")  # fmt: skip
    scene, design = _inputs(tmp_path / "b", normal, steps=2)
    result = fibrewrap.sweep(scene, design, client=client, out=tmp_path / "b" / "out", quiet=False)
    radius = result.samples["fibre.over.radius"].to_numpy()
    invalid = result.samples["status"].to_numpy() == "invalid"
    assert 0 < invalid.sum() < 6
    np.testing.assert_array_equal(invalid, radius <= 0)  # refused exactly where the scene is
    assert all(
        "fibre[0].radius: expected a number > 0" in r for r in result.samples["reason"][invalid]
    )
    assert set(result.fibres["sample"]) == set(np.flatnonzero(~invalid))  # no rows if invalid
    err = capsys.readouterr().err
    messages = [line.split("\r")[-1] for line in err.split("\n") if "fibrewrap:" in line]
    assert any(
        m.startswith("fibrewrap: sweep: 6 of 6 samples to run on 2 workers") for m in messages
    )
    assert any("dashboard: http" in m for m in messages)
    assert sum(m.startswith("fibrewrap: sample ") for m in messages) >= invalid.sum()
    for line in err.split("\n"):  # every message on a line of its own, never after the bar
        if "fibrewrap:" in line:
            assert line.split("\r")[-1].startswith("fibrewrap:"), line


def test_a_sample_that_raises_is_an_error_not_a_crash(tmp_path):
    from fibrewrap.sweeps.task import run_sample

    scene = load_scene(make_scene(tmp_path, steps=2))
    result = run_sample(scene, [])  # no bodies: a bug in the caller
    assert result["status"] == "error" and result["reason"].startswith("ValueError")
    assert "Traceback" in result["detail"] and result["steps"] == 0


def test_the_api_without_a_folder_returns_the_tables(tmp_path, client, monkeypatch):
    scene, _ = _inputs(tmp_path)
    monkeypatch.chdir(tmp_path)
    design = {"method": "grid", "vary": [{"path": "fibre.*.material.A", "shared": True,
              "apply": "multiply", "values": [1.0, 1.5]}]}  # fmt: skip
    before = sorted(p.name for p in tmp_path.iterdir())
    samples, fibres, bodies = fibrewrap.sweep(scene, design, client=client)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert list(samples["fibre.*.material.A"]) == [1.0, 1.5]  # a shared draw: the factor
    over = fibres[(fibres["fibre"] == "over") & (fibres["step"] == STEPS - 1)]
    assert over["max_force"].iloc[1] > over["max_force"].iloc[0]  # stiffer: more force
    assert len(bodies) == 2 * STEPS * 2


MESH_SCENE = """
units = "mm"

[[body]]
name = "ball"
mesh = "ball.stl"
tree = { method = "octree", levels = 3 }

[[body]]
name = "post"
sphere = { center = [0.0, -30.0, 0.0], radius = 2.0 }

[[fibre]]
name = "over"
origin = { body = "post", point = [-12.0, -2.0, 1.0] }
insertion = { body = "post", point = [12.0, -2.0, 1.0] }
spheres = 20
radius = 0.6
material = { law = "funk", A = 2.0, B = 20.0 }
reference_strain = 0.02
"""


@pytest.mark.parametrize("contact", ["leaves", "mesh"])
def test_a_varied_placement_reuses_the_tree_built_once(tmp_path, client, monkeypatch, contact):
    """A mesh body moved by each sample: one tree for the sweep, the same as a run alone
    builds; the fibre resting on the leaf spheres, or on the mesh itself."""
    import trimesh

    from fibrewrap.scene import bodies as bodies_module

    trimesh.creation.icosphere(subdivisions=2, radius=5.0).export(tmp_path / "ball.stl")
    (tmp_path / "scene.toml").write_text(MESH_SCENE + f'\n[solver]\ncontact = "{contact}"\n')
    (tmp_path / "design.toml").write_text(
        "samples = 3\nseed = 1\n[[vary]]\npath = 'body.ball.placement.translation'\n"
        "distribution = 'normal'\nsd = [0.3, 0.3, 0.0]\n"
    )
    built = []
    original = bodies_module._build
    monkeypatch.setattr(bodies_module, "_build", lambda *a: built.append(1) or original(*a))
    result = fibrewrap.sweep(tmp_path / "scene.toml", tmp_path / "design.toml", client=client,
                             out=tmp_path / "out")  # fmt: skip
    assert len(built) == 1 and list(result.samples["status"]) == ["ok"] * 3
    moved = result.samples[[f"body.ball.placement.translation.{a}" for a in "xy"]].to_numpy()
    assert np.all(np.abs(moved) > 0) and len({tuple(r) for r in moved}) == 3
    monkeypatch.undo()
    alone = tmp_path / "alone"
    assert main(["run", str(tmp_path / "out/scenes/sample_0002.toml"), "-o", str(alone),
                 "--quiet"]) == 0  # fmt: skip
    run_f = read_table(alone / "fibres.csv")
    f = _sample_rows(result.fibres, 2)
    assert (f["nodes_touching_body"] > 0).all()  # wrapped on the moved ball
    last = result.fibres[result.fibres["fibre"] == "over"]["max_force"]  # one step, no motion
    assert np.ptp(last) > 1e-3  # where the ball is matters
    np.testing.assert_allclose(f["max_force"], run_f["max_force"], rtol=0, atol=TOL)
    np.testing.assert_allclose(f["length"], run_f["length"], rtol=0, atol=TOL)


def test_a_sample_lost_with_its_workers_is_recorded_and_resume_redoes_it(swept, client, tmp_path):
    """No retries allowed: the killed worker's sample is lost (not stopping the sweep), then
    ``--resume`` solves it, and only it."""
    import dask
    from distributed import Client

    from fibrewrap.sweeps.engine import local_cluster

    _, scene, design, _, reference = swept
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = local_cluster(2)
    with cluster, Client(cluster) as fragile:
        for attempt in range(KILL_ATTEMPTS):
            out = tmp_path / f"out{attempt}"
            first, killed = _sweep_killing_a_worker(fragile, scene, design, out)
            lost = [int(k) for k in first.samples.index[first.samples["status"] == "lost"]]
            if int(killed["key"].rsplit("-", 1)[1]) in lost:
                break
            time.sleep(2)  # the nanny restarts the worker
    assert int(killed["key"].rsplit("-", 1)[1]) in lost
    assert set(first.samples["status"]) == {"ok", "lost"}
    assert all("KilledWorker" in r or "died" in r for r in first.samples["reason"][lost])
    again = fibrewrap.sweep(scene, design, client=client, out=out, resume=True)
    assert json.loads((out / "result.json").read_text())["this_run"]["solved"] == lost
    assert list(again.samples["status"]) == ["ok"] * 8
    pd.testing.assert_frame_equal(again.fibres, reference.fibres)


def test_a_sweep_on_an_existing_cluster_by_address(swept, tmp_path):
    """`dask scheduler` and `dask worker` started by hand; `fibrewrap sweep --scheduler`."""
    _, scene, _, _, reference = swept
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    info = tmp_path / "scheduler.json"
    common = {"env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--dashboard-address", "127.0.0.1:0",
                                  "--scheduler-file", str(info)], **common)  # fmt: skip
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nworkers", "2",
                                   "--nthreads", "1", "--host", "127.0.0.1"], **common)  # fmt: skip
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        design = tmp_path / "design.toml"
        design.write_text(DESIGN)
        out = tmp_path / "out"
        code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--quiet",
                     "--scheduler", address])  # fmt: skip
        assert code == 0
        fibres = pd.read_parquet(out / "fibres.parquet")
        pd.testing.assert_frame_equal(fibres, reference.fibres)
        summary = json.loads((out / "result.json").read_text())
        assert summary["this_run"]["workers"] == 2
        assert summary["this_run"]["dashboard"].startswith("http://127.0.0.1:")
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.terminate()
        for proc in (worker, scheduler):
            if proc is not None:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def test_without_the_sweep_extra_it_says_what_to_install(swept, tmp_path, capsys, monkeypatch):
    from fibrewrap.sweeps import runner

    _, scene, design, _, _ = swept
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--help"])
    assert exc.value.code == 0 and "--scheduler" in capsys.readouterr().out
    monkeypatch.setattr(runner, "EXTRA", (*runner.EXTRA, "no_such_module_here"))
    out = tmp_path / "out"
    code = main(["sweep", str(scene), "--design", str(design), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 3 and "pip install 'fibrewrap[sweep]'" in err and "no_such_module_here" in err
    assert not out.exists()


def test_the_report_of_a_sweep_without_a_converged_sample(tmp_path, client):
    design = ("samples = 3\nseed = 0\n[[vary]]\npath = 'fibre.over.radius'\n"
              "distribution = 'normal'\nmean = 0.6\nsd = 0.001\napply = 'set'\n"
              "[[vary]]\npath = 'solver.tolerance'\ndistribution = 'uniform'\nlow = 1e-30\n"
              "high = 2e-30\n")  # fmt: skip
    scene, design_path = _inputs(tmp_path, design, steps=1)
    result = fibrewrap.sweep(scene, design_path, client=client, out=tmp_path / "out")
    assert set(result.samples["status"]) == {"not converged"}
    page = (tmp_path / "out" / "sweep.html").read_text()
    assert page.count("data:image/png;base64,") == 3  # drawn all the same
    assert page.count(">-</td>") == 2 * 2  # no final force: no rank correlation


def test_a_bad_design_of_the_demo_is_one_line_too(tmp_path, capsys):
    """The demo closes a mesh hole (a note on stderr when the input is accepted): not before a
    refused design."""
    pytest.importorskip("myo_sim")
    from fibrewrap.cli import demo_scene

    design = tmp_path / "design.toml"
    design.write_text("samples = 2\n[[vary]]\npath = 'fibre.TiCa9.origin.point'\n"
                      "distribution = 'normal'\nsd = 1.0\n")  # fmt: skip
    out = tmp_path / "out"
    code = main(["sweep", str(demo_scene()), "--design", str(design), "--out", str(out)])
    assert_refused(code, capsys.readouterr().err, out, "design.toml", "vary[0].path", "TiCa4")
