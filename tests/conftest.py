"""Shared test setup: CPU only, float64 where a module asks for it."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# XLA's CPU fusion emitters make compile/run time of deep kinematic trees blow
# up (measured with jaxlib 0.10.2: an MJX panda-scene step 786 ms -> 5-10 ms
# with them off; the suite's MJX parity test 130 s -> ~40 s). Must be set
# before JAX initialises its backend.
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def x64():
  """Run a test in float64 (geometry is checked against MuJoCo in double)."""
  with jax.enable_x64(True):
    yield
