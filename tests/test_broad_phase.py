"""The broad phase (fibrewrap.contact.broad): the box hierarchy's range query against every
pair tested directly, and the obstacle index that carries it as the bodies move."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fibrewrap.contact import broad
from fibrewrap.contact.broad import build_bvh, near_pairs
from fibrewrap.contact.pairs import ObstacleIndex


def brute_pairs(P, C, R, reach):
    """Every (point, sphere) with |p - c| <= r + reach, tested directly."""
    d = np.linalg.norm(P[:, None] - C[None], axis=2)
    return set(zip(*np.nonzero(d <= R[None] + reach), strict=True))


def as_set(i, k):
    pairs = list(zip(i.tolist(), k.tolist(), strict=True))
    assert len(set(pairs)) == len(pairs), "a pair listed twice"
    return set(pairs)


@pytest.mark.parametrize("m", [0, 1, 7, 8, 9, 100, 3000])
def test_the_query_finds_exactly_the_pairs_within_reach(m):
    # radii over two decades (a bone's leaves: 0.16 to 20 mm), points inside and around the
    # spheres' box, several reaches; empty leaves (m not a multiple of the leaf size) too
    rng = np.random.default_rng(m)
    C = rng.uniform(-40.0, 40.0, (m, 3))
    R = np.exp(rng.uniform(np.log(0.2), np.log(20.0), m))
    P = rng.uniform(-60.0, 60.0, (200, 3))
    bvh = build_bvh(C, R)
    for reach in (0.0, 0.7, 6.0):
        got = as_set(*near_pairs(bvh, P, reach))
        assert got == brute_pairs(P, C, R, reach)
    if m >= 100:  # the test is not vacuous: some pairs, not all
        assert 0 < len(brute_pairs(P, C, R, 0.7)) < len(P) * m


def test_a_point_inside_more_spheres_than_the_first_output_holds():
    # the walk counts past the end of its first arrays and is run again at the right size
    rng = np.random.default_rng(1)
    n = 2 * broad.PAIRS_PER_POINT + 5
    C = rng.normal(scale=0.1, size=(n, 3))
    R = np.full(n, 1.0)
    P = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    i, k = near_pairs(build_bvh(C, R), P, 0.0)
    assert as_set(i, k) == {(0, j) for j in range(n)}


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    m=st.integers(1, 70),
    n=st.integers(1, 30),
    spread=st.floats(0.0, 30.0),
    reach=st.floats(0.0, 5.0),
)
def test_the_query_against_brute_force_fuzzed(seed, m, n, spread, reach):
    # clustered and coincident centres (spread 0), tiny and equal radii
    rng = np.random.default_rng(seed)
    C = rng.normal(scale=spread, size=(m, 3)) + rng.integers(0, 2, (m, 1)) * 3.0
    R = rng.choice([1e-3, 0.5, 1.0, rng.uniform(0.01, 8.0)], size=m)
    P = rng.normal(scale=spread + 1.0, size=(n, 3))
    assert as_set(*near_pairs(build_bvh(C, R), P, reach)) == brute_pairs(P, C, R, reach)


def test_the_index_finds_every_pair_after_the_obstacles_moved():
    # ObstacleIndex.near searches the centres of the build grown by the drift: every pair
    # within R + reach of the current centres is found, none beyond twice the drift more
    rng = np.random.default_rng(2)
    C = rng.uniform(-20.0, 20.0, (800, 3))
    R = rng.uniform(0.2, 3.0, 800)
    index = ObstacleIndex(C, R, np.full(3, -10.0), np.full(3, 10.0), reach=2.0, drift_limit=1.0)
    assert 0 < len(index.index) < 800  # the box filter left some out
    moved = C + rng.uniform(-0.5, 0.5, C.shape)
    assert index.update(moved, R)
    P = rng.uniform(-10.0, 10.0, (150, 3))
    i, k = index.near(P, 2.0)
    got = as_set(i, k)
    assert brute_pairs(P, moved, R, 2.0) <= got
    assert got <= brute_pairs(P, moved, R, 2.0 + 2.0 * index.drift)
    assert index.drift <= 0.5 * np.sqrt(3.0)
