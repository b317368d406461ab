"""Sphere trees: tree arrays, builders (octree, hubbard, burst), refit, queries, quality, .sph."""

from .build import METHODS, build_tree
from .geometry import union_distance
from .quality import LevelQuality, TreeQuality, exact_coverage, tree_quality
from .query import query_overlaps
from .sph import read_sph, write_sph
from .tree import SphereTree, parents_enclose, refit
from .triangles import leaf_triangles

__all__ = [
    "METHODS",
    "LevelQuality",
    "SphereTree",
    "TreeQuality",
    "build_tree",
    "exact_coverage",
    "leaf_triangles",
    "parents_enclose",
    "query_overlaps",
    "read_sph",
    "refit",
    "tree_quality",
    "union_distance",
    "write_sph",
]
