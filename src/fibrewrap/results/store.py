"""The results folder of a run: never lost, never contradicting itself.

- A run holds a lock on its folder (``fcntl.flock`` on ``.NAME.lock`` beside ``NAME``):
  a second run into the same folder stops with the PID of the first (exit code 3).
- A new run into a missing or empty folder writes in place; until ``result.json`` is
  there the folder is a partial run that ``--resume`` continues.  A new run into a folder
  with earlier results writes into ``NAME.partial-PID`` beside it and swaps it in at the
  end (``renameat2(RENAME_EXCHANGE)``, else two renames), so the earlier results stay
  whole until the new ones are complete, and stay untouched if the run fails.
- Every step writes ``state/step_NNNN.npz`` and ``vtk/step_NNNN.vtp`` (beside, fsync'ed,
  renamed into place), then appends its rows to the CSV tables (flushed and fsync'ed,
  ``steps.csv`` last).  :func:`recover` finds the last step that is complete in all of
  these files after a crash (a torn last line, rows missing, a truncated file) and drops
  everything after it.
- ``result.json``, ``report.html``, ``figure.png``, ``pictures/``, the animation, the
  ``.sto`` files and ``straight.csv``,
  ``vtk/steps.pvd`` and its ParaView script are written last, each beside and renamed;
  a resume deletes them before it changes anything.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import fcntl
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import EnvError, InputError
from .tables import COLUMNS, ORDER, TEXT_COLUMNS, read_table, rows_per_step

MARKER = "run.json"
SUMMARY_FILES = (
    "result.json",
    "report.html",
    "figure.png",
    "vtk/steps.pvd",
    "lengths.sto",
    "forces.sto",
    "straight.csv",
    "vtk/open_in_paraview.py",
    "animation.mp4",
    "animation.gif",
)
SUMMARY_FOLDERS = ("pictures",)
"""Written at the end of a run (a resume deletes them first), with the files above."""


# --- atomic files ---------------------------------------------------------------------


def fsync_dir(path: Path) -> None:
    """Make the renames and new entries of the folder ``path`` durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    """Flush the file ``path`` to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _tmp_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}.tmp{path.suffix}")


def tmp_path(path: Path) -> Path:
    """Where :func:`atomic_save` writes ``path`` first: ``NAME.tmp.SUFFIX`` beside it."""
    return _tmp_path(Path(path))


def commit_tmp(tmp: Path, path: Path) -> Path:
    """Flush ``tmp`` (written beside ``path``) to disk and rename it into place."""
    fsync_file(tmp)
    os.replace(tmp, path)
    return Path(path)


def atomic_save(path: Path, write: Callable[[Path], object]) -> Path:
    """Write ``path`` by calling ``write(tmp)`` for a file beside it, then rename it in place.

    Parameters
    ----------
    path : Path
        The file wanted.
    write : callable
        Writes the whole content into the path it is given (same folder, same suffix,
        ``NAME.tmp.SUFFIX``).

    Returns
    -------
    Path
    """
    path = Path(path)
    tmp = _tmp_path(path)
    try:
        write(tmp)
        fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` into ``path`` beside it first, then rename (see :func:`atomic_save`)."""
    return atomic_save(path, lambda tmp: Path(tmp).write_text(text))


# --- the lock -------------------------------------------------------------------------


class FolderLock:
    """An exclusive lock on a results folder, held by one run at a time.

    The lock file is ``.NAME.lock`` beside the folder ``NAME`` (it outlives the swap of
    a new run into place) and holds the PID of the run that has it.

    Parameters
    ----------
    out : Path
        The results folder (it need not exist).

    Raises
    ------
    EnvError
        When another process holds the lock (naming its PID), on entering.
    """

    def __init__(self, out: Path):
        self.out = Path(out)
        self.path = self.out.parent / f".{self.out.name}.lock"
        self.fd: int | None = None

    def __enter__(self) -> FolderLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise EnvError(
                    f"{self.out}: in use by another fibrewrap run (PID {holder}); wait for "
                    "it to finish or choose another --out"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing releases the flock
            self.fd = None


# --- what --out holds -----------------------------------------------------------------


def inspect_out(out: Path) -> tuple[str, dict | None]:
    """What the folder ``out`` holds.

    Returns
    -------
    kind : {"missing", "file", "empty", "results", "other"}
        ``results``: a fibrewrap results folder (finished or partial).
    info : dict or None
        The content of its ``run.json`` (``scene_digest``, ``version``) for ``results``.
    """
    return inspect_folder(out, MARKER, "scene_digest", "results")


def inspect_folder(out: Path, marker: str, key: str, kind: str) -> tuple[str, dict | None]:
    """What the folder ``out`` holds: "missing", "file", "empty", ``kind`` (its ``marker``
    JSON file holds a dict with ``key``, returned as the second value) or "other"."""
    out = Path(out)
    if not out.exists():
        return "missing", None
    if not out.is_dir():
        return "file", None
    if not any(out.iterdir()):
        return "empty", None
    try:
        info = json.loads((out / marker).read_text())
    except (OSError, ValueError):
        return "other", None
    if not isinstance(info, dict) or key not in info:
        return "other", None
    return kind, info


def write_marker(folder: Path, scene_digest: str, version: str) -> None:
    """Write ``run.json``: the mark of a fibrewrap results folder and of its scene."""
    text = json.dumps({"scene_digest": scene_digest, "version": version})
    atomic_write_text(Path(folder) / MARKER, text)


def staging_path(out: Path) -> Path:
    """Where a run that replaces the results in ``out`` writes first: ``out.partial-PID``."""
    return out.with_name(f"{out.name}.partial-{os.getpid()}")


def remove_stale(out: Path) -> None:
    """Remove what killed runs into ``out`` left beside it (call with the lock held)."""
    for p in out.parent.glob(f"{out.name}.partial-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in out.parent.glob(f"{out.name}.old-*"):
        shutil.rmtree(p, ignore_errors=True)


_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step (Linux ``renameat2``); False if unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    rc = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def swap_into_place(staging: Path, out: Path) -> None:
    """Put the complete folder ``staging`` where ``out`` is and delete the old ``out``."""
    if _exchange(staging, out):
        old = staging
    else:
        old = out.with_name(f"{out.name}.old-{os.getpid()}")
        os.rename(out, old)
        os.rename(staging, out)
    fsync_dir(out.parent)
    shutil.rmtree(old, ignore_errors=True)


def remove_summary(folder: Path) -> None:
    """Delete the files that say a run is finished (before a resume changes anything)."""
    for name in SUMMARY_FILES:
        with contextlib.suppress(FileNotFoundError):
            (Path(folder) / name).unlink()
    for name in SUMMARY_FOLDERS:
        shutil.rmtree(Path(folder) / name, ignore_errors=True)
    fsync_dir(folder)


# --- per-step files ---------------------------------------------------------------------


def state_path(folder: Path, step: int) -> Path:
    """``folder/state/step_NNNN.npz``: the warm state of a converged step."""
    return Path(folder) / "state" / f"step_{step:04d}.npz"


def vtp_path(folder: Path, step: int) -> Path:
    """``folder/vtk/step_NNNN.vtp``."""
    return Path(folder) / "vtk" / f"step_{step:04d}.vtp"


def write_warm_state(folder: Path, state) -> Path:
    """Save a :class:`~fibrewrap.simulate.WarmState` as ``state/step_NNNN.npz``, atomically."""
    path = state_path(folder, state.step)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_save(path, lambda tmp: np.savez(tmp, **state.to_arrays()))


def read_warm_state(folder: Path, step: int):
    """The :class:`~fibrewrap.simulate.WarmState` saved for ``step``, or None if it is damaged."""
    from ..simulate import WarmState  # noqa: PLC0415

    path = state_path(folder, step)
    try:
        with np.load(path) as arrays:
            state = WarmState.from_arrays(arrays)
    except Exception:  # a torn or damaged zip raises many kinds
        return None
    return state if state.step == step else None


def vtp_complete(path: Path) -> bool:
    """Whether a ``.vtp`` file is there and ends with its closing tag."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 64))
            tail = fh.read()
    except OSError:
        return False
    return tail.rstrip().endswith(b"</VTKFile>")


# --- torn tails -----------------------------------------------------------------------


def _numeric(value: str) -> bool:
    try:
        float(value)
    except ValueError:
        return False
    return True


def scan_table(path: Path, name: str, keys: list[tuple[str, ...]]) -> tuple[int, list[int]]:
    """The byte offsets at which each complete step of a CSV table ends.

    A step is complete when it has all its rows (``keys``, in order), each ending with a
    newline, with the right number of fields, its step number and numbers where numbers
    belong; steps are numbered 0, 1, 2, ...  Scanning stops at the first step that is not.

    Parameters
    ----------
    path : Path
    name : str
        One of :data:`fibrewrap.results.tables.ORDER`.
    keys : list of tuple of str
        The key columns after ``step`` of the rows of one step
        (:func:`~fibrewrap.results.tables.rows_per_step`).

    Returns
    -------
    header_end : int
        The length of the header (0 when the header itself is missing or torn).
    ends : list of int
        ``ends[k]``: the offset just after step ``k``'s last row.

    Raises
    ------
    InputError
        When the header is complete but not this version's.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return 0, []
    columns = COLUMNS[name]
    header = (",".join(columns) + "\n").encode()
    if data.startswith(header.replace(b"\n", b"\r\n")):  # rows ended by CRLF: also read
        header = header.replace(b"\n", b"\r\n")
    if not data.startswith(header):
        if header.startswith(data):
            return 0, []  # torn while the header was written
        raise InputError(
            f"{path}: --resume: expected the columns {','.join(columns)}, got others "
            "(written by another version?); run again without --resume"
        )
    numeric = [j for j, c in enumerate(columns) if c not in TEXT_COLUMNS and j > 0]
    pos, ends, step = len(header), [], 0
    while pos < len(data):
        p = pos
        for key in keys:
            nl = data.find(b"\n", p)
            if nl < 0:
                return len(header), ends
            try:
                rows = list(csv.reader([data[p:nl].decode("utf-8").removesuffix("\r")]))
            except (UnicodeDecodeError, csv.Error):
                return len(header), ends
            row = rows[0] if len(rows) == 1 else []
            if (
                len(row) != len(columns)
                or row[0] != str(step)
                or tuple(row[1 : 1 + len(key)]) != key
                or not all(_numeric(row[j]) for j in numeric if j > len(key))
            ):
                return len(header), ends
            p = nl + 1
        ends.append(p)
        pos, step = p, step + 1
    return len(header), ends


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` found in a results folder.

    Attributes
    ----------
    n_steps : int
        Steps 0 .. n_steps - 1 are complete in every file; the run goes on from n_steps.
    dropped : tuple of str
        The files whose tail was cut (torn or inconsistent rows, files of later steps).
    """

    n_steps: int
    dropped: tuple


def recover(folder: Path, fibre_sizes, body_names) -> Recovery:
    """Cut every per-step file of ``folder`` back to the last step complete in all of them.

    Per-step files: the five CSV tables, ``vtk/step_NNNN.vtp`` and, for a converged
    step, ``state/step_NNNN.npz``.  Whatever follows that step is removed (torn rows,
    rows of later steps, their ``.vtp`` and ``.npz`` files, files left half-written).

    Parameters
    ----------
    folder : Path
    fibre_sizes : list of (fibre name, spheres)
    body_names : list of str

    Returns
    -------
    Recovery
    """
    folder = Path(folder)
    scans = {}
    for name in ORDER:
        scans[name] = scan_table(folder / name, name, rows_per_step(name, fibre_sizes, body_names))
    n = min(len(ends) for _, ends in scans.values())
    if n:
        header_end, ends = scans["steps.csv"]
        with open(folder / "steps.csv", newline="") as fh:
            head = fh.read(ends[n - 1])
        rows = list(csv.reader(head.splitlines()))[1:]
        converged = [int(r[COLUMNS["steps.csv"].index("converged")]) > 0 for r in rows]
        for k in range(n):
            ok = vtp_complete(vtp_path(folder, k))
            if ok and converged[k]:
                ok = read_warm_state(folder, k) is not None
            if not ok:
                n = k
                break
    dropped = []
    for name, (header_end, ends) in scans.items():
        path = folder / name
        if not path.exists():
            continue
        size = path.stat().st_size
        keep = ends[n - 1] if n else header_end
        if size != keep:
            os.truncate(path, keep)
            fsync_file(path)
            dropped.append(name)
    for sub, pattern in (("vtk", "step_*.vtp"), ("state", "step_*.npz")):
        for p in sorted((folder / sub).glob(pattern)):
            stem = p.name.split(".")[0]
            if ".tmp" in p.name or int(stem.split("_")[1]) >= n:
                p.unlink()
                dropped.append(f"{sub}/{p.name}")
    for sub in ("vtk", "state"):
        if (folder / sub).is_dir():
            fsync_dir(folder / sub)
    return Recovery(n_steps=n, dropped=tuple(dropped))


def load_steps(folder: Path, fibre_sizes, body_names) -> list:
    """The StepResults of a recovered folder, rebuilt from its tables (for a resume's totals).

    Parameters
    ----------
    folder : Path
        After :func:`recover`: every step in the tables is complete.
    fibre_sizes : list of (fibre name, spheres)
    body_names : list of str

    Returns
    -------
    list of StepResult
        Without ``warm`` (read it with :func:`read_warm_state`).
    """
    from ..simulate import StepResult  # noqa: PLC0415

    folder = Path(folder)
    path = folder / "steps.csv"
    if not path.is_file() or path.stat().st_size == 0:  # cut before its header was written
        return []
    steps = read_table(path)
    if not len(steps["step"]):
        return []
    nodes = read_table(folder / "nodes.csv")
    segments = read_table(folder / "segments.csv")
    forces = read_table(folder / "forces.csv")
    sizes = [n for _, n in fibre_sizes]
    n_nodes, n_seg, n_bodies = sum(sizes), sum(sizes) - len(sizes), len(body_names)
    node_off = np.r_[0, np.cumsum(sizes)]
    seg_off = np.r_[0, np.cumsum([n - 1 for n in sizes])]
    out = []
    for i in range(len(steps["step"])):
        nd = slice(i * n_nodes, (i + 1) * n_nodes)
        sg = slice(i * n_seg, (i + 1) * n_seg)
        xyz = np.column_stack([nodes[c][nd] for c in "xyz"])

        def per(values, off):
            return tuple(np.array(values[off[f] : off[f + 1]]) for f in range(len(sizes)))

        fb = slice(i * n_bodies, (i + 1) * n_bodies)
        out.append(
            StepResult(
                step=int(steps["step"][i]),
                time_s=float(steps["time_s"][i]),
                converged=bool(steps["converged"][i] > 0),
                message=str(steps["message"][i]),
                iterations=int(steps["iterations"][i]),
                cycles=int(steps["cycles"][i]),
                energy=float(steps["energy"][i]),
                max_penetration=float(steps["max_penetration"][i]),
                kkt_residual=float(steps["kkt_residual"][i]),
                pierced=int(steps["pierced"][i]),
                max_link_ratio=float(steps["max_link_ratio"][i]),
                min_curvature=float(steps["min_curvature"][i]),
                nodes=per(xyz, node_off),
                radii=per(nodes["radius"][nd], node_off),
                lengths=per(segments["length"][sg], seg_off),
                strains=per(segments["strain"][sg], seg_off),
                tensions=per(segments["force"][sg], seg_off),
                node_contact_fibre=per(nodes["contact_fibre"][nd] > 0, node_off),
                node_contact_body=per(nodes["contact_body"][nd] > 0, node_off),
                body_forces=np.column_stack(
                    [forces[c][fb] for c in ("fx", "fy", "fz", "mx", "my", "mz")]
                ).reshape(n_bodies, 6),
                contacts_fibre_fibre=int(steps["contacts_fibre_fibre"][i]),
                contacts_fibre_body=int(steps["contacts_fibre_body"][i]),
                inertia_retries=int(steps["inertia_retries"][i]),
            )
        )
    return out
