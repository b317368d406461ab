"""The sphere-chain fibre: its definition, and its elastic energy, gradient and Hessian.

A fibre is a chain of n nodes (sphere centres) x_0 .. x_{n-1}; x_0 is fixed at the origin,
x_{n-1} at the insertion. Spring i joins x_i and x_{i+1} with rest length l0 and strain
e_i = (L_i - l0) / l0, L_i = |x_{i+1} - x_i|; the energy is sum_i l0 W(e_i).

With d_i = x_{i+1} - x_i and u_i = d_i / L_i, the spring's gradient with respect to x_{i+1}
is F(e_i) u_i (minus that for x_i) and its 3x3 Hessian block is

    K_i = F'(e_i) / l0 * u_i u_i^T + F(e_i) / L_i * (I - u_i u_i^T),

entering the (i, i) and (i+1, i+1) blocks with + and the (i, i+1) blocks with -.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import check_fibre_arguments
from .materials import Material, Polynomial

__all__ = ["Fibre", "spring_terms", "chain_energy", "chain_gradient", "chain_hessian"]


@dataclass(frozen=True, eq=False)
class Fibre:
    """A fibre of ``n_spheres`` spheres between two fixed attachment points.

    Parameters
    ----------
    origin, insertion : (3,) float
        The fixed end nodes, length unit.
    n_spheres : int
        Number of nodes n >= 3 (n - 1 springs, n - 2 free nodes).
    radius : float or (n,) float
        Sphere radius per node, > 0, length unit.
    material : Material
        The springs' force law (``Funk``, ``Blankevoort``, ``Polynomial``).
    reference_strain : float, optional
        Strain of the straight fibre between its ends: the rest length of the whole fibre is
        ``|insertion - origin| / (1 + reference_strain)``. Default 0 when ``rest_length``
        is not given.
    rest_length : float, optional
        The rest length of the whole fibre, > 0 (instead of ``reference_strain``).
    name : str
        A label for reports.
    origin_body, insertion_body : int or None
        The body id each end is attached to (see ``obstacle_body`` of the solver); nodes
        near that end are exempt from contact with that body. None: not attached to a body.
    """

    origin: np.ndarray
    insertion: np.ndarray
    n_spheres: int = 40
    radius: float | np.ndarray = 1.0
    material: Material = None
    reference_strain: float | None = None
    rest_length: float | None = None
    name: str = ""
    origin_body: int | None = None
    insertion_body: int | None = None
    radii: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        label = f"Fibre {self.name!r}" if self.name else "Fibre"
        o, i, r = check_fibre_arguments(
            label, self.origin, self.insertion, self.n_spheres, self.radius, self.material,
            self.reference_strain, self.rest_length, self.origin_body, self.insertion_body,
        )  # fmt: skip
        n = self.n_spheres
        span = float(np.sqrt((i - o) @ (i - o)))
        if self.rest_length is not None:
            total = float(self.rest_length)
            strain = span / total - 1.0
        else:
            strain = 0.0 if self.reference_strain is None else float(self.reference_strain)
            total = span / (1.0 + strain)
        r.setflags(write=False)
        object.__setattr__(self, "origin", o)
        object.__setattr__(self, "insertion", i)
        object.__setattr__(self, "n_spheres", int(n))
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "reference_strain", strain)
        object.__setattr__(self, "rest_length", total)

    @property
    def rest_segment_length(self) -> float:
        """l0 of each of the n - 1 springs, length unit."""
        return self.rest_length / (self.n_spheres - 1)

    def linearised(self) -> Fibre:
        """This fibre with its law replaced by the linear one of ``material.linear_stiffness()``
        (the same tension-only behaviour, geometry and rest length); itself when the law has
        no linear stand-in."""
        k = self.material.linear_stiffness()
        if k is None:
            return self
        return Fibre(origin=self.origin, insertion=self.insertion, n_spheres=self.n_spheres,
                     radius=self.radii, material=Polynomial((k,), self.material.tension_only),
                     rest_length=self.rest_length, name=self.name, origin_body=self.origin_body,
                     insertion_body=self.insertion_body)  # fmt: skip

    def straight_nodes(self) -> np.ndarray:
        """(n, 3) nodes evenly spaced on the straight line from origin to insertion."""
        t = np.linspace(0.0, 1.0, self.n_spheres)[:, None]
        return (1.0 - t) * self.origin + t * self.insertion


def spring_terms(nodes: np.ndarray, l0: float, material: Material):
    """Per-spring geometry and force of a chain.

    Parameters
    ----------
    nodes : (n, 3) float
        Node positions.
    l0 : float or (n-1,) float
        Rest length of each spring.
    material : Material

    Returns
    -------
    d : (n-1, 3) float
        Segment vectors x_{i+1} - x_i.
    L : (n-1,) float
        Lengths.
    e : (n-1,) float
        Strains.
    F : (n-1,) float
        Forces, N.
    dF : (n-1,) float
        Stiffnesses dF/de, N.
    """
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 2 or nodes.shape[1] != 3 or len(nodes) < 2:
        raise ValueError(f"nodes: expected shape (n, 3) with n >= 2, got {nodes.shape}")
    d = np.diff(nodes, axis=0)
    L = np.sqrt(np.einsum("ij,ij->i", d, d))
    e = L / l0 - 1.0
    return d, L, e, material.force(e), material.stiffness(e)


def spring_blocks(d, L, F, dF, l0) -> np.ndarray:
    """(s, 3, 3) Hessian blocks K_i = F'/l0 u u^T + F/L (I - u u^T) of s springs."""
    u = d / L[:, None]
    uu = u[:, :, None] * u[:, None, :]
    eye = np.eye(3)[None]
    return (dF / l0)[:, None, None] * uu + (F / L)[:, None, None] * (eye - uu)


def chain_energy(nodes: np.ndarray, l0: float, material: Material) -> float:
    """Elastic energy sum_i l0 W(e_i) of a chain, N * length unit; ``nodes`` (n, 3)."""
    _, _, e, _, _ = spring_terms(nodes, l0, material)
    return float(np.sum(material.energy(e, l0)))


def chain_gradient(nodes: np.ndarray, l0: float, material: Material) -> np.ndarray:
    """(n, 3) gradient of the chain energy with respect to every node, N."""
    d, L, _, F, _ = spring_terms(nodes, l0, material)
    # spring i pulls x_i towards x_{i+1} with F u_i: gradient +F u_i at x_{i+1}, -F u_i at x_i
    f = (F / L)[:, None] * d
    g = np.zeros_like(np.asarray(nodes, dtype=float))
    g[1:] += f
    g[:-1] -= f
    return g


def chain_hessian(nodes: np.ndarray, l0: float, material: Material) -> np.ndarray:
    """(3n, 3n) dense Hessian of the chain energy, node-major (x0, y0, z0, x1, ...), N / length."""
    d, L, _, F, dF = spring_terms(nodes, l0, material)
    K = spring_blocks(d, L, F, dF, l0)
    n = len(nodes)
    H = np.zeros((n, 3, n, 3))
    i = np.arange(n - 1)
    # scatter each spring block into (i, i), (i+1, i+1) with + and (i, i+1), (i+1, i) with -
    np.add.at(H, (i, slice(None), i), K)
    np.add.at(H, (i + 1, slice(None), i + 1), K)
    np.add.at(H, (i, slice(None), i + 1), -K)
    np.add.at(H, (i + 1, slice(None), i), -K)
    return H.reshape(3 * n, 3 * n)
