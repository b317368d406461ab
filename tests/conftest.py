"""Fixtures shared by the test modules; rendered pictures only in the tests about them.

A run renders its pictures and animation when VTK can render here; in the other tests
that costs seconds a run for nothing they check, so there ``FIBREWRAP_PICTURES=0`` (also
for the runs they start as child processes) and a run draws its figure with matplotlib,
as it does without PyVista. Tests marked ``pictures`` render for real.
"""

from __future__ import annotations

from pathlib import Path

import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "pictures: renders with PyVista (off screen)")


@pytest.fixture(autouse=True)
def _pictures_only_where_wanted(request, monkeypatch):
    from fibrewrap.results.outputs import PICTURES_SWITCH

    if request.node.get_closest_marker("pictures") is None:
        monkeypatch.setenv(PICTURES_SWITCH, "0")
    else:
        monkeypatch.delenv(PICTURES_SWITCH, raising=False)
    yield


@pytest.fixture(scope="session")
def demo_trees(tmp_path_factory) -> Path:
    """A tree cache folder for the demo's bodies, filled by the first test that builds them."""
    return tmp_path_factory.mktemp("demo_trees")
