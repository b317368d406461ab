"""Fibres: materials (force laws) and the sphere-chain energy, gradient and Hessian."""

from .chain import Fibre, chain_energy, chain_gradient, chain_hessian, spring_terms
from .materials import Blankevoort, Funk, Material, Polynomial, Spline

__all__ = [
    "Fibre",
    "Material",
    "Polynomial",
    "Funk",
    "Blankevoort",
    "Spline",
    "spring_terms",
    "chain_energy",
    "chain_gradient",
    "chain_hessian",
]
