"""Helpers the plan modules share: world axes, per-arm selection, resting heights, clearances.

Shapes: O objects of the scene, N points.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

from ucag_jax.experts.script import yaw_rad

E_X = jnp.array([1.0, 0.0, 0.0])
E_Z = jnp.array([0.0, 0.0, 1.0])  # world up
DOWN = jnp.array([0.0, 0.0, -1.0])


def up(p, dz_m):
  """``p`` raised by ``dz_m`` (world z, m)."""
  return p + dz_m * E_Z


def pick(choices: Sequence[jax.Array], index) -> jax.Array:
  """``choices[index]`` for a traced integer ``index`` (arrays of one shape)."""
  return jnp.stack(choices)[index]


def side_select(side, value, hold_left, hold_right):
  """Per arm: ``value`` for the arm on ``side`` (0 left, traced), the ``hold_*`` value for the other."""
  return jnp.where(side == 0, value, hold_left), jnp.where(side == 1, value, hold_right)


def rest_z(scene, obj: str, support_top_z) -> jax.Array:
  """World z of ``obj``'s origin resting upright on a surface at ``support_top_z``."""
  return support_top_z + scene.static.obj_half[scene.static.object_index(obj), 2]


def support_top_z(scene, qpos, support: str) -> jax.Array:
  """World z of the surface things rest on in ``support`` (plate / tray top, box floor)."""
  st = scene.static
  i = st.object_index(support)
  return st.object_poses(qpos)[i, 2] + st.obj_support_z[i]


def square_yaw(yaw):
  """A square object's yaw folded into [-pi/4, pi/4) (the least turn)."""
  return (yaw + jnp.pi / 4) % (jnp.pi / 2) - jnp.pi / 4


def _box_distance_xy(p_xy, centre_xy, yaw, half_xy):
  """Distance (m) from a point to a yawed rectangle in the plane (0 inside). ``p_xy (2,)``."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  d = p_xy - centre_xy
  local = jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
  out = jnp.maximum(jnp.abs(local) - half_xy, 0.0)
  return jnp.sqrt(jnp.sum(out * out) + 1e-12)  # eps: finite gradient inside


def clearance_m(scene, qpos, skip_index, points_xy):
  """``()`` smallest xy distance (m) from ``points_xy (N, 2)`` to the footprint of any object
  but ``skip_index`` (the one being grasped; may be traced)."""
  st = scene.static
  poses = st.object_poses(qpos)  # (O, 7)
  yaws = jax.vmap(yaw_rad)(poses[:, 3:7])
  half = jnp.asarray(st.obj_half)[:, :2]
  d = jax.vmap(lambda p: jax.vmap(lambda c, y, h: _box_distance_xy(p, c, y, h))(poses[:, :2], yaws, half))(points_xy)
  others = jnp.arange(len(st.object_names)) != skip_index
  return jnp.min(jnp.where(others[None], d, jnp.inf))


def object_index(scene, names: Sequence[str], choice) -> jax.Array:
  """Scene object index of ``names[choice]`` (``choice`` may be traced)."""
  return jnp.asarray([scene.static.object_index(c) for c in names])[choice]
