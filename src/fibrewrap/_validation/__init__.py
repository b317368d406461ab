"""Every check of fibrewrap's input, in one place.

Scene files (:mod:`.checker`, :mod:`.scene`), motion and ``.sph`` files (:mod:`.files`)
and the arguments of the Python API (:mod:`.api`, :mod:`.tree`) are checked here; the
readers and the public functions call these checks first and do no checking of their
own. A failed check raises :class:`fibrewrap.errors.InputError` with one line
``FILE: FIELD: expected WHAT, got VALUE`` (``FIELD: expected ...`` for API arguments).
The limits are in :mod:`.limits`.
"""

from .api import (
    check_bool,
    check_fibre_arguments,
    check_obstacles,
    check_solve_options,
)
from .checker import Checker
from .files import check_sph_header, check_sph_rows, parse_int, parse_number, read_text
from .limits import estimate_text, fits_in_memory
from .scene import check_attachments_outside_bodies, check_bodies, check_scene
from .tree import check_tree_arguments

__all__ = [
    "Checker",
    "check_attachments_outside_bodies",
    "check_bodies",
    "check_bool",
    "check_fibre_arguments",
    "check_obstacles",
    "check_scene",
    "check_solve_options",
    "check_tree_arguments",
    "check_sph_header",
    "check_sph_rows",
    "estimate_text",
    "fits_in_memory",
    "parse_int",
    "parse_number",
    "read_text",
]
