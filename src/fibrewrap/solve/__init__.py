"""The constrained equilibrium solver (primal-dual interior point) and comparison back ends.

Modules, in the order a solve runs through them (docs/solver.md has the map):
``equilibrium`` the public front end; ``system`` the problem (fibres, springs, exemptions,
contact search and rows, the lift); ``start`` the cold start; ``ipm`` the interior-point
loop; ``linalg`` the Newton matrix and its factorisation; ``second_order`` the test for a
minimum; ``result`` the result and its certificate; ``certificate`` the independent check;
``backends`` IPOPT and SLSQP on the same formulation.
"""

from .equilibrium import MAX_ESCAPES, METHODS, TOL_MAX, solve_equilibrium
from .result import EquilibriumResult
from .system import ChainSystem

__all__ = ["solve_equilibrium", "EquilibriumResult", "ChainSystem", "METHODS", "TOL_MAX",
           "MAX_ESCAPES"]  # fmt: skip
