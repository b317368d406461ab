"""CSV results, written step by step as the steps finish, and read back for reports and resume.

Files (all in the output folder; lengths in the scene unit, forces in N):

- ``steps.csv``: step, time_s, cycles, iterations, converged, energy, max_penetration,
  kkt_residual, pierced, max_link_ratio, min_curvature, contacts_fibre_fibre,
  contacts_fibre_body, message
- ``nodes.csv``: step, fibre, node, x, y, z, radius, contact_fibre, contact_body (world frame)
- ``segments.csv``: step, fibre, segment, length, strain, force
- ``fibres.csv``: step, fibre, length, straight_length, max_force
- ``forces.csv``: step, body, fx, fy, fz, mx, my, mz (the fibres' resultant on each body,
  moments about the body frame's origin, world frame)

``steps.csv`` is written last for each step, so a step is complete on disk when its row
is there; :func:`truncate_after` drops rows of a step that was cut short.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

COLUMNS = {
    "steps.csv": [
        "step",
        "time_s",
        "cycles",
        "iterations",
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
    return f"{value:.10g}"


class StepTables:
    """Appends each step's rows to the five CSV files and flushes them.

    Parameters
    ----------
    out_dir : Path
    fibre_names, body_names : list of str
    append : bool
        Keep what is there (``--resume``); otherwise start the files anew.
    """

    def __init__(self, out_dir: Path, fibre_names, body_names, append: bool = False):
        self.fibre_names = list(fibre_names)
        self.body_names = list(body_names)
        self.files = {}
        self.writers = {}
        for name in ORDER:
            path = Path(out_dir) / name
            fresh = not (append and path.is_file())
            fh = open(path, "w" if fresh else "a", newline="")
            self.files[name] = fh
            self.writers[name] = csv.writer(fh)
            if fresh:
                self.writers[name].writerow(COLUMNS[name])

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
                int(r.converged),
                _g(r.energy),
                _g(r.max_penetration),
                _g(r.kkt_residual),
                r.pierced,
                _g(r.max_link_ratio),
                _g(r.min_curvature),
                r.contacts_fibre_fibre,
                r.contacts_fibre_body,
                r.message,
            ]
        )
        for name in ORDER:
            self.files[name].flush()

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


def truncate_after(out_dir: Path, last_step: int) -> None:
    """Drop every row of a step after ``last_step`` from the CSV files (a cut-short step)."""
    for name in ORDER:
        path = Path(out_dir) / name
        if not path.is_file():
            continue
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= last_step]
        if len(kept) != len(rows):
            with open(path, "w", newline="") as fh:
                csv.writer(fh).writerows(kept)


def read_nodes(out_dir: Path, step: int, fibre_names) -> list[np.ndarray]:
    """The nodes of ``step`` from ``nodes.csv``: a list of (n_i, 3) arrays, one per fibre."""
    t = read_table(Path(out_dir) / "nodes.csv")
    sel = t["step"] == step
    out = []
    for name in fibre_names:
        rows = sel & (t["fibre"] == name)
        order = np.argsort(t["node"][rows])
        out.append(np.column_stack([t["x"][rows], t["y"][rows], t["z"][rows]])[order])
    return out
