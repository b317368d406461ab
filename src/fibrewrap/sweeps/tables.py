"""A sweep's tables: every sample's rows joined with its sampled values (pandas, Parquet, CSV).

- ``fibres.parquet``: a row per sample, step and fibre: ``sample``, the columns of
  :data:`fibrewrap.sweeps.task.FIBRE_COLUMNS`, then the sampled values.
- ``bodies.parquet``: a row per sample, step and body: ``sample``, the columns of
  :data:`fibrewrap.sweeps.task.BODY_COLUMNS`, then the sampled values.
- ``samples.csv``: a row per sample: ``sample``, ``status``, ``reason``, ``steps``,
  ``steps_converged``, ``solve_s``, ``task_s``, ``cpu_s``, ``worker``, then the sampled
  values.

Lengths are in the scene's unit, forces in N; the Parquet files say so in their metadata
(``units``, ``forces``).  Floats in ``samples.csv`` are written with every digit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..results import store
from .folder import read_part
from .task import BODY_COLUMNS, FIBRE_COLUMNS

SAMPLE_COLUMNS = ("sample", "status", "reason", "steps", "steps_converged", "solve_s", "task_s",
                  "cpu_s", "worker")  # fmt: skip
"""The columns of ``samples.csv`` before the sampled values."""


def values_table(design, recorded: np.ndarray):
    """A DataFrame: ``sample`` and the sampled values (:meth:`Design.recorded`), one row each."""
    import pandas as pd  # noqa: PLC0415

    values = pd.DataFrame(np.asarray(recorded, float), columns=design.columns)
    values.insert(0, "sample", np.arange(len(values), dtype=np.int64))
    return values


def samples_table(design, recorded: np.ndarray, done: dict[int, dict]):
    """``samples.csv`` as a DataFrame: every sample's status and sampled values.

    A sample that is not in ``done`` (a sweep cut short) is ``missing``.
    """
    import pandas as pd  # noqa: PLC0415

    rows = []
    for k in range(design.samples):
        s = done.get(k, {"status": "missing"})
        rows.append({
            "sample": k,
            "status": s.get("status"),
            "reason": s.get("reason") or "",
            "steps": int(s.get("steps") or 0),
            "steps_converged": int(s.get("steps_converged") or 0),
            "solve_s": float(s["solve_s"]) if s.get("solve_s") is not None else np.nan,
            "task_s": float(s["task_s"]) if s.get("task_s") is not None else np.nan,
            "cpu_s": float(s["cpu_s"]) if s.get("cpu_s") is not None else np.nan,
            "worker": s.get("worker") or "",
        })  # fmt: skip
    table = pd.DataFrame(rows, columns=list(SAMPLE_COLUMNS))
    return table.merge(values_table(design, recorded), on="sample", how="left")


def joined_tables(folder: Path, design, recorded: np.ndarray, done: dict[int, dict]):
    """(fibres, bodies) DataFrames: every finished sample's rows with its sampled values."""
    import pandas as pd  # noqa: PLC0415

    parts_f, parts_b = [], []
    for k in sorted(done):
        fibres, bodies = read_part(folder, k, design.samples)
        if fibres is None:
            continue
        fibres.insert(0, "sample", np.int64(k))
        bodies.insert(0, "sample", np.int64(k))
        parts_f.append(fibres)
        parts_b.append(bodies)
    values = values_table(design, recorded)
    out = []
    for parts, cols in ((parts_f, FIBRE_COLUMNS), (parts_b, BODY_COLUMNS)):
        if parts:
            table = pd.concat(parts, ignore_index=True)
        else:
            table = pd.DataFrame({c: [] for c in ("sample", *cols)})
        out.append(table.merge(values, on="sample", how="left"))
    return out[0], out[1]


def write_parquet(path: Path, table, units: str) -> Path:
    """Write a DataFrame as Parquet (pyarrow), its units in the metadata; beside, then renamed."""
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.parquet as pq  # noqa: PLC0415

    t = pa.Table.from_pandas(table, preserve_index=False)
    meta = dict(t.schema.metadata or {})
    meta.update({b"units": units.encode(), b"forces": b"N"})
    t = t.replace_schema_metadata(meta)
    return store.atomic_save(path, lambda tmp: pq.write_table(t, tmp))


def _repr(value) -> str:
    """A float as the shortest text that reads back as the same double."""
    return repr(float(value))


def write_csv(path: Path, table) -> Path:
    """Write a DataFrame as CSV with every digit of its floats; beside, then renamed."""
    return store.atomic_save(path, lambda tmp: table.to_csv(tmp, index=False, float_format=_repr))
