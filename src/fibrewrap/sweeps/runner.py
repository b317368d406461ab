"""``fibrewrap sweep``: a scene's motion solved for every sample of a design, one Dask task each.

:func:`sweep` checks the scene and the design before anything is written, takes the
folder's lock, builds the sphere trees once (or reads them from the cache), writes every
sample's scene file, runs the samples on the cluster and writes each as it finishes
(:mod:`fibrewrap.sweeps.folder`), then the joined tables, ``samples.csv``, ``sweep.html``
and ``result.json``.  Without a folder it works in a temporary one and only returns the
tables.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from .._validation import check_attachments_outside_bodies, check_bodies
from .._validation.design import check_engine
from .._version import __version__
from ..errors import EnvError, InputError
from ..results import store
from ..scene.bodies import build_bodies, load_bodies
from ..scene.schema import load_scene
from .design import load_design
from .folder import (
    FINISHED,
    clear_scenes,
    finished,
    plan,
    remove_summary,
    sample_stem,
    write_marker,
    write_part,
)
from .scenes import load_sample, read_scene_tables, write_sample
from .task import INVALID, OK, STATUSES

if TYPE_CHECKING:
    from pandas import DataFrame

EXTRA = ("dask", "distributed", "pandas", "pyarrow", "tomli_w")
"""The packages of the ``sweep`` extra."""


class SweepResult(NamedTuple):
    """The tables of a sweep (pandas DataFrames; see :mod:`fibrewrap.sweeps.tables`).

    Attributes
    ----------
    samples : DataFrame
        A row per sample: status, reason, steps, times, worker, sampled values.
    fibres : DataFrame
        A row per sample, step and fibre: lengths (scene unit), force (N), strain, the
        step's certificate, sampled values.
    bodies : DataFrame
        A row per sample, step and body: force (N) and moment (N * scene unit).
    """

    samples: DataFrame
    fibres: DataFrame
    bodies: DataFrame


@dataclass(frozen=True, eq=False)
class _Inputs:
    scene: object
    data: dict
    loaded: list
    design: object
    digest: str


@dataclass(frozen=True)
class _Engine:
    client: object = None
    scheduler: str | None = None
    workers: int | None = None


def _need_extra() -> None:
    import importlib.util  # noqa: PLC0415

    missing = [m for m in EXTRA if importlib.util.find_spec(m) is None]
    if missing:
        raise EnvError(
            f"fibrewrap sweep needs the sweep extra (missing {', '.join(missing)}): "
            "pip install 'fibrewrap[sweep]'"
        )


def _check(scene_path, design, engine: _Engine, out, resume: bool, force: bool) -> _Inputs:
    """Everything that can be wrong with the input, found before anything is written."""
    if out is not None and str(out) == "":
        raise InputError("--out: expected a folder, got an empty string")
    if resume and force:
        raise InputError("--resume, --force: expected one of them, got both")
    if resume and out is None:
        raise InputError("resume: expected an out folder to resume")
    check_engine(engine.client, engine.workers, engine.scheduler)
    _need_extra()
    scene = load_scene(scene_path)
    data = read_scene_tables(scene.path)
    loaded = load_bodies(scene)
    check_attachments_outside_bodies(scene, loaded)
    design = load_design(design, scene, data, loaded)
    check_bodies(scene, loaded)  # the input is accepted: say what a mesh repair did
    digest = hashlib.sha256(f"{scene.digest}|{design.digest}".encode()).hexdigest()
    return _Inputs(scene, data, loaded, design, digest)


def sweep(
    scene,
    design,
    client=None,
    *,
    out=None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    quiet: bool = True,
    cache_dir=None,
) -> SweepResult:
    """Solve a scene's motion for every sample of a design, one Dask task a sample.

    Each sample is the scene with the design's sampled values written in
    (``scenes/sample_NNNN.toml``), solved step by step and warm-started as
    ``fibrewrap run`` solves it; the sphere trees are built once and shared.  A sample
    that fails or does not converge is recorded with its reason; the sweep goes on.

    Parameters
    ----------
    scene : str or Path
        The scene file (docs/scene.md).
    design : str, Path or dict
        The design file, or its tables as a dict (docs/sweeps.md).
    client : distributed.Client or None
        The cluster to run on; None: a LocalCluster of ``workers`` processes (default one
        per core), or the scheduler at ``scheduler``.
    out : str, Path or None
        The results folder (missing, empty, or this sweep's: replaced once the new sweep
        is complete; anything else needs ``force``); None: only return the tables.
    workers : int or None
    scheduler : str or None
        ``tcp://HOST:PORT`` of an existing Dask scheduler.
    resume : bool
        Continue the sweep in ``out``: only the samples that are not finished are run.
    force : bool
        Replace whatever ``out`` holds.
    quiet : bool
        No progress bars and no dashboard line (failures are still printed).
    cache_dir : str, Path or None
        The sphere tree cache; default ``out/cache`` (none without ``out``).

    Returns
    -------
    SweepResult
        ``samples``, ``fibres``, ``bodies``: pandas DataFrames.

    Raises
    ------
    InputError
        Bad input: the scene, the design, an option (the CLI's exit code 2).
    EnvError, OSError
        The folder in use, the disk, a scheduler out of reach (exit code 3).
    """
    engine = _Engine(client, scheduler, workers)
    inp = _check(scene, design, engine, out, resume, force)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="fibrewrap-sweep-") as tmp:
            folder = Path(tmp) / "sweep"
            cache = None if cache_dir is None else Path(cache_dir)
            return _sweep_into(inp, folder, folder, "new", cache, engine, quiet)
    return _into_folder(inp, Path(os.path.abspath(out)), resume, force, cache_dir, engine, quiet)


def _into_folder(inp, out: Path, resume, force, cache_dir, engine, quiet) -> SweepResult:
    """The sweep into ``out`` with its lock held: in place, or beside it and swapped in."""
    plan(out, inp.digest, resume, force)  # refused before a lock file is made beside it
    out.parent.mkdir(parents=True, exist_ok=True)
    with store.FolderLock(out):
        store.remove_stale(out)
        mode, kind = plan(out, inp.digest, resume, force)
        folder = store.staging_path(out) if mode == "replace" else out
        if cache_dir is None:
            keep = mode != "replace" or kind == "sweep"
            cache_dir = out / "cache" if keep else folder / "cache"
        try:
            result = _sweep_into(inp, out, folder, mode, Path(cache_dir), engine, quiet)
            if mode == "replace":
                old_cache, new_cache = out / "cache", folder / "cache"
                if old_cache.is_dir() and not new_cache.exists():
                    os.rename(old_cache, new_cache)
                store.swap_into_place(folder, out)
        except BaseException:
            if mode == "replace":  # the earlier results stay as they were
                shutil.rmtree(folder, ignore_errors=True)
            raise
    return result


def _prepare(folder: Path, mode: str, inp: _Inputs) -> dict[int, dict]:
    """Make or recover the folder; the finished samples (a resume's)."""
    design = inp.design
    done = {}
    if mode == "resume":
        remove_summary(folder)
        clear_scenes(folder)
        done = finished(folder, design.samples)
    else:
        folder.mkdir(parents=True, exist_ok=True)
    info = {
        "scene_digest": inp.scene.digest,
        "design_digest": design.digest,
        "samples": design.samples,
        "version": __version__,
    }
    write_marker(folder, inp.digest, info)
    store.atomic_write_text(folder / "scene.toml", inp.scene.path.read_text())
    store.atomic_write_text(folder / "design.toml", design.text)
    for sub in ("scenes", "parts"):
        (folder / sub).mkdir(exist_ok=True)
    return done


def _bodies(inp: _Inputs, cache_dir: Path | None, quiet: bool):
    """The scene's bodies with their trees, built once (or read from the cache)."""
    from tqdm import tqdm  # noqa: PLC0415

    bar = tqdm(total=len(inp.loaded), desc="sphere trees", disable=quiet, unit="body", leave=False)

    def progress(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    try:
        return build_bodies(inp.scene, inp.loaded, cache_dir=cache_dir, progress=progress)
    finally:
        bar.close()


class _Progress:
    """The bar over samples, its counts by status, and a line above it for each failure."""

    def __init__(self, total: int, done: dict, quiet: bool):
        from tqdm import tqdm  # noqa: PLC0415

        self.counts = {s: 0 for s in STATUSES}
        for s in done.values():
            self.counts[s["status"]] += 1
        self.bar = tqdm(total=total, initial=len(done), desc="samples", unit="sample",
                        disable=quiet)  # fmt: skip
        self._postfix()

    def _postfix(self) -> None:
        text = ", ".join(f"{n} {s}" for s, n in self.counts.items() if n)
        self.bar.set_postfix_str(text)

    def add(self, k: int, result: dict) -> None:
        from tqdm import tqdm  # noqa: PLC0415

        status = result["status"]
        self.counts[status] += 1
        if status != OK:
            tqdm.write(f"fibrewrap: sample {k}: {status}: {result.get('reason', '')}",
                       file=sys.stderr)  # fmt: skip
        self.bar.update(1)
        self._postfix()

    def close(self) -> None:
        self.bar.close()


def _record(folder: Path, inp: _Inputs, k: int, result: dict, done: dict, bar) -> None:
    """Write a finished sample's part and count it."""
    write_part(folder, k, inp.design.samples, result, inp.scene.units)
    done[k] = {
        key: v for key, v in result.items() if key not in ("fibres", "bodies", "detail", "warnings")
    }
    bar.add(k, result)


def _scenes(folder: Path, inp: _Inputs, drawn, done: dict, bar) -> Iterator[tuple]:
    """Write every sample's scene file (a finished one's if missing) and read the pending ones.

    A sample whose scene is refused is recorded as invalid. Yields (sample, Scene) of the
    others, one by one.
    """
    design, n = inp.design, inp.design.samples
    for k in range(n):
        path = folder / "scenes" / f"{sample_stem(k, n)}.toml"
        if k in done and path.is_file():
            continue
        header = (
            f"sample {k} of {n} of the sweep {design.path} over {inp.scene.path}\n"
            f"(fibrewrap {__version__}); run it alone: fibrewrap run {path.name} --out DIR"
        )
        write_sample(path, inp.data, inp.scene.path.parent, design.assignments(drawn[k]), header)
        if k in done:
            continue
        try:
            scene = load_sample(path, inp.loaded)
        except InputError as exc:
            _record(folder, inp, k, {"status": INVALID, "reason": str(exc)}, done, bar)
            continue
        yield k, scene
    store.fsync_dir(folder / "scenes")


@contextlib.contextmanager
def _cluster(engine: _Engine, pending: int, total: int, quiet: bool, prefix: str):
    """The client to run on (None when nothing is pending), its workers warming up.

    Yields (client, {"workers": n, "dashboard": link}); prints the dashboard above the bar.
    """
    from tqdm import tqdm  # noqa: PLC0415

    from .engine import describe, logs_above_bars, open_client, warm_up  # noqa: PLC0415

    if not pending:
        yield None, {"workers": 0, "dashboard": None}
        return
    with open_client(engine.client, engine.scheduler, engine.workers) as client, logs_above_bars():
        warming = warm_up(client, prefix)  # the workers import while the scenes are written
        n_workers, link = describe(client)
        if not quiet:
            where = engine.scheduler or ("the given client" if engine.client else "LocalCluster")
            dashboard = link or "none (install bokeh on the scheduler)"
            tqdm.write(f"fibrewrap: sweep: {pending} of {total} samples to run on {n_workers} "
                       f"workers ({where}); dashboard: {dashboard}", file=sys.stderr)  # fmt: skip
        ran = {"workers": n_workers, "dashboard": link}
        yield client, ran
        ran["workers"] = max(n_workers, describe(client)[0])  # a cluster may grow meanwhile
        del warming


def _sweep_into(inp, out, folder, mode, cache_dir, engine, quiet) -> SweepResult:
    """Run the sweep into ``folder`` (``out`` itself or its staging folder)."""
    from ..run import _messages_above_bars  # noqa: PLC0415
    from .engine import solve  # noqa: PLC0415
    from .task import shared_bodies  # noqa: PLC0415

    t0 = time.perf_counter()
    prefix = f"fibrewrap-sweep-{inp.digest[:12]}-{uuid.uuid4().hex[:8]}"  # keys of this run
    done = _prepare(folder, mode, inp)
    before = set(done)
    drawn = inp.design.draw()
    with _messages_above_bars():
        bodies = _bodies(inp, cache_dir, quiet)
        bar = _Progress(inp.design.samples, done, quiet)
        pending = inp.design.samples - len(done)
        try:
            with _cluster(engine, pending, inp.design.samples, quiet, prefix) as (client, ran):
                jobs = _scenes(folder, inp, drawn, done, bar)
                if client is None:  # nothing to solve: a finished sweep's missing scene files
                    for _ in jobs:
                        pass
                else:
                    solve(client, jobs, shared_bodies(bodies),
                          lambda k, result: _record(folder, inp, k, result, done, bar),
                          prefix=prefix)  # fmt: skip
        finally:
            bar.close()
    ran.update(time_s=time.perf_counter() - t0, solved=sorted(set(done) - before))
    return _finish(inp, out, folder, inp.design.recorded(drawn), done, ran)


def _finish(inp, out, folder, recorded, done, ran) -> SweepResult:
    """The joined tables, samples.csv, the report and, last, result.json."""
    from .report import write_sweep_report  # noqa: PLC0415
    from .tables import joined_tables, samples_table, write_csv, write_parquet  # noqa: PLC0415

    design, units = inp.design, inp.scene.units
    samples = samples_table(design, recorded, done)
    fibres, bodies = joined_tables(folder, design, recorded, done)
    write_parquet(folder / "fibres.parquet", fibres, units)
    write_parquet(folder / "bodies.parquet", bodies, units)
    write_csv(folder / "samples.csv", samples)
    counts = {s: int((samples["status"] == s).sum()) for s in STATUSES}
    write_sweep_report(folder / "sweep.html", inp.scene, design, samples, fibres, counts, ran)
    summary = {
        "scene": {"path": str(inp.scene.path), "units": units, "digest": inp.scene.digest},
        "design": {"path": str(design.path), "digest": design.digest, "method": design.method,
                   "seed": design.seed, "samples": design.samples,
                   "columns": design.columns},  # fmt: skip
        "status": counts,
        "this_run": {"solved": ran["solved"], "time_s": ran["time_s"],
                     "workers": ran["workers"], "dashboard": ran["dashboard"]},  # fmt: skip
        "versions": {"fibrewrap": __version__, "python": platform.python_version()},
        "machine": {"cores": os.cpu_count(), "platform": platform.platform()},
        "files": {name: str(out / name) for name in (
            "fibres.parquet", "bodies.parquet", "samples.csv", "sweep.html", "scenes", "parts")},
    }  # fmt: skip
    store.atomic_write_text(folder / FINISHED, json.dumps(summary, indent=2))  # last: done
    store.fsync_dir(folder)
    return SweepResult(samples, fibres, bodies)
