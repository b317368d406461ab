"""The limits of every input, and the memory estimates that refuse sizes that cannot fit.

Lengths (coordinates, radii, rest lengths, translations, clearances) are bounded by
``MAX_LENGTH`` in the unit of the scene (or of the caller, for the Python API): beyond it
squared distances lose the precision the contact tests need. The memory estimates are
rough upper bounds of what a run holds at once; a size is refused when its estimate
exceeds the machine's physical memory, with the estimate in the message.
"""

from __future__ import annotations

import os

MAX_LENGTH = 1e6
"""Largest magnitude of a coordinate or a length (a kilometre in mm)."""

COINCIDE = {"mm": 1e-6, "m": 1e-9}
"""Attachment points closer than this (1 nm, in the scene's unit) coincide."""

MAX_ROTATION = 1e3
"""Largest norm of a rotation vector, rad."""

MAX_COORDINATE = 1e12
"""Largest magnitude of a value of a motion's coordinate (a time, an angle, a drawer)."""

MAX_LABEL = 80
"""Longest name or unit of a motion's coordinate, characters."""

MAX_FORCE = 1e9
"""Largest force parameter (Funk A, Blankevoort stiffness, polynomial coefficients), N."""

MIN_FORCE = 1e-9
"""Smallest force parameter, N (below it the Newton scales underflow)."""

MIN_FUNK_B = 1e-6
"""Smallest Funk exponent B and Blankevoort transition strain."""

MAX_FUNK_B = 1e3
"""Largest Funk exponent B (exp(B e) overflows a double at B e ~ 709)."""

MAX_STRAIN = 1e3
"""Largest reference strain."""

MAX_TRANSITION_STRAIN = 1.0
"""Largest Blankevoort transition strain e_t."""

CURVE_MIN_SPACING = 1e-7
"""Smallest step between the x of a spline law's points (OpenSim's ``SimmSpline`` and
``PiecewiseLinearFunction`` treat closer points as this far apart: TINY_NUMBER)."""

MAX_CURVE_POINTS = 10_000
"""Most points of a spline law's force-length curve."""

MAX_CURVE_VALUE = 1e6
"""Largest magnitude of a spline law's normalised length or normalised force."""

CURVE_CHECKED_UP_TO = 2.0
"""A spline law's curve must be >= 0 from x = 1 up to its last point, and at least up to
this normalised length (strain 1)."""

TOL_MAX = 1e-2
"""Loosest solver tolerance that still certifies an equilibrium."""

MAX_ITERATIONS = 1_000_000

TREE_LIMITS = {
    "levels": (1, 64),
    "branching": (1, 64),
    "samples": (8, 10**9),
    "seed": (0, 2**32 - 1),
}
"""Ranges of the tree parameters (before the memory estimate)."""

MAX_SAMPLES = 1_000_000
"""Most samples of a sweep design (a grid's product included)."""

MAX_SEED = 2**63 - 1
"""Largest seed of a sweep design (numpy's generators take any integer >= 0)."""

# bytes a run holds per item (rough upper bounds, measured orders of magnitude)
BYTES_PER_NODE = 4096
"""A fibre node: its coordinates, Newton bands, contact candidates and step tables."""
BYTES_PER_TREE_SPHERE = 1024
"""A sphere of a tree being built (builder work arrays included)."""
BYTES_PER_SAMPLE = 4096
"""A surface sample of the medial-axis builders (its distances and candidates)."""
BYTES_PER_POSE = 256
"""A pose of one body at one step (and its share of the step's results)."""


def physical_memory() -> int:
    """The machine's physical memory in bytes (16 GB when it cannot be read)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16 * 2**30


def estimate_text(nbytes: float) -> str:
    """``"~80 GB"``: a byte count in the largest unit that keeps it >= 1."""
    for unit, size in (("EB", 2**60), ("PB", 2**50), ("TB", 2**40), ("GB", 2**30), ("MB", 2**20)):
        if nbytes >= size:
            value = nbytes / size
            return f"~{value:.3g} {unit}" if value < 1e6 else f"~{value:.1e} {unit}"
    return f"~{max(nbytes, 0) / 2**10:.3g} kB"


def fits_in_memory(nbytes: float) -> str | None:
    """None when ``nbytes`` fits in the physical memory, else the text of the refusal."""
    ram = physical_memory()
    if nbytes <= ram:
        return None
    return f"needs {estimate_text(nbytes)}, this machine has {estimate_text(ram)}"


def tree_spheres(levels: int, branching: int) -> float:
    """Spheres of a complete tree (all levels), as a float (no overflow for any size)."""
    if branching == 1:
        return float(levels)
    return (float(branching) ** levels - 1.0) / (branching - 1.0)
