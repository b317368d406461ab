"""Segment rows: the point-segment distance, its gradient and Hessian against finite differences."""

import numpy as np
import pytest

from fibrewrap.contact.capsules import segment_geometry, segment_hessians, segment_weights


def _distance(z):
    return segment_geometry(z[None, :3], z[None, 3:6], z[None, 6:])[2][0]


@pytest.mark.parametrize("where", ["inside", "near end a", "past end b"])
def test_gradient_and_hessian_match_finite_differences(where):
    rng = np.random.default_rng({"inside": 1, "near end a": 2, "past end b": 3}[where])
    a, b = rng.standard_normal(3), rng.standard_normal(3)
    t = {"inside": 0.4, "near end a": 0.03, "past end b": 1.4}[where]
    y = a + t * (b - a) + 0.7 * np.cross(b - a, rng.standard_normal(3))
    z = np.concatenate((y, a, b))
    s, n, d, u = segment_geometry(y[None], a[None], b[None])
    assert (0.0 < s[0] < 1.0) == (where != "past end b")
    grad = (segment_weights(s)[0][:, None] * n[0][None]).ravel()
    H = segment_hessians(s, n, d, u)[0]
    h = 1e-5
    eye = np.eye(9)
    fd_g = np.array([(_distance(z + h * e) - _distance(z - h * e)) / (2 * h) for e in eye])
    fd_h = np.array(
        [
            [
                (_distance(z + h * ei + h * ej) - _distance(z + h * ei - h * ej)
                 - _distance(z - h * ei + h * ej) + _distance(z - h * ei - h * ej)) / (4 * h * h)
                for ej in eye
            ]
            for ei in eye
        ]
    )  # fmt: skip
    np.testing.assert_allclose(grad, fd_g, atol=1e-8)
    np.testing.assert_allclose(H, fd_h, atol=1e-5 * max(1.0, np.abs(fd_h).max()))
    np.testing.assert_allclose(H, H.T, atol=1e-14)


def test_distance_is_continuous_across_the_end_of_a_segment():
    # the point slides past end b: distance and gradient continuous (C1), Hessian jumps
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    ts = np.linspace(0.98, 1.02, 41)
    Y = np.c_[ts, np.full_like(ts, 0.5), np.zeros_like(ts)]
    s, n, d, _ = segment_geometry(Y, np.tile(a, (41, 1)), np.tile(b, (41, 1)))
    g = segment_weights(s)[:, :, None] * n[:, None, :]
    assert np.max(np.abs(np.diff(d))) < 2e-3
    assert np.max(np.abs(np.diff(g, axis=0))) < 0.05
