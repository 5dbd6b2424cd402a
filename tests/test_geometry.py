"""Geometry: round trips, agreement with MuJoCo's C math, finite gradients."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ucag_jax import geometry as G

pytestmark = pytest.mark.usefixtures("x64")
TOL = 1e-10  # float64 identities


def _rand_quat(rng):
  q = rng.normal(size=4)
  return q / np.linalg.norm(q)


@pytest.fixture
def rng():
  return np.random.default_rng(0)


def test_quat_matrix_matches_mujoco(rng):
  for _ in range(20):
    q = _rand_quat(rng)
    R_mj = np.zeros(9)
    mujoco.mju_quat2Mat(R_mj, q)
    np.testing.assert_allclose(G.quat_to_matrix(jnp.asarray(q)), R_mj.reshape(3, 3), atol=TOL)
    q_back = np.asarray(G.matrix_to_quat(jnp.asarray(R_mj.reshape(3, 3))))
    np.testing.assert_allclose(q_back, q * np.sign(q[0]), atol=1e-9)  # w >= 0 convention


def test_quat_multiply_rotate_match_mujoco(rng):
  for _ in range(10):
    a, b, v = _rand_quat(rng), _rand_quat(rng), rng.normal(size=3)
    ab = np.zeros(4)
    mujoco.mju_mulQuat(ab, a, b)
    np.testing.assert_allclose(G.quat_multiply(jnp.asarray(a), jnp.asarray(b)), ab, atol=TOL)
    rv = np.zeros(3)
    mujoco.mju_rotVecQuat(rv, v, a)
    np.testing.assert_allclose(G.quat_rotate(jnp.asarray(a), jnp.asarray(v)), rv, atol=TOL)
    np.testing.assert_allclose(
        G.quat_multiply(jnp.asarray(a), G.quat_conjugate(jnp.asarray(a))), [1, 0, 0, 0], atol=TOL)


def test_matrix_to_quat_near_pi():
  # Rotations by ~pi stress the trace branch of Shepperd's method.
  for axis in np.eye(3):
    R = G.so3_exp(jnp.asarray(axis * (np.pi - 1e-9)))
    np.testing.assert_allclose(G.quat_to_matrix(G.matrix_to_quat(R)), R, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_so3_exp_log_roundtrip(w):
  with jax.enable_x64(True):
    w = jnp.asarray(w)
    R = G.so3_exp(w)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(float(jnp.linalg.det(R)) - 1) < 1e-12
    np.testing.assert_allclose(G.so3_exp(G.so3_log(R)), R, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6))
def test_rot6d_gram_schmidt_is_rotation(r6):
  with jax.enable_x64(True):
    R = G.matrix_from_rot6d(jnp.asarray(r6))
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert abs(float(jnp.linalg.det(R)) - 1) < 1e-9


def test_rot6d_roundtrip(rng):
  for _ in range(10):
    R = G.quat_to_matrix(jnp.asarray(_rand_quat(rng)))
    r6 = G.rot6d_from_matrix(R)
    np.testing.assert_array_equal(r6, np.concatenate([R[:, 0], R[:, 1]]))
    np.testing.assert_allclose(G.matrix_from_rot6d(r6), R, atol=TOL)


def test_rot6d_degenerate_inputs_are_finite():
  for r6 in (np.zeros(6), np.array([1.0, 0, 0, 2.0, 0, 0]), np.array([0, 0, 0, 0, 1.0, 0])):
    R = G.matrix_from_rot6d(jnp.asarray(r6))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    grad = jax.grad(lambda x: jnp.sum(G.matrix_from_rot6d(x) ** 3))(jnp.asarray(r6))
    assert np.all(np.isfinite(grad))


def test_se3_compose_inverse_apply(rng):
  def rand_T():
    return G.se3_from_quat_pos(jnp.asarray(_rand_quat(rng)), jnp.asarray(rng.normal(size=3)))
  A, B = rand_T(), rand_T()
  p = jnp.asarray(rng.normal(size=3))
  np.testing.assert_allclose(G.se3_compose(A, B), np.asarray(A) @ np.asarray(B), atol=TOL)
  np.testing.assert_allclose(G.se3_inverse(A), np.linalg.inv(np.asarray(A)), atol=TOL)
  np.testing.assert_allclose(G.se3_apply(G.se3_inverse(A), G.se3_apply(A, p)), p, atol=TOL)
  np.testing.assert_allclose(G.se3_rotate(A, p), np.asarray(A)[:3, :3] @ np.asarray(p), atol=TOL)


def test_project_unproject_roundtrip(rng):
  K = G.intrinsics_from_fovy(np.deg2rad(60.0), 64, 64)
  assert float(K[0, 0]) == pytest.approx(32 / np.tan(np.deg2rad(30)))
  for _ in range(10):
    p = jnp.asarray([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 3)])
    uv, front = G.project(K, p)
    assert bool(front)
    np.testing.assert_allclose(G.unproject(K, uv, p[2]), p, atol=1e-12)
    ray = G.pixel_ray(K, uv)
    np.testing.assert_allclose(ray, p / np.linalg.norm(p), atol=1e-12)


def test_project_behind_and_at_zero_depth_is_finite():
  K = G.intrinsics_from_fovy(1.0, 32, 32)
  for p in (jnp.zeros(3), jnp.array([0.1, 0.2, -1.0])):
    uv, front = G.project(K, p)
    assert np.all(np.isfinite(uv)) and not bool(front)
    assert np.all(np.isfinite(jax.jacfwd(lambda x: G.project(K, x)[0])(p)))


def test_mujoco_camera_conversion():
  # A MuJoCo camera with identity xmat looks along world -z with y up; in
  # OpenCV convention its optical axis (z) is world -z and image-down is -y.
  R = G.cv_from_mujoco_camera(jnp.eye(3))
  np.testing.assert_allclose(R[:, 2], [0, 0, -1])
  np.testing.assert_allclose(R[:, 1], [0, -1, 0])


def test_look_at():
  T = G.look_at(jnp.array([1.0, 2.0, 3.0]), jnp.array([1.0, 2.0, 0.0]), up=jnp.array([0.0, 1.0, 0.0]))
  np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=TOL)  # optical axis toward target
  np.testing.assert_allclose(T[:3, 1], [0, -1, 0], atol=TOL)  # image down = -up
  np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=TOL)


def test_rotate_about_optical_axis_keeps_axis_and_centre(rng):
  T = G.look_at(jnp.array([0.5, -1.0, 1.0]), jnp.zeros(3))
  T2 = G.rotate_about_optical_axis(T, jnp.asarray(0.7))
  np.testing.assert_allclose(T2[:3, 2], T[:3, 2], atol=TOL)
  np.testing.assert_allclose(T2[:3, 3], T[:3, 3], atol=TOL)
  # Relative rotation is a pure twist about the optical axis by the angle.
  dR = T[:3, :3].T @ T2[:3, :3]
  assert float(G.twist_angle(dR, jnp.array([0.0, 0, 1]))) == pytest.approx(0.7, abs=1e-12)


def test_twist_angle_ignores_swing():
  z = jnp.array([0.0, 0, 1])
  twist = G.so3_exp(jnp.array([0.0, 0, 0.4]))
  swing = G.so3_exp(jnp.array([0.3, -0.2, 0.0]))
  # R = swing * twist with swing perpendicular to z: the twist is recovered.
  assert float(G.twist_angle(swing @ twist, z)) == pytest.approx(0.4, abs=1e-12)
  assert float(G.twist_angle(swing, z)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("fn,x", [
    (lambda x: G.so3_log(G.so3_exp(x)).sum(), np.zeros(3)),  # identity
    (lambda x: G.so3_exp(x).sum(), np.zeros(3)),
    (lambda x: G.safe_norm(x), np.zeros(3)),
    (lambda x: G.normalize(x).sum(), np.zeros(3)),
    (lambda x: G.twist_angle(G.so3_exp(x), jnp.array([0.0, 0, 1])), np.zeros(3)),
    (lambda x: G.safe_atan2(x[0], x[1]), np.zeros(2)),
    (lambda x: G.matrix_to_quat(G.so3_exp(x)).sum(), np.array([np.pi, 0, 0])),  # singular-ish
])
def test_gradients_finite_at_singular_points(fn, x):
  g = jax.grad(fn)(jnp.asarray(x, jnp.float64))
  assert np.all(np.isfinite(g))


def test_so3_exp_gradient_matches_finite_differences(rng):
  w = jnp.asarray(rng.normal(size=3))
  f = lambda x: jnp.sum(G.so3_exp(x) * jnp.arange(9.0).reshape(3, 3))
  g = jax.grad(f)(w)
  eps = 1e-6
  fd = np.array([(f(w + eps * e) - f(w - eps * e)) / (2 * eps) for e in np.eye(3)])
  np.testing.assert_allclose(g, fd, atol=1e-7)
