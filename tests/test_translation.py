"""translate(g, state, T, J): recovery of known motion, masks, singularities, jit/vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

import ucag_jax
from ucag_jax import anchors as A
from ucag_jax import geometry as G
from ucag_jax import layout
from ucag_jax import translation as TR
from _util import random_qpos

pytestmark = pytest.mark.usefixtures("x64")
H = 10
_robot_anchors = jax.jit(A.robot_anchors)


def _camera_for(geom, state):
  """A third-person camera 1.5 m from the first wrist, looking at it."""
  anchors, _ = A.robot_anchors(geom, state)
  target = anchors.p0[0]
  return G.look_at(target + jnp.array([1.2, -0.6, 0.7]), target)


def _start_state(name, seed):
  from ucag_jax import embodiments
  geom = A.robot_geometry(name)
  qpos = random_qpos(embodiments.get(name).model(), np.random.default_rng(seed))
  # Stay away from joint limits so a small motion is feasible both ways.
  state = A.state_from_qpos(geom, jnp.asarray(qpos))
  finite = np.isfinite(geom.q_lo) & np.isfinite(geom.q_hi)
  mid = np.where(finite, 0.5 * (np.where(finite, geom.q_lo, 0) + np.where(finite, geom.q_hi, 0)), 0.0)
  state = jnp.where(geom.command_mask, 0.5 * state + 0.5 * mid, 0.0)
  return geom, state


def _chunk_from_joint_motion(geom, state, du, T_world_cam):
  """The exact camera-frame motion of a straight joint-space move state -> state + du."""
  frames = [_robot_anchors(geom, state + (h / H) * du)[0] for h in range(H + 1)]
  stack = lambda k: jnp.stack([getattr(f, k) for f in frames])
  g, m = A.motion_chunk(stack("p0"), stack("p1"), stack("R"), stack("gripper"),
                        jnp.broadcast_to(T_world_cam, (H + 1, 4, 4)), 0,
                        arm_valid=jnp.asarray(geom.arm_valid), horizon=H)
  return g, m, frames


def _inputs(geom, state):
  _, T_world_base = A.robot_anchors(geom, state)
  T_world_cam = _camera_for(geom, state)
  T_base_cam = G.se3_compose(G.se3_inverse(T_world_base), T_world_cam)
  J = TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom)
  return T_world_cam, T_base_cam, J


@pytest.mark.parametrize("name", ["panda", "aloha", "arx", "gr1"])
def test_recovers_known_small_joint_motion(name):
  geom, state = _start_state(name, 0)
  rng = np.random.default_rng(1)
  arm_cols = np.asarray(geom.command_mask) & ~np.asarray(geom.hand_slot).any(0)
  du = jnp.asarray(np.where(arm_cols, rng.normal(scale=0.02, size=80), 0.0))  # ~1 deg per joint
  T_world_cam, T_base_cam, J = _inputs(geom, state)
  g, m, frames = _chunk_from_joint_motion(geom, state, du, T_world_cam)
  u, umask = ucag_jax.translate(g, (state, geom.command_mask), T_base_cam, J, motion_mask=m,
                                robot=geom, clamp_to_limits=False, damping_m=1e-4)
  assert u.shape == (H, 80) and umask.shape == (H, 80)
  for h in (1, H // 2, H):
    got, _ = _robot_anchors(geom, u[h - 1])
    want = frames[h]
    motion = max(float(jnp.abs(want.p0 - frames[0].p0).max()), float(jnp.abs(want.p1 - frames[0].p1).max()))
    err = max(float(jnp.abs(got.p0 - want.p0).max()), float(jnp.abs(got.p1 - want.p1).max()))
    assert motion > 1e-3
    # First-order map, exact-J input: residual is second order in the motion.
    assert err < 0.05 * motion, (h, err, motion)
  if name in ("aloha", "arx"):  # 6-DoF arms: p0, p1, ψ pin the joints down
    rel = float(jnp.linalg.norm(u[H - 1] - state - du) / jnp.linalg.norm(du))
    assert rel < 0.1, rel


def test_inactive_slots_zero_and_masked():
  geom, state = _start_state("panda", 2)
  _, T_base_cam, J = _inputs(geom, state)
  g = jax.random.normal(jax.random.PRNGKey(0), (H, 30), jnp.float64) * 0.01
  u, m = ucag_jax.translate(g, state, T_base_cam, J, robot=geom)
  expected = layout.command_mask("panda")
  assert np.all(np.asarray(m) == expected[None])
  assert np.all(np.asarray(u)[:, ~expected] == 0)


def test_zero_motion_maps_to_no_joint_change():
  geom, state = _start_state("gr1", 3)
  _, T_base_cam, J = _inputs(geom, state)
  g = jnp.zeros((H, 30))
  # Every hand joint at 30 % openness, and γ = 0.3: the hands hold too.
  hand = np.asarray(geom.hand_slot).any(0)
  state = jnp.where(hand, geom.hand_closed + 0.3 * (geom.hand_open - geom.hand_closed), state)
  gam = A.gripper_openness(geom, state)
  np.testing.assert_allclose(gam, [0.3, 0.3], atol=1e-12)
  g = g.at[:, 8].set(gam[0]).at[:, 18].set(gam[1]).at[:, 7].set(1.0).at[:, 17].set(1.0)
  u, m = ucag_jax.translate(g, state, T_base_cam, J, robot=geom)
  np.testing.assert_allclose(np.asarray(u)[:, np.asarray(m[0])], np.broadcast_to(state, (H, 80))[:, np.asarray(m[0])], atol=1e-9)


def test_gripper_openness_fills_hand_slots():
  geom, state = _start_state("panda", 4)
  _, T_base_cam, J = _inputs(geom, state)
  g = jnp.zeros((H, 30)).at[:, 7].set(1.0).at[:, 8].set(jnp.linspace(0, 1, H))
  u, _ = ucag_jax.translate(g, state, T_base_cam, J, robot=geom)
  np.testing.assert_allclose(u[:, 20], 0.04 * np.linspace(0, 1, H), atol=1e-12)  # 0 closed, 0.04 m open


def test_finite_at_singular_jacobian():
  # Panda at q = 0 is stretched straight up: a singular configuration.
  geom = A.robot_geometry("panda")
  state = jnp.zeros(80)
  _, T_base_cam, J = _inputs(geom, state)
  s = np.linalg.svd(np.asarray(J[0, :6]), compute_uv=False)
  assert s[-1] < 1e-9 * s[0] or np.sum(s > 1e-9) < 6
  g = jnp.ones((H, 30)) * 0.05
  u, _ = ucag_jax.translate(g, state, T_base_cam, J, robot=geom)
  assert np.all(np.isfinite(u))
  grad = jax.grad(lambda gg: ucag_jax.translate(gg, state, T_base_cam, J, robot=geom)[0].sum())(g)
  assert np.all(np.isfinite(grad))
  # All-zero J (e.g. every arm masked): finite, and the state is held.
  u0, _ = ucag_jax.translate(g.at[:, 8].set(0.0).at[:, 18].set(0.0), state, T_base_cam, jnp.zeros((2, 9, 80)),
                             state_mask=geom.command_mask & ~np.asarray(geom.hand_slot).any(0))
  np.testing.assert_allclose(u0, 0.0, atol=1e-12)


def test_gradients_match_finite_differences():
  geom, state = _start_state("aloha", 5)
  _, T_base_cam, J = _inputs(geom, state)
  g = jax.random.normal(jax.random.PRNGKey(1), (H, 30), jnp.float64) * 0.01
  w = jax.random.normal(jax.random.PRNGKey(2), (H, 80), jnp.float64)
  f = lambda gg: jnp.sum(w * ucag_jax.translate(gg, state, T_base_cam, J, robot=geom, clamp_to_limits=False)[0])
  grad = jax.grad(f)(g)
  v = jax.random.normal(jax.random.PRNGKey(3), g.shape, jnp.float64)
  v = v.at[:, 8].set(0).at[:, 18].set(0)  # γ is clipped: keep FD off the kink
  eps = 1e-6
  fd = (f(g + eps * v) - f(g - eps * v)) / (2 * eps)
  assert float(jnp.sum(grad * v)) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)


def test_jit_vmap_and_no_jit_agree():
  geom, state = _start_state("panda", 6)
  _, T_base_cam, J = _inputs(geom, state)
  gs = jax.random.normal(jax.random.PRNGKey(4), (3, H, 30), jnp.float64) * 0.01
  plain = [ucag_jax.translate(gs[i], state, T_base_cam, J)[0] for i in range(3)]
  jitted = jax.jit(ucag_jax.translate)
  batched = jax.jit(jax.vmap(ucag_jax.translate, in_axes=(0, None, None, None)))(gs, state, T_base_cam, J)[0]
  for i in range(3):
    np.testing.assert_allclose(jitted(gs[i], state, T_base_cam, J)[0], plain[i], atol=1e-12)
    np.testing.assert_allclose(batched[i], plain[i], atol=1e-12)


def test_vmap_over_embodiments():
  names = ["panda", "aloha", "gr1"]
  geoms = [A.robot_geometry(n) for n in names]
  stacked = A.stack_geometries(geoms)
  states = jnp.stack([_start_state(n, 7)[1] for n in names])
  qs = jax.vmap(A.chain_q)(stacked, states)
  Js = jax.vmap(lambda gm, q: TR.anchor_jacobian(gm.chain, q, gm))(stacked, qs)
  for i, gm in enumerate(geoms):
    np.testing.assert_allclose(Js[i], TR.anchor_jacobian(gm.chain, A.chain_q(gm, states[i]), names[i]), atol=1e-12)
  T = jnp.broadcast_to(jnp.eye(4), (3, 4, 4))
  g = jnp.full((3, H, 30), 0.01)
  u, m = jax.jit(jax.vmap(lambda g_, s, T_, J_, r: ucag_jax.translate(g_, s, T_, J_, robot=r)))(g, states, T, Js, stacked)
  for i, n in enumerate(names):
    np.testing.assert_array_equal(m[i, 0], layout.command_mask(n))
    ref, _ = ucag_jax.translate(g[i], states[i], T[i], Js[i], robot=geoms[i])
    np.testing.assert_allclose(u[i], ref, atol=1e-10)


def test_anchor_jacobian_by_name_equals_by_geometry_and_matches_fd():
  geom, state = _start_state("gr1", 8)
  q = A.chain_q(geom, state)
  J1 = TR.anchor_jacobian(geom.chain, q, "gr1")
  J2 = TR.anchor_jacobian(geom.chain, q, geom)
  np.testing.assert_allclose(J1, J2, atol=1e-14)
  # Columns are ∂(base-frame anchors)/∂(slot): check against finite differences of FK.
  def anchors_base(s):
    a, T_wb = A.robot_anchors(geom, s)
    inv = G.se3_inverse(T_wb)
    return jnp.stack([jax.vmap(lambda p: G.se3_apply(inv, p))(a.p0), jax.vmap(lambda p: G.se3_apply(inv, p))(a.p1)])
  fd_slot = 61  # a waist joint moves both arms
  eps = 1e-6
  d = (anchors_base(state.at[fd_slot].add(eps)) - anchors_base(state.at[fd_slot].add(-eps))) / (2 * eps)
  np.testing.assert_allclose(J1[:, 0:3, fd_slot], d[0], atol=1e-7)
  np.testing.assert_allclose(J1[:, 3:6, fd_slot], d[1], atol=1e-7)


def test_bad_shapes_are_clear_errors():
  z80, T, J = jnp.zeros(80), jnp.eye(4), jnp.zeros((2, 9, 80))
  with pytest.raises(ValueError, match=r"g must have shape \(H, 30\)"):
    ucag_jax.translate(jnp.zeros((5, 29)), z80, T, J)
  with pytest.raises(ValueError, match="state must have shape"):
    ucag_jax.translate(jnp.zeros((5, 30)), jnp.zeros(79), T, J)
  with pytest.raises(ValueError, match="T_base_cam"):
    ucag_jax.translate(jnp.zeros((5, 30)), z80, jnp.eye(3), J)
  with pytest.raises(ValueError, match="J must have shape"):
    ucag_jax.translate(jnp.zeros((5, 30)), z80, T, jnp.zeros((9, 80)))


finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.floats(-5, 5), st.floats(1e-6, 1.0))
def test_finite_for_random_finite_inputs(seed, log_scale, damping):
  with jax.enable_x64(True):
    k = jax.random.split(jax.random.PRNGKey(seed), 5)
    scale = 10.0 ** log_scale
    g = jax.random.normal(k[0], (H, 30)) * scale
    state = jax.random.normal(k[1], (80,))
    T = G.se3_from_rt(G.so3_exp(jax.random.normal(k[2], (3,))), jax.random.normal(k[3], (3,)))
    J = jax.random.normal(k[4], (2, 9, 80)) * scale
    mask = jax.random.bernoulli(k[4], 0.5, (80,))
    u, m = _translate_jit(g, state, T, J, mask, damping)
    assert np.all(np.isfinite(u))
    assert np.all(np.asarray(u)[~np.asarray(m)] == 0)


_translate_jit = jax.jit(lambda g, s, T, J, msk, lam: ucag_jax.translate(g, s, T, J, state_mask=msk, damping_m=lam))


_MANY_BATCHED = """
import jax, jax.numpy as jnp
from ucag_jax import anchors as A, translation as TR
geom = A.robot_geometry("panda")
state = jnp.zeros(80)
J = TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom)
B = 512
g = 0.01 * jnp.ones((B, 30, 30)) * (1 + jnp.arange(B)[:, None, None] / B)
m = jnp.ones((B, 30, 30), bool).at[::2, 5, 3].set(False)  # a batched mask: vmap runs both factorisation paths
f = jax.jit(jax.vmap(lambda g_, m_: TR.translate(g_, state, jnp.eye(4), J, robot=geom, motion_mask=m_)))
for _ in range(3):
  u, mask = f(g, m)
  jax.block_until_ready(u)
print("finite", bool(jnp.all(jnp.isfinite(u))))
"""


@pytest.mark.slow
def test_many_batched_translates_finish():
  # jaxlib 0.10's batched LAPACK kernels could wait forever on each other inside a 2-thread pool when
  # two ran at once (translation.py's note); here hundreds of vmapped translates must return (slow set:
  # a subprocess; test_translation_hardening.py::test_no_lapack_kernels_on_the_cpu is the fast check).
  import os
  import subprocess
  import sys
  r = subprocess.run([sys.executable, "-c", _MANY_BATCHED], env={**os.environ, "JAX_PLATFORMS": "cpu"},
                     capture_output=True, text=True, timeout=120)
  assert r.returncode == 0, r.stderr[-2000:]
  assert "finite True" in r.stdout
