"""Time-boxed fuzz of ``solve_equilibrium``, checked from the output alone.

Random scenarios are solved for ``--seconds`` of wall clock, one seed after another from
``--seed``; every solve is checked by physics computed independently of the solver, from the
result's nodes, tensions, energy and contacts and the scenario's own numbers, and written to
``--out`` as one JSON line (appended). The kinds cycle s1 s2 s3 s4 s5 s6 s1 s3 with the seed:

s1  one fibre over one sphere: centred, offset or grazing, 3-60 nodes, tapered or random
    per-node radii, slack to very taut, at a random rotation and position.
s2  a field of 20-200 random bumps, or a cylinder of overlapping spheres in a row, under 1-3
    fibres (sometimes exactly through a row sphere's centre).
s3  2-4 fibres crossing at one point (exactly, 1e-9 apart, or near), with or without a
    sphere beneath.
s4  a slack fibre (compressed 1-30 %) with, mostly, a taut fibre pressed against it, and
    sometimes a sphere.
s5  unit scaling: a scenario of s1-s4 solved as is and scaled by 1e-3 and 1e3 (energy and
    nodes should scale with it).
s6  warm sequences: a sphere moves in 5-10 small steps, each solved warm from the previous
    result; the last step is also solved cold (warm should not end higher).

The laws are Funk, Blankevoort and polynomial, tension-only or not (the polynomials only
valid ones: F <= 0 on -1 < e < 0 unless tension-only). A fibre the package refuses when it is
built (a very taut Funk fibre above the force cap) is recorded as an InputError. On small
cases (<= 30 nodes, <= 5 spheres) half of s1-s4 are also solved by IPOPT and the energies
compared, when ``cyipopt`` imports (skipped, with a note, otherwise).

Checks of a converged result (labels of ``flags``): ends fixed; (a) node-obstacle and (b)
segment-obstacle penetration; (c) fibre-fibre node-node, node-segment and segment-segment
distances, and the capsules of coarse segments (rest length above the sum of their end
radii: the package's pair rows keep them apart); an overlap of two finer capsules without
any axis inside the other capsule is flagged apart, as not in the model (node rows bound it
to 0.27 r: see fibrewrap.contact.capsules); (d)
tensions from own copies of the force laws, contact geometry and complementarity from
``res.contacts``, per-node force balance of springs and contacts; (e) the energy by
quadrature of the laws; and the certificate (no pierced segment, no penetration, curvature
>= 0). A run ends with a summary per kind; ``--summary FILE...`` prints the summary of
earlier JSON-lines files instead of running.

Run:  OPENBLAS_NUM_THREADS=1 python benchmarks/fuzz.py [--seconds 600] [--seed 1000]
      [--out fuzz.jsonl] [--summary FILE...]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import sys
import time
import traceback

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.integrate import quad  # noqa: E402

from fibrewrap import (  # noqa: E402
    Blankevoort,
    Fibre,
    Funk,
    InputError,
    Polynomial,
    solve_equilibrium,
)
from solver import machine  # noqa: E402  (benchmarks/solver.py: one machine line)

try:
    import cyipopt  # noqa: F401

    HAVE_IPOPT = True
except ImportError:
    HAVE_IPOPT = False

DEFAULT_SECONDS, DEFAULT_SEED, DEFAULT_OUT = 600.0, 1000, "fuzz.jsonl"
KINDS = ("s1", "s2", "s3", "s4", "s5", "s6", "s1", "s3")  # by seed % len(KINDS)
SCALES = (1e-3, 1e3)  # s5's unit scalings
GENERATE_TRIES = 100  # draws until a scenario's ends are clear of everything
SMALL_NODES, SMALL_OBSTACLES = 30, 5  # at most, for the IPOPT comparison
IPOPT_SHARE = 0.5  # of the small cases
EXP_CAP = 700.0  # Funk's exponent cap (overflow)
DIFF_STEP = 1e-7  # central differences of the laws
REF_STRAIN = 0.01  # strain of the laws' reference force and stiffness
# tolerances of the checks
PEN_TOL = 1e-6  # penetrations, times the smallest fibre radius
END_TOL = 1e-9  # end displacement, times max(1, largest origin coordinate)
TENSION_TOL = 1e-9  # tension mismatch, times the largest tension (+ 1e-12 N)
IMBALANCE_REL, IMBALANCE_ABS = 1e-5, 1e-9  # net node force: both exceeded
GEOMETRY_TOL = 1e-6  # reported gap (times the smallest radius) and normal
COMPLEMENTARITY_TOL = 1e-5  # force x gap, over force scale x smallest radius
ENERGY_REL, ENERGY_ABS = 1e-6, 1e-12  # energy mismatch: both exceeded
CURVATURE_TOL = 1e-6  # min curvature, times the stiffness scale
COMPARE_TOL = 1e-6  # relative energy differences the summary lists
SEG_SEG = "c_segment_segment_overlap(not_in_model)"
MESSAGE_PREFIX = 60  # characters of a not-converged message (digits as #)


# ------------------------------------------------------------------------------ scenarios
def random_rotation(rng) -> np.ndarray:
    """A uniformly random rotation matrix (from a random unit quaternion)."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def random_law(rng, which=None, tension_only=None) -> list:
    """A law spec: ["funk", A, B, to], ["blank", k, et, to] or ["poly", [a1, a2?], to].

    Polynomials that may compress have a2 <= a1, so that F <= 0 on -1 < e < 0."""
    which = which or rng.choice(["funk", "blank", "poly"])
    share = 0.5 if which == "poly" else 0.8
    to = bool(rng.random() < share) if tension_only is None else tension_only
    if which == "funk":
        return ["funk", float(10 ** rng.uniform(-1, 1)), float(rng.uniform(5, 80)), to]
    if which == "blank":
        return ["blank", float(10 ** rng.uniform(1, 3)), float(rng.uniform(0.02, 0.1)), to]
    if rng.random() < 0.5:
        return ["poly", [float(10 ** rng.uniform(0, 3))], to]
    a1, u = float(10 ** rng.uniform(0, 2)), float(rng.uniform(0, 3))
    return ["poly", [a1, float(10**u) if to else a1 * float(10 ** (u - 3))], to]


def fibre_spec(o, i, n, r, law, strain) -> dict:
    """A fibre spec from origin to insertion, its rest length at the given reference strain."""
    span = float(np.linalg.norm(np.asarray(i) - np.asarray(o)))
    r = [float(v) for v in r] if np.ndim(r) else float(r)
    return {"origin": list(map(float, o)), "insertion": list(map(float, i)), "n": int(n),
            "radius": r, "law": law, "rest_length": span / (1 + strain)}  # fmt: skip


def max_radius(f) -> float:
    """The largest node radius of a fibre spec."""
    return float(np.max(f["radius"]))


def clear_ends(spec, margin_factor=1.0) -> bool:
    """True when every end sphere is clear of every obstacle by ``margin_factor`` radii, and
    ends of different fibres are 3 radii sums apart."""
    C = np.array(spec["centers"], float).reshape(-1, 3)
    R = np.array(spec["radii"], float).reshape(-1)
    ends = []
    for f in spec["fibres"]:
        for p in (np.array(f["origin"]), np.array(f["insertion"])):
            reach = (1 + margin_factor) * max_radius(f)
            if len(R) and np.min(np.linalg.norm(C - p, axis=1) - R - reach) < 0:
                return False
            ends.append((p, max_radius(f)))
    for i in range(len(ends)):
        for j in range(i + 1, len(ends)):
            apart = np.linalg.norm(ends[i][0] - ends[j][0]) >= 3 * (ends[i][1] + ends[j][1])
            if i // 2 != j // 2 and not apart:
                return False
    return True


def s1_one_sphere(rng) -> dict:
    """One fibre over one sphere: centred, offset or grazing, maybe rotated and tapered."""
    r = float(10 ** rng.uniform(-0.7, 0.3))
    R = r * float(10 ** rng.uniform(-0.3, 1.7))
    n = int(rng.integers(3, 61))
    mode = rng.choice(["centre", "offset", "graze"])
    if mode == "centre":
        h = 0.0
    elif mode == "offset":
        h = float(rng.uniform(-1, 1)) * (R + r) * 0.9
    else:
        h = (R + r) * float(rng.uniform(0.95, 1.001))
    half = (R + 2 * r) * float(rng.uniform(1.05, 4)) + float(abs(h))
    half = max(half, np.sqrt(max((R + 2.2 * r) ** 2 - h * h, 0)) + r)
    o, i, c = np.array([-half, h, 0.0]), np.array([half, h, 0.0]), np.zeros(3)
    if rng.random() < 0.6:
        Q = random_rotation(rng)
        c = rng.normal(size=3) * 5
        o, i = Q @ o + c, Q @ i + c
    strain = float(rng.uniform(-0.05, 0.15))
    if rng.random() < 0.25:
        strain = float(rng.uniform(0.15, 0.6))  # very taut
    rr = r * rng.uniform(0.3, 1.0, n) if rng.random() < 0.25 else r  # random per-node radii
    fibres = [fibre_spec(o, i, n, rr, random_law(rng), strain)]
    return {"kind": "s1", "fibres": fibres, "centers": [list(map(float, c))], "radii": [R],
            "solve": {}, "desc": f"mode={mode} r={r:.3g} R={R:.3g} h={h:.3g} n={n}"}  # fmt: skip


def _bumps(rng, r):
    """s2's field of random bumps and 1-3 fibres across it: (centres, radii, fibres)."""
    m = int(rng.integers(20, 200))
    W = float(rng.uniform(10, 40))
    C = np.c_[rng.uniform(-W, W, m), rng.uniform(-W / 3, W / 3, m), rng.uniform(-2, 0, m)]
    R = rng.uniform(1, 5, m)
    top = float(np.max(C[:, 2] + R))
    fibres = []
    for _ in range(int(rng.integers(1, 4))):
        y, z = float(rng.uniform(-W / 3, W / 3)), float(rng.uniform(0, top))
        o = np.array([-W - 6 - 2 * r, y, z])
        i = np.array([W + 6 + 2 * r, y + rng.uniform(-3, 3), z])
        n = int(rng.integers(10, 61))
        law = random_law(rng)
        fibres.append(fibre_spec(o, i, n, r, law, float(rng.uniform(0.0, 0.1))))
    return C, R, fibres


def _cylinder(rng, r):
    """s2's row of overlapping spheres and 1-3 fibres across it: (centres, radii, fibres)."""
    Rc, Lc = float(rng.uniform(2, 8)), float(rng.uniform(20, 60))
    ys = np.arange(-Lc / 2, Lc / 2 + 1e-9, Rc * float(rng.uniform(0.3, 0.8)))
    C = np.c_[np.zeros(len(ys)), ys, np.zeros(len(ys))]
    fibres = []
    for _ in range(int(rng.integers(1, 4))):
        ang = float(rng.uniform(-0.6, 0.6))
        y0 = float(rng.uniform(-Lc / 4, Lc / 4))
        dz = float(rng.uniform(-Rc, Rc * 0.5))
        if rng.random() < 0.3:  # exactly through a row sphere's centre
            y0, dz, ang = float(ys[len(ys) // 2]), 0.0, 0.0
        half = Rc * float(rng.uniform(1.5, 4)) + 2 * r
        d, mid = np.array([np.cos(ang), np.sin(ang), 0.0]), np.array([0, y0, dz])
        n = int(rng.integers(10, 61))
        law = random_law(rng)
        strain = float(rng.uniform(0.0, 0.1))
        fibres.append(fibre_spec(mid - half * d, mid + half * d, n, r, law, strain))
    return C, np.full(len(ys), Rc), fibres


def s2_field(rng) -> dict:
    """Fibres over a field of bumps or a cylinder of spheres."""
    r = float(rng.uniform(0.2, 1.0))
    kind = rng.choice(["bumps", "cylinder"])
    C, R, fibres = (_bumps if kind == "bumps" else _cylinder)(rng, r)
    return {"kind": "s2", "fibres": fibres, "centers": C.tolist(), "radii": R.tolist(),
            "solve": {}, "desc": f"{kind} m={len(R)} nf={len(fibres)}"}  # fmt: skip


def s3_crossing(rng) -> dict:
    """2-4 fibres crossing (exactly, 1e-9 apart or near), maybe over a sphere."""
    r = float(rng.uniform(0.2, 1.0))
    nf = int(rng.integers(2, 5))
    mode = rng.choice(["exact", "tiny", "near"])
    Lh = float(rng.uniform(8, 30))
    fibres = []
    for k in range(nf):
        ang = np.pi * k / nf + float(rng.uniform(-0.1, 0.1)) * (mode != "exact")
        d = np.array([np.cos(ang), np.sin(ang), 0.0])
        if mode == "exact":
            off = np.zeros(3)
        elif mode == "tiny":
            off = np.array([0, 0, 1e-9 * k])
        else:
            off = rng.normal(size=3) * r
        n = int(rng.integers(5, 41))
        law = random_law(rng)
        strain = float(rng.uniform(0.01, 0.12))
        fibres.append(fibre_spec(off - Lh * d, off + Lh * d, n, r, law, strain))
    C, R = [], []
    if rng.random() < 0.5:
        Rs = float(rng.uniform(1, 6))
        C, R = [[0.0, 0.0, -Rs - float(rng.uniform(-1.5, 0.5)) * r]], [Rs]
    return {"kind": "s3", "fibres": fibres, "centers": C, "radii": R, "solve": {},
            "desc": f"{mode} nf={nf} obst={len(R)}"}  # fmt: skip


def s4_slack(rng) -> dict:
    """A slack fibre, mostly with a taut one pressed across it, maybe with a sphere."""
    r = float(rng.uniform(0.2, 1.0))
    Lh = float(rng.uniform(8, 25))
    which = rng.choice(["funk", "blank", "poly"])
    n = int(rng.integers(5, 41))
    law = random_law(rng, which, tension_only=bool(rng.random() < 0.85))
    slack = fibre_spec([-Lh, 0, 0], [Lh, 0, 0], n, r, law, float(rng.uniform(-0.3, -0.01)))
    fibres = [slack]
    ang = float(rng.uniform(0.3, np.pi / 2))
    d = np.array([np.cos(ang), np.sin(ang), 0.0])
    mid = np.array([0, 0, -float(rng.uniform(0.5, 4)) * r])
    if rng.random() < 0.7:
        n, law = int(rng.integers(5, 41)), random_law(rng)
        strain = float(rng.uniform(0.02, 0.1))
        fibres.append(fibre_spec(mid - Lh * d, mid + Lh * d, n, r, law, strain))
    C, R = [], []
    if rng.random() < 0.5:
        Rs = float(rng.uniform(1, 6))
        C, R = [[0.0, 0.0, Rs + float(rng.uniform(-2, 0.5))]], [Rs]
    return {"kind": "s4", "fibres": fibres, "centers": C, "radii": R, "solve": {},
            "desc": f"slack={slack['law']} nf={len(fibres)} obst={len(R)}"}  # fmt: skip


GENERATORS = (s1_one_sphere, s2_field, s3_crossing, s4_slack)


def scaled(spec, s) -> dict:
    """The spec with every length times s (kind gets "_scaled")."""
    out = {"kind": spec["kind"] + "_scaled", "desc": spec.get("desc", "") + f" x{s}",
           "solve": dict(spec["solve"]), "fibres": []}  # fmt: skip
    for f in spec["fibres"]:
        g = dict(f)
        g["origin"] = [s * v for v in f["origin"]]
        g["insertion"] = [s * v for v in f["insertion"]]
        r = f["radius"]
        g["radius"] = [s * v for v in r] if isinstance(r, list) else s * r
        g["rest_length"] = s * f["rest_length"]
        out["fibres"].append(g)
    out["centers"] = [[s * v for v in c] for c in spec["centers"]]
    out["radii"] = [s * v for v in spec["radii"]]
    return out


# ------------------------------------------------------------------------------ own physics
def force_law(law):
    """F(e) of a law spec: the checks' own copy of the package's laws."""
    kind = law[0]
    if kind == "funk":
        _, A, B, to = law

        def F(e):
            return 0.0 if to and e <= 0 else A * np.expm1(min(B * e, EXP_CAP))
    elif kind == "blank":
        _, k, et, to = law

        def F(e):
            if e < 0:
                return 0.0 if to else -F(-e)
            return k * e * e / (2 * et) if e <= et else k * (e - et / 2)
    elif kind == "poly":
        _, coefs, to = law

        def F(e):
            if to and e <= 0:
                return 0.0
            return float(sum(a * e ** (j + 1) for j, a in enumerate(coefs)))
    else:
        raise ValueError(kind)
    return F


def energy_density(F, e) -> float:
    """The integral of F from 0 to e (energy per unit rest length)."""
    return 0.0 if e == 0 else quad(F, 0.0, e, limit=200, epsabs=0, epsrel=1e-12)[0]


def material(law):
    """The package's material of a law spec."""
    if law[0] == "funk":
        return Funk(A=law[1], B=law[2], tension_only=law[3])
    if law[0] == "blank":
        return Blankevoort(stiffness=law[1], transition_strain=law[2], tension_only=law[3])
    return Polynomial(tuple(law[1]), law[2])


def build(spec):
    """The package's fibres and obstacles ((centres, radii) or None) of a spec."""
    fibres = []
    for f in spec["fibres"]:
        r = f["radius"]
        fibres.append(Fibre(origin=np.array(f["origin"], float),
                            insertion=np.array(f["insertion"], float), n_spheres=int(f["n"]),
                            radius=np.array(r, float) if isinstance(r, list) else float(r),
                            material=material(f["law"]),
                            rest_length=float(f["rest_length"])))  # fmt: skip
    C = np.array(spec["centers"], float).reshape(-1, 3)
    R = np.array(spec["radii"], float).reshape(-1)
    return fibres, ((C, R) if len(R) else None)


# ------------------------------------------------------------------------------ geometry
def point_segment(p, a, b):
    """Distances from points p (m, 3) to the segment [a, b], and the segment parameters."""
    d = b - a
    dd = float(d @ d)
    s = np.zeros(len(p)) if dd == 0 else np.clip((p - a) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * d), axis=1), s


def segment_segment(p1, q1, p2, q2) -> float:
    """Closest distance between the segments [p1, q1] and [p2, q2] (Ericson), polished by
    alternate projections against round-off when nearly parallel."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    eps = 1e-300
    if a <= eps and e <= eps:
        return float(np.linalg.norm(r))
    if a <= eps:
        s, t = 0.0, np.clip(f / e, 0, 1)
    else:
        c = d1 @ r
        if e <= eps:
            t, s = 0.0, np.clip(-c / a, 0, 1)
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0:
                t, s = 0.0, np.clip(-c / a, 0, 1)
            elif t > 1:
                t, s = 1.0, np.clip((b - c) / a, 0, 1)
    for _ in range(3):
        t = np.clip((p1 + s * d1 - p2) @ d2 / e, 0, 1) if e > eps else 0.0
        s = np.clip((p2 + t * d2 - p1) @ d1 / a, 0, 1) if a > eps else 0.0
    return float(np.linalg.norm((p1 + s * d1) - (p2 + t * d2)))


def segment_segment_min(P1, P2):
    """(distance, i, j): the closest segments of the chains P1 (n, 3) and P2 (m, 3), pairs
    taken by their bounding spheres' distance until no closer pair can remain."""
    best = (np.inf, -1, -1)
    m1, h1 = 0.5 * (P1[1:] + P1[:-1]), 0.5 * np.linalg.norm(np.diff(P1, axis=0), axis=1)
    m2, h2 = 0.5 * (P2[1:] + P2[:-1]), 0.5 * np.linalg.norm(np.diff(P2, axis=0), axis=1)
    D = np.linalg.norm(m1[:, None] - m2[None], axis=2) - h1[:, None] - h2[None]
    for idx in np.argsort(D, axis=None):
        i, j = np.unravel_index(idx, D.shape)
        if D[i, j] > best[0]:
            break
        d = segment_segment(P1[i], P1[i + 1], P2[j], P2[j + 1])
        if d < best[0]:
            best = (d, int(i), int(j))
    return best


# ------------------------------------------------------------------------------ checks
def radii(f) -> np.ndarray:
    """The node radii of a fibre spec."""
    return np.broadcast_to(np.asarray(f["radius"], float), (f["n"],)).copy()


def obstacle_metrics(spec, nodes, C, R) -> dict:
    """(a) node-obstacle and (b) segment-obstacle penetration, and where the worst are."""
    pen_node = pen_seg = 0.0
    worst_a = worst_b = None
    for fi, (f, X) in enumerate(zip(spec["fibres"], nodes, strict=True)):
        r = radii(f)
        if not len(R):
            continue
        D = np.linalg.norm(X[:, None] - C[None], axis=2) - (r[:, None] + R[None])
        if -D.min() > pen_node:
            pen_node = float(-D.min())
            worst_a = (fi, *map(int, np.unravel_index(D.argmin(), D.shape)))
        for i in range(len(X) - 1):
            g = point_segment(C, X[i], X[i + 1])[0] - (min(r[i], r[i + 1]) + R)
            if -g.min() > pen_seg:
                pen_seg = float(-g.min())
                worst_b = (fi, i, int(g.argmin()))
    return {"pen_node_obst": pen_node, "pen_seg_obst": pen_seg,
            "worst_a": worst_a, "worst_b": worst_b}  # fmt: skip


def coarse_overlap(Xa, Xb, ra, rb, coarse_a, coarse_b) -> float:
    """The largest capsule overlap of a segment of chain Xa and one of Xb where either is
    coarse (``coarse_a`` (n - 1,), ``coarse_b`` (m - 1,) bool): the pairs the package keeps
    apart by pair rows. Brute force behind the midpoints' bound."""
    m1, h1 = 0.5 * (Xa[1:] + Xa[:-1]), 0.5 * np.linalg.norm(np.diff(Xa, axis=0), axis=1)
    m2, h2 = 0.5 * (Xb[1:] + Xb[:-1]), 0.5 * np.linalg.norm(np.diff(Xb, axis=0), axis=1)
    sa, sb = np.minimum(ra[:-1], ra[1:]), np.minimum(rb[:-1], rb[1:])
    D = np.linalg.norm(m1[:, None] - m2[None], axis=2) - h1[:, None] - h2[None]
    near = (D < sa[:, None] + sb[None]) & (coarse_a[:, None] | coarse_b[None])
    worst = 0.0
    for i, j in zip(*np.nonzero(near), strict=True):
        d = segment_segment(Xa[i], Xa[i + 1], Xb[j], Xb[j + 1])
        worst = max(worst, float(sa[i] + sb[j] - d))
    return worst


def fibre_fibre_metrics(spec, nodes) -> dict:
    """(c) node-node, node-segment and segment-segment overlaps of different fibres, how far
    an axis is inside the other fibre's capsule (max radius - axis distance), and the
    overlaps of the capsules of coarse segments (rest length above the sum of their end
    radii), which the package's pair rows keep apart."""
    pen_nn = pen_ns = pen_ss = axis_cross = pen_coarse = 0.0
    worst_c = None
    for a, b in ((a, b) for a in range(len(nodes)) for b in range(len(nodes)) if a != b):
        ra, rb = radii(spec["fibres"][a]), radii(spec["fibres"][b])
        Xa, Xb = nodes[a], nodes[b]
        if a < b:
            D = np.linalg.norm(Xa[:, None] - Xb[None], axis=2) - (ra[:, None] + rb[None])
            pen_nn = max(pen_nn, float(-D.min()))
            dmin, i, j = segment_segment_min(Xa, Xb)
            overlap = min(ra[i], ra[i + 1]) + min(rb[j], rb[j + 1]) - dmin
            if overlap > pen_ss:
                pen_ss, worst_c = float(overlap), (a, b, i, j, dmin)
            widest = max(ra[i], ra[i + 1], rb[j], rb[j + 1])
            axis_cross = max(axis_cross, float(widest - dmin))
            fa, fb = spec["fibres"][a], spec["fibres"][b]
            ca = fa["rest_length"] / (len(Xa) - 1) > ra[:-1] + ra[1:]
            cb = fb["rest_length"] / (len(Xb) - 1) > rb[:-1] + rb[1:]
            if ca.any() or cb.any():
                pen_coarse = max(pen_coarse, coarse_overlap(Xa, Xb, ra, rb, ca, cb))
        for i in range(len(Xa) - 1):  # nodes of b against segments of a
            dist = point_segment(Xb, Xa[i], Xa[i + 1])[0]
            pen_ns = max(pen_ns, float(-(dist - (min(ra[i], ra[i + 1]) + rb)).min()))
    return {"pen_node_node": pen_nn, "pen_node_seg": pen_ns, "pen_seg_seg": pen_ss,
            "axis_cross": axis_cross, "pen_coarse": pen_coarse, "worst_c": worst_c}  # fmt: skip


def spring_metrics(spec, res, nodes):
    """(d) tensions from the own laws against res.tensions, (e) the energy by quadrature,
    the force and stiffness scales; and each fibre's spring force vectors."""
    springs, tens_err, maxT, E, stiff, Fref, Kref = [], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    h = DIFF_STEP
    for fi, (f, X) in enumerate(zip(spec["fibres"], nodes, strict=True)):
        F = force_law(f["law"])
        l0 = f["rest_length"] / (len(X) - 1)
        d = np.diff(X, axis=0)
        L = np.linalg.norm(d, axis=1)
        e = L / l0 - 1
        T = np.array([F(x) for x in e])
        tens_err = max(tens_err, float(np.abs(T - np.asarray(res.tensions[fi])).max()))
        maxT = max(maxT, float(np.abs(T).max()))
        E += sum(l0 * energy_density(F, x) for x in e)
        springs.append((T / L)[:, None] * d)
        dF = np.array([(F(x + h) - F(x - h)) / (2 * h) for x in e])
        stiff = max(stiff, float(np.max(np.abs(dF)) / l0), float(np.max(np.abs(T) / L)))
        Fref = max(Fref, abs(F(REF_STRAIN)))
        Kref = max(Kref, abs((F(REF_STRAIN + h) - F(REF_STRAIN - h)) / (2 * h)) / l0)
    relerr = abs(E - res.energy) / max(abs(E), 1e-300) if E != 0 else abs(res.energy)
    return {"maxT": maxT, "tension_err": tens_err, "energy_own": float(E),
            "energy_res": float(res.energy), "energy_relerr": float(relerr),
            "stiff_scale": stiff, "force_ref": max(maxT, Fref),
            "stiff_ref": max(stiff, Kref)}, springs  # fmt: skip


def contact_metrics(spec, res, nodes, C, R, rmin, force_ref):
    """(d) res.contacts' gaps and normals against the nodes, complementarity; and the
    contact forces on each fibre's nodes."""
    forces = [np.zeros_like(X) for X in nodes]
    c, comp, geo_err = res.contacts, 0.0, 0.0
    for j in range(len(c)):
        fa, na = int(c.fibre_a[j]), int(c.node_a[j])
        fn = float(c.force[j]) * np.asarray(c.normal[j], float)
        ra = radii(spec["fibres"][fa])
        if c.segment[j]:
            s = float(c.segment_s[j])
            forces[fa][na] += (1 - s) * fn
            forces[fa][na + 1] += s * fn
            pa, ra = (1 - s) * nodes[fa][na] + s * nodes[fa][na + 1], min(ra[na], ra[na + 1])
        else:
            forces[fa][na] += fn
            pa, ra = nodes[fa][na], ra[na]
        t = -1.0 if c.segment_t is None else float(c.segment_t[j])
        if c.kind[j] == 0 and t >= 0:
            # a pair contact: the other fibre's segment from node b, at t
            fb, nb = int(c.fibre_b[j]), int(c.node_b[j])
            forces[fb][nb] -= (1 - t) * fn
            forces[fb][nb + 1] -= t * fn
            rf = radii(spec["fibres"][fb])
            pb, rb = (1 - t) * nodes[fb][nb] + t * nodes[fb][nb + 1], min(rf[nb], rf[nb + 1])
        elif c.kind[j] == 0:
            fb, nb = int(c.fibre_b[j]), int(c.node_b[j])
            forces[fb][nb] -= fn
            pb, rb = nodes[fb][nb], radii(spec["fibres"][fb])[nb]
        else:
            pb, rb = C[int(c.obstacle[j])], R[int(c.obstacle[j])]
        dist = np.linalg.norm(pa - pb)
        gap = dist - ra - rb
        normal_err = float(np.abs((pa - pb) / dist - c.normal[j]).max())
        geo_err = max(geo_err, float(abs(gap - c.gap[j]) / rmin), normal_err)
        comp = max(comp, float(c.force[j]) * max(gap, 0.0))
    return {"n_contacts": int(len(c)), "contact_geo_err": geo_err,
            "complementarity": comp / max(force_ref * rmin, 1e-300)}, forces  # fmt: skip


def balance_metrics(nodes, springs, contacts, force_ref) -> dict:
    """(d) the largest net force on an inner node (springs + contacts), and where."""
    imb, worst_d = 0.0, None
    for fi, X in enumerate(nodes):
        net = np.zeros_like(X)
        net[:-1] += springs[fi]
        net[1:] -= springs[fi]
        v = np.linalg.norm((net + contacts[fi])[1:-1], axis=1)
        if len(v) and v.max() > imb:
            imb, worst_d = float(v.max()), (fi, int(v.argmax()) + 1)
    return {"imbalance_abs": imb, "imbalance_rel": imb / force_ref, "worst_d": worst_d}


def check(spec, res) -> dict:
    """The metrics of a result, from its nodes, tensions, energy and contacts and the spec."""
    C = np.array(spec["centers"], float).reshape(-1, 3)
    R = np.array(spec["radii"], float).reshape(-1)
    rmin = min(float(np.min(f["radius"])) for f in spec["fibres"])
    nodes = [np.asarray(x, float) for x in res.nodes]
    end_err = 0.0
    for f, X in zip(spec["fibres"], nodes, strict=True):
        moved = max(np.abs(X[0] - f["origin"]).max(), np.abs(X[-1] - f["insertion"]).max())
        end_err = max(end_err, moved)
    m = {"eps": PEN_TOL * rmin, "end_err": float(end_err)}
    m.update(obstacle_metrics(spec, nodes, C, R))
    m.update(fibre_fibre_metrics(spec, nodes))
    springs_m, springs = spring_metrics(spec, res, nodes)
    m.update(springs_m)
    contacts_m, contacts = contact_metrics(spec, res, nodes, C, R, rmin, m["force_ref"])
    m.update(contacts_m)
    m.update(balance_metrics(nodes, springs, contacts, m["force_ref"]))
    stiff = m["stiff_scale"]
    m["min_curv_rel"] = float(res.min_curvature) / stiff if stiff > 0 else float(res.min_curvature)
    return m


def flags(m, res, spec) -> list:
    """The failed checks of a converged result's metrics."""
    eps = m["eps"]
    span = max(1.0, np.abs(np.array([f["origin"] for f in spec["fibres"]])).max())
    failed = {
        "ends_moved": m["end_err"] > END_TOL * span,
        "a_node_obstacle_penetration": m["pen_node_obst"] > eps,
        "b_segment_obstacle_penetration": m["pen_seg_obst"] > eps,
        "c_node_node_penetration": m["pen_node_node"] > eps,
        "c_node_segment_penetration": m["pen_node_seg"] > eps,
        "c_axis_inside_other_capsule": m["axis_cross"] > eps,
        "c_coarse_capsule_overlap": m["pen_coarse"] > eps,
        SEG_SEG: m["axis_cross"] <= eps and m["pen_seg_seg"] > eps and m["pen_coarse"] <= eps,
        "d_tension_mismatch": m["tension_err"] > TENSION_TOL * max(m["maxT"], 1e-12) + 1e-12,
        "d_force_imbalance": m["imbalance_rel"] > IMBALANCE_REL
        and m["imbalance_abs"] > IMBALANCE_ABS,
        "d_contact_geometry_mismatch": m["contact_geo_err"] > GEOMETRY_TOL,
        "d_complementarity": m["complementarity"] > COMPLEMENTARITY_TOL,
        "e_energy_mismatch": m["energy_relerr"] > ENERGY_REL
        and abs(m["energy_own"] - m["energy_res"]) > ENERGY_ABS,
        "pierced>0": res.pierced > 0,
        "max_penetration>0": res.max_penetration > 0,
        "negative_curvature": res.min_curvature < -CURVATURE_TOL * m["stiff_ref"],
    }
    return [label for label, bad in failed.items() if bad]


# ------------------------------------------------------------------------------ runner
def to_json(x) -> str:
    """One JSON line of a record (numpy scalars and arrays as Python's, the rest as str)."""

    def convert(o):
        if isinstance(o, np.integer):
            return int(o)
        if isinstance(o, np.floating):
            return float(o)
        if isinstance(o, np.ndarray):
            return o.tolist()
        return str(o)

    return json.dumps(x, default=convert)


class Log:
    """The JSON-lines output (appended, flushed per record) and the run's records."""

    def __init__(self, path):
        self.file = open(path, "a")
        self.records = []

    def write(self, rec):
        """Append one record."""
        self.file.write(to_json(rec) + "\n")
        self.file.flush()
        self.records.append(json.loads(to_json(rec)))


def solve_and_check(log, spec, tag, seed, warm=None, method="ipm", extra=None):
    """Solve a spec, check the result, log the record; (result or None, record)."""
    rec = {"tag": tag, "seed": seed, "kind": spec["kind"], "desc": spec.get("desc", ""),
           "method": method, **(extra or {})}  # fmt: skip
    t = time.time()
    try:  # the package refuses some drawn fibres (force cap) when they are built
        fibres, obstacles = build(spec)
        res = solve_equilibrium(fibres, obstacles=obstacles, method=method, warm=warm,
                                **spec["solve"])  # fmt: skip
    except InputError as e:
        rec.update(status="inputerror", error=str(e), time=time.time() - t)
        log.write(rec)
        return None, rec
    except Exception as e:  # noqa: BLE001
        rec.update(status="exception", error=repr(e), tb=traceback.format_exc(),
                   time=time.time() - t)  # fmt: skip
        log.write(rec)
        return None, rec
    rec["time"] = time.time() - t
    rec.update(status="ok", converged=bool(res.converged), message=res.message,
               energy=float(res.energy), iterations=int(res.iterations),
               pierced=int(res.pierced), max_pen=float(res.max_penetration),
               kkt=float(res.kkt_residual), min_curv=float(res.min_curvature))  # fmt: skip
    try:
        rec["m"] = check(spec, res)
        rec["flags"] = flags(rec["m"], res, spec) if res.converged else []
    except Exception:  # noqa: BLE001
        rec.update(check_error=traceback.format_exc(), flags=["check_error"])
    log.write(rec)
    return res, rec


def generate(fn, rng):
    """A scenario of the generator fn whose ends are clear, or None."""
    for _ in range(GENERATE_TRIES):
        spec = fn(rng)
        if clear_ends(spec):
            return spec
    return None


def is_small(spec) -> bool:
    """Small enough for the IPOPT comparison."""
    nodes = sum(f["n"] for f in spec["fibres"])
    return nodes <= SMALL_NODES and len(spec["radii"]) <= SMALL_OBSTACLES


def relative(a, b) -> float:
    """(a - b) / |b|."""
    return (a - b) / max(abs(b), 1e-300)


def run_basic(log, fn, seed, tag, ipopt):
    """s1-s4: one scenario, and on small ones (half of them) IPOPT for comparison."""
    rng = np.random.default_rng(seed)
    spec = generate(fn, rng)
    if spec is None:
        return
    spec["seed"] = seed
    res, _ = solve_and_check(log, spec, tag, seed)
    if ipopt and res is not None and is_small(spec) and rng.random() < IPOPT_SHARE:
        other, _ = solve_and_check(log, spec, tag + "_ipopt", seed, method="ipopt")
        if other is not None:
            log.write({"tag": tag + "_cmp", "seed": seed, "kind": spec["kind"],
                       "e_ipm": res.energy, "e_ipopt": other.energy, "c_ipm": res.converged,
                       "c_ipopt": other.converged,
                       "ipm_higher_rel": relative(res.energy, other.energy)})  # fmt: skip


def run_scale(log, seed):
    """s5: a scenario of s1-s4 (by seed) as is and scaled by each of SCALES."""
    rng = np.random.default_rng(seed)
    spec = generate(GENERATORS[seed % len(GENERATORS)], rng)
    if spec is None:
        return
    base, _ = solve_and_check(log, spec, "s5_base", seed)
    rmin = float(np.min(spec["fibres"][0]["radius"]))
    for s in SCALES:
        res, _ = solve_and_check(log, scaled(spec, s), "s5_scaled", seed, extra={"scale": s})
        if res is None or base is None:
            continue
        pairs = zip(res.nodes, base.nodes, strict=True)
        diff = max(float(np.abs(a / s - b).max()) for a, b in pairs)
        log.write({"tag": "s5_cmp", "seed": seed, "scale": s, "c_base": base.converged,
                   "c_scaled": res.converged, "e_base": base.energy,
                   "e_scaled_over_s": res.energy / s,
                   "e_rel": relative(res.energy / s, base.energy),
                   "node_diff_rel": diff / rmin})  # fmt: skip


def run_warm(log, seed):
    """s6: a sphere moves in 5-10 steps, each solved warm from the previous converged
    result; the last step also cold, for comparison."""
    rng = np.random.default_rng(seed)
    spec = generate(GENERATORS[seed % len(GENERATORS)], rng)
    if spec is None or not spec["radii"]:
        spec = generate(s1_one_sphere, rng)
    prev, _ = solve_and_check(log, spec, "s6_cold", seed)
    steps = int(rng.integers(5, 11))
    rmin = min(float(np.min(f["radius"])) for f in spec["fibres"])
    v = rng.normal(size=3)
    v *= rmin * float(rng.uniform(0.05, 0.5)) / np.linalg.norm(v)
    C0 = np.array(spec["centers"], float)
    for k in range(1, steps + 1):
        step = dict(spec, centers=(C0 + k * v).tolist(), kind="s6")
        if not clear_ends(step, margin_factor=0.0):
            break
        warm = prev if prev is not None and prev.converged else None
        res, _ = solve_and_check(log, step, "s6_warm", seed, warm=warm, extra={"step": k})
        if k == steps and res is not None:
            cold, _ = solve_and_check(log, step, "s6_coldref", seed, extra={"step": k})
            if cold is not None:
                log.write({"tag": "s6_cmp", "seed": seed, "e_warm": res.energy,
                           "e_cold": cold.energy, "c_warm": res.converged,
                           "c_cold": cold.converged,
                           "warm_higher_rel": relative(res.energy, cold.energy)})  # fmt: skip
        prev = res


def run(seconds, seed0, out) -> tuple[list, int]:
    """Scenarios by seed from seed0 until the time is up: (the run's records, seeds run)."""
    log = Log(out)
    basic = dict(zip(("s1", "s2", "s3", "s4"), GENERATORS, strict=True))
    t0, seed = time.time(), seed0
    while time.time() - t0 < seconds:
        kind = KINDS[seed % len(KINDS)]
        try:
            if kind in basic:
                run_basic(log, basic[kind], seed, kind, HAVE_IPOPT)
            elif kind == "s5":
                run_scale(log, seed)
            else:
                run_warm(log, seed)
        except Exception:  # noqa: BLE001
            log.write({"tag": "harness_error", "seed": seed, "tb": traceback.format_exc()})
        seed += 1
    log.file.close()
    return log.records, seed - seed0


# ------------------------------------------------------------------------------ summary
def message_prefix(message) -> str:
    """A not-converged message's group: its start, numbers as #."""
    return re.sub(r"\d[\d.e+-]*", "#", str(message))[:MESSAGE_PREFIX]


def seeds(recs, most=8) -> str:
    """The first seeds of some records, as " (seeds 1,2,...)", or "" when there are none."""
    found = sorted({r["seed"] for r in recs})
    if not found:
        return ""
    return f" (seeds {','.join(map(str, found[:most]))}{',...' if len(found) > most else ''})"


def kind_lines(kind, method, solves) -> list:
    """The summary lines of one kind and method's solves."""
    by = collections.defaultdict(list)
    for r in solves:
        by[r["status"] if r["status"] != "ok" else ("ok" if r["converged"] else "nc")].append(r)
    lines = [f"{kind:3} {method:6} {len(solves):6} {len(by['ok']):9} {len(by['nc']):9} "
             f"{len(by['exception']):10} {len(by['inputerror']):11}"]  # fmt: skip
    groups = (
        ("exception", "exception", lambda r: r["error"].split("(")[0]),
        ("inputerror", "InputError", lambda r: r["error"].split(":")[0]),
        ("nc", "not converged", lambda r: message_prefix(r["message"])),
    )
    for status, name, key in groups:
        grouped = collections.defaultdict(list)
        for r in by[status]:
            grouped[key(r)].append(r)
        for text, group in sorted(grouped.items(), key=lambda kv: -len(kv[1])):
            lines.append(f"      {name}: {len(group)} x {text}{seeds(group, 4)}")
    failed = collections.defaultdict(list)
    for r in by["ok"]:
        for label in r.get("flags") or []:
            failed[label].append(r)
    checks = [f"{k} {len(v)}{seeds(v, 4)}" for k, v in sorted(failed.items()) if k != SEG_SEG]
    if checks:
        lines.append("      failed checks: " + "; ".join(checks))
    if failed[SEG_SEG]:
        lines.append(f"      fine segments' capsule overlap (not in the model): "
                     f"{len(failed[SEG_SEG])}{seeds(failed[SEG_SEG], 4)}")  # fmt: skip
    return lines


def comparison_lines(recs) -> list:
    """The comparisons: IPOPT, unit scaling and warm against cold."""
    cmps = collections.defaultdict(list)
    names = {"s5_cmp": "s5", "s6_cmp": "s6"}
    for r in recs:
        if r["tag"].endswith("_cmp"):
            cmps[names.get(r["tag"], "ipopt")].append(r)
    ipm_higher = [c for c in cmps["ipopt"] if c["c_ipm"] and c["c_ipopt"]
                  and c["ipm_higher_rel"] > COMPARE_TOL]  # fmt: skip
    scale_off = [c for c in cmps["s5"] if c["c_base"] != c["c_scaled"]
                 or (abs(c["e_rel"]) > COMPARE_TOL and abs(c["e_base"]) > 1e-9)]  # fmt: skip
    warm_off = [c for c in cmps["s6"] if c["c_warm"] != c["c_cold"]
                or c["warm_higher_rel"] > COMPARE_TOL]  # fmt: skip
    ipopt = (f"IPOPT: {len(cmps['ipopt'])} compared, ipm higher (> {COMPARE_TOL:g}, both "
             f"converged) {len(ipm_higher)}{seeds(ipm_higher)}")  # fmt: skip
    if not HAVE_IPOPT and not cmps["ipopt"]:
        ipopt = "IPOPT: skipped (cyipopt does not import)"
    return [ipopt,
            f"unit scaling: {len(cmps['s5'])} compared, convergence differs or energy/s off "
            f"by > {COMPARE_TOL:g}: {len(scale_off)}{seeds(scale_off)}",
            f"warm vs cold: {len(cmps['s6'])} compared, convergence differs or warm higher "
            f"by > {COMPARE_TOL:g}: {len(warm_off)}{seeds(warm_off)}"]  # fmt: skip


def summary(recs) -> str:
    """A compact summary of records: per kind and method, then the comparisons."""
    solves = collections.defaultdict(list)
    for r in recs:
        if r.get("status"):
            solves[(r["tag"].split("_")[0], r["method"])].append(r)
    n_solves = sum(map(len, solves.values()))
    lines = [f"{len(recs)} records, {n_solves} solves",
             "kind method solves converged  not conv exceptions InputErrors"]  # fmt: skip
    for (kind, method), group in sorted(solves.items(), key=lambda kv: (kv[0][1] != "ipm", kv[0])):
        lines += kind_lines(kind, method, group)
    lines += comparison_lines(recs)
    harness = [r for r in recs if r["tag"] == "harness_error"]
    lines.append(f"harness errors: {len(harness)}{seeds(harness)}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run for --seconds from --seed and print the summary, or summarise --summary files."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)  # fmt: skip
    p.add_argument("--seconds", type=float, default=DEFAULT_SECONDS, help="wall clock")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="first seed")
    p.add_argument("--out", default=DEFAULT_OUT, help="JSON lines, appended")
    p.add_argument("--summary", nargs="+", metavar="FILE",
                   help="print the summary of these JSON-lines files, do not run")  # fmt: skip
    args = p.parse_args(argv)
    if args.summary:
        recs = [json.loads(line) for path in args.summary for line in open(path) if line.strip()]
        print(summary(recs))
        return 0
    if not HAVE_IPOPT:
        print("note: cyipopt does not import: the IPOPT comparison is skipped", file=sys.stderr)
    t0 = time.time()
    recs, n_seeds = run(args.seconds, args.seed, args.out)
    print(f"fuzz: seeds {args.seed}-{args.seed + n_seeds - 1} in {time.time() - t0:.0f} s, "
          f"records appended to {args.out}")  # fmt: skip
    print(summary(recs))
    print(f"machine: {machine()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
