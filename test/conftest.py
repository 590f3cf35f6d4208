"""Shared test fixtures: paths to the repository, its configs and the real frames beside it."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
REALDATA = REPO.parent / "shared" / "realdata"


@pytest.fixture
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real frames not found at {REALDATA} (they live beside the project, never in it)")
    return REALDATA


@pytest.fixture
def artifacts_dir() -> Path:
    """A folder the tests write pictures into, so a person can look at them after a run."""
    path = REPO / "out" / "test-artifacts"
    path.mkdir(parents=True, exist_ok=True)
    return path
