"""fibrewrap: equilibrium of elastic sphere-chain fibres wrapping around rigid bodies.

The pipeline runs one way: mesh -> sphere tree -> scene -> solve -> results.
Public names are collected here; each has a docstring with shapes and units.
"""

from ._version import __version__
from .contact import Contacts
from .errors import InputError
from .fibre import Blankevoort, Fibre, Funk, Polynomial
from .mesh import apply_transform, contains, kabsch, load_mesh, rigid_transform, winding_number
from .scene import Scene, build_bodies, load_bodies, load_scene
from .simulate import SimulationResult, StepResult, run_scene, simulate
from .solve import EquilibriumResult, solve_equilibrium
from .solve.certificate import Certificate, certify
from .spheretree import (
    SphereTree,
    TreeQuality,
    build_tree,
    query_overlaps,
    read_sph,
    refit,
    tree_quality,
    write_sph,
)

__all__ = [
    "__version__",
    "InputError",
    "Fibre",
    "Funk",
    "Blankevoort",
    "Polynomial",
    "solve_equilibrium",
    "EquilibriumResult",
    "Certificate",
    "certify",
    "Contacts",
    "load_mesh",
    "rigid_transform",
    "apply_transform",
    "kabsch",
    "winding_number",
    "contains",
    "SphereTree",
    "TreeQuality",
    "build_tree",
    "refit",
    "query_overlaps",
    "read_sph",
    "write_sph",
    "tree_quality",
    "Scene",
    "load_scene",
    "load_bodies",
    "build_bodies",
    "simulate",
    "run_scene",
    "StepResult",
    "SimulationResult",
]
