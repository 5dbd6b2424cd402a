"""Shared test setup: CPU only, float64 where a module asks for it."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def x64():
  """Run a test in float64 (geometry is checked against MuJoCo in double)."""
  with jax.enable_x64(True):
    yield
