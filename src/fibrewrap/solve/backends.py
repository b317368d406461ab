"""Comparison back ends: scipy's SLSQP and IPOPT (cyipopt, exact Hessian) on the same formulation.

Both minimise the chain energy over the free node coordinates subject to the candidate contact
constraints g_j(x) >= 0 with analytic gradients, a sparse Jacobian and (IPOPT) the exact
Hessian of the Lagrangian, built from the same 3x3 blocks as the interior-point method. They
have no in-loop contact refresh: after a solve, if the solution penetrates a pair that was not
listed, the pairs within the margin of the new solution are added and the problem is solved
again from there (each re-solve is a "cycle"). They start from the same lifted nodes and the
same candidate set (margin) as the interior-point method.
"""

from __future__ import annotations

import numpy as np

from ..contact.rows import ContactRows
from ..errors import InputError
from .assembly import newton_scatter
from .linalg import SPARSE
from .result import EquilibriumResult, make_result
from .second_order import second_order
from .system import ChainSystem

__all__ = ["solve_generic"]

_MAX_CYCLES = 10


class _Formulation:
    """Energy, constraints and their derivatives over the flat free coordinates x (3 n_free,).

    The constraints are all rows of the candidate set, node rows and segment rows, with the
    Jacobian of :class:`ContactRows` and the Hessian of the Lagrangian assembled like the
    interior-point method's Newton matrix (sigma = 0) and handed over in its band (or dense)
    storage as a fixed lower-triangle pattern.
    """

    def __init__(self, S: ChainSystem, X: np.ndarray, cs):
        self.S, self.X, self.cs = S, X.copy(), cs
        self.rows = ContactRows(S, cs)
        self.st = newton_scatter(S, cs)
        J = self.rows.J.tocoo()
        self.jac_rows, self.jac_cols = J.row, J.col
        n = 3 * S.n_free
        if self.st.banded:
            u = self.st.u
            # storage ab[u + i - j, j] = a[i, j] for i <= j, column-major: (row j, col i) below
            k, j = np.divmod(np.arange((u + 1) * n), u + 1)[::-1]
            i = k + j - u  # j is the column, k the band row
            keep = i >= 0
            self._sel = np.flatnonzero(keep)
            self.h_rows, self.h_cols = j[keep], i[keep]
        elif self.st.mode == SPARSE:
            # CSC storage of both triangles in the pattern's order: the lower entries (row >=
            # column) in the unknowns' own order
            pat = self.st.pattern
            col = pat.order[np.repeat(np.arange(n), np.diff(pat.indptr))]
            row = pat.order[pat.indices]
            self._sel = np.flatnonzero(row >= col)
            self.h_rows, self.h_cols = row[self._sel], col[self._sel]
        else:
            r, c = np.tril_indices(n)
            self._sel = r * n + c
            self.h_rows, self.h_cols = r, c

    def nodes(self, x) -> np.ndarray:
        return self.S.set_free(self.X, np.asarray(x).reshape(-1, 3))

    def objective(self, x) -> float:
        return self.S.energy(self.nodes(x))

    def gradient(self, x) -> np.ndarray:
        return self.S.energy_gradient(self.nodes(x))[self.S.free].ravel()

    def constraints(self, x) -> np.ndarray:
        return self.rows.gaps(self.nodes(x), normals=False)

    def _jacobian_matrix(self, x):
        return self.rows.jacobian(self.rows.gaps(self.nodes(x))[1])

    def jacobian(self, x) -> np.ndarray:
        # the CSR values, in the order of the pattern's COO (row, col) pairs
        return self._jacobian_matrix(x).data.copy()

    def jacobian_dense(self, x) -> np.ndarray:
        return self._jacobian_matrix(x).toarray()

    def hessianstructure(self):
        return self.h_rows, self.h_cols

    def hessian(self, x, lagrange, obj_factor) -> np.ndarray:
        # IPOPT's Lagrangian is obj_factor * E + sum lagrange_j g_j: our lam = -lagrange
        X = self.nodes(x)
        S, rows = self.S, self.rows
        sp = S.springs(X)
        gap, geo = rows.gaps(X)
        lam = -np.asarray(lagrange)
        m, zero = rows.m, np.zeros(len(gap))
        B = S.newton_stack(sp, geo.normal[:m], geo.dist[:m], lam[:m], zero[:m], obj_factor,
                           geo.curvature)  # fmt: skip
        seg = rows.segment_terms(geo, lam[m:], zero[m:]) if rows.q else None
        M = self.st.assemble(B, np.zeros(S.n_free), segments=seg)
        flat = (M.ab.ravel(order="F") if M.banded else M.data if M.mode == SPARSE
                else M.A.ravel())  # fmt: skip
        return flat[self._sel]


def _ipopt(F: _Formulation, x0, tol, max_iterations):
    try:
        import cyipopt
    except ImportError:  # pragma: no cover - depends on the installation
        raise InputError(
            "method='ipopt' needs cyipopt (pip install 'fibrewrap[ipopt]', with the system "
            "IPOPT: Debian coinor-libipopt-dev pkg-config)"
        ) from None

    count = [0]

    class Problem:
        objective = staticmethod(F.objective)
        gradient = staticmethod(F.gradient)
        constraints = staticmethod(F.constraints)
        jacobian = staticmethod(F.jacobian)
        hessian = staticmethod(F.hessian)

        @staticmethod
        def jacobianstructure():
            return F.jac_rows, F.jac_cols

        @staticmethod
        def hessianstructure():
            return F.hessianstructure()

        @staticmethod
        def intermediate(alg_mod, iter_count, *args):
            count[0] = iter_count
            return True

    m = F.cs.n_rows
    nlp = cyipopt.Problem(
        n=len(x0),
        m=m,
        problem_obj=Problem(),
        cl=np.zeros(m),
        cu=np.full(m, 2e19),
    )
    # IPOPT's tol bounds its own scaled error; a hundredth of ours gives the same energy
    nlp.add_option("tol", float(tol) * 1e-2)
    nlp.add_option("max_iter", int(max_iterations))
    nlp.add_option("print_level", 0)
    nlp.add_option("sb", "yes")
    x, info = nlp.solve(x0)
    lam = np.maximum(-np.asarray(info["mult_g"]), 0.0)
    return x, lam, count[0], info["status"] in (0, 1), info["status_msg"]


def _slsqp(F: _Formulation, x0, tol, max_iterations):
    from scipy.optimize import minimize

    res = minimize(
        F.objective,
        x0,
        jac=F.gradient,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": F.constraints, "jac": F.jacobian_dense}],
        options={"maxiter": int(max_iterations), "ftol": float(tol) * 1e-2},
    )
    lam = getattr(res, "multipliers", None)
    m = F.cs.n_rows
    lam = np.zeros(m) if lam is None else np.maximum(np.asarray(lam)[:m], 0.0)
    return res.x, lam, int(res.nit), bool(res.success), str(res.message)


def solve_generic(
    S: ChainSystem, X, cs, margin, *, method, tol, max_iterations
) -> EquilibriumResult:
    """Solve with ``method`` ("slsqp" or "ipopt") from the feasible nodes X (N, 3).

    ``cs`` are the candidates with gap < ``margin`` near X, the same set the interior-point
    method starts from.
    """
    run = {"ipopt": _ipopt, "slsqp": _slsqp}[method]
    iterations, ok, msg, lam = 0, False, "", np.zeros(cs.n_rows)
    for cycle in range(1, _MAX_CYCLES + 1):  # noqa: B007 - the count is reported
        F = _Formulation(S, X, cs)
        x, lam, nit, ok, msg = run(F, X[S.free].ravel(), tol, max_iterations)
        iterations += nit
        X = F.nodes(x)
        # pairs the solution penetrates that were not constraints: add them and solve again
        missed = S.candidates(X, 0.0)
        if np.all(np.isin(missed.keys, cs.keys)):
            break
        cs = cs.union(S.candidates(X, margin))
    else:
        ok, msg = False, f"penetrations remain after {_MAX_CYCLES} cycles; last: {msg}"
    # the second-order test, reported (a comparison back end's own stopping test decides)
    curvature = second_order(S, X, cs, lam)[0] if ok else float("nan")
    return make_result(
        S,
        X,
        cs,
        lam,
        min_curvature=curvature,
        iterations=iterations,
        cycles=cycle,
        converged=ok,
        status=0 if ok else 2,
        message=str(msg),
        method=method,
        tol=tol,
    )
