"""The design of a sweep: what is varied and how it is sampled (random, latin hypercube, grid).

A design file (TOML) names ``samples``, ``seed``, ``method`` and one ``[[vary]]`` table
for each varied scene field (:mod:`fibrewrap.sweeps.fields`); :func:`load_design` reads
and checks it (:mod:`fibrewrap._validation.design`) into a :class:`Design`, whose
:meth:`Design.draw` gives every sample's numbers, the same for the same seed.  The
format is in ``docs/sweeps.md``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import ndtri

from .fields import Target, columns

METHODS = ("random", "latin-hypercube", "grid")
DISTRIBUTIONS = ("normal", "uniform")
APPLY = ("set", "add", "multiply")
UNIT_EPS = 2.0**-53
"""Uniform numbers are kept in [UNIT_EPS, 1 - UNIT_EPS]: the normal's quantile is finite."""


@dataclass(frozen=True, eq=False)
class Parameter:
    """One sampled quantity: a number or a point, written into one field or several alike.

    Attributes
    ----------
    name : str
        The column name (``NAME.x``, ``NAME.y``, ``NAME.z`` for a point): the field's path
        with its fibre's or body's name, or the design's path for ``shared``.
    size : int
        1 (a number) or 3 (a point or vector, one draw per axis).
    targets : tuple of Target
        The fields it sets (several only when ``shared``).
    vary : int
        Its ``[[vary]]`` table in the design.
    distribution : {"normal", "uniform", "values"}
    apply : {"set", "add", "multiply"}
        What a drawn number d does to a field of value v: v = d, v + d or v * d.
    shared : bool
        One draw for every field the path names (else one parameter a field).
    mean, sd, low, high : (size,) float or None
        The distribution's numbers (scene unit for ``set`` and ``add``).
    values : tuple of (size,) float
        A grid's values.
    """

    name: str
    size: int
    targets: tuple
    vary: int
    distribution: str
    apply: str
    shared: bool = False
    mean: np.ndarray | None = None
    sd: np.ndarray | None = None
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    values: tuple = ()

    @property
    def columns(self) -> list[str]:
        """Its column names: ``NAME``, or ``NAME.x``, ``NAME.y``, ``NAME.z``."""
        return columns(self.name, self.size)

    def field_value(self, target: Target, drawn: np.ndarray) -> np.ndarray:
        """(size,) the value a field gets for the drawn numbers ``drawn`` (size,)."""
        if self.apply == "add":
            return target.value + drawn
        if self.apply == "multiply":
            return target.value * drawn
        return np.asarray(drawn, dtype=float)

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """(n, size) drawn numbers for (n, size) numbers ``u`` in (0, 1)."""
        if self.distribution == "normal":
            return self.mean + self.sd * ndtri(u)
        return self.low + (self.high - self.low) * u


@dataclass(frozen=True, eq=False)
class Design:
    """A validated sweep design.

    Attributes
    ----------
    path : Path or str
        The design file (``"design"`` for a dict given to the Python API).
    samples, seed : int
    method : {"random", "latin-hypercube", "grid"}
    parameters : tuple of Parameter
    coordinate : tuple of (int, int) or None
        The report's motion coordinate: (body index, world axis 0-2), or None for the step.
    text : str
        The design file's text (or the dict as JSON).
    digest : str
        SHA-256 of ``text``.
    """

    path: Path | str
    samples: int
    seed: int
    method: str
    parameters: tuple
    coordinate: tuple | None
    text: str
    digest: str

    @property
    def columns(self) -> list[str]:
        """Every parameter's columns, in order."""
        return [c for p in self.parameters for c in p.columns]

    def draw(self) -> np.ndarray:
        """(samples, columns) the drawn numbers of every sample (see :meth:`Parameter.quantile`).

        ``random``: independent uniforms; ``latin-hypercube``: each column's n numbers fall
        one in each of n equal strata of (0, 1), the strata in a random order; ``grid``: the
        product of the parameters' values, the first parameter varying slowest.  Then each
        column is mapped through its distribution's quantile function.
        """
        if self.method == "grid":
            rows = itertools.product(*[p.values for p in self.parameters])
            return np.array([np.concatenate(r) for r in rows], float).reshape(self.samples, -1)
        rng = np.random.default_rng(self.seed)
        n, d = self.samples, len(self.columns)
        if self.method == "random":
            u = rng.random((n, d))
        else:
            u = np.column_stack([(rng.permutation(n) + rng.random(n)) / n for _ in range(d)])
        u = np.clip(u, UNIT_EPS, 1.0 - UNIT_EPS)
        out, j = np.empty((n, d)), 0
        for p in self.parameters:
            out[:, j : j + p.size] = p.quantile(u[:, j : j + p.size])
            j += p.size
        return out

    def assignments(self, drawn: np.ndarray) -> list[tuple[Target, np.ndarray]]:
        """[(field, value)] of one sample, for its drawn numbers (columns,)."""
        out, j = [], 0
        for p in self.parameters:
            d = drawn[j : j + p.size]
            out.extend((t, p.field_value(t, d)) for t in p.targets)
            j += p.size
        return out

    def recorded(self, drawn: np.ndarray) -> np.ndarray:
        """(samples, columns) the values the tables record for the drawn numbers.

        A parameter of one field records the value the field gets (scene unit); a shared
        one records the drawn number itself (the value, the offset or the factor).
        """
        out, j = np.array(drawn, float, copy=True), 0
        for p in self.parameters:
            if not p.shared:
                t = p.targets[0]
                out[:, j : j + p.size] = p.field_value(t, drawn[:, j : j + p.size])
            j += p.size
        return out


def load_design(design, scene, data: dict, loaded) -> Design:
    """Read and check a design against its scene (:func:`fibrewrap._validation.read_design`).

    Parameters
    ----------
    design : str, Path or dict
        The design file, or its tables as a dict.
    scene : Scene
    data : dict
        The scene file's tables.
    loaded : list
        The scene's bodies as :func:`fibrewrap.scene.load_bodies` returned them.

    Returns
    -------
    Design

    Raises
    ------
    InputError
        One line naming the design file, the field and what was expected.
    """
    from .._validation.design import read_design  # noqa: PLC0415

    return read_design(design, scene, data, loaded)
