"""State predicates (jittable, one state): lifted, held, on, inside, ... — what success checks combine.

Thresholds: lifted = the object's centre at least :data:`LIFT_M` above its
resting height on the table; held by a manipulator = lifted and within
:data:`HOLD_DIST_M` of that manipulator's grasp point (p1; for the human hand
the thumb-index midpoint); released by the other = farther than
:data:`RELEASE_DIST_M`; on a plate / cube / tray = centre inside its inner
footprint at resting height (:data:`REST_TOL_M`); in the box = centre inside
the walls, bottom between the floor and the rim; resting = speed below
:data:`REST_SPEED_M_S` (checked only when ``qvel`` is given).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.sim import scenes as scenes_lib

LIFT_M = 0.05
HOLD_DIST_M = 0.07
RELEASE_DIST_M = 0.10
HANDLE_DIST_M = 0.05
REST_TOL_M = 0.012
REST_SPEED_M_S = 0.05
LEVEL_COS = float(np.cos(np.deg2rad(20.0)))  # a lifted tray tilts less than 20 deg


class State:
  """Object poses and grasp points of one state, with the predicates tasks combine."""

  def __init__(self, st: scenes_lib.SceneStatic, qpos, qvel=None):
    self.st = st
    poses = st.object_poses(qpos)
    self.pos = poses[:, :3]
    self.R = jax.vmap(geometry.quat_to_matrix)(geometry.quat_normalize(poses[:, 3:]))
    self.grasp = st.grasp_points(qpos)
    self.speed = None if qvel is None else st.object_speeds(qvel)

  def i(self, name: str) -> int:
    return self.st.object_index(name)

  def _local(self, a: int, b: int) -> jax.Array:
    """Position of object a in object b's body frame, ``(3,)``."""
    return self.R[b].T @ (self.pos[a] - self.pos[b])

  def rest_height(self, a: int) -> jax.Array:
    return self.pos[a, 2] - (self.st.table_top_z + self.st.obj_half[a, 2])

  def lifted(self, a: int) -> jax.Array:
    return self.rest_height(a) >= LIFT_M

  def resting(self, a: int) -> jax.Array:
    return jnp.asarray(True) if self.speed is None else self.speed[a] <= REST_SPEED_M_S

  def on_table(self, a: int) -> jax.Array:
    xy = self.pos[a, :2]
    inside = jnp.all((xy >= self.st.table_lo) & (xy <= self.st.table_hi))
    return inside & (jnp.abs(self.rest_height(a)) <= REST_TOL_M)

  def in_region(self, a: int, region: str) -> jax.Array:
    r = self.st.region_index(region)
    xy = self.pos[a, :2]
    return jnp.all((xy >= self.st.region_lo[r]) & (xy <= self.st.region_hi[r]))

  def on(self, a: int, b: int) -> jax.Array:
    """a rests on b: centre over b's inner footprint at resting height (b upright)."""
    d = self._local(a, b)
    inside = jnp.all(jnp.abs(d[:2]) <= self.st.obj_inner_half[b])
    height = jnp.abs(d[2] - (self.st.obj_support_z[b] + self.st.obj_half[a, 2])) <= REST_TOL_M
    return inside & height

  def inside(self, a: int, box: int) -> jax.Array:
    """a is in the open box: centre within the walls, its bottom between the floor and the rim
    (tall objects stick out; a cube on a cube in the box still counts)."""
    d = self._local(a, box)
    xy_in = jnp.all(jnp.abs(d[:2]) <= self.st.obj_inner_half[box])
    bottom = d[2] - self.st.obj_half[a, 2]
    z_in = (bottom >= self.st.obj_support_z[box] - REST_TOL_M) & (bottom <= self.st.obj_wall_top_z[box] - 0.005)
    return xy_in & z_in

  def near_grasp(self, p: jax.Array, m: int, radius: float) -> jax.Array:
    # Squared distances: no sqrt, so no NaN gradient at zero distance.
    d = p - self.grasp[m]
    return jnp.sum(d * d) <= radius * radius

  def held_by(self, a: int, m: int) -> jax.Array:
    return self.lifted(a) & self.near_grasp(self.pos[a], m, HOLD_DIST_M)

  def released_by(self, a: int, m: int) -> jax.Array:
    return ~self.near_grasp(self.pos[a], m, RELEASE_DIST_M)

  def handle(self, a: int, k: int) -> jax.Array:
    return self.pos[a] + self.R[a] @ self.st.obj_handles[a, k]

  def level(self, a: int) -> jax.Array:
    return self.R[a][2, 2] >= LEVEL_COS


def cube_on_plate(s: State, cubes, plates, choice: jax.Array) -> jax.Array:
  """``()`` bool: cube ``cubes[choice[0]]`` rests on plate ``plates[choice[1]]`` (jittable choice)."""
  ok = jnp.stack([jnp.stack([s.on(s.i(c), s.i(p)) & s.resting(s.i(c)) for p in plates]) for c in cubes])
  return ok[choice[0], choice[1]]
