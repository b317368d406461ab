"""The results folder of a sweep: one part a finished sample, whole tables at the end.

Layout (``DIR``): ``sweep.json`` (the mark of a sweep folder: the scene's and the design's
digests), ``scene.toml`` and ``design.toml`` (copies of the input), ``scenes/`` (every
sample's scene file), ``parts/`` (a finished sample's rows,
``sample_NNNN.fibres.parquet`` and ``.bodies.parquet``, then ``sample_NNNN.json`` with
its status, written last: a sample is finished when its ``.json`` is there and its
tables read), then at the end ``fibres.parquet``, ``bodies.parquet``, ``samples.csv``,
``sweep.html`` and, last, ``result.json``.  Every file is written beside and renamed
into place (:func:`fibrewrap.results.store.atomic_save`); the lock, the staging folder
and the swap are :mod:`fibrewrap.results.store`'s.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from ..errors import InputError
from ..results import store
from .task import DONE

MARKER = "sweep.json"
FINISHED = "result.json"
SUMMARY_FILES = (FINISHED, "sweep.html", "fibres.parquet", "bodies.parquet", "samples.csv")
MIN_DIGITS = 4
"""Sample numbers in file names have at least this many digits (``sample_0007``)."""


def digits(samples: int) -> int:
    """The width of sample numbers in file names for a sweep of ``samples``."""
    return max(MIN_DIGITS, len(str(samples - 1)))


def sample_stem(k: int, samples: int) -> str:
    """``sample_NNNN``."""
    return f"sample_{k:0{digits(samples)}d}"


def inspect(out: Path) -> tuple[str, dict | None]:
    """What the folder ``out`` holds: missing, file, empty, sweep (with its marker) or other."""
    return store.inspect_folder(out, MARKER, "digest", "sweep")


def plan(out: Path, digest: str, resume: bool, force: bool) -> tuple[str, str]:
    """How to write into ``out``: (mode, kind), mode ``new``, ``replace`` or ``resume``.

    Raises
    ------
    InputError
        A file; ``--resume`` of a folder that is not this sweep's; a folder holding
        anything but this sweep's results, without ``force``.
    """
    kind, info = inspect(out)
    if kind == "file":
        raise InputError(f"{out}: --out: expected a folder, got a file")
    if resume:
        if kind != "sweep":
            raise InputError(f"{out}: --resume: expected the output folder of an earlier sweep")
        if info.get("digest") != digest:
            raise InputError(
                f"{out}: --resume: expected a sweep of this scene and design, found another's"
            )
        return "resume", kind
    if kind in ("missing", "empty"):
        return "new", kind
    if force or (kind == "sweep" and info.get("digest") == digest):
        return "replace", kind
    what = "another sweep's results" if kind == "sweep" else "files not from fibrewrap sweep"
    raise InputError(
        f"{out}: --out: expected a new folder or this sweep's results, found {what}; "
        "choose another folder, or give --force to replace it"
    )


def write_marker(folder: Path, digest: str, info: dict) -> None:
    """``sweep.json``: the sweep's digest and what it is (samples, method, digests)."""
    store.atomic_write_text(Path(folder) / MARKER, json.dumps({"digest": digest, **info}, indent=2))


def remove_summary(folder: Path) -> None:
    """Delete the files that say a sweep is finished (before a resume changes anything)."""
    for name in SUMMARY_FILES:
        with contextlib.suppress(FileNotFoundError):
            (Path(folder) / name).unlink()
    store.fsync_dir(folder)


def part_paths(folder: Path, k: int, samples: int) -> dict[str, Path]:
    """The files of sample ``k``'s part: ``fibres``, ``bodies`` (Parquet), ``status`` (JSON)."""
    stem = Path(folder) / "parts" / sample_stem(k, samples)
    return {
        "fibres": stem.with_name(stem.name + ".fibres.parquet"),
        "bodies": stem.with_name(stem.name + ".bodies.parquet"),
        "status": stem.with_name(stem.name + ".json"),
    }


def write_part(folder: Path, k: int, samples: int, result: dict, units: str) -> None:
    """Write a finished sample: its two tables, then its status (the mark that it is done).

    Parameters
    ----------
    folder : Path
    k, samples : int
        The sample and the number of samples.
    result : dict
        What :func:`fibrewrap.sweeps.task.run_sample` returned (``fibres`` and ``bodies``
        may be missing: an invalid or lost sample has no rows).
    units : str
        The scene's length unit, in the tables' metadata.
    """
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.parquet as pq  # noqa: PLC0415

    paths = part_paths(folder, k, samples)
    paths["status"].parent.mkdir(parents=True, exist_ok=True)
    meta = {b"units": units.encode(), b"forces": b"N", b"sample": str(k).encode()}
    for name in ("fibres", "bodies"):
        columns = result.get(name)
        if columns is None:
            continue
        table = pa.table(columns).replace_schema_metadata(meta)
        store.atomic_save(paths[name], lambda tmp, t=table: pq.write_table(t, tmp))
    status = {key: result.get(key) for key in ("status", "reason", "detail", "steps",
              "steps_converged", "solve_s", "task_s", "cpu_s", "worker", "warnings")}  # fmt: skip
    status["sample"] = k
    status["tables"] = all(result.get(name) is not None for name in ("fibres", "bodies"))
    store.atomic_write_text(paths["status"], json.dumps(status, indent=1))


def read_status(folder: Path, k: int, samples: int) -> dict | None:
    """Sample ``k``'s status if it is finished and whole (its tables read), else None."""
    import pyarrow.parquet as pq  # noqa: PLC0415

    paths = part_paths(folder, k, samples)
    try:
        status = json.loads(paths["status"].read_text())
        if status.get("sample") != k or status.get("status") not in DONE:
            return None
        if status.get("tables"):
            for name in ("fibres", "bodies"):
                pq.read_table(paths[name])
    except Exception:  # missing, torn or damaged files raise many kinds
        return None
    return status


def finished(folder: Path, samples: int) -> dict[int, dict]:
    """{sample: status} of the finished samples; the files of the others are removed."""
    parts = Path(folder) / "parts"
    if not parts.is_dir():
        return {}
    done = {}
    for k in range(samples):
        status = read_status(folder, k, samples)
        if status is not None:
            done[k] = status
    keep = {p.name for k in done for p in part_paths(folder, k, samples).values()}
    for p in parts.iterdir():
        if p.name not in keep:
            p.unlink()
    store.fsync_dir(parts)
    return done


def read_part(folder: Path, k: int, samples: int):
    """(fibres, bodies) DataFrames of a finished sample with tables, else (None, None)."""
    import pandas as pd  # noqa: PLC0415

    paths = part_paths(folder, k, samples)
    if not paths["fibres"].is_file():
        return None, None
    return pd.read_parquet(paths["fibres"]), pd.read_parquet(paths["bodies"])


def clear_scenes(folder: Path) -> None:
    """Remove half-written sample scene files (``*.tmp.toml``) a cut left."""
    for p in (Path(folder) / "scenes").glob("*.tmp.toml"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(p)
