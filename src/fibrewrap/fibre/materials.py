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

from .._validation.api import check_bool, check_coefficients, check_positive
from .._validation.limits import MIN_FUNK_B

__all__ = ["Material", "Polynomial", "Funk", "Blankevoort"]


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
        ``(a1, a2, ...)`` in N; at least one, all finite, not all zero.
    tension_only : bool
        No force in compression (default False).
    """

    coefficients: tuple = (1.0,)
    tension_only: bool = False

    def __post_init__(self):
        c = check_coefficients(self.coefficients, "Polynomial.coefficients")
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(
            self,
            "tension_only",
            check_bool(self.tension_only, f"{type(self).__name__}.tension_only"),
        )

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
