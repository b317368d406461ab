"""TOML values written by hand (tomllib only reads): strings, numbers, lists, tables."""

from __future__ import annotations

import json
import math


def toml_value(value) -> str:
    """A Python value as an inline TOML value; floats with every digit (``repr``).

    Parameters
    ----------
    value : str, bool, int, float, list or dict
        Lists and dicts nest; dict keys must be bare words.

    Returns
    -------
    str
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML: a finite number expected, got {value!r}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string is a JSON string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(_plain(v)) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(_plain(v))}" for k, v in value.items()) + " }"
    return toml_value(_plain(value))


def _plain(value):
    """numpy scalars as Python numbers."""
    if hasattr(value, "item") and not isinstance(value, list | tuple | dict | str):
        return value.item()
    return value
