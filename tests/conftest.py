"""Shared fixtures and hypothesis settings for the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

DATA = Path(__file__).resolve().parents[1] / "data"

# Numba compiles on first call, so the first example of a test can be slow:
# no deadline. The CI profile runs a fixed, derandomised set of examples so a
# run never flakes and its length is predictable.
settings.register_profile(
    "ci",
    deadline=None,
    max_examples=200,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA
