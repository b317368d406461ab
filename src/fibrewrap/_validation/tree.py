"""Arguments of :func:`fibrewrap.spheretree.build_tree`; every message names the argument."""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from .api import _is_int
from .checker import show
from .limits import TREE_LIMITS

TREE_METHODS = ("octree", "hubbard", "burst")
"""The sphere-tree builders."""

MIN_BUILD_FACES = 4
"""Fewest triangles a decimated working mesh may be asked for (a tetrahedron)."""


def _int_at_least(value: Any, name: str, low: int) -> int:
    if not _is_int(value) or int(value) < low:
        raise InputError(f"{name}: expected an integer >= {low}, got {show(value)}")
    return int(value)


def check_tree_arguments(
    method: Any,
    levels: Any,
    branching: Any,
    samples: Any,
    cover_triangles: Any,
    build_faces: Any,
) -> tuple[str, int, int, int, int, int | None]:
    """Check the arguments of ``build_tree``; return them as (str, int, int, int, int, int|None).

    ``levels``, ``branching`` and ``samples`` must be integers within
    :data:`~fibrewrap._validation.limits.TREE_LIMITS`; ``cover_triangles`` at least 1;
    ``build_faces`` None or at least :data:`MIN_BUILD_FACES`.
    """
    if method not in TREE_METHODS:
        raise InputError(f"method: expected one of {', '.join(TREE_METHODS)}, got {show(method)}")
    out = []
    for name, value in (("levels", levels), ("branching", branching), ("samples", samples)):
        lo, hi = TREE_LIMITS[name]
        if not _is_int(value) or not lo <= int(value) <= hi:
            raise InputError(f"{name}: expected an integer from {lo} to {hi}, got {show(value)}")
        out.append(int(value))
    cover = _int_at_least(cover_triangles, "cover_triangles", 1)
    faces = build_faces
    if faces is not None:
        faces = _int_at_least(faces, "build_faces", MIN_BUILD_FACES)
    return (method, *out, cover, faces)
