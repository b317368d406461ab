"""Sweep design files: every field checked against the scene before any sample is run.

:func:`read_design` refuses with one line ``FILE: FIELD: expected WHAT, got VALUE``: an
unknown key, a missing field, a path that names no field a sweep can vary, a
distribution's numbers of the wrong kind or sign, a grid whose ``samples`` is not the
product of its values, fields varied twice, and grid values, uniform bounds and normal
means that the scene itself would refuse (each is written into the scene and read back
as ``fibrewrap run`` reads a scene).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .checker import Checker
from .files import read_text
from .limits import MAX_LENGTH, MAX_SAMPLES, MAX_SEED, fits_in_memory

DESIGN_KEYS = {"samples", "seed", "method", "vary", "report"}
VARY_KEYS = {"path", "distribution", "sd", "mean", "low", "high", "values", "apply", "shared"}
DISTRIBUTION_KEYS = {"normal": {"sd", "mean"}, "uniform": {"low", "high"}}
MAX_GRID_VALUES = 10_000
"""Most values of one grid parameter."""
BYTES_PER_ROW_VALUE = 16
"""A number of a result table's row, held twice while the tables are joined."""


def _plain(value: Any) -> Any:
    """A design given as a dict, with tuples and numpy values as TOML would read them."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _parse(design) -> tuple[str | Path, dict, str]:
    """(name for messages, tables, text) of a design file or dict."""
    if isinstance(design, dict):
        raw = _plain(copy.deepcopy(design))
        return "design", raw, json.dumps(raw, sort_keys=True, default=repr)
    path = Path(design)
    if not path.is_file():
        raise InputError(f"{path}: expected an existing design file")
    text = read_text(path, "a design file (TOML)")
    try:
        return path, tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        one_line = " ".join(str(exc).split())
        raise InputError(f"{path}: expected a TOML file ({one_line})") from None


def _axes(chk: Checker, value: Any, where: str, size: int, nonneg: bool = False) -> np.ndarray:
    """A number, or for a point also a list of 3 (one per axis), as a (size,) float array."""
    low = 0.0 if nonneg else -MAX_LENGTH
    if isinstance(value, list):
        if size != 3 or len(value) != 3:
            what = "a number" + (" or a list of 3 numbers (one per axis)" if size == 3 else "")
            chk.fail(where, what, value)
        return np.array(
            [chk.number(v, f"{where}[{k}]", low=low, high=MAX_LENGTH) for k, v in enumerate(value)],
            float,
        )
    return np.full(size, float(chk.number(value, where, low=low, high=MAX_LENGTH)))


def _refuse_keys(chk: Checker, entry: dict, where: str, allowed: set, context: str) -> None:
    for key in entry:
        if key not in allowed:
            chk.fail(f"{where}.{key}", f"no such field for {context}", entry[key])


def _grid_values(chk: Checker, entry: dict, where: str, size: int) -> list[np.ndarray]:
    if "values" not in entry:
        chk.fail(f"{where}.values", "this field (it is required for method = 'grid')",
                 show_got=False)  # fmt: skip
    values = entry["values"]
    if not isinstance(values, list) or not 1 <= len(values) <= MAX_GRID_VALUES:
        chk.fail(f"{where}.values", f"a list of 1 to {MAX_GRID_VALUES} values", values)
    return [_axes(chk, v, f"{where}.values[{k}]", size) for k, v in enumerate(values)]


def _distribution(chk: Checker, entry: dict, where: str, size: int) -> dict:
    """The distribution's numbers: ``{"distribution", "sd", "mean" or None, "low", "high"}``."""
    if "distribution" not in entry:
        chk.fail(f"{where}.distribution", "this field (normal or uniform; or method = 'grid' "
                 "with values)", show_got=False)  # fmt: skip
    dist = chk.string(entry["distribution"], f"{where}.distribution", tuple(DISTRIBUTION_KEYS))
    allowed = {"path", "apply", "shared", "distribution"} | DISTRIBUTION_KEYS[dist]
    _refuse_keys(chk, entry, where, allowed, f"distribution = {dist!r}")
    out = {"distribution": dist, "sd": None, "mean": None, "low": None, "high": None}
    if dist == "normal":
        if "sd" not in entry:
            chk.fail(f"{where}.sd", "this field (it is required for a normal)", show_got=False)
        out["sd"] = _axes(chk, entry["sd"], f"{where}.sd", size, nonneg=True)
        if not np.any(out["sd"] > 0):
            chk.fail(f"{where}.sd", "a standard deviation > 0 (on one axis at least)", entry["sd"])
        if "mean" in entry:
            out["mean"] = _axes(chk, entry["mean"], f"{where}.mean", size)
        return out
    for key in ("low", "high"):
        if key not in entry:
            chk.fail(f"{where}.{key}", "this field (it is required for a uniform)", show_got=False)
        out[key] = _axes(chk, entry[key], f"{where}.{key}", size)
    if np.any(out["low"] > out["high"]) or np.all(out["low"] == out["high"]):
        chk.fail(f"{where}.high", "a number above low (>= low on every axis, > on one)",
                 entry["high"])  # fmt: skip
    return out


def _mean(chk: Checker, where: str, apply: str, shared: bool, targets, given) -> list:
    """The normal's mean for each target: given, 0 (add), 1 (multiply) or the scene's value."""
    size = targets[0].size
    if given is not None:
        return [given] * len(targets)
    if apply != "set":
        return [np.full(size, 0.0 if apply == "add" else 1.0)] * len(targets)
    values = [t.value for t in targets]
    if shared and any(not np.array_equal(v, values[0]) for v in values):
        chk.fail(f"{where}.mean", "a mean: shared = true sets one value for fields the scene "
                 "gives different values (or apply = 'add')", show_got=False)  # fmt: skip
    return values


def _read_vary(chk: Checker, entry: Any, i: int, method: str, scene, data) -> list[tuple]:
    """The parameters of one ``[[vary]]`` table, with the values to try on the scene.

    Returns a list of (Parameter, [(field, shown value, drawn (size,))]).
    """
    from ..sweeps.design import APPLY, Parameter  # noqa: PLC0415
    from ..sweeps.fields import resolve  # noqa: PLC0415

    where = f"vary[{i}]"
    chk.keys(entry, where, VARY_KEYS, {"path"})
    path = chk.string(entry["path"], f"{where}.path")
    try:
        targets, _ = resolve(path, scene, data)
    except ValueError as exc:
        chk.fail(f"{where}.path", str(exc), path)
    apply = chk.string(entry.get("apply", "set"), f"{where}.apply", APPLY)
    shared = chk.boolean(entry.get("shared", False), f"{where}.shared")
    size = targets[0].size
    if method == "grid":
        _refuse_keys(chk, entry, where, {"path", "apply", "shared", "values"}, "method = 'grid'")
        values = _grid_values(chk, entry, where, size)
        dist = {"distribution": "values", "sd": None, "mean": None, "low": None, "high": None}
        tries = [(f"{where}.values[{k}]", entry["values"][k], v) for k, v in enumerate(values)]
    else:
        dist, values = _distribution(chk, entry, where, size), []
        keys = ("mean",) if dist["distribution"] == "normal" else ("low", "high")
        tries = [(f"{where}.{k}", entry.get(k), dist[k]) for k in keys]
    missing = [t.name for t in targets if t.value is None]
    if missing and apply != "set":
        chk.fail(f"{where}.apply", f"'set': the scene gives no {missing[0]} to add to or "
                 "multiply", apply)  # fmt: skip
    if missing and dist["distribution"] == "normal" and dist["mean"] is None:
        chk.fail(f"{where}.mean", f"this field: the scene gives no {missing[0]} to vary about",
                 show_got=False)  # fmt: skip
    means = [None] * len(targets)
    if dist["distribution"] == "normal":
        means = _mean(chk, where, apply, shared, targets, dist["mean"])
    groups = [(path, tuple(targets), means[0])] if shared else [
        (t.name, (t,), m) for t, m in zip(targets, means, strict=True)
    ]  # fmt: skip
    out = []
    for name, group, mean in groups:
        param = Parameter(name=name, size=size, targets=group, vary=i, apply=apply, shared=shared,
                          values=tuple(values), **{**dist, "mean": mean})  # fmt: skip
        shown = [(w, v if v is not None else "the scene's value", d) for w, v, d in tries]
        out.append((param, [(w, v, mean if d is None else d) for w, v, d in shown]))
    return out


def _check_duplicates(chk: Checker, params) -> None:
    """Refuse a field varied by two ``[[vary]]`` tables (a rest length and strain are one)."""
    seen: dict[tuple, int] = {}
    for p in params:
        for t in p.targets:
            field = "rest" if t.field in ("rest_length", "reference_strain") else t.field
            key = (t.kind, t.index, field)
            if key in seen and seen[key] != p.vary:
                chk.fail(f"vary[{p.vary}].path", f"a field no other [[vary]] varies "
                         f"(vary[{seen[key]}] varies {t.name})", show_got=False)  # fmt: skip
            seen[key] = p.vary


def _try_on_scene(chk: Checker, tries, data: dict, scene, loaded) -> None:
    """Write each value to try into the scene and read it back; refuse the first it refuses."""
    from ..sweeps.scenes import load_sample, write_sample  # noqa: PLC0415

    with tempfile.TemporaryDirectory(prefix="fibrewrap-design-") as tmp:
        path = Path(tmp) / "scene.toml"
        for param, where, shown, drawn in tries:
            assignments = [(t, param.field_value(t, drawn)) for t in param.targets]
            write_sample(path, data, scene.path.parent, assignments, "")
            try:
                load_sample(path, loaded)
            except InputError as exc:
                chk.fail(where, f"a value the scene accepts (the scene refuses it: {exc})", shown)


def _samples(chk: Checker, raw: dict, method: str, params, scene) -> int:
    if method == "grid":
        n = math.prod(len(p.values) for p in params)
        if n > MAX_SAMPLES:
            chk.fail("vary", f"a grid of at most {MAX_SAMPLES} samples", n)
        if "samples" in raw and raw["samples"] != n:
            chk.fail("samples", f"{n} (the product of the grid's values), or no samples",
                     raw["samples"])  # fmt: skip
    else:
        if "samples" not in raw:
            chk.fail("samples", f"this field (it is required for method = {method!r})",
                     show_got=False)  # fmt: skip
        n = chk.number(raw["samples"], "samples", integer=True, low=1, high=MAX_SAMPLES)
    rows = n * scene.motion.n_steps * (len(scene.fibres) + len(scene.bodies))
    width = 20 + sum(p.size for p in params)
    refusal = fits_in_memory(rows * width * BYTES_PER_ROW_VALUE)
    if refusal:
        chk.fail("samples", f"a sweep whose tables fit in memory ({refusal})", n)
    return int(n)


def _coordinate(chk: Checker, raw: dict, scene) -> tuple[int, int] | None:
    report = raw.get("report", {})
    chk.keys(report, "report", {"coordinate"})
    if "coordinate" not in report:
        return None
    c = report["coordinate"]
    chk.keys(c, "report.coordinate", {"body", "axis"}, {"body", "axis"})
    names = [b.name for b in scene.bodies]
    body = chk.string(c["body"], "report.coordinate.body")
    if body not in names:
        chk.fail("report.coordinate.body", "the name of a body: " + ", ".join(names), body)
    axis = chk.string(c["axis"], "report.coordinate.axis", ("x", "y", "z"))
    return names.index(body), "xyz".index(axis)


def read_design(design, scene, data: dict, loaded):
    """Read and check a sweep design against its scene.

    Parameters
    ----------
    design : str, Path or dict
        The design file (TOML), or its tables as a dict (named ``design`` in messages).
    scene : Scene
        The validated scene.
    data : dict
        The scene file's tables.
    loaded : list
        The scene's bodies, as :func:`fibrewrap.scene.load_bodies` returned them.

    Returns
    -------
    Design

    Raises
    ------
    InputError
        ``FILE: FIELD: expected WHAT, got VALUE`` for the first problem.
    """
    from ..sweeps.design import METHODS, Design  # noqa: PLC0415

    path, raw, text = _parse(design)
    chk = Checker(path)
    chk.keys(raw, "", DESIGN_KEYS, {"vary"})
    method = chk.string(raw.get("method", "random"), "method", METHODS)
    seed = chk.number(raw.get("seed", 0), "seed", integer=True, low=0, high=MAX_SEED)
    vary = raw["vary"]
    if not isinstance(vary, list) or not vary:
        chk.fail("vary", "one or more [[vary]] tables", vary)
    read = [item for i, entry in enumerate(vary) for item in
            _read_vary(chk, entry, i, method, scene, data)]  # fmt: skip
    params = tuple(p for p, _ in read)
    _check_duplicates(chk, params)
    samples = _samples(chk, raw, method, params, scene)
    coordinate = _coordinate(chk, raw, scene)
    _try_on_scene(chk, [(p, w, s, d) for p, tries in read for w, s, d in tries], data, scene,
                  loaded)  # fmt: skip
    return Design(
        path=path,
        samples=samples,
        seed=int(seed),
        method=method,
        parameters=params,
        coordinate=coordinate,
        text=text,
        digest=hashlib.sha256(text.encode()).hexdigest(),
    )


def check_engine(client, workers, scheduler) -> None:
    """The options that choose the cluster: one of a client, ``workers`` or ``scheduler``.

    Raises
    ------
    InputError
        Two of them given, ``workers`` that is not an integer >= 1, or a scheduler
        address that is not ``PROTOCOL://HOST:PORT``.
    """
    if workers is not None and scheduler is not None:
        raise InputError("--workers, --scheduler: expected one of them, got both")
    if client is not None and (workers is not None or scheduler is not None):
        raise InputError("client: expected a client, or workers or scheduler, not both")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise InputError(f"--workers: expected an integer >= 1, got {workers!r}")
    if scheduler is not None:
        ok = isinstance(scheduler, str) and "://" in scheduler
        if not ok or not scheduler.rsplit(":", 1)[-1].isdigit():
            raise InputError(
                "--scheduler: expected an address PROTOCOL://HOST:PORT such as "
                f"tcp://10.0.0.5:8786, got {scheduler!r}"
            )
