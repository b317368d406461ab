"""Force laws: closed forms, derivatives against finite differences, tension-only, bad input."""

import numpy as np
import pytest

from fibrewrap import Blankevoort, Funk, InputError, Polynomial, Spline

# OpenSim's default force-length curve of a Ligament (a SimmSpline), 300 N pcsa_force
OPENSIM_CURVE = (
    (-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, 1.602, 5.0),
    (0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, 2.0),
)
SPLINES = [
    Spline(*OPENSIM_CURVE, force_scale=300.0),
    Spline((0.9, 1.0, 1.3), (-0.1, 0.0, 0.5), force_scale=20.0),  # three points: a parabola
    Spline((1.0, 1.5), (0.0, 2.0), force_scale=10.0),
    # piecewise linear: its kinks (strains 0.03, 0.08, 0.2) away from STRAINS
    Spline((1.0, 1.03, 1.08, 1.2), (0.0, 0.1, 0.5, 1.5), force_scale=50.0, degree=1),
]

MATERIALS = [
    Polynomial(coefficients=(120.0, -100.0, 300.0)),  # a negative term, a positive force
    Polynomial(coefficients=(50.0,), tension_only=True),
    Funk(A=5.0, B=40.0),
    Funk(A=2.0, B=10.0, tension_only=False),
    Blankevoort(stiffness=800.0),
    Blankevoort(stiffness=800.0, transition_strain=0.03, tension_only=False),
    *SPLINES,
]
# strains away from the kinks at 0 and at the Blankevoort transition, where F' jumps
STRAINS = np.array([-0.05, -0.011, 0.004, 0.02, 0.045, 0.09, 0.15])


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_force_is_derivative_of_energy_density(mat):
    h = 1e-6
    fd = (mat.energy_density(STRAINS + h) - mat.energy_density(STRAINS - h)) / (2 * h)
    np.testing.assert_allclose(fd, mat.force(STRAINS), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_stiffness_is_derivative_of_force(mat):
    h = 1e-7
    fd = (mat.force(STRAINS + h) - mat.force(STRAINS - h)) / (2 * h)
    np.testing.assert_allclose(fd, mat.stiffness(STRAINS), rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_energy_is_zero_at_rest_and_scales_with_l0(mat):
    assert mat.force(0.0) == pytest.approx(0.0, abs=1e-12)
    assert mat.energy(0.0, 3.0) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(mat.energy(STRAINS, 2.5), 2.5 * mat.energy_density(STRAINS))


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_evaluate_matches_the_separate_laws(mat):
    # the solver's one-call evaluation (Funk shares one exponential) against the three laws
    e = np.concatenate((STRAINS, [0.0, -1e-9, 1e-9]))
    F, dF, W = mat.evaluate(e)
    np.testing.assert_allclose(F, mat.force(e), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(dF, mat.stiffness(e), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(W, mat.energy_density(e), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("mat", [m for m in MATERIALS if m.tension_only], ids=repr)
def test_tension_only_is_slack_in_compression(mat):
    e = np.array([-0.3, -0.01, -1e-9])
    assert np.all(mat.force(e) == 0) and np.all(mat.stiffness(e) == 0)
    assert np.all(mat.energy(e, 1.0) == 0)


def test_closed_forms():
    e = np.array([0.01, 0.05, 0.1])
    np.testing.assert_allclose(Funk(A=5.0, B=40.0).force(e), 5.0 * (np.exp(40 * e) - 1))
    p = Polynomial(coefficients=(2.0, 3.0), tension_only=True)
    np.testing.assert_allclose(p.force(e), 2 * e + 3 * e**2)
    np.testing.assert_allclose(p.energy(e, 4.0), 4.0 * (e**2 + e**3))
    b = Blankevoort(stiffness=100.0, transition_strain=0.06)
    np.testing.assert_allclose(b.force(e), [100 * 0.01**2 / 0.12, 100 * 0.05**2 / 0.12, 7.0])
    # continuity of force and stiffness at the transition strain
    et = np.array([0.06 - 1e-12, 0.06 + 1e-12])
    assert np.ptp(b.force(et)) < 1e-8 and np.ptp(b.stiffness(et)) < 1e-6
    # the odd extension to compression
    bc = Blankevoort(stiffness=100.0, tension_only=False)
    np.testing.assert_allclose(bc.force(-e), -bc.force(e))


@pytest.mark.parametrize(
    "make",
    [
        lambda: Funk(A=-1.0, B=3.0),
        lambda: Funk(A=1.0, B=0.0),
        lambda: Funk(A=float("nan"), B=1.0),
        lambda: Blankevoort(stiffness=-5.0),
        lambda: Blankevoort(stiffness=5.0, transition_strain=0.0),
        lambda: Polynomial(coefficients=()),
        lambda: Polynomial(coefficients=(0.0, 0.0)),
        lambda: Polynomial(coefficients=("a",)),
        lambda: Polynomial(coefficients=(120.0, 900.0, -300.0)),  # pushes beyond e = 3.1
        lambda: Polynomial(coefficients=(1.0, 100.0)),  # pulls when compressed below -0.01
        lambda: Polynomial(coefficients=(0.0, 5.0)),  # e^2 pulls at every compression
        lambda: Spline((1.0, 2.0), (0.0, 1.0, 2.0), force_scale=1.0),
        lambda: Spline((1.0, 1.0 + 1e-8), (0.0, 1.0), force_scale=1.0),
        lambda: Spline((2.0, 1.0), (1.0, 0.0), force_scale=1.0),
        lambda: Spline((1.0,), (0.0,), force_scale=1.0),
        lambda: Spline((0.5, 2.0), (0.1, 1.0), force_scale=1.0),  # f(1) = 0.4
        lambda: Spline((1.0, 2.0, 3.0), (0.0, 1.0, -3.0), force_scale=1.0),  # f < 0 at 3
        lambda: Spline((1.0, 2.0), (0.0, -1.0), force_scale=1.0),
        lambda: Spline((1.0, 2.0), (0.0, 0.0), force_scale=1.0),
        lambda: Spline((1.0, 2.0), (0.0, 1.0), force_scale=0.0),
        lambda: Spline((1.0, 2.0), (0.0, 1.0), force_scale=1.0, degree=2),
        lambda: Spline((1.0, 2.0), (0.0, float("inf")), force_scale=1.0),
    ],
)
def test_invalid_parameters_raise(make):
    with pytest.raises(InputError):
        make()


def test_a_polynomial_that_pulls_in_compression_is_refused_unless_tension_only():
    # F = e + 100 e^2 pulls (F > 0) below e = -0.01: its energy falls as a spring collapses,
    # and a slack fibre of it drove a spring to zero length, where the solver divided by it
    with pytest.raises(InputError, match=r"Polynomial.coefficients.*strain from -1 to 0"):
        Polynomial((1.0, 100.0))
    law = Polynomial((1.0, 100.0), tension_only=True)  # no force in compression: fine
    assert law.force(np.array([-0.5]))[0] == 0.0
    with pytest.raises(InputError, match=r"strain > 0"):
        Polynomial((1.0, -1.0), tension_only=True)  # F = e - e^2 pushes beyond e = 1


@pytest.mark.parametrize("tension_only", [True, False])
def test_funk_force_and_evaluate_agree_at_any_strain(tension_only):
    # the exponent cap is one: no strain gives inf in one and a capped value in the other
    mat = Funk(A=5.0, B=40.0, tension_only=tension_only)
    e = np.array([-1.0, -1e-3, 0.0, 1e-3, 0.5, 17.4, 17.6, 100.0, 1e6])
    F, dF, W = mat.evaluate(e)
    np.testing.assert_allclose(F, mat.force(e), rtol=1e-14, atol=0)
    np.testing.assert_allclose(dF, mat.stiffness(e), rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(W, mat.energy_density(e), rtol=1e-14, atol=1e-300)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(W))


def _divided_difference(x, y):
    """f[x_0, ..., x_k] of the points."""
    table = list(y)
    for level in range(1, len(x)):
        table = [(table[i + 1] - table[i]) / (x[i + level] - x[i]) for i in range(len(table) - 1)]
    return table[0]


@pytest.mark.parametrize(
    "points", [OPENSIM_CURVE, ((0.9, 1.0, 1.1, 1.25, 1.4, 1.6), (-0.02, 0.0, 0.05, 0.2, 0.5, 1.0))]
)
def test_spline_is_the_simm_spline_of_its_points(points):
    """The cubic through every point, C2 at the knots, its third derivative at each end that
    of the cubic through the four end points, straight lines outside (OpenSim's SimmSpline)."""
    x, y = map(np.array, points)
    s = Spline(x, y, force_scale=1.0)
    np.testing.assert_allclose(s.curve(x), y, atol=1e-15)
    # each cubic piece at its right end against the next one at its left end
    pieces = [np.polynomial.Polynomial(c) for c in s._coef[1:-1]]
    for k, h in enumerate(np.diff(x)[:-1]):
        for order in (0, 1, 2):
            end, start = pieces[k].deriv(order)(h), pieces[k + 1].deriv(order)(0.0)
            assert end == pytest.approx(start, rel=1e-9, abs=1e-9), (k, order)
    for four, piece in ((slice(0, 4), 0), (slice(-4, None), -1)):
        third = 6.0 * _divided_difference(x[four], y[four])
        assert pieces[piece].deriv(3)(0.0) == pytest.approx(third, rel=1e-9, abs=1e-9)
    # outside: the end slopes, and no curvature
    for end, step in ((x[0], -1.0), (x[-1], 2.0)):
        slope = s.curve(end, 1)
        assert s.curve(end + step) == pytest.approx(s.curve(end) + step * slope, rel=1e-12)
        assert s.curve(end + step, 2) == 0.0


def test_spline_energy_is_the_integral_of_its_force():
    from scipy.integrate import quad

    for s in SPLINES:
        breaks = [v - 1.0 for v in s.x if v > 1.0]
        for e in (0.004, 0.05, 0.1, 0.35, 0.61, 1.2, 4.5, 6.0):
            ref, _ = quad(lambda t, s=s: float(s.force(t)), 0.0, e, points=breaks, limit=200)
            assert s.energy(e, 2.0) == pytest.approx(2.0 * ref, rel=1e-9, abs=1e-12)


def test_spline_degree_one_is_the_chords():
    s = Spline((1.0, 1.03, 1.08, 1.2), (0.0, 0.1, 0.5, 1.5), force_scale=50.0, degree=1)
    chords = 50.0 * np.array([0.05, 0.3, 1.0, 1.5 + 0.1 / 0.12])  # the last one continued
    np.testing.assert_allclose(s.force([0.015, 0.055, 0.14, 0.3]), chords, rtol=1e-12)
    assert s.linear_stiffness() == pytest.approx(50.0 * 1.0 / 0.12)


@pytest.mark.parametrize(
    "material",
    [
        Funk(A=1.0, B=10.0),
        Funk(A=5.0, B=200.0, tension_only=False),
        Blankevoort(stiffness=50.0),
        Blankevoort(stiffness=80.0, transition_strain=0.03, tension_only=False),
        Polynomial((3.0, -1.0, 5.0), tension_only=True),
        Polynomial((2.0,)),
    ],
    ids=repr,
)
def test_the_compiled_springs_are_the_numpy_laws(material):
    # fibrewrap.fibre.compiled: geometry, force, stiffness and energy density of every spring
    # in one compiled pass, the same numbers as the numpy path of the ChainSystem (segment
    # vectors, einsum lengths, the law's evaluate), over slack, toe, linear and huge strains
    from fibrewrap.fibre.compiled import law_table, springs_kernel

    rng = np.random.default_rng(1)
    # springs at strains from -0.9 through the toe and linear regions to 100 (Funk's cap)
    strain = np.concatenate((np.linspace(-0.9, 0.2, 300), np.geomspace(0.2, 100.0, 99)))
    u = rng.normal(size=(399, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    l0 = np.full(399, 1.7)
    X = np.concatenate((np.zeros((1, 3)), np.cumsum(u * (l0 * (1 + strain))[:, None], axis=0)))
    a = np.arange(399)
    law = law_table([material], [399])
    assert law is not None
    d, L, e, F, dF, W = springs_kernel(X, a, l0, *law)
    dn = (X[1:] - X[:-1]).take(a, axis=0)
    Ln = np.sqrt(np.einsum("ij,ij->i", dn, dn))
    en = Ln / l0 - 1.0
    np.testing.assert_allclose(en, strain, atol=1e-9)
    for got, want in zip((d, L, e, F, dF, W), (dn, Ln, en, *material.evaluate(en)), strict=True):
        np.testing.assert_array_equal(got, want)
    # a law without a kernel leaves the whole table to numpy
    assert law_table([material, Spline([1.0, 1.1, 1.5], [0.0, 0.2, 2.0], 10.0)], [3, 3]) is None
