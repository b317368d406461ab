"""CSV results, appended step by step as the steps finish.

Files (all in the output folder; lengths in the scene unit, forces in N):

- ``steps.csv``: step, time_s, cycles, iterations, inertia_retries, converged, energy,
  max_penetration, kkt_residual, pierced, max_link_ratio, min_curvature,
  contacts_fibre_fibre, contacts_fibre_body, message
- ``nodes.csv``: step, fibre, node, x, y, z, radius, contact_fibre, contact_body (world frame)
- ``segments.csv``: step, fibre, segment, length, strain, force
- ``fibres.csv``: step, fibre, length, straight_length, max_force
- ``forces.csv``: step, body, fx, fy, fz, mx, my, mz (the fibres' resultant on each body,
  moments about the body frame's origin, world frame)

Floats are written with ``repr`` (the shortest text that reads back as the same double),
one row a line (``\\n``), and each file is flushed and fsync'ed after every step, ``steps.csv``
last.  :mod:`fibrewrap.results.store` finds a torn or inconsistent tail after a crash.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

COLUMNS = {
    "steps.csv": [
        "step",
        "time_s",
        "cycles",
        "iterations",
        "inertia_retries",
        "converged",
        "energy",
        "max_penetration",
        "kkt_residual",
        "pierced",
        "max_link_ratio",
        "min_curvature",
        "contacts_fibre_fibre",
        "contacts_fibre_body",
        "message",
    ],
    "nodes.csv": [
        "step",
        "fibre",
        "node",
        "x",
        "y",
        "z",
        "radius",
        "contact_fibre",
        "contact_body",
    ],
    "segments.csv": ["step", "fibre", "segment", "length", "strain", "force"],
    "fibres.csv": ["step", "fibre", "length", "straight_length", "max_force"],
    "forces.csv": ["step", "body", "fx", "fy", "fz", "mx", "my", "mz"],
}
TEXT_COLUMNS = {"fibre", "body", "message"}
# steps.csv last: its row marks a step as complete
ORDER = ["nodes.csv", "segments.csv", "fibres.csv", "forces.csv", "steps.csv"]


def _g(value: float) -> str:
    """A float as the shortest text that reads back as the same double."""
    return repr(float(value))


def _one_line(text: str) -> str:
    """A message on one line (rows are split at newlines when a run is resumed)."""
    return " ".join(str(text).split())


def rows_per_step(name: str, sizes, body_names) -> list[tuple[str, ...]]:
    """The key columns (after ``step``) of every row that one step writes into ``name``.

    Parameters
    ----------
    name : str
        One of :data:`ORDER`.
    sizes : list of (fibre name, spheres)
    body_names : list of str

    Returns
    -------
    list of tuple of str
        E.g. ``[("fibre1", "0"), ("fibre1", "1"), ...]`` for ``nodes.csv``; ``[()]`` for
        ``steps.csv``.
    """
    if name == "nodes.csv":
        return [(f, str(k)) for f, n in sizes for k in range(n)]
    if name == "segments.csv":
        return [(f, str(k)) for f, n in sizes for k in range(n - 1)]
    if name == "fibres.csv":
        return [(f,) for f, _ in sizes]
    if name == "forces.csv":
        return [(b,) for b in body_names]
    return [()]


class StepTables:
    """Appends each step's rows to the five CSV files, then flushes and fsyncs them.

    Parameters
    ----------
    out_dir : Path
    fibre_names, body_names : list of str
    append : bool
        Keep what is there (``--resume``, after :func:`fibrewrap.results.store.recover`);
        otherwise start the files anew.  A file that is missing or empty gets its header.
    """

    def __init__(self, out_dir: Path, fibre_names, body_names, append: bool = False):
        self.fibre_names = list(fibre_names)
        self.body_names = list(body_names)
        self.files = {}
        self.writers = {}
        try:
            for name in ORDER:
                path = Path(out_dir) / name
                fh = open(path, "a" if append else "w", newline="")
                self.files[name] = fh
                self.writers[name] = csv.writer(fh, lineterminator="\n")
                if fh.tell() == 0:
                    self.writers[name].writerow(COLUMNS[name])
                    fh.flush()
        except BaseException:
            self.close()
            raise

    def write(self, r, straight_lengths: np.ndarray) -> None:
        """Write one StepResult; ``straight_lengths`` (fibres,) are the end-to-end distances."""
        w = self.writers
        for f, name in enumerate(self.fibre_names):
            x, rad = r.nodes[f], r.radii[f]
            cf, cb = r.node_contact_fibre[f], r.node_contact_body[f]
            w["nodes.csv"].writerows(
                [r.step, name, k, _g(p[0]), _g(p[1]), _g(p[2]), _g(rad[k]), int(cf[k]), int(cb[k])]
                for k, p in enumerate(x)
            )
            w["segments.csv"].writerows(
                [r.step, name, k, _g(r.lengths[f][k]), _g(r.strains[f][k]), _g(r.tensions[f][k])]
                for k in range(len(r.lengths[f]))
            )
            tension = np.asarray(r.tensions[f])
            max_force = float(np.max(tension)) if np.all(np.isfinite(tension)) else float("nan")
            w["fibres.csv"].writerow(
                [
                    r.step,
                    name,
                    _g(float(np.sum(r.lengths[f]))),
                    _g(straight_lengths[f]),
                    _g(max_force),
                ]
            )
        for b, name in enumerate(self.body_names):
            w["forces.csv"].writerow([r.step, name, *(_g(v) for v in r.body_forces[b])])
        w["steps.csv"].writerow(
            [
                r.step,
                f"{r.time_s:.6f}",
                r.cycles,
                r.iterations,
                r.inertia_retries,
                int(r.converged),
                _g(r.energy),
                _g(r.max_penetration),
                _g(r.kkt_residual),
                r.pierced,
                _g(r.max_link_ratio),
                _g(r.min_curvature),
                r.contacts_fibre_fibre,
                r.contacts_fibre_body,
                _one_line(r.message),
            ]
        )
        for name in ORDER:  # steps.csv last: its row is the last thing a step writes
            fh = self.files[name]
            fh.flush()
            os.fsync(fh.fileno())

    def close(self) -> None:
        for fh in self.files.values():
            fh.close()


def read_table(path: Path) -> dict[str, np.ndarray]:
    """Read one of the CSV files into columns: numbers as float arrays, text as str arrays."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    columns = {}
    for j, name in enumerate(header):
        values = [row[j] if j < len(row) else "" for row in body]
        if name in TEXT_COLUMNS:
            columns[name] = np.array(values, dtype=str)
            continue
        try:
            columns[name] = np.array([float(v) for v in values])
        except ValueError:
            columns[name] = np.array(values, dtype=str)
    return columns


def steps_columns(results) -> dict[str, np.ndarray]:
    """The columns of ``steps.csv`` from StepResults held in memory (as :func:`read_table`)."""
    out = {}
    for name in COLUMNS["steps.csv"][:-1]:
        out[name] = np.array([float(getattr(r, name)) for r in results], float)
    out["message"] = np.array([_one_line(r.message) for r in results], dtype=str)
    return out


def fibres_columns(results, fibre_names, straight_lengths) -> dict[str, np.ndarray]:
    """The columns of ``fibres.csv`` from StepResults held in memory.

    Parameters
    ----------
    results : list of StepResult
    fibre_names : list of str
    straight_lengths : list of (fibres,) float
        Origin-to-insertion distance of every fibre, one array per result.
    """
    step, fibre, length, straight, force = [], [], [], [], []
    for r, d in zip(results, straight_lengths, strict=True):
        for f, name in enumerate(fibre_names):
            tension = np.asarray(r.tensions[f])
            step.append(r.step)
            fibre.append(name)
            length.append(float(np.sum(r.lengths[f])))
            straight.append(float(d[f]))
            force.append(float(np.max(tension)) if np.all(np.isfinite(tension)) else np.nan)
    return {
        "step": np.array(step, float),
        "fibre": np.array(fibre, dtype=str),
        "length": np.array(length),
        "straight_length": np.array(straight),
        "max_force": np.array(force),
    }
