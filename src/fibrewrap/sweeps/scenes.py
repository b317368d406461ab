"""A sample's scene: the scene file with the sampled values written in, read back as any scene.

Every sample of a sweep is a scene file of its own (``scenes/sample_NNNN.toml`` in the
sweep's folder, its file paths absolute), read by :func:`fibrewrap.load_scene` and checked
as ``fibrewrap run`` checks a scene, so that ``fibrewrap run`` of that file solves the
very same problem.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from .._validation import check_attachments_outside_bodies, read_text
from ..errors import InputError
from ..results import store
from ..scene.schema import Scene, load_scene
from .fields import absolute_paths, apply


def read_scene_tables(path: Path) -> dict:
    """The tables of a scene file that :func:`fibrewrap.load_scene` accepted."""
    return tomllib.loads(read_text(path, "a scene file (TOML)"))


def scene_text(data: dict, header: str) -> str:
    """A scene file's text: ``header`` as comment lines, then the tables as TOML."""
    import tomli_w  # noqa: PLC0415

    comments = "".join(f"# {line}\n" for line in header.splitlines())
    return comments + "\n" + tomli_w.dumps(data)


def write_sample(path: Path, data: dict, base: Path, assignments, header: str) -> Path:
    """Write a sample's scene file: the scene's tables with ``assignments`` written in.

    Parameters
    ----------
    path : Path
        The file to write (beside, then renamed into place).
    data : dict
        The scene file's tables.
    base : Path
        The scene file's folder (its relative paths are made absolute).
    assignments : list of (Target, (size,) float)
    header : str
        Comment lines at the top.
    """
    text = scene_text(apply(absolute_paths(data, base), assignments), header)
    return store.atomic_write_text(Path(path), text)


def load_sample(path: Path, loaded) -> Scene:
    """Read a sample's scene file and check it as ``fibrewrap run`` does.

    Parameters
    ----------
    path : Path
    loaded : list of (BodySpec, mesh, note)
        The sweep scene's bodies as :func:`fibrewrap.scene.load_bodies` read them (the
        meshes a sample cannot change).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        ``FIELD: expected ...`` without the file name (the sample's scene refused).
    """
    path = Path(path).resolve()
    try:
        scene = load_scene(path)
        bodies = zip(scene.bodies, loaded, strict=True)
        check_attachments_outside_bodies(scene, [(spec, m, note) for spec, (_, m, note) in bodies])
    except InputError as exc:
        text = str(exc)
        prefix = f"{path}: "
        raise InputError(text[len(prefix) :] if text.startswith(prefix) else text) from None
    return scene
