"""translate under hostile input: masked NaN/inf, any magnitude and rank, clear errors, one factorisation.

Issue 17. Today's results at ordinary scale are kept: the new solver is compared
with the old implementation (kept as ``_translate_before`` in
``experiments/bench_geometry.py``) at a stated tolerance.
"""

import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.spatial.transform import Rotation

import ucag_jax
from ucag_jax import anchors as A
from ucag_jax import geometry as G
from ucag_jax import layout
from ucag_jax import translation as TR

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "experiments"))
from bench_geometry import _translate_before  # noqa: E402

H = 8
HAND = np.asarray(layout.command_block_mask(("left_hand", "right_hand")))


def _setup(name, dtype, seed=0):
  """An ordinary-scale input: state mid-range, a look-at camera, the exact anchor Jacobian."""
  geom = A.robot_geometry(name)
  rng = np.random.default_rng(seed)
  lo, hi = np.asarray(geom.q_lo), np.asarray(geom.q_hi)
  mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (np.nan_to_num(lo) + np.nan_to_num(hi)), 0.0)
  state = np.where(geom.command_mask, mid + 0.2 * rng.normal(size=80), 0.0)
  state = np.where(np.isfinite(lo), np.maximum(state, lo), state)
  state = np.where(np.isfinite(hi), np.minimum(state, hi), state)
  with jax.enable_x64(True):
    state = jnp.asarray(state)
    anchors, T_world_base = A.robot_anchors(geom, state)
    T_world_cam = G.look_at(anchors.p0[0] + jnp.array([1.2, -0.6, 0.7]), anchors.p0[0])
    T = np.asarray(G.se3_compose(G.se3_inverse(T_world_base), T_world_cam))
    J = np.asarray(TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom))
  g = 0.01 * rng.normal(size=(H, 30))
  g[:, [7, 17]] = 1.0
  g[:, [8, 18]] = rng.uniform(0, 1, (H, 2))
  cast = lambda a: jnp.asarray(a, dtype)
  return geom, cast(g), cast(np.asarray(state)), cast(T), cast(J)


def _mask(rng, geom, shared):
  """A motion mask as motion_chunk makes them: absent arm and camera pads off, some channels/steps off."""
  m = np.ones((H, 30), bool)
  if not np.asarray(geom.arm_valid)[1]:
    m[:, 10:20] = False
  m[:, [9, 19, 29]] = False
  if shared:
    m[:, 4] = False  # p1's y channel of the left arm, at every step
  else:
    m &= rng.uniform(size=(H, 30)) > 0.15
    m[-2:] = False  # past the episode's end
  return m


# ---- 1. masked entries never reach a valid output ---------------------------------------------------
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("name,shared", [("panda", True), ("panda", False), ("gr1", True), ("gr1", False)])
def test_masked_nan_inf_change_no_valid_output_bit(dtype, name, shared):
  with jax.enable_x64(dtype == jnp.float64):
    geom, g, state, T, J = _setup(name, dtype)
    rng = np.random.default_rng(1)
    m = _mask(rng, geom, shared)
    smask = np.asarray(geom.command_mask)
    # J's rows of a manipulator the robot lacks; columns of slots it lacks, and its hand slots.
    # NaN, inf and -inf planted in turn over every masked place.
    planted = lambda shape: np.array([np.nan, np.inf, -np.inf])[np.arange(np.prod(shape)) % 3].reshape(shape)
    J_bad = np.asarray(J).copy()
    cols = ~smask | HAND
    J_bad[:, :, cols] = planted(J_bad[:, :, cols].shape)
    absent = ~np.asarray(geom.arm_valid)
    J_bad[absent] = planted(J_bad[absent].shape)
    g_bad = np.where(m, np.asarray(g), planted(m.shape))
    state_bad = np.where(smask, np.asarray(state), planted((80,)))
    f = jax.jit(lambda g_, s, J_: TR.translate(g_, (s, smask), T, J_, motion_mask=m, robot=geom))
    clean_J = np.where(np.isfinite(J_bad), J_bad, 0.0)  # the masked places at a finite value
    u_ref, mask = f(jnp.where(m, g, 0.0), jnp.where(smask, state, 0.0), jnp.asarray(clean_J, dtype))
    u_bad, _ = f(jnp.asarray(g_bad, dtype), jnp.asarray(state_bad, dtype), jnp.asarray(J_bad, dtype))
    assert np.isfinite(np.asarray(u_ref)).all()
    np.testing.assert_array_equal(np.asarray(u_bad), np.asarray(u_ref))  # bit for bit
    # ... and no NaN gradient either (the double-where rule).
    grad = jax.grad(lambda g_: f(g_, jnp.asarray(state_bad, dtype), jnp.asarray(J_bad, dtype))[0].sum())(
        jnp.asarray(g_bad, dtype))
    assert np.isfinite(np.asarray(grad)).all()


# ---- 2. conditioning at any scale ---------------------------------------------------------------------
def _structured_J(rng, kind, base_J):
  J = rng.normal(size=(2, 9, 80))
  if kind == "robot":
    J = np.asarray(base_J, np.float64).copy()
  elif kind == "rank1":
    J = rng.normal(size=(2, 9, 1)) * rng.normal(size=(1, 1, 80))
  elif kind == "rank3":
    J = np.einsum("mir,rk->mik", rng.normal(size=(2, 9, 3)), rng.normal(size=(3, 80)))
  elif kind == "duplicate":
    J[:, :, 1::2] = J[:, :, 0::2]
  elif kind == "zero_cols":
    J[:, :, rng.uniform(size=80) < 0.8] = 0.0
  elif kind == "zero":
    J[:] = 0.0
  return J


_PANDA = {}


def _panda_singular():
  if not _PANDA:  # panda at q = 0 is stretched straight up: singular
    geom = A.robot_geometry("panda")
    with jax.enable_x64(True):
      _PANDA["J"] = np.asarray(TR.anchor_jacobian(geom.chain, A.chain_q(geom, jnp.zeros(80)), geom))
  return _PANDA["J"]


_translate_jit = jax.jit(lambda g, s, T, J, msk, motion, lam: ucag_jax.translate(
    g, s, T, J, state_mask=msk, motion_mask=motion, damping_m=lam))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), log_J=st.floats(-30, 30), log_g=st.floats(-30, 30),
       log_s=st.floats(-30, 30), kind=st.sampled_from(["random", "robot", "rank1", "rank3", "duplicate",
                                                      "zero_cols", "zero"]),
       damping=st.sampled_from([TR.DEFAULT_DAMPING_M, 1e-6, 1.0]), f64=st.booleans())
def test_finite_for_finite_inputs_of_any_magnitude_and_rank(seed, log_J, log_g, log_s, kind, damping, f64):
  dtype = jnp.float64 if f64 else jnp.float32
  rng = np.random.default_rng(seed)
  J = _structured_J(rng, kind, _panda_singular()) * 10.0 ** log_J
  g = rng.normal(size=(H, 30)) * 10.0 ** log_g
  state = rng.normal(size=80) * 10.0 ** log_s
  T = np.eye(4)
  T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
  T[:3, 3] = rng.normal(size=3) * 10.0 ** log_s
  msk = rng.uniform(size=80) < 0.6
  motion = rng.uniform(size=(H, 30)) < 0.8
  with jax.enable_x64(f64):
    args = [jnp.asarray(a, dtype) for a in (g, state, T, J)]
    lam = jnp.asarray(damping, dtype)
    u, m = _translate_jit(*args, jnp.asarray(msk), jnp.ones((H, 30), bool), lam)  # one shared row set
    assert np.isfinite(np.asarray(u)).all(), (kind, log_J, log_g, log_s)
    assert np.all(np.asarray(u)[~np.asarray(m)] == 0)
    u2, _ = _translate_jit(*args, jnp.asarray(msk), jnp.asarray(motion), lam)  # rows differ by step
    assert np.isfinite(np.asarray(u2)).all(), (kind, log_J, log_g, log_s, "per-step mask")


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("scale,rank_deficient", [(1e5, False), (1e10, False), (10.0, True), (100.0, True)])
def test_issue_cases_are_finite(dtype, scale, rank_deficient):
  """The reported failures: random J ×1e5, panda J ×1e10, rank-deficient J ×10…×100."""
  with jax.enable_x64(dtype == jnp.float64):
    rng = np.random.default_rng(0)
    if rank_deficient:
      J = np.einsum("mir,rk->mik", rng.normal(size=(2, 9, 2)), rng.normal(size=(2, 80)))
    elif scale == 1e10:
      J = _panda_singular()
    else:
      J = rng.normal(size=(2, 9, 80))
    g = jnp.asarray(0.01 * rng.normal(size=(H, 30)), dtype)
    u, _ = ucag_jax.translate(g, jnp.zeros(80, dtype), jnp.eye(4, dtype=dtype), jnp.asarray(J * scale, dtype),
                              state_mask=np.ones(80, bool))
    assert np.isfinite(np.asarray(u)).all()


# ---- today's results at ordinary scale ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["panda", "aloha", "arx", "gr1"])
@pytest.mark.parametrize("shared", [True, False])
def test_same_results_as_before_at_ordinary_scale(name, shared):
  """Tolerance: float64 1e-9 (absolute, rad or m) and float32 2e-3 of the joint displacement's size."""
  for dtype, tol in ((jnp.float64, 1e-9), (jnp.float32, 2e-3)):
    with jax.enable_x64(dtype == jnp.float64):
      geom, g, state, T, J = _setup(name, dtype, seed=3)
      m = _mask(np.random.default_rng(4), geom, shared)
      kw = dict(motion_mask=m, robot=geom, clamp_to_limits=False)
      new, _ = jax.jit(lambda *a: TR.translate(*a, **kw))(g, state, T, J)
      old, _ = jax.jit(lambda *a: _translate_before(*a, **kw))(g, state, T, J)
      size = float(np.abs(np.asarray(old) - np.asarray(state)).max())
      assert size > 1e-3
      err = float(np.abs(np.asarray(new, np.float64) - np.asarray(old, np.float64)).max())
      assert err <= (tol if dtype == jnp.float64 else tol * size), (dtype, err, size)


# ---- latency: one factorisation when every step keeps the same rows ----------------------------------
def test_shared_mask_factorises_once_not_per_step():
  geom, g, state, T, J = _setup("gr1", jnp.float32)
  f = jax.jit(lambda g_, s, T_, J_: TR.translate(g_, s, T_, J_, robot=geom))
  hlo = f.lower(g, state, T, J).compile().as_text()
  # One (14, 14) factorisation with H right-hand sides: no (H, 14, 14) stack is left once XLA folds the
  # cond (on a CPU: the three 14-step loops of translation._cholesky_loop / _cho_solve_loop).
  assert "f32[14,14]" in hlo and f"f32[{H},14,14]" not in hlo
  assert hlo.count("while(") == (3 if jax.devices()[0].platform == "cpu" else 0)
  # With a traced motion mask the per-step path exists too, behind a cond on "every step keeps the same rows".
  hlo_m = jax.jit(lambda m: TR.translate(g, state, T, J, robot=geom, motion_mask=m)).lower(
      jnp.ones((H, 30), bool)).as_text()
  assert "stablehlo.case" in hlo_m or "stablehlo.if" in hlo_m


def test_no_lapack_kernels_on_the_cpu():
  # translation.py's note: jaxlib 0.10's batched LAPACK kernels can deadlock each other on a small CPU.
  geom, g, state, T, J = _setup("gr1", jnp.float32)
  hlo = jax.jit(lambda m: TR.translate(g, state, T, J, robot=geom, motion_mask=m)).lower(
      jnp.ones((H, 30), bool)).compile().as_text()
  assert [ln for ln in hlo.splitlines() if "custom-call(" in ln] == []


# ---- clear errors ---------------------------------------------------------------------------------------
def test_lists_are_accepted_and_junk_is_named():
  geom, g, state, T, J = _setup("panda", jnp.float32)
  want, _ = TR.translate(g, state, T, J, robot=geom)
  got, _ = TR.translate(np.asarray(g).tolist(), np.asarray(state).tolist(), np.asarray(T).tolist(),
                        np.asarray(J).tolist(), robot=geom)
  np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
  with pytest.raises(ValueError, match=r"^T must be a \(4, 4\)"):
    TR.translate(g, state, [[1, 0], [0]], J)
  with pytest.raises(ValueError, match=r"^J must be a \(2, 9, 80\)"):
    TR.translate(g, state, T, "jacobian")


@pytest.mark.parametrize("arg", ["hand_open", "hand_closed"])
def test_hand_maps_of_wrong_length_are_named(arg):
  geom, g, state, T, J = _setup("panda", jnp.float32)
  with pytest.raises(ValueError, match=rf"{arg} must have shape \(80,\)"):
    TR.translate(g, state, T, J, **{arg: jnp.zeros(7)})


@pytest.mark.parametrize("damping", [0.0, -1e-3, float("nan"), float("inf")])
def test_damping_must_be_positive(damping):
  geom, g, state, T, J = _setup("panda", jnp.float32)
  with pytest.raises(ValueError, match="damping_m must be > 0"):
    TR.translate(g, state, T, J, robot=geom, damping_m=damping)


def test_rotation_block_must_be_a_rotation():
  geom, g, state, T, J = _setup("panda", jnp.float32)
  for bad in (T.at[:3, :3].multiply(1.1), T.at[:3, 0].multiply(-1.0), T.at[0, 1].add(0.2)):
    with pytest.raises(ValueError, match=r"T \(T_base_cam\) must have a rotation"):
      TR.translate(g, state, bad, J, robot=geom)
  # Under jit it cannot be checked; one Newton–Schulz step removes small drift to second order.
  f = jax.jit(lambda T_: TR.translate(g, state, T_, J, robot=geom, clamp_to_limits=False)[0])
  exact = np.asarray(f(T))
  drift = np.asarray(f(T.at[:3, :3].multiply(1.01)))  # a 1 % scaled block
  du = np.abs(exact - np.asarray(state)).max()
  assert np.abs(drift - exact).max() < 1e-3 * du  # raw use would be ~1e-2 * du
  assert np.isfinite(np.asarray(f(jnp.zeros((4, 4))))).all()  # a masked sample's T


def test_steps_past_the_end_keep_the_single_factorisation_path():
  """A window whose tail is masked (past the episode's end) solves like the shared case, same result."""
  geom, g, state, T, J = _setup("gr1", jnp.float32)
  m = np.ones((H, 30), bool)
  m[H // 2:] = False
  f = jax.jit(lambda m_: TR.translate(g, state, T, J, robot=geom, motion_mask=m_)[0])
  u = np.asarray(f(jnp.asarray(m)))
  full = np.asarray(f(jnp.ones((H, 30), bool)))
  np.testing.assert_allclose(u[:H // 2], full[:H // 2], rtol=0, atol=0)  # same factorisation, same bits
  np.testing.assert_array_equal(u[H // 2:], np.broadcast_to(np.asarray(state) * geom.command_mask, (H - H // 2, 80)))
