"""fibrewrap: equilibrium of elastic sphere-chain fibres wrapping around rigid bodies.

The pipeline runs one way: mesh -> sphere tree -> scene -> solve -> results.
Public names are collected here; each has a docstring with shapes and units.  They are
imported on first use (module ``__getattr__``), so that ``import fibrewrap`` and the
``fibrewrap`` command start without loading numpy, scipy, trimesh or matplotlib.
"""

from __future__ import annotations

import importlib
import sys
import types

from ._version import __version__
from .errors import EnvError, InputError

# public name -> the module that defines it
_LAZY = {
    "Contacts": ".contact",
    "Fibre": ".fibre",
    "Funk": ".fibre",
    "Blankevoort": ".fibre",
    "Polynomial": ".fibre",
    "Spline": ".fibre",
    "apply_transform": ".mesh",
    "contains": ".mesh",
    "kabsch": ".mesh",
    "load_mesh": ".mesh",
    "rigid_transform": ".mesh",
    "winding_number": ".mesh",
    "Scene": ".scene",
    "build_bodies": ".scene",
    "load_bodies": ".scene",
    "load_scene": ".scene",
    "SimulationResult": ".simulate",
    "StepResult": ".simulate",
    "WarmState": ".simulate",
    "simulate": ".simulate",
    "import_opensim": ".interop",
    "read_osim": ".interop",
    "sweep_joint": ".interop.mujoco",
    "run_scene": ".run",
    "RunSummary": ".run",
    "RunTotals": ".run",
    "sweep": ".sweeps",
    "SweepResult": ".sweeps",
    "load_design": ".sweeps",
    "EquilibriumResult": ".solve",
    "solve_equilibrium": ".solve",
    "Certificate": ".solve.certificate",
    "certify": ".solve.certificate",
    "SphereTree": ".spheretree",
    "TreeQuality": ".spheretree",
    "build_tree": ".spheretree",
    "exact_coverage": ".spheretree",
    "leaf_triangles": ".spheretree",
    "query_overlaps": ".spheretree",
    "read_sph": ".spheretree",
    "refit": ".spheretree",
    "tree_quality": ".spheretree",
    "write_sph": ".spheretree",
}

__all__ = ["__version__", "InputError", "EnvError", *_LAZY]


def __getattr__(name: str):
    """Import a public name (or a sub-module) on first use."""
    module = _LAZY.get(name)
    if module is None:
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":  # a sub-module's own missing dependency
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package module: ``fibrewrap.simulate`` stays the function, not its module.

    Importing the sub-module ``fibrewrap.simulate`` sets the package attribute of that
    name to the module; this keeps it out, so that the attribute is found by
    :func:`__getattr__` (the function), as with an eager ``from .simulate import simulate``.
    """

    def __setattr__(self, name, value):
        if name == "simulate" and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
