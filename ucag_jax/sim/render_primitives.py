"""Ray tests against MuJoCo primitives in the geom's frame, for both of the renderer's searches.

``mjx.ray`` (mujoco-mjx 3.17) tests planes, spheres, capsules, ellipsoids,
boxes and meshes; a cylinder test is here (``mjx.ray`` skips cylinders). The
culled search of :mod:`ucag_jax.sim.render` runs the same tests on (tile,
geom) pairs, split in two (:data:`PAIR_TESTS`) so that its float32 results
round as ``mjx.ray``'s do; :func:`rotate_T` maps its rays into geom frames
the same way. Functions take one geom and one ray (vmap for more).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco.mjx._src import math as _mjx_math  # mjx.ray's helpers and per-type tests (pinned 3.17): the culled
from mujoco.mjx._src import ray as _mjx_ray  # search reuses them, so it computes what mjx.ray computes

from ucag_jax import geometry

_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_MINVAL = float(mujoco.mjMINVAL)


def ray_cylinder(size: jax.Array, pnt: jax.Array, vec: jax.Array) -> jax.Array:
  """Ray parameter of the first hit with a cylinder in its frame, inf if none.

  ``size (3,)`` = (radius, half-height, -), ``pnt (3,)``, ``vec (3,)`` local.
  Divisions are guarded (``where`` on the denominator) so no branch makes NaN.
  """
  return ray_cylinder_pre(size, pnt, vec, cylinder_pre(size, pnt))


def cylinder_pre(size: jax.Array, pnt: jax.Array) -> tuple[jax.Array]:
  """The ray-independent term of :func:`ray_cylinder`: ``(3,), (3,) -> ((),)``."""
  return (pnt[:2] @ pnt[:2] - size[0] * size[0],)


def ray_cylinder_pre(size: jax.Array, pnt: jax.Array, vec: jax.Array, pre: tuple[jax.Array]) -> jax.Array:
  """:func:`ray_cylinder` given :func:`cylinder_pre` ``(size, pnt)``."""
  r, h = size[0], size[1]
  a = vec[:2] @ vec[:2]
  b = vec[:2] @ pnt[:2]
  c = pre[0]
  det = b * b - a * c
  sq = jnp.sqrt(jnp.maximum(det, 0.0))
  side_ok = (det >= _MINVAL) & (a >= _MINVAL)
  a_safe = jnp.where(side_ok, a, 1.0)

  def side(x):
    valid = side_ok & (x >= 0) & (jnp.abs(pnt[2] + x * vec[2]) <= h)
    return jnp.where(valid, x, jnp.inf)

  x = jnp.minimum(side((-b - sq) / a_safe), side((-b + sq) / a_safe))
  cap_ok = jnp.abs(vec[2]) >= _MINVAL
  vz_safe = jnp.where(cap_ok, vec[2], 1.0)
  for sign in (-1.0, 1.0):
    xc = (sign * h - pnt[2]) / vz_safe
    q = pnt[:2] + xc * vec[:2]
    valid = cap_ok & (xc >= 0) & (q @ q <= r * r)
    x = jnp.minimum(x, jnp.where(valid, xc, jnp.inf))
  return x


def normal_local(gtype: jax.Array, size: jax.Array, p: jax.Array, vec: jax.Array) -> jax.Array:
  """Outward unit normal at a surface point ``p (3,)`` in the geom frame. -> ``(3,)``.

  All candidates are computed and one is selected by ``gtype``; each one is
  NaN-free for any input (``normalize`` returns 0 for 0, sizes are guarded).
  Unknown types (mesh) get ``-vec`` normalised: flat, facing the ray.
  """
  size_safe = jnp.where(size > 0, size, 1.0)
  ez = jnp.array([0.0, 0.0, 1.0], p.dtype)
  plane = ez
  sphere = geometry.normalize(p)
  ellipsoid = geometry.normalize(p / (size_safe * size_safe))
  capsule = geometry.normalize(p - jnp.clip(p[2], -size[1], size[1]) * ez)
  radial = geometry.normalize(p * jnp.array([1.0, 1.0, 0.0], p.dtype))
  rho = geometry.safe_norm(p[:2])
  on_cap = jnp.abs(jnp.abs(p[2]) - size[1]) < jnp.abs(rho - size[0])
  cylinder = jnp.where(on_cap, jnp.sign(p[2]) * ez, radial)
  k = jnp.argmax(jnp.abs(p) / size_safe)
  box = jnp.where(jnp.arange(3) == k, jnp.sign(p), 0.0).astype(p.dtype)
  facing = -geometry.normalize(vec)
  return jnp.select([gtype == _PLANE, gtype == _SPHERE, gtype == _ELLIPSOID, gtype == _CAPSULE,
                     gtype == _CYLINDER, gtype == _BOX], [plane, sphere, ellipsoid, capsule, cylinder, box], facing)


def ray_test(gtype: int):
  """``(size (3,), pnt (3,), vec (3,)) -> x ()`` of one geom type, local frame (inf on a miss)."""
  if gtype == _CYLINDER:
    return ray_cylinder
  return lambda size, pnt, vec: _mjx_ray.ray_geom(size, pnt, vec, gtype)


# ``mjx.ray``'s primitive tests step for step, split in two: the terms that do
# not depend on the ray direction, computed once per geom (``pre(size (3,),
# pnt (3,)) -> tuple of ()``, as mjx.ray computes them for rays from one
# point), then the rest per ray (``test(size, pnt, vec (3,), pre) -> x ()``).
# Computed per (pair, pixel) instead, those terms round differently on
# XLA:CPU (measured: capsules, spheres, ellipsoids), wherever XLA contracts
# them into other multiply-adds, and coincident surfaces would then change
# hands between the two searches.
def _sphere_pre(size, pnt):
  return (pnt @ pnt - size[0] * size[0],)


def _ray_sphere_pre(size, pnt, vec, pre):
  x0, x1 = _mjx_ray._ray_quad(vec @ vec, vec @ pnt, pre[0])
  return jnp.where(jnp.isinf(x0), x1, x0)


def _capsule_pre(size, pnt):
  top = pnt - jnp.array([0, 0, size[1]])
  bottom = pnt + jnp.array([0, 0, size[1]])
  return (pnt[0:2] @ pnt[0:2] - size[0] * size[0], top @ top - size[0] * size[0],
          bottom @ bottom - size[0] * size[0])


def _ray_capsule_pre(size, pnt, vec, pre):
  x0, x1 = _mjx_ray._ray_quad(vec[0:2] @ vec[0:2], vec[0:2] @ pnt[0:2], pre[0])  # the round side
  x = jnp.where(jnp.isinf(x0), x1, x0)
  x = jnp.where(jnp.abs(pnt[2] + x * vec[2]) <= size[1], x, jnp.inf)
  dif = pnt - jnp.array([0, 0, size[1]])  # top cap: the upper half of its sphere
  x0, x1 = _mjx_ray._ray_quad(vec @ vec, vec @ dif, pre[1])
  x = jnp.where((pnt[2] + x0 * vec[2] >= size[1]) & (x0 < x), x0, x)
  x = jnp.where((pnt[2] + x1 * vec[2] >= size[1]) & (x1 < x), x1, x)
  dif = pnt + jnp.array([0, 0, size[1]])  # bottom cap: the lower half
  x0, x1 = _mjx_ray._ray_quad(vec @ vec, vec @ dif, pre[2])
  x = jnp.where((pnt[2] + x0 * vec[2] <= -size[1]) & (x0 < x), x0, x)
  x = jnp.where((pnt[2] + x1 * vec[2] <= -size[1]) & (x1 < x), x1, x)
  return x


def _ellipsoid_pre(size, pnt):
  inv_sq = _mjx_math.safe_div(1, jnp.square(size))
  return inv_sq, (inv_sq * pnt) @ pnt - 1


def _ray_ellipsoid_pre(size, pnt, vec, pre):
  svec = pre[0] * vec
  x0, x1 = _mjx_ray._ray_quad(svec @ vec, svec @ pnt, pre[1])
  return jnp.where(jnp.isinf(x0), x1, x0)


#: geom type -> ``(pre, test)`` for the culled search's (tile, geom) pairs.
PAIR_TESTS = {
    _SPHERE: (_sphere_pre, _ray_sphere_pre),
    _CAPSULE: (_capsule_pre, _ray_capsule_pre),
    _ELLIPSOID: (_ellipsoid_pre, _ray_ellipsoid_pre),
    _BOX: (lambda size, pnt: (), lambda size, pnt, vec, pre: _mjx_ray.ray_geom(size, pnt, vec, _BOX)),
    _CYLINDER: (cylinder_pre, ray_cylinder_pre),
}


def rotate_T(R_Mx3x3: jax.Array, u_MxQx3: jax.Array) -> jax.Array:
  """``R^T u`` for each pair's rays: ``(M, 3, 3), (M, Q, 3) -> (M, Q, 3)``.

  Summed as ``(u1 R1 + u0 R0) + u2 R2`` (rows ``Rj``): on XLA:CPU, which
  contracts multiply-adds into FMAs, that gives bit for bit what the dense
  path's matmul gives (``fma(u2, R2, fma(u1, R1, u0 R0))``); written as
  ``R.T @ u`` under vmap it does not (a batched dot rounds otherwise). On
  other backends the two may differ by rounding (``RenderConfig.recast_ties``).
  """
  R = R_Mx3x3[:, None]
  u = u_MxQx3[..., None]
  return (u[..., 1, :] * R[..., 1, :] + u[..., 0, :] * R[..., 0, :]) + u[..., 2, :] * R[..., 2, :]
