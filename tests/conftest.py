"""Fixtures shared by the test modules."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def demo_trees(tmp_path_factory) -> Path:
    """A tree cache folder for the demo's bodies, filled by the first test that builds them."""
    return tmp_path_factory.mktemp("demo_trees")
