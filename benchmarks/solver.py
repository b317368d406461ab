"""Benchmark of the equilibrium solver: fibrewrap's interior-point method vs IPOPT and SLSQP.

Cases
-----
a  1 fibre x 40 spheres over one sphere obstacle, cold start.
b  4 fibres x 40 spheres side by side over a bumpy surface of 39 x 39 = 1521 spheres, cold.
c  8 warm-started quasi-static steps of (b): the surface slides 0.1 along x per step, each
   method starting from its own previous solution (``warm=previous result``: the nodes for
   all methods; fibrewrap also starts its multipliers and candidate contacts from it). The
   sequence runs ``--repeat`` times from the same start; the median pools all its solves.
d  the bed of spheres (``fibrewrap.solve.examples.bed_of_spheres``): 4 fibres whose straight
   lines run through a bumpy bed of 1,069 overlapping spheres, cold.
e  the dome sheet (``dome_sheet``): a fibre whose straight line crosses a dome of spheres
   twice, cold.
f  the sphere sweep (``sphere_sweep``): a sphere of R = 10 crossing a fibre's line in 61
   steps of 0.4, each step warm from the method's own previous solution.

Cold starts are the same for every method: fibrewrap's sweep start, lifted (the comparison
back ends solve from there with the same candidate set).

For each method: median wall time per solve (ms), median iterations, the energy (last
solve), max penetration, KKT residual (N), the certificate (the most pierced segments and the
smallest curvature of any solve: 0 and >= 0 at physical equilibria), and the ratio of its
time and energy to fibrewrap's.
IPOPT uses the exact Hessian. SLSQP is slow: it runs once per case (for c, the first step
only), with ``--slsqp-maxiter`` iterations at most, or not at all with ``--skip-slsqp``.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/solver.py [--json] [--skip-slsqp] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402

from fibrewrap import Fibre, Polynomial, solve_equilibrium  # noqa: E402
from fibrewrap.solve.examples import (  # noqa: E402
    bed_of_spheres,
    bumpy_surface,
    dome_sheet,
    fibres_over_surface,
    sphere_sweep,
)


def four_fibres(n: int = 40):
    """Four Funk fibres side by side over the surface, converging towards their insertions."""
    return fibres_over_surface((-3.3, -1.1, 1.1, 3.3), n_spheres=n)


def case_a():
    fib = Fibre(origin=(-20, 0, 0), insertion=(20, 0, 0), n_spheres=40, radius=1.0,
                material=Polynomial(coefficients=(1e4,)), reference_strain=0.0)  # fmt: skip
    return [fib], (np.zeros((1, 3)), np.array([5.0]))


def _solve(fibres, obstacles, method, x0=None, max_iterations=200, warm=None):
    """One solve; returns the result, its wall time and its CPU time (ms)."""
    t, c = time.perf_counter(), time.process_time()
    res = solve_equilibrium(fibres, obstacles=obstacles, x0=x0, method=method,
                            max_iterations=max_iterations, warm=warm)  # fmt: skip
    return res, (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3


def _nanmin(values) -> float:
    """The smallest finite value, NaN when there is none (a back end that stopped early)."""
    v = np.asarray(values, float)
    return float(v[np.isfinite(v)].min()) if np.isfinite(v).any() else float("nan")


def _row(case, method, times, cpus, results, note=""):
    last = results[-1]
    return {
        "case": case,
        "method": method,
        "solves": len(times),
        "median_ms": float(np.median(times)),
        "median_cpu_ms": float(np.median(cpus)),
        "iterations": float(np.median([r.iterations for r in results])),
        "energy": float(last.energy),
        "max_penetration": float(max(r.max_penetration for r in results)),
        "kkt_residual": float(max(r.kkt_residual for r in results)),
        "converged": all(r.converged for r in results),
        "pierced": int(max(r.pierced for r in results)),
        "min_curvature": _nanmin([r.min_curvature for r in results]),
        "note": note,
    }


def run(methods, repeat: int, slsqp_maxiter: int):
    rows = []
    cold = {"a": case_a(), "b": (four_fibres(), bumpy_surface()), "d": bed_of_spheres(),
            "e": dome_sheet()}  # fmt: skip
    for case, (fibres, obstacles) in cold.items():
        for method in methods:
            n = 1 if method == "slsqp" else repeat
            out = [
                _solve(
                    fibres,
                    obstacles,
                    method,
                    max_iterations=slsqp_maxiter if method == "slsqp" else 500,
                )  # fmt: skip
                for _ in range(n)
            ]
            note = "1 solve" if method == "slsqp" else ""
            rows.append(
                _row(
                    case,
                    method,
                    [o[1] for o in out],
                    [o[2] for o in out],
                    [o[0] for o in out],
                    note,
                )
            )
    # c: quasi-static steps of b, each method warm-started from its own previous solution
    fibres = four_fibres()
    start = solve_equilibrium(fibres, obstacles=bumpy_surface())
    surfaces = [bumpy_surface(shift=0.1 * k) for k in range(1, 9)]
    for method in methods:
        times, cpus, results = [], [], []
        steps = 1 if method == "slsqp" else 8
        # the whole sequence `repeat` times (each pass from the same start), all solves pooled
        for _ in range(1 if method == "slsqp" else repeat):
            x0, prev = start.nodes, start
            for k in range(steps):
                limit = slsqp_maxiter if method == "slsqp" else 500
                res, ms, cpu = _solve(
                    fibres, surfaces[k], method, x0=x0, max_iterations=limit, warm=prev
                )  # fmt: skip
                x0, prev = res.nodes, res
                times.append(ms)
                cpus.append(cpu)
                results.append(res)
        note = "first step only" if method == "slsqp" else f"8 steps x {repeat}"
        rows.append(_row("c", method, times, cpus, results, note))
    # f: the sphere sweep, 61 warm steps (SLSQP: too slow for 61 steps, left out)
    fib, centers, R = sphere_sweep()
    for method in [m for m in methods if m != "slsqp"]:
        times, cpus, results, prev = [], [], [], None
        for c in centers:
            res, ms, cpu = _solve([fib], (c[None], np.array([R])), method, warm=prev,
                                  max_iterations=500)  # fmt: skip
            prev = res
            times.append(ms)
            cpus.append(cpu)
            results.append(res)
        rows.append(_row("f", method, times, cpus, results, "61 steps"))
    # ratios to fibrewrap (ipm) in the same case; for c the energies compare at the same step
    for row in rows:
        ref = next(r for r in rows if r["case"] == row["case"] and r["method"] == "ipm")
        row["time_ratio"] = row["median_ms"] / ref["median_ms"]
        row["energy_ratio"] = row["energy"] / ref["energy"] if row["note"] != "first step only" \
            else float("nan")  # fmt: skip
    if "slsqp" in methods:
        # the energy of c's first step for SLSQP against fibrewrap's first step
        first = solve_equilibrium(fibres, obstacles=bumpy_surface(shift=0.1), warm=start)
        for row in rows:
            if row["case"] == "c" and row["method"] == "slsqp":
                row["energy_ratio"] = row["energy"] / first.energy
    return rows


def machine() -> str:
    return (
        f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    ).replace("  ", " ")


NAMES = {"ipm": "fibrewrap", "ipopt": "IPOPT", "slsqp": "SLSQP"}


def table(rows) -> str:
    head = (
        f"{'case':4} {'method':9} {'ms/solve':>10} {'cpu ms':>10} {'ratio':>7} {'iters':>6} "
        f"{'energy':>14} "
        f"{'E ratio-1':>10} {'max pen':>9} {'KKT (N)':>9} {'conv':>5} {'pierced':>7} "
        f"{'min curv':>9}  note"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:4} {NAMES[r['method']]:9} {r['median_ms']:10.2f} "
            f"{r['median_cpu_ms']:10.2f} {r['time_ratio']:7.1f} "
            f"{r['iterations']:6.0f} {r['energy']:14.8f} {r['energy_ratio'] - 1:10.1e} "
            f"{r['max_penetration']:9.1e} {r['kkt_residual']:9.1e} {str(r['converged']):>5} "
            f"{r['pierced']:7d} {r['min_curvature']:9.2e}  {r['note']}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--skip-slsqp", action="store_true", help="leave SLSQP out (slow)")
    p.add_argument("--skip-ipopt", action="store_true", help="leave IPOPT out")
    p.add_argument(
        "--repeat", type=int, default=5, help="cold solves per case, passes of c (default 5)"
    )
    p.add_argument("--slsqp-maxiter", type=int, default=400, help="SLSQP iteration limit")
    args = p.parse_args(argv)
    methods = ["ipm"]
    if not args.skip_ipopt:
        try:
            import cyipopt  # noqa: F401

            methods.append("ipopt")
        except ImportError:
            print("cyipopt not installed: IPOPT left out", file=sys.stderr)
    if not args.skip_slsqp:
        methods.append("slsqp")
    rows = run(methods, args.repeat, args.slsqp_maxiter)
    if args.json:
        print(json.dumps({"machine": machine(), "rows": rows}, indent=2))
    else:
        print(f"machine: {machine()}")
        print(table(rows))
        print("ms/solve: median wall time; cpu ms: median CPU time of this process (shared)")
        print("ratio: wall time / fibrewrap's, same case; E ratio-1: energy / fibrewrap's - 1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
