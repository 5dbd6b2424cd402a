"""Rigid-body geometry in pure JAX, written for one example (vmap at the edges).

Conventions (jaxlie / MJX style, always in the names):

* quaternions are ``quat_wxyz`` ``(4,)``, scalar first, as in MuJoCo;
* rotations ``R_a_b`` ``(3, 3)`` map b-frame vectors into frame a;
* poses ``T_a_b`` ``(4, 4)`` homogeneous, map b-frame points into frame a, so
  ``T_a_c = se3_compose(T_a_b, T_b_c)``;
* camera frames follow OpenCV: x right, y down, z forward along the optical
  axis (MuJoCo cameras look along -z with y up; see
  :func:`cv_from_mujoco_camera`);
* 6-D rotation ``r6`` ``(6,)`` is the first two columns of R, column-major
  (``[R00, R10, R20, R01, R11, R21]``), Zhou et al. 2019;
* lengths in metres, angles in radians.

Autodiff traps are handled by named helpers (``safe_norm``, ``safe_atan2``,
``_safe_div``): the double-``where`` keeps NaN out of the branch not taken, so
gradients stay finite at identity, zero vectors and other singular points.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_EPS = 1e-12


# ---- safe numerics -------------------------------------------------------------
def safe_norm(x: jax.Array, axis: int = -1, keepdims: bool = False, eps: float = _EPS) -> jax.Array:
  """Euclidean norm whose gradient is 0 (not NaN) at ``x == 0``.

  Shapes: ``(*, n) -> (*,)`` (or ``(*, 1)`` with ``keepdims``).
  """
  sq = jnp.sum(x * x, axis=axis, keepdims=True)
  is_zero = sq <= eps * eps
  # Double where: sqrt never sees 0, so its derivative 1/(2 sqrt) stays finite.
  n = jnp.where(is_zero, 0.0, jnp.sqrt(jnp.where(is_zero, 1.0, sq)))
  return n if keepdims else jnp.squeeze(n, axis=axis)


def normalize(x: jax.Array, axis: int = -1, eps: float = _EPS) -> jax.Array:
  """``x / |x|``, returning 0 for a zero vector. ``(*, n) -> (*, n)``."""
  n = safe_norm(x, axis=axis, keepdims=True, eps=eps)
  return x / jnp.where(n > 0, n, 1.0)


def safe_atan2(y: jax.Array, x: jax.Array, eps: float = _EPS) -> jax.Array:
  """``atan2(y, x)`` with value 0 and gradient 0 at ``x = y = 0``."""
  zero = (x * x + y * y) <= eps * eps
  return jnp.where(zero, 0.0, jnp.arctan2(jnp.where(zero, 0.0, y), jnp.where(zero, 1.0, x)))


def wrap_angle(a_rad: jax.Array) -> jax.Array:
  """Wrap angles to ``[-pi, pi)``."""
  return (a_rad + jnp.pi) % (2 * jnp.pi) - jnp.pi


# ---- quaternions (wxyz) --------------------------------------------------------
def quat_normalize(quat_wxyz: jax.Array) -> jax.Array:
  """Unit quaternion; the zero quaternion maps to identity. ``(4,) -> (4,)``."""
  n = safe_norm(quat_wxyz, keepdims=True)
  return jnp.where(n > 0, quat_wxyz / jnp.where(n > 0, n, 1.0), jnp.array([1.0, 0, 0, 0], quat_wxyz.dtype))


def quat_multiply(a_wxyz: jax.Array, b_wxyz: jax.Array) -> jax.Array:
  """Hamilton product ``a ⊗ b`` (apply b, then a). ``(4,), (4,) -> (4,)``."""
  aw, ax, ay, az = a_wxyz
  bw, bx, by, bz = b_wxyz
  return jnp.stack([
      aw * bw - ax * bx - ay * by - az * bz,
      aw * bx + ax * bw + ay * bz - az * by,
      aw * by - ax * bz + ay * bw + az * bx,
      aw * bz + ax * by - ay * bx + az * bw,
  ])


def quat_conjugate(quat_wxyz: jax.Array) -> jax.Array:
  """Conjugate (inverse of a unit quaternion). ``(4,) -> (4,)``."""
  return quat_wxyz * jnp.array([1.0, -1.0, -1.0, -1.0], quat_wxyz.dtype)


def quat_rotate(quat_wxyz: jax.Array, v: jax.Array) -> jax.Array:
  """Rotate ``v (3,)`` by a unit quaternion. Returns ``(3,)``."""
  w, u = quat_wxyz[0], quat_wxyz[1:]
  t = 2.0 * jnp.cross(u, v)
  return v + w * t + jnp.cross(u, t)


def quat_to_matrix(quat_wxyz: jax.Array) -> jax.Array:
  """Rotation matrix of a unit quaternion. ``(4,) -> (3, 3)``."""
  w, x, y, z = quat_wxyz
  return jnp.array([
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ])


def matrix_to_quat(R: jax.Array) -> jax.Array:
  """Unit quaternion (wxyz, w >= 0) of a rotation matrix. ``(3, 3) -> (4,)``.

  Shepperd's method: the four candidate solutions are all computed with
  clamped square roots and the best-conditioned one is selected, so there is
  no branch with a NaN and the gradient is finite everywhere.
  """
  m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
  tr = m00 + m11 + m22
  cands_sq = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22])
  s = 2.0 * jnp.sqrt(jnp.maximum(cands_sq, 1e-12))  # s = 4 * |component|
  q_w = jnp.stack([s[0] / 4, (R[2, 1] - R[1, 2]) / s[0], (R[0, 2] - R[2, 0]) / s[0], (R[1, 0] - R[0, 1]) / s[0]])
  q_x = jnp.stack([(R[2, 1] - R[1, 2]) / s[1], s[1] / 4, (R[0, 1] + R[1, 0]) / s[1], (R[0, 2] + R[2, 0]) / s[1]])
  q_y = jnp.stack([(R[0, 2] - R[2, 0]) / s[2], (R[0, 1] + R[1, 0]) / s[2], s[2] / 4, (R[1, 2] + R[2, 1]) / s[2]])
  q_z = jnp.stack([(R[1, 0] - R[0, 1]) / s[3], (R[0, 2] + R[2, 0]) / s[3], (R[1, 2] + R[2, 1]) / s[3], s[3] / 4])
  cands = jnp.stack([q_w, q_x, q_y, q_z])
  q = cands[jnp.argmax(cands_sq)]
  q = q * jnp.where(q[0] < 0, -1.0, 1.0)
  return q / safe_norm(q)


def axis_angle_to_quat(axis: jax.Array, angle_rad: jax.Array) -> jax.Array:
  """Quaternion of a rotation by ``angle_rad`` about unit ``axis (3,)``. -> ``(4,)``."""
  h = 0.5 * angle_rad
  return jnp.concatenate([jnp.cos(h)[None], jnp.sin(h) * axis])


# ---- SO(3) exp / log -------------------------------------------------------------
def skew(v: jax.Array) -> jax.Array:
  """Cross-product matrix: ``skew(a) @ b == cross(a, b)``. ``(3,) -> (3, 3)``."""
  x, y, z = v
  zero = jnp.zeros_like(x)
  return jnp.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]])


def so3_exp(omega_rad: jax.Array) -> jax.Array:
  """Rotation matrix of a rotation vector (Rodrigues). ``(3,) -> (3, 3)``.

  Taylor-expanded near 0, so value and gradient are exact at identity.
  """
  theta_sq = jnp.sum(omega_rad * omega_rad)
  small = theta_sq < 1e-8
  theta_sq_safe = jnp.where(small, 1.0, theta_sq)
  theta = jnp.sqrt(theta_sq_safe)
  a = jnp.where(small, 1.0 - theta_sq / 6.0, jnp.sin(theta) / theta)
  b = jnp.where(small, 0.5 - theta_sq / 24.0, (1.0 - jnp.cos(theta)) / theta_sq_safe)
  K = skew(omega_rad)
  return jnp.eye(3, dtype=omega_rad.dtype) + a * K + b * (K @ K)


def so3_log(R: jax.Array) -> jax.Array:
  """Rotation vector (axis * angle, angle in [0, pi]) of R. ``(3, 3) -> (3,)``.

  Computed through the quaternion, which is well conditioned at identity and
  near pi alike.
  """
  q = matrix_to_quat(R)
  w, v = q[0], q[1:]
  n = safe_norm(v)
  angle = 2.0 * safe_atan2(n, w)
  # angle / n -> 2 / w as n -> 0 (first-order), finite gradient at identity.
  small = n < 1e-7
  scale = jnp.where(small, 2.0 / jnp.where(small, w, 1.0), angle / jnp.where(small, 1.0, n))
  return scale * v


def twist_angle(R: jax.Array, axis: jax.Array) -> jax.Array:
  """Angle (rad, in [-pi, pi)) of the twist of R about a unit ``axis (3,)``.

  Swing–twist decomposition: R = R_swing R_twist with R_twist a rotation about
  ``axis``. This is the in-plane rotation Δψ when ``axis`` is a camera's
  optical axis and R a relative rotation expressed in that camera frame.
  ``(3, 3), (3,) -> ()``.
  """
  q = matrix_to_quat(R)
  return wrap_angle(2.0 * safe_atan2(jnp.dot(q[1:], axis), q[0]))


# ---- 6-D rotation (Zhou et al. 2019) ------------------------------------------------
def rot6d_from_matrix(R: jax.Array) -> jax.Array:
  """First two columns of R, column-major. ``(3, 3) -> (6,)``."""
  return jnp.concatenate([R[:, 0], R[:, 1]])


def matrix_from_rot6d(r6: jax.Array) -> jax.Array:
  """Gram–Schmidt back to a rotation matrix. ``(6,) -> (3, 3)``.

  Degenerate input (zero or parallel columns) falls back to an orthonormal
  completion instead of NaN: a zero first column becomes x, a second column
  parallel to the first is replaced by a vector orthogonal to it.
  """
  a, b = r6[:3], r6[3:]
  e1 = normalize(a)
  e1 = jnp.where(safe_norm(e1) > 0.5, e1, jnp.array([1.0, 0.0, 0.0], r6.dtype))
  b = b - jnp.dot(e1, b) * e1
  b = b - jnp.dot(e1, b) * e1  # second pass: orthogonal to rounding even for near-parallel input
  fallback = normalize(jnp.cross(e1, jnp.where(jnp.abs(e1[0]) < 0.9, jnp.array([1.0, 0, 0], r6.dtype),
                                                jnp.array([0.0, 1.0, 0], r6.dtype))))
  e2 = normalize(b)
  e2 = jnp.where(safe_norm(b) > 1e-9, e2, fallback)
  e3 = jnp.cross(e1, e2)
  return jnp.stack([e1, e2, e3], axis=1)


# ---- SE(3) as 4x4 matrices ---------------------------------------------------------------
def se3_from_rt(R: jax.Array, t: jax.Array) -> jax.Array:
  """``(3, 3), (3,) -> (4, 4)``."""
  top = jnp.concatenate([R, t[:, None]], axis=1)
  bottom = jnp.array([[0.0, 0.0, 0.0, 1.0]], dtype=top.dtype)
  return jnp.concatenate([top, bottom], axis=0)


def se3_from_quat_pos(quat_wxyz: jax.Array, pos: jax.Array) -> jax.Array:
  """``(4,), (3,) -> (4, 4)``."""
  return se3_from_rt(quat_to_matrix(quat_wxyz), pos)


def se3_compose(T_a_b: jax.Array, T_b_c: jax.Array) -> jax.Array:
  """``T_a_c = T_a_b T_b_c``. ``(4, 4), (4, 4) -> (4, 4)``."""
  R = T_a_b[:3, :3] @ T_b_c[:3, :3]
  t = T_a_b[:3, :3] @ T_b_c[:3, 3] + T_a_b[:3, 3]
  return se3_from_rt(R, t)


def se3_inverse(T_a_b: jax.Array) -> jax.Array:
  """``T_b_a`` from ``T_a_b`` (uses R^T, no matrix inverse). ``(4, 4) -> (4, 4)``."""
  Rt = T_a_b[:3, :3].T
  return se3_from_rt(Rt, -Rt @ T_a_b[:3, 3])


def se3_apply(T_a_b: jax.Array, p_b: jax.Array) -> jax.Array:
  """Map a point from frame b to frame a. ``(4, 4), (3,) -> (3,)``."""
  return T_a_b[:3, :3] @ p_b + T_a_b[:3, 3]


def se3_rotate(T_a_b: jax.Array, v_b: jax.Array) -> jax.Array:
  """Map a free vector (a displacement) from b to a: rotation only. -> ``(3,)``."""
  return T_a_b[:3, :3] @ v_b


# ---- cameras ------------------------------------------------------------------------
_MJ_TO_CV = jnp.diag(jnp.array([1.0, -1.0, -1.0]))


def cv_from_mujoco_camera(R_world_mjcam: jax.Array) -> jax.Array:
  """OpenCV-convention camera rotation from MuJoCo's ``cam_xmat``.

  MuJoCo cameras: x right, y up, looking along -z. OpenCV: x right, y down,
  z forward. ``R_world_cvcam = R_world_mjcam @ diag(1, -1, -1)``.
  ``(3, 3) -> (3, 3)``.
  """
  return R_world_mjcam @ _MJ_TO_CV.astype(R_world_mjcam.dtype)


def intrinsics_from_fovy(fovy_rad: float, width: int, height: int) -> jax.Array:
  """Pinhole intrinsics ``K (3, 3)`` for a vertical field of view (MuJoCo's ``fovy``).

  Square pixels, principal point at the image centre, pixel centres at
  half-integers (pixel ``(i, j)`` covers ``[j, j+1) x [i, i+1)``).
  """
  f = 0.5 * height / jnp.tan(0.5 * jnp.asarray(fovy_rad))
  return jnp.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


def project(K: jax.Array, p_cam: jax.Array, min_depth_m: float = 1e-6) -> tuple[jax.Array, jax.Array]:
  """Pinhole projection of a camera-frame point.

  Args:
    K: ``(3, 3)`` intrinsics.
    p_cam: ``(3,)`` point in the (OpenCV) camera frame, metres.
    min_depth_m: depths below this are clamped (sign kept) so the division is
      finite; the returned flag says whether the point is in front.

  Returns:
    ``uv (2,)`` pixel coordinates and ``in_front ()`` bool.
  """
  z = p_cam[2]
  z_safe = jnp.where(jnp.abs(z) < min_depth_m, jnp.where(z < 0, -min_depth_m, min_depth_m), z)
  x = p_cam[0] / z_safe
  y = p_cam[1] / z_safe
  uv = jnp.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]])
  return uv, z > min_depth_m


def unproject(K: jax.Array, uv: jax.Array, depth_m: jax.Array) -> jax.Array:
  """Camera-frame point at pixel ``uv (2,)`` and depth ``depth_m ()`` (along z). -> ``(3,)``."""
  y = (uv[1] - K[1, 2]) / K[1, 1]
  x = (uv[0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
  return depth_m * jnp.stack([x, y, jnp.ones_like(x)])


def pixel_ray(K: jax.Array, uv: jax.Array) -> jax.Array:
  """Unit direction (camera frame) of the ray through pixel ``uv (2,)``. -> ``(3,)``."""
  return normalize(unproject(K, uv, jnp.asarray(1.0, K.dtype)))


def rotate_about_optical_axis(T_world_cam: jax.Array, angle_rad: jax.Array) -> jax.Array:
  """Roll a camera about its own optical axis (in-plane image rotation).

  The camera centre and optical axis stay put; image content rotates by
  ``-angle_rad``. ``(4, 4), () -> (4, 4)``.
  """
  c, s = jnp.cos(angle_rad), jnp.sin(angle_rad)
  zero, one = jnp.zeros_like(c), jnp.ones_like(c)
  Rz = jnp.array([[c, -s, zero], [s, c, zero], [zero, zero, one]])
  return se3_compose(T_world_cam, se3_from_rt(Rz, jnp.zeros(3, Rz.dtype)))


def look_at(eye: jax.Array, target: jax.Array, up: jax.Array = jnp.array([0.0, 0.0, 1.0])) -> jax.Array:
  """OpenCV camera pose ``T_world_cam`` at ``eye`` looking at ``target``.

  Image-down (y) is as close as possible to ``-up``. ``(3,), (3,) -> (4, 4)``.
  """
  z = normalize(target - eye)
  x = normalize(jnp.cross(z, up))
  y = jnp.cross(z, x)
  return se3_from_rt(jnp.stack([x, y, z], axis=1), eye)
