"""Force laws: closed forms, derivatives against finite differences, tension-only, bad input."""

import numpy as np
import pytest

from fibrewrap import Blankevoort, Funk, InputError, Polynomial

MATERIALS = [
    Polynomial(coefficients=(120.0, 900.0, -300.0)),
    Polynomial(coefficients=(50.0,), tension_only=True),
    Funk(A=5.0, B=40.0),
    Funk(A=2.0, B=10.0, tension_only=False),
    Blankevoort(stiffness=800.0),
    Blankevoort(stiffness=800.0, transition_strain=0.03, tension_only=False),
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
    p = Polynomial(coefficients=(2.0, 3.0))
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
    ],
)
def test_invalid_parameters_raise(make):
    with pytest.raises(InputError):
        make()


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
