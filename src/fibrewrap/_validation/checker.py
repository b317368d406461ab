"""Typed fields out of nested TOML tables, every error naming the file and the field."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..errors import InputError
from .limits import MAX_LENGTH


def show(value: Any) -> str:
    """A short one-line repr of a bad value for a message."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 80 else text[:77] + "..."


class Checker:
    """Reads and checks the fields of one input file.

    Parameters
    ----------
    path : Path or str
        The file named at the start of every message.
    """

    def __init__(self, path: Path | str):
        self.path = path

    def fail(
        self, where: str, expected: str, got: Any = None, *, show_got: bool = True
    ) -> NoReturn:
        """Raise InputError ``FILE: WHERE: expected EXPECTED, got GOT``."""
        tail = f", got {show(got)}" if show_got else ""
        raise InputError(f"{self.path}: {where}: expected {expected}{tail}")

    def keys(self, table: Any, where: str, allowed: set[str], required: set[str] = frozenset()):
        """Refuse a non-table, unknown keys and missing required keys."""
        if not isinstance(table, dict):
            self.fail(where or "the file", "a table", table)
        prefix = f"{where}." if where else ""
        for key in table:
            if key not in allowed:
                self.fail(
                    f"{prefix}{key}",
                    "one of the known keys " + ", ".join(sorted(allowed)),
                    show_got=False,
                )
        for key in sorted(required):
            if key not in table:
                self.fail(f"{prefix}{key}", "this field (it is required)", show_got=False)

    def number(
        self,
        value: Any,
        where: str,
        *,
        positive: bool = False,
        nonneg: bool = False,
        integer: bool = False,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
    ):
        """A finite int or float (a TOML bool is not a number) within the given bounds.

        ``positive`` is ``> 0``, ``nonneg`` ``>= 0``; ``low`` a lower bound (``> low`` with
        ``low_open``, else ``>=``), ``high`` an upper bound (``<=``).
        """
        kind = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(where, kind, value)
        if integer and not isinstance(value, int):
            self.fail(where, kind, value)
        if not math.isfinite(value):
            self.fail(where, f"a finite {kind[2:] if integer else 'number'}", value)
        if positive:
            low, low_open = 0, True
        elif nonneg:
            low, low_open = 0, False
        bounds = []
        if low is not None:
            bounds.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            bounds.append(f"<= {high:g}")
        bad = (low is not None and (value <= low if low_open else value < low)) or (
            high is not None and value > high
        )
        if bad:
            self.fail(where, f"{kind} {' and '.join(bounds)}", value)
        return value

    def length(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False):
        """A number of magnitude <= MAX_LENGTH (a coordinate, or a length with ``positive``)."""
        if positive or nonneg:
            return self.number(value, where, positive=positive, nonneg=nonneg, high=MAX_LENGTH)
        return self.number(value, where, low=-MAX_LENGTH, high=MAX_LENGTH)

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            self.fail(where, "true or false", value)
        return value

    def string(self, value: Any, where: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(where, "a string", value)
        if choices is not None and value not in choices:
            self.fail(where, "one of " + ", ".join(repr(c) for c in choices), value)
        return value

    def vector(self, value: Any, where: str, n: int = 3, *, high: float = MAX_LENGTH) -> np.ndarray:
        """A list of ``n`` numbers of magnitude <= ``high``, as an (n,) float array."""
        if not isinstance(value, list) or len(value) != n:
            self.fail(where, f"a list of {n} numbers", value)
        return np.array(
            [self.number(v, f"{where}[{i}]", low=-high, high=high) for i, v in enumerate(value)],
            float,
        )
