"""Shared test setup: CPU only, float64 where a module asks for it."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# XLA's CPU fusion emitters make compile/run time of deep kinematic trees blow
# up (measured with jaxlib 0.10.2: an MJX panda-scene step 786 ms -> 5-10 ms
# with them off; the suite's MJX parity test 130 s -> ~40 s). Must be set
# before JAX initialises its backend.
if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import pathlib  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402

#: The renderer tests' 8-geom scene (boxes, spheres, a capsule, a slab, a floor; three cameras).
RENDER_TEST_SCENE = pathlib.Path(__file__).resolve().parents[1] / "assets" / "scenes" / "render_test.xml"


@pytest.fixture
def x64():
  """Run a test in float64 (geometry is checked against MuJoCo in double)."""
  with jax.enable_x64(True):
    yield


@pytest.fixture(scope="module")
def render_test_scene():
  """``(MjModel, MjData after mj_forward, RenderModel)`` of :data:`RENDER_TEST_SCENE`."""
  import mujoco  # noqa: PLC0415
  from ucag_jax.sim import render  # noqa: PLC0415
  m = mujoco.MjModel.from_xml_path(str(RENDER_TEST_SCENE))
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  return m, d, render.RenderModel.from_mujoco(m)
