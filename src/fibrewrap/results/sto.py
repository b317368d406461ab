"""``lengths.sto`` and ``forces.sto``: fibre lengths and tensions in OpenSim's Storage format.

One row per step, one column per fibre; the first column is ``time``, as OpenSim's
``TimeSeriesTable`` requires (strictly increasing): the motion's coordinate (time, a
joint angle; named in the header) where it increases at every step, else the step
number.  A step that did not converge has ``NaN`` values.  Numbers are written with
every digit (``repr``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..scene.motion import Coordinate
from .store import atomic_write_text


def independent_column(n_steps: int, coordinate) -> tuple[np.ndarray, str, str]:
    """(values (steps,), name, unit) of the ``time`` column for a scene's coordinate or None."""
    if coordinate is not None:
        values = np.asarray(coordinate.values, float)
        if len(values) == n_steps and (n_steps == 1 or np.all(np.diff(values) > 0)):
            return values, coordinate.name, coordinate.unit
    steps = Coordinate.steps(n_steps)
    return steps.values, steps.name, steps.unit


def storage_text(
    title: str, time: np.ndarray, labels: list[str], data: np.ndarray, header: dict
) -> str:
    """The text of a Storage file.

    Parameters
    ----------
    title : str
        First line (the table's name).
    time : (rows,) float
        The first column, strictly increasing.
    labels : list of str
        Column labels after ``time`` (no tabs or line breaks).
    data : (rows, len(labels)) float
    header : dict of str to str
        Further ``key=value`` header lines.

    Returns
    -------
    str
    """
    lines = [
        title,
        "version=1",
        f"nRows={len(time)}",
        f"nColumns={len(labels) + 1}",
        "inDegrees=no",
        *(f"{k}={v}" for k, v in header.items()),
        "endheader",
        "\t".join(["time", *labels]),
    ]
    for t, row in zip(time, data, strict=True):
        lines.append("\t".join(_num(v) for v in (t, *row)))
    return "\n".join(lines) + "\n"


def _num(v: float) -> str:
    v = float(v)
    return repr(v) if np.isfinite(v) else "NaN"


def write_sto_files(folder: Path, results, fibre_names, units: str, coordinate, n_steps: int):
    """Write ``lengths.sto`` (wrapped length, scene unit) and ``forces.sto`` (tension, N).

    Parameters
    ----------
    folder : Path
    results : list of StepResult
        Every step of the run, in order.
    fibre_names : list of str
    units : str
        The scene's length unit.
    coordinate : Coordinate or None
        The scene's coordinate (``Scene.coordinate``).
    n_steps : int
        Steps of the motion.

    Returns
    -------
    list of Path
    """
    steps = [r.step for r in results]
    time_all, name, unit = independent_column(n_steps, coordinate)
    time = time_all[steps]
    lengths = np.full((len(results), len(fibre_names)), np.nan)
    forces = np.full_like(lengths, np.nan)
    for i, r in enumerate(results):
        if not r.converged:
            continue
        for f in range(len(fibre_names)):
            lengths[i, f] = float(np.sum(r.lengths[f]))
            forces[i, f] = float(np.max(r.tensions[f]))
    header = {"time_is": name, "time_unit": unit}
    out = []
    for file, title, data, extra in (
        ("lengths.sto", "fibre lengths", lengths, {"length_units": units}),
        ("forces.sto", "fibre tensions", forces, {"force_units": "N"}),
    ):
        path = Path(folder) / file
        atomic_write_text(path, storage_text(title, time, list(fibre_names), data, header | extra))
        out.append(path)
    return out
