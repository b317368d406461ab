"""Force laws of a fibre's springs: force, stiffness and stored energy as functions of strain.

Every material is a small frozen dataclass with three vectorised methods over the strain
``e = (L - l0) / l0`` of a spring of rest length ``l0``:

* ``force(e)``: the spring force F(e) in N (positive in tension),
* ``stiffness(e)``: dF/de in N,
* ``energy(e, l0)``: the stored energy ``l0 * integral_0^e F(s) ds`` in N * length unit
  (the work of F over the elongation ``l0 * e``).

``tension_only`` materials carry no load in compression: F = dF/de = energy = 0 for e < 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation.api import check_bool, check_polynomial, check_positive
from .._validation.limits import MIN_FUNK_B

__all__ = ["Material", "Polynomial", "Funk", "Blankevoort", "Spline"]


_MAX_EXPONENT = 700.0  # Funk: exp(B e) with B e capped here, exp(700) ~ 1e304 (no overflow)


class Material:
    """Base of the force laws: subclasses define ``_f``, ``_df`` and ``_w`` for e >= 0.

    For e < 0 a tension-only material is slack; otherwise the subclass law is used
    as written (``_odd`` subclasses extend it to compression as an odd function).
    """

    tension_only: bool = False
    _odd = False  # extend the e >= 0 law to e < 0 by F(-e) = -F(e)

    def _f(self, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _df(self, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _w(self, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _eval(self, law, e, sign: float) -> np.ndarray:
        """Apply ``law`` with tension-only and odd extension handled; ``sign`` = parity of law."""
        e = np.asarray(e, dtype=float)
        if self.tension_only:
            # slack springs carry nothing: evaluate at max(e, 0), zero where e < 0
            return np.where(e > 0.0, law(np.maximum(e, 0.0)), 0.0)
        if self._odd:
            # odd force law: F(-e) = -F(e), so F' and W are even
            return np.where(e >= 0.0, 1.0, sign) * law(np.abs(e))
        return law(e)

    def force(self, e):
        """Spring force F(e), N; ``e`` any shape of strains (dimensionless)."""
        return self._eval(self._f, e, -1.0)

    def stiffness(self, e):
        """dF/de, N, same shape as ``e``."""
        return self._eval(self._df, e, 1.0)

    def force_stiffness(self, e):
        """``(force(e), stiffness(e))`` in one call, N each (the slack mask is found once)."""
        e = np.asarray(e, dtype=float)
        if self.tension_only:
            pos = e > 0.0
            ep = np.maximum(e, 0.0)
            return np.where(pos, self._f(ep), 0.0), np.where(pos, self._df(ep), 0.0)
        if self._odd:
            ae, neg = np.abs(e), e < 0.0
            return np.where(neg, -1.0, 1.0) * self._f(ae), self._df(ae)
        return self._f(e), self._df(e)

    def evaluate(self, e):
        """``(force(e), stiffness(e), energy_density(e))`` in one call, N each.

        What the solver needs at every trial point; subclasses may share work between the
        three (Funk evaluates one exponential).
        """
        F, dF = self.force_stiffness(e)
        return F, dF, self.energy_density(e)

    def linear_stiffness(self) -> float | None:
        """The slope k (N per unit strain) of a linear law F = k e close to this one at small
        strains, for a stiffening law (see ``solve_equilibrium(presolve=...)``); None for a
        law that needs no such stand-in."""
        return None

    def energy_density(self, e):
        """W(e) = integral_0^e F(s) ds, N (energy per unit rest length)."""
        return self._eval(self._w, e, 1.0)

    def energy(self, e, l0):
        """Stored energy ``l0 * W(e)``, N * length unit; ``l0`` broadcasts against ``e``."""
        return np.asarray(l0, dtype=float) * self.energy_density(e)


@dataclass(frozen=True)
class Polynomial(Material):
    """F(e) = sum_j a_j e^j (j = 1, 2, ...), energy l0 * sum_j a_j e^(j+1) / (j+1).

    Parameters
    ----------
    coefficients : sequence of float
        ``(a1, a2, ...)`` in N; at least one, all finite, not all zero. The force must not
        be negative at any strain e > 0, nor, unless ``tension_only``, positive at any
        -1 < e < 0 (a compressed spring that pulls collapses): InputError otherwise.
    tension_only : bool
        No force in compression (default False).
    """

    coefficients: tuple = (1.0,)
    tension_only: bool = False

    def __post_init__(self):
        tension_only = check_bool(self.tension_only, f"{type(self).__name__}.tension_only")
        object.__setattr__(self, "tension_only", tension_only)
        c = check_polynomial(self.coefficients, tension_only, "Polynomial.coefficients")
        object.__setattr__(self, "coefficients", c)

    def _f(self, e):
        # F = sum_j a_j e^j, as a power series with a zero constant term
        return np.polynomial.polynomial.polyval(e, (0.0, *self.coefficients))

    def _w(self, e):
        # W = sum_j a_j e^(j+1) / (j+1)
        c = [a / (j + 2) for j, a in enumerate(self.coefficients)]
        return np.polynomial.polynomial.polyval(e, (0.0, 0.0, *c))

    def _df(self, e):
        # F' = sum_j j a_j e^(j-1)
        c = [(j + 1) * a for j, a in enumerate(self.coefficients)]
        return np.polynomial.polynomial.polyval(e, c)


@dataclass(frozen=True)
class Funk(Material):
    """Exponential law of Funk et al. (2000): F(e) = A (exp(B e) - 1).

    Parameters
    ----------
    A : float
        Force scale, N, > 0.
    B : float
        Exponent, dimensionless, > 0.
    tension_only : bool
        No force in compression (default True).
    """

    A: float = 1.0
    B: float = 1.0
    tension_only: bool = True

    def __post_init__(self):
        object.__setattr__(self, "A", check_positive(self.A, "Funk.A"))
        object.__setattr__(self, "B", check_positive(self.B, "Funk.B", MIN_FUNK_B))
        object.__setattr__(
            self,
            "tension_only",
            check_bool(self.tension_only, f"{type(self).__name__}.tension_only"),
        )

    # the exponent B e is capped (exp(700) ~ 1e304): a huge strain (a trial step of a
    # generic optimiser) has a finite, astronomically large force and energy, the same in
    # force, stiffness, energy_density and evaluate
    def _t(self, e):
        return np.minimum(self.B * np.asarray(e, dtype=float), _MAX_EXPONENT)

    def _f(self, e):
        return self.A * np.expm1(self._t(e))

    def _df(self, e):
        return self.A * self.B * np.exp(self._t(e))

    def _w(self, e):
        # integral of A (exp(B s) - 1) ds from 0 to e: A (exp(B e) - 1 - B e) / B
        t = self._t(e)
        return self.A * (np.expm1(t) - t) / self.B

    def linear_stiffness(self) -> float:
        """A B, the slope of the law at zero strain, N."""
        return self.A * self.B

    def evaluate(self, e):
        """Force, stiffness and energy density from one exponential, N each.

        The exponent is capped at ``_MAX_EXPONENT`` = 700 (exp(700) ~ 1e304), as in
        :meth:`force`: a strain that large has a finite, astronomically large energy.
        """
        e = np.asarray(e, dtype=float)
        t = self.B * e
        if self.tension_only:
            # at max(e, 0) the force and energy vanish by themselves for e <= 0
            np.maximum(t, 0.0, out=t)
        np.minimum(t, _MAX_EXPONENT, out=t)
        em1 = np.expm1(t)
        F = self.A * em1
        dF = em1 + 1.0
        dF *= self.A * self.B
        if self.tension_only:
            dF *= e > 0.0
        # W = A (exp(B e) - 1 - B e) / B
        W = em1 - t
        W *= self.A / self.B
        return F, dF, W


@dataclass(frozen=True, init=False)
class Blankevoort(Material):
    """Ligament law of Blankevoort et al. (1991): quadratic toe region, then linear.

    F(e) = k e^2 / (2 e_t) for 0 <= e <= e_t and k (e - e_t / 2) for e > e_t.
    Without ``tension_only`` the law is extended to compression as an odd function.

    Parameters
    ----------
    stiffness : float
        k, N per unit strain, > 0.
    transition_strain : float
        e_t, the end of the toe region, > 0 (default 0.06).
    tension_only : bool
        No force in compression (default True).
    """

    stiffness_: float = 1.0
    transition_strain: float = 0.06
    tension_only: bool = True
    _odd = True

    def __init__(self, stiffness: float = 1.0, transition_strain: float = 0.06, tension_only=True):
        object.__setattr__(self, "stiffness_", check_positive(stiffness, "Blankevoort.stiffness"))
        object.__setattr__(
            self,
            "transition_strain",
            check_positive(transition_strain, "Blankevoort.transition_strain", MIN_FUNK_B),
        )
        object.__setattr__(
            self, "tension_only", check_bool(tension_only, "Blankevoort.tension_only")
        )

    def __repr__(self):
        return (
            f"Blankevoort(stiffness={self.stiffness_!r}, "
            f"transition_strain={self.transition_strain!r}, tension_only={self.tension_only!r})"
        )

    @property
    def k(self) -> float:
        """The linear-region stiffness, N per unit strain."""
        return self.stiffness_

    def linear_stiffness(self) -> float:
        """k, the slope of the linear region, N."""
        return self.stiffness_

    def _f(self, e):
        k, et = self.stiffness_, self.transition_strain
        # np.where evaluates both branches: the toe at min(e, e_t), which it only takes there
        # (a huge strain must not overflow the branch it does not use)
        t = np.minimum(e, et)
        return np.where(e <= et, k * t * t / (2 * et), k * (e - et / 2))

    def _df(self, e):
        k, et = self.stiffness_, self.transition_strain
        return np.where(e <= et, k * e / et, k)

    def _w(self, e):
        k, et = self.stiffness_, self.transition_strain
        # toe: k e^3 / (6 e_t); linear: toe energy at e_t plus k ((e - e_t/2)^2 - (e_t/2)^2) / 2
        toe = k * np.minimum(e, et) ** 3 / (6 * et)
        lin = k * et**2 / 6 + 0.5 * k * ((e - et / 2) ** 2 - (et / 2) ** 2)
        return np.where(e <= et, toe, lin)


DEFAULT_SPLINE_DEGREE = 3
"""``Spline.degree`` unless given: 3, OpenSim's ``SimmSpline`` (1: ``PiecewiseLinearFunction``)."""


def simm_spline_slopes(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of OpenSim's ``SimmSpline`` through the points (x_k, y_k).

    The cubic spline of Forsythe, Malcolm and Moler (1977), which OpenSim's ``SimmSpline``
    computes: it interpolates every point, is twice continuously differentiable, and its
    third derivative at each end equals that of the cubic through the four points nearest
    that end.  Three points give the parabola through them, two the straight line.

    Parameters
    ----------
    x : (n,) float
        Strictly increasing abscissae, n >= 2.
    y : (n,) float
        Ordinates.

    Returns
    -------
    b, c, d : (n,) float each
        On [x_k, x_k+1] the spline is y_k + b_k t + c_k t^2 + d_k t^3 with t = x - x_k;
        ``b[-1]`` is the slope at the last point (``c[-1]``, ``d[-1]`` are not used).
    """
    n = len(x)
    h = np.diff(x)
    delta = np.diff(y) / h
    if n == 2:
        return np.full(2, delta[0]), np.zeros(2), np.zeros(2)
    # tridiagonal system for sigma (a third of the second derivative at each point):
    # diagonal `diag`, off-diagonal h, right-hand side `rhs`; its first and last rows set
    # the third derivatives at the ends from the divided differences of four points
    diag = np.empty(n)
    rhs = np.zeros(n)
    diag[0], diag[-1] = -h[0], -h[-1]
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    rhs[1:-1] = np.diff(delta)
    if n > 3:
        first = rhs[2] / (x[3] - x[1]) - rhs[1] / (x[2] - x[0])
        last = rhs[-2] / (x[-1] - x[-3]) - rhs[-3] / (x[-2] - x[-4])
        rhs[0] = first * h[0] ** 2 / (x[3] - x[0])
        rhs[-1] = -last * h[-1] ** 2 / (x[-1] - x[-4])
    sigma = _tridiagonal(diag, h, rhs)
    b = np.empty(n)
    b[:-1] = delta - h * (sigma[1:] + 2.0 * sigma[:-1])
    b[-1] = delta[-1] + h[-1] * (sigma[-2] + 2.0 * sigma[-1])
    d = np.append(np.diff(sigma) / h, 0.0)
    return b, 3.0 * sigma, d


def _tridiagonal(diag: np.ndarray, off: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the symmetric tridiagonal system (diagonal ``diag``, off-diagonal ``off``)."""
    diag, rhs = diag.copy(), rhs.copy()
    for i in range(1, len(diag)):  # forward elimination, no pivoting (as OpenSim)
        t = off[i - 1] / diag[i - 1]
        diag[i] -= t * off[i - 1]
        rhs[i] -= t * rhs[i - 1]
    out = np.empty_like(rhs)
    out[-1] = rhs[-1] / diag[-1]
    for i in range(len(diag) - 2, -1, -1):
        out[i] = (rhs[i] - off[i] * out[i + 1]) / diag[i]
    return out


def _pieces(x: np.ndarray, y: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(anchors (n+1,), coefficients (n+1, 4)) of the curve on the whole line.

    Region 0 is u < x_0 (the straight line with the first slope, as OpenSim extrapolates),
    region k (1 <= k <= n-1) is [x_k-1, x_k), region n is u >= x_n-1 (the straight line
    with the last slope); in region r the curve is sum_j P[r, j] (u - A[r])^j.
    """
    n = len(x)
    if degree == 3:
        b, c, d = simm_spline_slopes(x, y)
    else:  # PiecewiseLinearFunction: the chords, the last one continued
        b = np.append(np.diff(y) / np.diff(x), 0.0)
        b[-1] = b[-2]
        c = d = np.zeros(n)
    anchors = np.concatenate(([x[0]], x))
    coef = np.zeros((n + 1, 4))
    coef[0, :2] = y[0], b[0]
    coef[1:n, 0], coef[1:n, 1], coef[1:n, 2], coef[1:n, 3] = y[:-1], b[:-1], c[:-1], d[:-1]
    coef[n, :2] = y[-1], b[-1]
    return anchors, coef


@dataclass(frozen=True, init=False)
class Spline(Material):
    """OpenSim's ``Ligament`` law: F(e) = force_scale * f(1 + e) for e > 0, else 0.

    ``f`` is the force-length curve of the normalised length x = L / l0 = 1 + e through
    the points (x_k, y_k), exactly as OpenSim evaluates it: with ``degree = 3`` the cubic
    spline of OpenSim's ``SimmSpline`` (:func:`simm_spline_slopes`), with ``degree = 1``
    the straight segments of its ``PiecewiseLinearFunction``.  Outside the points the
    curve goes on as a straight line with the slope at the first or last point (OpenSim's
    extrapolation).  The law is tension-only, as OpenSim's ``Ligament``: no force at or
    below the rest length.  The energy density is the closed-form integral of the
    piecewise cubic, W(e) = force_scale * integral_1^(1+e) f(x) dx (a piecewise quartic).

    Parameters
    ----------
    x : sequence of float
        Normalised lengths x_k (dimensionless), at least 2, strictly increasing by more
        than 1e-7 (OpenSim's ``SimmSpline`` treats closer points as 1e-7 apart).
    y : sequence of float
        Normalised forces f(x_k) (dimensionless), as many as ``x``.  The curve must be 0 at
        x = 1 and >= 0 from there up to the last point (and at least up to x = 2).
    force_scale : float
        N, > 0: OpenSim's ``pcsa_force``.
    degree : {3, 1}
        3: ``SimmSpline`` (default); 1: ``PiecewiseLinearFunction``.
    """

    x: tuple
    y: tuple
    force_scale: float
    degree: int = DEFAULT_SPLINE_DEGREE
    tension_only = True

    def __init__(self, x, y, force_scale: float, degree: int = DEFAULT_SPLINE_DEGREE):
        from .._validation.api import check_spline, check_spline_curve  # noqa: PLC0415

        self._setup(*check_spline(x, y, force_scale, degree, "Spline"))
        check_spline_curve(self, "Spline")

    def _setup(self, xs: tuple, ys: tuple, scale: float, deg: int) -> None:
        """Set the fields (already checked) and the pieces of the curve and its integral."""
        for name, value in (("x", xs), ("y", ys), ("force_scale", scale), ("degree", deg)):
            object.__setattr__(self, name, value)
        anchors, coef = _pieces(np.array(xs), np.array(ys), deg)
        object.__setattr__(self, "_xs", np.array(xs))
        object.__setattr__(self, "_anchors", anchors)
        object.__setattr__(self, "_coef", coef)
        # the integral of the curve from x_0 to each region's anchor, then from 1
        q = [self._integral(r, anchors[r + 1] - anchors[r]) for r in range(len(xs))]
        object.__setattr__(self, "_cumulative", np.concatenate(([0.0], np.cumsum(q))))
        object.__setattr__(self, "_at_one", 0.0)
        object.__setattr__(self, "_at_one", float(self._antiderivative(np.array(1.0))))

    def _integral(self, r, t):
        """Integral of region r's polynomial from its anchor to anchor + t."""
        c = self._coef[r]
        return t * (c[0] + t * (c[1] / 2 + t * (c[2] / 3 + t * c[3] / 4)))

    def _region(self, u):
        """(region index, distance from its anchor) of normalised lengths ``u``."""
        r = np.searchsorted(self._xs, u, side="right")
        return r, u - self._anchors[r]

    def curve(self, u, derivative: int = 0):
        """f(u) (``derivative`` 0), f'(u) (1) or f''(u) (2) of normalised lengths ``u``."""
        u = np.asarray(u, dtype=float)
        r, t = self._region(u)
        c = self._coef[r]
        if derivative == 0:
            return c[..., 0] + t * (c[..., 1] + t * (c[..., 2] + t * c[..., 3]))
        if derivative == 1:
            return c[..., 1] + t * (2 * c[..., 2] + 3 * t * c[..., 3])
        return 2 * c[..., 2] + 6 * t * c[..., 3]

    def _antiderivative(self, u):
        """integral_1^u f(x) dx for normalised lengths ``u`` (any shape)."""
        r, t = self._region(u)
        c = self._coef[r]
        part = t * (c[..., 0] + t * (c[..., 1] / 2 + t * (c[..., 2] / 3 + t * c[..., 3] / 4)))
        return self._cumulative[r] + part - self._at_one

    def extremes(self, lo: float, hi: float) -> np.ndarray:
        """The normalised lengths in [lo, hi] where f can take its least or largest value.

        The ends, the points inside, and where f' = 0 within a cubic piece.
        """
        xs = np.asarray(self.x)
        out = [lo, hi, *xs[(xs > lo) & (xs < hi)]]
        for r in range(1, len(xs)):
            c, a = self._coef[r], self._anchors[r]
            # f' = c1 + 2 c2 t + 3 c3 t^2 on [0, x_r - x_r-1)
            roots = np.roots([3 * c[3], 2 * c[2], c[1]]) if np.any(c[2:]) else []
            for t in np.real(np.asarray(roots)[np.abs(np.imag(roots)) < 1e-12]):
                if 0 <= t <= xs[r] - a and lo <= a + t <= hi:
                    out.append(a + t)
        return np.array(out, dtype=float)

    def linear_stiffness(self) -> float | None:
        """The largest slope of F between the rest length and the last point, N (a stand-in
        for a stiffening curve); None where the curve does not rise there."""
        hi = max(self.x[-1], 1.0)
        cands = [1.0, hi, *self.x]
        for r in range(1, len(self.x)):
            c, a = self._coef[r], self._anchors[r]
            if c[3] != 0:
                cands.append(a - c[2] / (3 * c[3]))  # f'' = 0: where f' is extreme
        u = np.array([v for v in cands if 1.0 <= v <= hi])
        k = float(np.max(self.curve(u, 1))) * self.force_scale if len(u) else 0.0
        return k if k > 0 else None

    def _f(self, e):
        return self.force_scale * self.curve(1.0 + e)

    def _df(self, e):
        return self.force_scale * self.curve(1.0 + e, 1)

    def _w(self, e):
        return self.force_scale * self._antiderivative(1.0 + e)
