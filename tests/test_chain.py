"""The sphere-chain energy: gradient and Hessian against finite differences; the Fibre's checks."""

import numpy as np
import pytest

from fibrewrap import Blankevoort, Fibre, Funk, InputError, Polynomial
from fibrewrap.fibre import chain_energy, chain_gradient, chain_hessian

MATERIALS = [
    Polynomial(coefficients=(120.0, 90.0)),  # F < 0 at every compression: no pull
    Polynomial(coefficients=(50.0, 10.0), tension_only=True),
    Funk(A=5.0, B=40.0),
    Funk(A=2.0, B=10.0, tension_only=False),
    Blankevoort(stiffness=800.0),
    Blankevoort(stiffness=800.0, tension_only=False),
]


def _wiggly_chain(n=7, seed=0):
    # a chain whose springs span slack, toe and linear strains
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    nodes = np.c_[t * 10.0, np.zeros(n), np.zeros(n)] + rng.normal(scale=0.35, size=(n, 3))
    l0 = 10.0 / (n - 1) * 0.98
    return nodes, l0


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_gradient_matches_finite_differences(mat):
    nodes, l0 = _wiggly_chain()
    g = chain_gradient(nodes, l0, mat)
    h = 1e-6
    fd = np.zeros_like(nodes)
    for idx in np.ndindex(nodes.shape):
        xp, xm = nodes.copy(), nodes.copy()
        xp[idx] += h
        xm[idx] -= h
        fd[idx] = (chain_energy(xp, l0, mat) - chain_energy(xm, l0, mat)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(g).max())


@pytest.mark.parametrize("mat", MATERIALS, ids=repr)
def test_hessian_matches_finite_differences(mat):
    nodes, l0 = _wiggly_chain(seed=1)
    H = chain_hessian(nodes, l0, mat)
    h = 1e-6
    fd = np.zeros_like(H)
    for k in range(nodes.size):
        xp, xm = nodes.ravel().copy(), nodes.ravel().copy()
        xp[k] += h
        xm[k] -= h
        gp = chain_gradient(xp.reshape(-1, 3), l0, mat).ravel()
        gm = chain_gradient(xm.reshape(-1, 3), l0, mat).ravel()
        fd[:, k] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(H, H.T, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(H, fd, rtol=1e-4, atol=1e-6 * np.abs(H).max())


def test_tension_only_slack_chain_has_no_energy():
    nodes = np.c_[np.linspace(0, 5, 6), np.zeros(6), np.zeros(6)]
    mat = Funk(A=5.0, B=40.0)
    assert chain_energy(nodes, 1.2, mat) == 0.0
    assert np.all(chain_gradient(nodes, 1.2, mat) == 0)
    assert np.all(chain_hessian(nodes, 1.2, mat) == 0)


def test_fibre_rest_length_from_reference_strain_and_absolute():
    f = Fibre(
        origin=(0, 0, -20),
        insertion=(0, 0, 20),
        n_spheres=41,
        material=Funk(5.0, 40.0),
        reference_strain=0.02,
    )
    assert f.rest_length == pytest.approx(40.0 / 1.02)
    assert f.rest_segment_length == pytest.approx(40.0 / 1.02 / 40)
    assert f.radii.shape == (41,) and np.all(f.radii == 1.0)
    g = Fibre(
        origin=(0, 0, 0),
        insertion=(3, 4, 0),
        n_spheres=5,
        radius=np.linspace(1, 2, 5),
        material=Blankevoort(100.0),
        rest_length=4.0,
    )
    assert g.reference_strain == pytest.approx(0.25)
    assert g.rest_segment_length == pytest.approx(1.0)
    np.testing.assert_allclose(g.straight_nodes()[[0, -1]], [[0, 0, 0], [3, 4, 0]])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_spheres": 2},
        {"radius": -1.0},
        {"radius": np.ones(3)},
        {"material": "funk"},
        {"insertion": (0, 0, 0)},
        {"origin": (0, 0)},
        {"rest_length": -2.0},
        {"rest_length": 10.0, "reference_strain": 0.1},
        {"reference_strain": -1.5},
        {"origin_body": "femur"},
    ],
)
def test_fibre_rejects_bad_input(kwargs):
    base = dict(origin=(0, 0, 0), insertion=(0, 0, 10), n_spheres=10, material=Funk(5.0, 40.0))
    base.update(kwargs)
    with pytest.raises(InputError):
        Fibre(**base)
