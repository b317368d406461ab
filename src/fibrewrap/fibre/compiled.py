"""The springs of all fibres in one compiled pass: geometry, force laws and energy densities.

:meth:`fibrewrap.solve.ChainSystem.springs_energy` runs at every trial point of the line
search; with numpy it is a dozen array operations for the geometry and as many per law. Here
each spring carries its law as a kind and a row of parameters (:func:`law_table`), and one
loop computes its vector, length, strain, force, stiffness and energy density, with the same
formulas, in the same order, as the laws' numpy methods in :mod:`fibrewrap.fibre.materials`
(tested to give the same numbers). A law without a kernel (``Spline``) keeps the numpy path.

Arrays: nodes (N, 3) float; springs (S,): first node ``a`` (the second is ``a + 1``), rest
length ``l0``, law ``kind`` (int) and parameters ``par`` (S, P).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .materials import _MAX_EXPONENT, Blankevoort, Funk, Polynomial

__all__ = ["law_table", "springs_kernel"]

POLYNOMIAL, FUNK, BLANKEVOORT = 0, 1, 2  # the law kinds
# parameters: Polynomial (tension_only, m, a_1 .. a_m); Funk (tension_only, A, B);
# Blankevoort (tension_only, k, e_t)


def law_parameters(material) -> tuple[int, np.ndarray] | None:
    """(kind, parameters) of a law the kernel evaluates, or None."""
    if isinstance(material, Funk):
        return FUNK, np.array([float(material.tension_only), material.A, material.B])
    if isinstance(material, Blankevoort):
        return BLANKEVOORT, np.array(
            [float(material.tension_only), material.stiffness_, material.transition_strain]
        )
    if isinstance(material, Polynomial):
        c = [float(a) for a in material.coefficients]
        return POLYNOMIAL, np.array([float(material.tension_only), float(len(c)), *c])
    return None


def law_table(materials, counts) -> tuple[np.ndarray, np.ndarray] | None:
    """Per spring (kind (S,) int, parameters (S, P) float) for fibres with the laws
    ``materials`` and ``counts`` springs each, or None when a law has no kernel."""
    laws = [law_parameters(m) for m in materials]
    if any(law is None for law in laws):
        return None
    width = max(len(p) for _, p in laws)
    kind = np.repeat([k for k, _ in laws], counts).astype(np.int64)
    par = np.zeros((len(kind), width))
    rows = np.repeat(np.arange(len(laws)), counts)
    for i, (_, p) in enumerate(laws):
        par[rows == i, : len(p)] = p
    return kind, par


def springs_kernel(X, a, l0, kind, par):
    """(d (S, 3), L, e, F, dF, W (S,)): segment vectors, lengths, strains, forces (N),
    stiffnesses (N) and energy densities (N) of the springs from node a to a + 1 of X."""
    n = len(a)
    d, L, e = np.empty((n, 3)), np.empty(n), np.empty(n)
    F, dF, W = np.empty(n), np.empty(n), np.empty(n)
    _springs(np.ascontiguousarray(X, dtype=float), a, l0, kind, par, d, L, e, F, dF, W)
    return d, L, e, F, dF, W


@njit(cache=True)
def _springs(X, a, l0, kind, par, d, L, e, F, dF, W):  # pragma: no cover - compiled
    """The loop of :func:`springs_kernel`, into the given arrays."""
    for j in range(a.shape[0]):
        i = a[j]
        d0, d1, d2 = X[i + 1, 0] - X[i, 0], X[i + 1, 1] - X[i, 1], X[i + 1, 2] - X[i, 2]
        d[j, 0], d[j, 1], d[j, 2] = d0, d1, d2
        # summed as numpy's einsum("ij,ij->i") sums three products: x z first, then y
        L[j] = np.sqrt((d0 * d0 + d2 * d2) + d1 * d1)
        ej = L[j] / l0[j] - 1.0
        e[j] = ej
        F[j], dF[j], W[j] = _law(kind[j], par[j], ej)


@njit(cache=True)
def _law(kind, p, e):  # pragma: no cover - compiled
    """(F, F', W) of one spring at strain e (see :mod:`fibrewrap.fibre.materials`)."""
    tension_only = p[0] != 0.0
    if kind == FUNK:
        A, B = p[1], p[2]
        t = B * e
        if tension_only:
            t = max(t, 0.0)
        t = min(t, _MAX_EXPONENT)
        em1 = np.expm1(t)
        F = A * em1
        dF = (em1 + 1.0) * (A * B)
        if tension_only and not e > 0.0:
            dF = 0.0
        return F, dF, (em1 - t) * (A / B)
    if tension_only and not e > 0.0:
        return 0.0, 0.0, 0.0
    if kind == BLANKEVOORT:
        # Blankevoort is odd: F(-e) = -F(e), F' and W even (tension-only: e > 0 here)
        sign = -1.0 if e < 0.0 else 1.0
        x = abs(e)
        k, et = p[1], p[2]
        if x <= et:
            F = k * x * x / (2 * et)
            dF = k * x / et
            W = k * min(x, et) ** 3.0 / (6 * et)  # pow, as numpy
        else:
            F = k * (x - et / 2)
            dF = k
            W = k * et**2 / 6 + 0.5 * k * ((x - et / 2) ** 2 - (et / 2) ** 2)
        return sign * F, dF, W
    # Polynomial: Horner's scheme, as numpy's polyval, for F, F' and W
    m = int(p[1])
    F = p[2 + m - 1]
    for j in range(m - 2, -1, -1):
        F = p[2 + j] + F * e
    F = F * e  # the zero constant term
    dF = m * p[2 + m - 1]
    for j in range(m - 2, -1, -1):
        dF = (j + 1) * p[2 + j] + dF * e
    W = p[2 + m - 1] / (m + 1)
    for j in range(m - 2, -1, -1):
        W = p[2 + j] / (j + 2) + W * e
    W = W * e * e
    return F, dF, W
