"""Scenes: the TOML scene schema and its validation, bodies and motion."""

from .bodies import Body, build_bodies, load_bodies
from .motion import Coordinate, Motion, pose_matrix, read_motion
from .schema import BodySpec, FibreSpec, Scene, SolverSpec, TreeSpec, load_scene

__all__ = [
    "Body",
    "BodySpec",
    "Coordinate",
    "FibreSpec",
    "Motion",
    "Scene",
    "SolverSpec",
    "TreeSpec",
    "build_bodies",
    "load_bodies",
    "load_scene",
    "pose_matrix",
    "read_motion",
]
