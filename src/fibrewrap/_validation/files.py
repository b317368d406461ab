"""Text input files (motion CSV, scene TOML) and ``.sph`` sphere-tree files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import EnvError, InputError
from .limits import MAX_LENGTH, fits_in_memory, tree_spheres

_INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
# a decimal number as a spreadsheet writes it: no underscores, no hex, no "nan"/"inf" words
_NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)


def read_text(path: Path | str, what: str = "a text file") -> str:
    """The text of a UTF-8 file; a UTF-8 byte-order mark (spreadsheets write one) is dropped.

    Raises
    ------
    InputError
        A missing file, a binary file (a NUL byte) or bytes that are not UTF-8 (e.g.
        Latin-1), naming the byte offset.
    EnvError
        A file that exists but cannot be read (a permission, a failing disk).
    """
    try:
        raw = Path(path).read_bytes()
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError) as exc:
        raise InputError(f"{path}: expected {what}, cannot read it ({exc.strerror})") from None
    except OSError as exc:
        # a permission or a failing disk: the environment, not the input (exit code 3)
        raise EnvError(f"{path}: cannot read {what} ({exc.strerror})") from None
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise InputError(
            f"{path}: expected {what} in UTF-8, got binary data (a NUL byte at byte {nul})"
        )
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{path}: expected {what} in UTF-8, got byte 0x{raw[exc.start]:02x} at byte "
            f"{exc.start} (save it as UTF-8)"
        ) from None


def parse_int(text: str, where: str) -> int:
    """A decimal integer (no ``1_0``, no spaces inside); InputError naming ``where``."""
    if not _INT.fullmatch(text):
        raise InputError(f"{where}: expected an integer, got {text!r}")
    return int(text)


def parse_number(text: str, where: str) -> float:
    """A finite decimal number (no ``1_0``, ``nan``, ``inf``, hex); InputError naming ``where``."""
    if not _NUMBER.fullmatch(text):
        raise InputError(f"{where}: expected a number, got {text!r}")
    value = float(text)
    if not np.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {text!r}")
    return value


MAX_SPH_LEVELS = 64


def check_sph_header(name: str, lines: list[list[str]]) -> tuple[int, int, int]:
    """``(levels, branching, total nodes)`` from the first line of a ``.sph`` file.

    Refuses, before any node is read: no header, levels or branching that are not
    integers >= 1, more levels than ``MAX_SPH_LEVELS``, a tree that would not fit in
    memory, and a file with fewer node lines than the header announces.
    """
    if not lines:
        raise InputError(f"{name}: line 1: expected 'levels branching', got an empty file")
    head = lines[0]
    if len(head) < 2 or not _INT.fullmatch(head[0]) or not _INT.fullmatch(head[1]):
        raise InputError(
            f"{name}: line 1: expected 'levels branching', got {' '.join(head)[:40]!r}"
        )
    L, B = int(head[0]), int(head[1])
    if not 1 <= L <= MAX_SPH_LEVELS or B < 1:
        raise InputError(
            f"{name}: line 1: expected levels from 1 to {MAX_SPH_LEVELS} and branching >= 1, "
            f"got {L} {B}"
        )
    total = tree_spheres(L, B)
    from .limits import BYTES_PER_TREE_SPHERE  # noqa: PLC0415

    refusal = fits_in_memory(total * BYTES_PER_TREE_SPHERE)
    if refusal:
        raise InputError(f"{name}: line 1: expected a tree that fits in memory, got {L} levels "
                         f"of branching {B} ({total:.3g} spheres: {refusal})")  # fmt: skip
    total = int(total)
    if len(lines) - 1 < total:
        raise InputError(
            f"{name}: expected {total} nodes for {L} levels of branching {B}, got {len(lines) - 1}"
        )
    return L, B, total


def check_sph_rows(name: str, lines: list[list[str]], total: int) -> np.ndarray:
    """(total, 4) ``x y z r`` of the node lines 2 .. total + 1 of a ``.sph`` file."""
    rows = np.empty((total, 4))
    for k, line in enumerate(lines[1 : total + 1]):
        if len(line) < 4:
            raise InputError(f"{name}: node {k + 1}: expected 4 numbers 'x y z r', got {len(line)}")
        try:
            rows[k] = [float(v) for v in line[:4]]
        except ValueError:
            got = " ".join(line[:4])[:60]
            raise InputError(
                f"{name}: node {k + 1}: expected 4 numbers 'x y z r', got {got!r}"
            ) from None
    bad = ~np.isfinite(rows).all(axis=1) | (np.abs(rows) > MAX_LENGTH).any(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"{name}: node {k + 1}: expected finite numbers of magnitude <= {MAX_LENGTH:g}, got "
            f"{' '.join(lines[k + 1][:4])[:60]!r}"
        )
    if rows[0, 3] <= 0:
        raise InputError(f"{name}: node 1 (the root): expected a radius > 0, got {rows[0, 3]:g}")
    return rows
