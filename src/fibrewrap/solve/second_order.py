"""The second-order test at a KKT point: the Lagrangian's curvature on the active tangent space.

A KKT point is a local minimum (not a saddle) when the Hessian of the Lagrangian
H_L = H_E - sum_j lam_j H(g_j) is positive semidefinite on the tangent space
T = {v : J_A v = 0} of the strongly active constraints A (lam_j > 0) (Nocedal & Wright,
Numerical Optimization, 2nd ed., Theorems 12.5 and 12.6). Its smallest eigenvalue there is
found from the penalised matrix K = H_L + rho J_A^T J_A: for rho large, the eigenvalues of K
split into those of Z^T H_L Z (Z a basis of T) and ones of order rho (Debreu's lemma), so the
smallest eigenvalue of K is that of the reduced Hessian, less c / rho + O(1 / rho^2). K has
the band of the Newton matrix: a banded Cholesky factor and shift-invert Lanczos find its
smallest eigenvalue, LAPACK's banded eigensolver (``scipy.linalg.eig_banded``, dsbevx) its
vector where it is negative, without forming Z; a negative value is extrapolated from rho
and 2 rho to remove the penalty's bias (see :func:`second_order`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig_banded, eigh
from scipy.linalg.blas import dsbmv
from scipy.linalg.lapack import dpbtrf, dpbtrs
from scipy.sparse.linalg import ArpackError, LinearOperator, eigsh

from ..contact.rows import ContactRows
from .linalg import SPARSE, sparse_ldu
from .scales import force_scales
from .system import ChainSystem

__all__ = ["second_order", "PENALTY", "CURVATURE_TOL", "SHIFT", "ACTIVE"]

PENALTY = 1e7  # rho of K = H_L + rho J_A^T J_A, in units of H_L's largest diagonal entry
# a smallest eigenvalue below -this * that entry is negative curvature: it is the one
# extrapolated to rho -> infinity wherever K's is negative (the penalty lowers every
# eigenvalue by up to |H|^2 / rho = 1e-7 of the entry; round-off is about 1e-9 of it)
CURVATURE_TOL = 1e-7
SHIFT = 1e-6  # the shift-invert Lanczos about -this * that entry (K + shift I is factored)
ACTIVE = 1e-6  # strongly active: lam_j > this * the row's force scale (solve.scales)
FAR_WEIGHT = 1e-10  # segment rows whose weights are below this times k_ref are left out


def second_order(S: ChainSystem, X, cs, lam, rows: ContactRows | None = None,
                 scatter=None, vector: bool = False):  # fmt: skip
    """Smallest eigenvalue of the Lagrangian's Hessian on the active tangent space.

    Parameters
    ----------
    S : ChainSystem
        With the node order (``S.pos``) that ``rows`` were built for.
    X : (N, 3) float
        A KKT point.
    cs : ContactSet
        The candidate rows, with multipliers ``lam`` (n_rows,), N.
    rows, scatter : ContactRows, BlockScatter, optional
        The rows and matrix scatter of ``cs`` in the order of ``S`` (built here when None).
    vector : bool
        Also return an eigenvector where the curvature is negative (else None), in the band
        order of the free coordinates (3 n_free,).

    Returns
    -------
    value : float
        The smallest eigenvalue, N / length unit.
    scale : float
        max(H_L's largest diagonal entry, ``S.k_ref``) (N / length unit):
        ``value < -CURVATURE_TOL * scale`` is negative curvature.
    v : (3 n_free,) float or None
        Only with ``vector``.

    Notes
    -----
    K's smallest eigenvalue is found by shift-invert Lanczos with the banded Cholesky factor
    of K + SHIFT * scale * I (a few banded solves); where that factorisation fails, or a
    vector is wanted, by the banded eigensolver (``scipy.linalg.eig_banded``). A positive
    value is final (K's eigenvalues lie below the reduced Hessian's); a negative one is
    extrapolated to rho -> infinity from K at rho and 2 rho (Richardson), and that value is
    the one tested against ``-CURVATURE_TOL * scale``.
    """
    if S.n_free == 0:
        return (0.0, 1.0, None) if vector else (0.0, 1.0)
    rows = ContactRows(S, cs) if rows is None else rows
    st = S.newton_scatter(cs) if scatter is None else scatter
    gap, geo = rows.gaps(X)
    sp = S.springs(X)
    # strongly active against the forces at the row's own nodes (fibrewrap.solve.scales)
    active = (lam > ACTIVE * force_scales(S, sp, rows, geo, lam)[1]).astype(float)
    m = rows.m
    zero = np.zeros(S.n_free)

    def assemble(rho):
        sigma = rho * active
        B = S.newton_stack(sp, geo.normal[:m], geo.dist[:m], lam[:m], sigma[:m],
                           curvature=geo.curvature)  # fmt: skip
        # far candidates (weights below FAR_WEIGHT of the nominal stiffness) change nothing
        seg = rows.segment_terms(geo, lam[m:], sigma[m:], FAR_WEIGHT * S.k_ref) if rows.q else None
        return st.assemble(B, zero, segments=seg)

    H = assemble(0.0)
    # the stiffness scale: the largest diagonal entry, at least the nominal spring stiffness
    # (a slack fibre has almost none, and round-off must not read as negative curvature)
    scale = max(float(np.abs(H.diag).max()), S.k_ref)
    value, v = _smallest(assemble(PENALTY * scale), SHIFT * scale, False)
    if value < 0.0:
        # K's eigenvalues lie below the reduced Hessian's by c / rho + O(1 / rho^2) (Debreu):
        # Richardson's extrapolation from rho and 2 rho removes the bias, which could read
        # as negative curvature or hide a weak one (a fibre over the top of a sphere that
        # has just passed its line: -9e-7 of the entry)
        value2, v = _smallest(assemble(2.0 * PENALTY * scale), SHIFT * scale, vector)
        value = 2.0 * value2 - value
    if not vector:
        return value, scale
    return value, scale, (v if value < -CURVATURE_TOL * scale else None)


def _smallest(K, shift: float, vector: bool):
    """(the smallest eigenvalue of the assembled K, its eigenvector (band order) or None).

    Shift-invert Lanczos with the factor of K + shift I where that is positive definite,
    else (or when ``vector`` is asked for) the banded, dense or sparse eigensolver."""
    if K.mode == SPARSE:
        return _sparse_smallest(K, shift, vector)
    if K.banded:
        value = None if vector else _inverse_iteration(K, shift)
        if value is not None:
            return value, None
        w, u = eig_banded(K.ab, lower=False, select="i", select_range=(0, 0))
        return float(w[0]), u[:, 0]
    w, u = eigh(K.A, subset_by_index=[0, 0])  # the dense assembly holds both triangles
    return float(w[0]), u[:, 0]


def _sparse_smallest(K, shift: float, vector: bool):
    """(value, vector or None) of :func:`_smallest` for a sparse K: shift-invert Lanczos
    with the factor of K + shift I where that is positive definite and no vector is
    wanted, else Lanczos for the smallest algebraic eigenvalue and its vector."""
    # in the pattern's order (the same eigenvalues; the vector is mapped back)
    A, back = K.permuted(), K.pattern.position
    lu = None if vector else sparse_ldu(K.permuted(shift))
    if lu is not None:
        op = LinearOperator(A.shape, matvec=lu.solve, dtype=float)
        try:
            w = eigsh(A, k=1, sigma=-shift, which="LM", OPinv=op, return_eigenvectors=False,
                      v0=np.ones(K.n), tol=1e-10)  # fmt: skip
            return float(w[0]), None
        except ArpackError:
            pass
    w, v = eigsh(A, k=1, which="SA", v0=np.ones(K.n), tol=1e-10, maxiter=100 * K.n)
    return float(w[0]), v[back, 0]


def _inverse_iteration(K, shift: float):
    """The smallest eigenvalue of the banded K, or None when K + shift I is not positive
    definite (an eigenvalue below -shift).

    Shift-invert Lanczos (ARPACK through ``scipy.sparse.linalg.eigsh``) about -shift, with
    the banded Cholesky factor of K + shift I as the inverse and BLAS dsbmv as the product.
    """
    ab, n, u = K.ab, K.n, K.u
    fac = ab.copy(order="F")
    fac[u] += shift
    c, info = dpbtrf(fac, lower=0, overwrite_ab=1)
    if info != 0:
        return None
    if n <= 2:
        return float(eig_banded(ab, lower=False, eigvals_only=True)[0])
    op = LinearOperator((n, n), matvec=lambda x: dpbtrs(c, x, lower=0)[0], dtype=float)
    A = LinearOperator((n, n), matvec=lambda x: dsbmv(u, 1.0, ab, x, lower=0), dtype=float)
    try:
        w = eigsh(A, k=1, sigma=-shift, which="LM", OPinv=op, return_eigenvectors=False,
                  v0=np.ones(n), tol=1e-10)  # fmt: skip
    except ArpackError:
        # no convergence (or a breakdown on extreme entries): the banded eigensolver decides
        return float(eig_banded(ab, lower=False, select="i", select_range=(0, 0),
                                eigvals_only=True)[0])  # fmt: skip
    return float(w[0])
