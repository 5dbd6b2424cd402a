"""Layout sampling (jittable): non-overlapping object poses in named regions of a scene."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax.sim import scenes as scenes_lib

MARGIN_M = 0.01  # free gap between objects at reset
N_CANDIDATES = 128  # layout candidates drawn per object
PLATE_YAW = (-0.3, 0.3)  # square plates: small turns keep their footprint compact


def _extent(half_xy: jax.Array, yaw: jax.Array) -> jax.Array:
  """``(*, 2)`` world-axis half extents of a box of half sizes ``(2,)`` turned by ``yaw (*,)``."""
  c, s = jnp.abs(jnp.cos(yaw)), jnp.abs(jnp.sin(yaw))
  return jnp.stack([c * half_xy[0] + s * half_xy[1], s * half_xy[0] + c * half_xy[1]], axis=-1)


def sample_layout(key: jax.Array, st: scenes_lib.SceneStatic, lo: jax.Array, hi: jax.Array, yaw_lo: jax.Array,
                  yaw_hi: jax.Array, support: Sequence[int], order: Sequence[int],
                  margin: float = MARGIN_M, n_candidates: int = N_CANDIDATES) -> jax.Array:
  """Non-overlapping object poses, ``(O, 7)`` free-joint qpos.

  Objects are placed one at a time in ``order``; each draws ``n_candidates``
  positions uniformly in its box and yaws in its range, and keeps the first
  candidate whose yaw-rotated bounding box clears every object already placed
  on the same surface by ``margin`` (else the candidate with the largest
  clearance). A fixed number of draws keeps the shapes static under ``jit``.

  Args:
    key: PRNG key.
    st: the scene's arrays.
    lo, hi: ``(O, 2)`` box for each object's centre: world xy on the table,
      or in the support's body frame for an object resting on another.
    yaw_lo, yaw_hi: ``(O,)`` yaw range (rad): world yaw on the table, yaw
      relative to the support otherwise.
    support: static, per object the index of the object it rests on, or -1
      for the table. A support is placed before what rests on it.
    order: static placement order (every object once).
  """
  n_obj = len(st.object_names)
  half = jnp.asarray(st.obj_half)
  xy, yaw, ext = [None] * n_obj, [None] * n_obj, [None] * n_obj
  # One draw for everything (one PRNG call keeps the compiled program small).
  u_all = jax.random.uniform(key, (n_obj, n_candidates, 3), dtype=lo.dtype)
  placed: list[int] = []
  for i in order:
    u = u_all[i]
    local_xy = lo[i] + (hi[i] - lo[i]) * u[:, :2]
    local_yaw = yaw_lo[i] + (yaw_hi[i] - yaw_lo[i]) * u[:, 2]
    s = support[i]
    if s < 0:
      xy_c, yaw_c = local_xy, local_yaw
    else:
      if xy[s] is None:
        raise ValueError(f"object {st.object_names[s]!r} must be placed before what rests on it")
      c, sn = jnp.cos(yaw[s]), jnp.sin(yaw[s])
      xy_c = xy[s] + jnp.stack([c * local_xy[:, 0] - sn * local_xy[:, 1],
                                sn * local_xy[:, 0] + c * local_xy[:, 1]], axis=-1)
      yaw_c = yaw[s] + local_yaw
    ext_c = _extent(half[i, :2], yaw_c)
    clearance = jnp.full((n_candidates,), jnp.inf, dtype=lo.dtype)
    for j in placed:
      if support[j] != s:  # different surfaces: separated by their supports
        continue
      gap = jnp.abs(xy_c - xy[j]) - (ext_c + ext[j])  # boxes are apart if apart along x OR y
      clearance = jnp.minimum(clearance, jnp.max(gap, axis=-1))
    ok = clearance >= margin
    best = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(clearance))
    xy[i], yaw[i], ext[i] = xy_c[best], yaw_c[best], ext_c[best]
    placed.append(i)
  if sorted(placed) != list(range(n_obj)):
    raise ValueError(f"order {tuple(order)} must list every object once")
  z = [None] * n_obj
  for i in order:
    s = support[i]
    base = st.table_top_z if s < 0 else z[s] + st.obj_support_z[s]
    z[i] = base + half[i, 2]
  pos = jnp.stack([jnp.concatenate([xy[i], z[i][None]]) for i in range(n_obj)])
  yaws = jnp.stack(yaw)
  quat = jnp.stack([jnp.cos(0.5 * yaws), jnp.zeros_like(yaws), jnp.zeros_like(yaws), jnp.sin(0.5 * yaws)], -1)
  return jnp.concatenate([pos, quat], axis=-1)


class LayoutBuilder:
  """Per-object region / yaw arrays for :func:`sample_layout`, filled by name."""

  def __init__(self, st: scenes_lib.SceneStatic):
    self.st = st
    n = len(st.object_names)
    self.lo = [None] * n
    self.hi = [None] * n
    self.yaw = [(0.0, 0.0)] * n
    self.support = [-1] * n

  def region(self, name: str) -> tuple[jax.Array, jax.Array]:
    r = self.st.region_index(name)
    return jnp.asarray(self.st.region_lo[r]), jnp.asarray(self.st.region_hi[r])

  def on_table(self, obj: str, region, yaw=(-np.pi / 4, np.pi / 4)):
    """``region`` is a region name or a traced ``(lo, hi)`` pair."""
    i = self.st.object_index(obj)
    lo, hi = self.region(region) if isinstance(region, str) else region
    self.lo[i], self.hi[i], self.yaw[i] = lo, hi, yaw

  def on(self, obj: str, support: str, lo, hi, yaw=(0.0, 0.0)):
    i = self.st.object_index(obj)
    self.lo[i], self.hi[i], self.yaw[i] = jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32), yaw
    self.support[i] = self.st.object_index(support)

  def sample(self, key, order: Sequence[str], tray_choice=(None, None)) -> jax.Array:
    """Sample the layout. ``tray_choice = (index, {obj: (lo, hi[, yaw])})``: object
    the object ``index`` (traced) (traced) rests on the tray in the given local box (and
    yaw range relative to the tray, default +-0.05 rad) instead; both variants are
    sampled and the chosen one kept (static shapes)."""
    missing = [n for n, lo in zip(self.st.object_names, self.lo) if lo is None]
    if missing:
      raise ValueError(f"no placement for {missing}")
    lo = jnp.stack([jnp.asarray(x, jnp.float32) for x in self.lo])
    hi = jnp.stack([jnp.asarray(x, jnp.float32) for x in self.hi])
    yaw = np.asarray(self.yaw, np.float32)
    idx = [self.st.object_index(n) for n in order]
    which, local = tray_choice
    if which is None:
      return sample_layout(key, self.st, lo, hi, jnp.asarray(yaw[:, 0]), jnp.asarray(yaw[:, 1]),
                           tuple(self.support), idx)
    tray = self.st.object_index("tray")
    variants = []
    for i, (l_lo, l_hi, *l_yaw) in local.items():
      support = list(self.support)
      support[i] = tray
      v_lo, v_hi, v_yaw = lo.at[i].set(l_lo), hi.at[i].set(l_hi), yaw.copy()
      v_yaw[i] = l_yaw[0] if l_yaw else (-0.05, 0.05)
      variants.append(sample_layout(key, self.st, v_lo, v_hi, jnp.asarray(v_yaw[:, 0]), jnp.asarray(v_yaw[:, 1]),
                                    tuple(support), idx))
    return jnp.stack(variants)[which]


def select(index: jax.Array, options: Sequence[tuple[jax.Array, jax.Array]]) -> tuple[jax.Array, jax.Array]:
  """The ``(lo, hi)`` region ``options[index]`` for a traced integer ``index``."""
  lo = jnp.stack([o[0] for o in options])
  hi = jnp.stack([o[1] for o in options])
  return lo[index], hi[index]


def side_of_first(choice: jax.Array, side: jax.Array) -> jax.Array:
  """Side (0 left) of object 0 of a pair such that object ``choice`` (0/1) ends up on ``side``;
  the other object goes opposite."""
  return jnp.where(choice == 0, side, 1 - side).astype(jnp.int32)
