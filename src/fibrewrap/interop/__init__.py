"""Models in and out: OpenSim import (.osim, .mot, .sto), MuJoCo joint sweeps, .sto export."""

from .opensim import ImportResult, import_opensim
from .osim import OsimModel, read_osim

__all__ = ["ImportResult", "OsimModel", "import_opensim", "read_osim"]
