"""Session fixtures shared across the test files, and how the suite is spread over processes."""
from __future__ import annotations

import pytest

import gallery_plans


@pytest.fixture(scope="session")
def gallery_builds(tmp_path_factory) -> gallery_plans.Builds:
    """The gallery models' full builds, each made once per session (see ``gallery_plans.Builds``)."""
    return gallery_plans.Builds(tmp_path_factory.mktemp("gallery"))


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``-n auto --dist loadgroup``), every test that uses the
    gallery's builds runs in one worker: a session fixture is made once per worker, and the builds
    (CAD, export, the slicer round trip of every model) are the suite's dearest set-up."""
    for item in items:
        if "gallery_builds" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("gallery"))
