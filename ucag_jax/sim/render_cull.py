"""Which geoms can a tile of rays hit: per-tile culling for :mod:`ucag_jax.sim.render`.

The image is cut into square tiles of pixels. Every geom of one type group
(all boxes, all capsules, ...) is bounded by a sphere and by a box; a tile
keeps a geom as a candidate only when both can meet one of the tile's rays.
Planes (unbounded), meshes and types with fewer than :data:`MIN_GROUP` geoms
are tested by every ray (:func:`cull_plan`). The
candidate (tile, geom) pairs of a view are compacted into one list and run in
chunks of a fixed size M, so the ray tests cost M x Q per chunk, not P x G,
and temporaries are bounded by the chunk, whatever the number of geoms. A
``lax.while_loop`` runs as many chunks as the view has pairs: the result is
exact for any M (a small M only costs more chunks), and shapes stay static
under ``jit`` and ``vmap`` (a vmapped loop runs the most chunks any batch
element needs).

Culling is conservative: a geom that a ray can hit is never dropped. Each
test widens the sphere by :data:`MARGIN_REL` and :data:`MARGIN_M`, far above
float32 rounding of the ray tests (~1e-6 m at metre scale).

* Primary rays (:func:`frustum_mask`) leave the camera centre; a tile's rays
  lie in the wedge bounded by its extreme pixel directions, so a sphere is a
  candidate if it is not wholly outside one of the wedge's four planes or
  behind the camera. A camera inside a sphere keeps it everywhere.
  :func:`box_frustum_mask` projects a box's corners onto the image plane
  (boxes reaching behind the camera plane are kept everywhere).
* Shadow rays (:func:`light_mask`) are parallel (directional lights) and start
  at surface points; a sphere is a candidate if its disc, seen along the
  light, overlaps the box of the tile's start points and it is not wholly
  behind all of them.

Shape legend (this module): T tiles, Q = t * t pixels a tile, N geoms of one
group, M pairs a chunk; P = S * S pixels, t the tile side.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

#: Relative widening of every bounding sphere.
MARGIN_REL = 1e-3
#: Absolute widening of every bounding sphere (metres).
MARGIN_M = 1e-4
#: "No geom" priority: larger than any geom's rank.
NO_PRIO = np.iinfo(np.int32).max
#: Hits this close (relative, plus :data:`TIE_ABS`) to the nearest count as a
#: possible tie (coincident surfaces), where float rounding picks the geom.
TIE_REL = 1e-5
TIE_ABS = 1e-6

_T = mujoco.mjtGeom
_PLANE, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = (
    int(x) for x in (_T.mjGEOM_PLANE, _T.mjGEOM_SPHERE, _T.mjGEOM_CAPSULE, _T.mjGEOM_ELLIPSOID,
                     _T.mjGEOM_CYLINDER, _T.mjGEOM_BOX, _T.mjGEOM_MESH))
# mjx.ray tests types in this order and keeps the first minimum; the renderer's
# cylinder test then wins only when strictly nearer. A geom's rank in this order
# breaks ties the same way in the culled search.
RANK_TYPES = (_PLANE, _SPHERE, _CAPSULE, _ELLIPSOID, _BOX, _MESH, _CYLINDER)
#: Tested by every ray: planes are unbounded; meshes keep mjx.ray's
#: per-triangle test (no scene here has one).
DENSE_TYPES = (_PLANE, _MESH)
#: Culled per tile, one group per type.
CULLED_TYPES = (_SPHERE, _CAPSULE, _ELLIPSOID, _BOX, _CYLINDER)
#: A type with fewer geoms than this is tested by every ray instead: culling
#: it would save less than its candidate search and loop cost (and compile).
MIN_GROUP = 3


# ---- static plan ---------------------------------------------------------------------
class CullPlan(NamedTuple):
  """Static geom tables of the culled search (NumPy).

  Attributes:
    rank: ``(G,)`` int32 tie-break order (:data:`NO_PRIO`: never drawn).
    gid_of_rank: ``(R,)`` int32 geom of each rank.
    dense_ids: ``(D,)`` int32 geoms every ray tests: planes, meshes, and
      the types with fewer than ``min_group`` geoms.
    groups: ``(geom type, ids (N,) int32)`` per culled type.
  """

  rank: np.ndarray
  gid_of_rank: np.ndarray
  dense_ids: np.ndarray
  groups: tuple[tuple[int, np.ndarray], ...]


def cull_plan(geom_type_G: np.ndarray, keep_G: np.ndarray, min_group: int = MIN_GROUP) -> CullPlan:
  """The plan for geoms of types ``geom_type_G (G,)`` that pass ``keep_G (G,)`` bool."""
  gtype = np.asarray(geom_type_G)
  ordered = [np.flatnonzero(keep_G & (gtype == t)) for t in RANK_TYPES]
  gid_of_rank = np.concatenate(ordered).astype(np.int32)
  rank = np.full(gtype.shape[0], NO_PRIO, np.int32)
  rank[gid_of_rank] = np.arange(gid_of_rank.size, dtype=np.int32)
  by_type = dict(zip(RANK_TYPES, ordered))
  culled = [t for t in CULLED_TYPES if by_type[t].size >= max(1, min_group)]
  dense = np.sort(np.concatenate([by_type[t] for t in RANK_TYPES if t not in culled])).astype(np.int32)
  return CullPlan(rank, gid_of_rank, dense, tuple((t, by_type[t].astype(np.int32)) for t in culled))


def bounding_radius(gtype: int, size_Nx3: jax.Array) -> jax.Array:
  """``(N,)`` radius of a sphere about the geom origin that holds each geom of type ``gtype``.

  ``size_Nx3 (N, 3)``: MuJoCo geom sizes (metres), traced (sizes may be randomised).
  """
  s = size_Nx3
  if gtype == _SPHERE:
    return s[:, 0]
  if gtype == _CAPSULE:
    return s[:, 0] + s[:, 1]
  if gtype == _ELLIPSOID:
    return jnp.max(s, axis=-1)
  if gtype == _CYLINDER:
    return jnp.sqrt(s[:, 0] * s[:, 0] + s[:, 1] * s[:, 1])
  if gtype == _BOX:
    return jnp.sqrt(jnp.sum(s * s, axis=-1))
  raise ValueError(f"no bounding sphere for geom type {gtype}")


def half_extents(gtype: int, size_Nx3: jax.Array) -> jax.Array:
  """``(N, 3)`` half extents of a box in the geom frame that holds each geom of type ``gtype``."""
  s = size_Nx3
  if gtype in (_SPHERE,):
    return jnp.repeat(s[:, :1], 3, axis=1)
  if gtype == _CAPSULE:
    return jnp.stack([s[:, 0], s[:, 0], s[:, 0] + s[:, 1]], axis=1)
  if gtype == _CYLINDER:
    return jnp.stack([s[:, 0], s[:, 0], s[:, 1]], axis=1)
  if gtype in (_ELLIPSOID, _BOX):
    return s
  raise ValueError(f"no bounding box for geom type {gtype}")


# ---- tiles ---------------------------------------------------------------------------
def tile_side(size: int, tile_px: int) -> int:
  """The largest tile side t <= ``tile_px`` that divides the image side ``size``."""
  return max(t for t in range(1, max(1, min(tile_px, size)) + 1) if size % t == 0)


def to_tiles(x_SxSxC: jax.Array, t: int) -> jax.Array:
  """``(S, S, *C) -> (T, Q, *C)``: tiles row-major, pixels row-major inside a tile."""
  S, rest = x_SxSxC.shape[0], x_SxSxC.shape[2:]
  n = S // t
  x = x_SxSxC.reshape(n, t, n, t, *rest)
  x = jnp.moveaxis(x, 2, 1)  # (tile row, tile col, row in tile, col in tile, ...)
  return x.reshape(n * n, t * t, *rest)


def from_tiles(x_TxQxC: jax.Array, size: int) -> jax.Array:
  """Inverse of :func:`to_tiles`: ``(T, Q, *C) -> (S, S, *C)``."""
  T, Q, rest = x_TxQxC.shape[0], x_TxQxC.shape[1], x_TxQxC.shape[2:]
  n, t = round(T ** 0.5), round(Q ** 0.5)
  x = x_TxQxC.reshape(n, n, t, t, *rest)
  x = jnp.moveaxis(x, 1, 2)
  return x.reshape(size, size, *rest)


# ---- candidate masks ------------------------------------------------------------------
def _widen(r_N: jax.Array) -> jax.Array:
  return r_N * (1.0 + MARGIN_REL) + MARGIN_M


def frustum_mask(T_world_cam: jax.Array, c_world_Nx3: jax.Array, r_N: jax.Array,
                 dir_cam_TxQx3: jax.Array) -> jax.Array:
  """Tiles whose primary rays may hit each bounding sphere. -> ``(T, N)`` bool.

  Args:
    T_world_cam: ``(4, 4)`` camera pose; rays leave its origin along
      ``R_world_cam @ dir_cam`` at parameters x >= 0.
    c_world_Nx3: ``(N, 3)`` sphere centres, world frame (metres).
    r_N: ``(N,)`` sphere radii (metres).
    dir_cam_TxQx3: ``(T, Q, 3)`` camera-frame ray directions with z = 1.
  """
  R, pnt = T_world_cam[:3, :3], T_world_cam[:3, 3]
  rel_Nx3 = c_world_Nx3 - pnt
  c_Nx3 = rel_Nx3 @ R  # R^T (c - pnt): camera-frame centres
  # R^T stands for R^-1; where R is not quite orthonormal, widen by the error.
  ortho_err = jnp.sqrt(jnp.sum(jnp.square(R.T @ R - jnp.eye(3, dtype=R.dtype))))
  r_N = _widen(r_N) + 2.0 * ortho_err * jnp.sqrt(jnp.sum(rel_Nx3 * rel_Nx3, -1))
  lo_Tx2 = jnp.min(dir_cam_TxQx3[..., :2], axis=1)
  hi_Tx2 = jnp.max(dir_cam_TxQx3[..., :2], axis=1)
  cz_N = c_Nx3[:, 2]
  keep_TxN = jnp.broadcast_to(cz_N + r_N >= 0.0, (lo_Tx2.shape[0], cz_N.shape[0]))
  for axis in (0, 1):
    for a_T, sign in ((lo_Tx2[:, axis], 1.0), (hi_Tx2[:, axis], -1.0)):
      # Plane through the origin spanned by the other image axis and (a, ., 1);
      # the wedge lies on the side sign * (c_axis - a c_z) >= 0.
      dist_TxN = sign * (c_Nx3[None, :, axis] - a_T[:, None] * cz_N[None]) / jnp.sqrt(1.0 + a_T * a_T)[:, None]
      keep_TxN &= dist_TxN >= -r_N[None]
  return keep_TxN


_CORNERS_8x3 = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)


def box_frustum_mask(T_world_cam: jax.Array, xpos_Nx3: jax.Array, xmat_Nx3x3: jax.Array, half_Nx3: jax.Array,
                     dir_cam_TxQx3: jax.Array) -> jax.Array:
  """Tiles whose primary rays may hit each oriented box. -> ``(T, N)`` bool.

  Tighter than :func:`frustum_mask` for flat or long geoms: the box's eight
  corners are projected onto the image plane (z = 1) and the tile's ray
  bounds must overlap their bounding rectangle. A box reaching behind the
  camera plane is kept everywhere (use it beside :func:`frustum_mask`).

  Args:
    T_world_cam: ``(4, 4)`` camera pose. xpos_Nx3, xmat_Nx3x3: box centres and
      rotations ``R_world_box`` (metres). half_Nx3: ``(N, 3)`` half extents.
    dir_cam_TxQx3: ``(T, Q, 3)`` camera-frame ray directions with z = 1.
  """
  R, pnt = T_world_cam[:3, :3], T_world_cam[:3, 3]
  half = half_Nx3 * (1.0 + MARGIN_REL) + MARGIN_M
  corners_Nx8x3 = xpos_Nx3[:, None] + jnp.einsum("nij,nkj->nki", xmat_Nx3x3, _CORNERS_8x3[None] * half[:, None])
  c_Nx8x3 = (corners_Nx8x3 - pnt) @ R
  z = c_Nx8x3[..., 2]
  in_front_N = jnp.all(z > 0.0, axis=1)
  # Where R is not quite orthonormal the projection is not exact: keep the box everywhere.
  ortho_ok = jnp.sum(jnp.square(R.T @ R - jnp.eye(3, dtype=R.dtype))) < 1e-8
  uv_Nx8x2 = c_Nx8x3[..., :2] / jnp.where(z > 0.0, z, 1.0)[..., None]
  eps = 1e-4  # on the image plane: 1e-4 of the focal length
  lo_Nx2, hi_Nx2 = jnp.min(uv_Nx8x2, axis=1) - eps, jnp.max(uv_Nx8x2, axis=1) + eps
  t_lo_Tx2 = jnp.min(dir_cam_TxQx3[..., :2], axis=1)
  t_hi_Tx2 = jnp.max(dir_cam_TxQx3[..., :2], axis=1)
  overlap_TxN = jnp.all((lo_Nx2[None] <= t_hi_Tx2[:, None]) & (hi_Nx2[None] >= t_lo_Tx2[:, None]), axis=-1)
  return overlap_TxN | ~(in_front_N & ortho_ok)[None]


def _basis_along(w_3: jax.Array) -> jax.Array:
  """``(3, 3)`` rows e1, e2, w/|w|: an orthonormal basis whose third axis is ``w (3,)``."""
  w = w_3 / jnp.sqrt(jnp.sum(w_3 * w_3))
  k = jnp.argmin(jnp.abs(w))  # the world axis least aligned with w
  a = jnp.where(jnp.arange(3) == k, 1.0, 0.0).astype(w.dtype)
  e1 = jnp.cross(w, a)
  e1 = e1 / jnp.sqrt(jnp.sum(e1 * e1))
  return jnp.stack([e1, jnp.cross(w, e1), w])


def light_mask(c_world_Nx3: jax.Array, r_N: jax.Array, p_world_TxQx3: jax.Array, valid_TxQ: jax.Array,
               w_world_3: jax.Array) -> jax.Array:
  """Tiles whose parallel rays ``p + x w, x >= 0`` may hit each sphere. -> ``(T, N)`` bool.

  Args:
    c_world_Nx3: ``(N, 3)`` sphere centres; r_N: ``(N,)`` radii (metres).
    p_world_TxQx3: ``(T, Q, 3)`` ray origins, world frame.
    valid_TxQ: ``(T, Q)`` bool, the rays whose answer is used (others are
      ignored; a tile without any keeps no geom).
    w_world_3: ``(3,)`` the common ray direction (any non-zero length).
  """
  B = _basis_along(w_world_3)
  c_Nx3 = c_world_Nx3 @ B.T
  q_TxQx3 = p_world_TxQx3 @ B.T
  v = valid_TxQ[..., None]
  lo_Tx3 = jnp.min(jnp.where(v, q_TxQx3, jnp.inf), axis=1)
  hi_Tx3 = jnp.max(jnp.where(v, q_TxQx3, -jnp.inf), axis=1)
  r = _widen(r_N)[None]
  c = c_Nx3[None]
  keep = (c[..., 0] + r >= lo_Tx3[:, None, 0]) & (c[..., 0] - r <= hi_Tx3[:, None, 0])
  keep &= (c[..., 1] + r >= lo_Tx3[:, None, 1]) & (c[..., 1] - r <= hi_Tx3[:, None, 1])
  return keep & (c[..., 2] + r >= lo_Tx3[:, None, 2])  # not wholly behind every start point


# ---- chunked candidate pairs -------------------------------------------------------------
def _pairs(mask_TxN: jax.Array, budget: int) -> tuple[jax.Array, jax.Array, int]:
  """Flat (tile-major) indices of the candidate pairs, padded to whole chunks, their count, and M."""
  T, N = mask_TxN.shape
  M = max(1, min(int(budget), T * N))
  n_chunks = -(-(T * N) // M)
  flat = mask_TxN.reshape(-1)
  (idx,) = jnp.nonzero(flat, size=n_chunks * M, fill_value=0)
  return idx.astype(jnp.int32), jnp.sum(flat, dtype=jnp.int32), M


def _within_tie(lo: jax.Array, x: jax.Array) -> jax.Array:
  """``x`` finite and within the tie tolerance above ``lo <= x``."""
  return jnp.isfinite(x) & (x <= lo + (TIE_REL * jnp.abs(lo) + TIE_ABS))


def nearest(mask_TxN: jax.Array, budget: int, hit_fn: Callable[[jax.Array, jax.Array], jax.Array],
            prio_N: jax.Array, best_d_TxQ: jax.Array, best_p_TxQ: jax.Array,
            tie_TxQ: jax.Array | None = None) -> tuple[jax.Array, jax.Array, jax.Array | None]:
  """Fold the nearest hits of the candidate pairs into the running best, exactly.

  The best is the lexicographic minimum of (hit parameter, priority), so ties
  go to the lower priority whatever the order pairs run in. Given a tie flag,
  it also tracks whether some other hit lies within the tie tolerance of the
  best (one more scatter a chunk).

  Args:
    mask_TxN: ``(T, N)`` candidate pairs.
    budget: pairs a chunk (M, static).
    hit_fn: ``(tile_M (M,), geom_M (M,)) -> (M, Q)`` hit parameters of the
      tiles' rays against those geoms (inf on a miss), indices into T and N.
    prio_N: ``(N,)`` int32 priority of each geom (unique, < :data:`NO_PRIO`).
    best_d_TxQ: ``(T, Q)`` running best parameter (inf: none yet).
    best_p_TxQ: ``(T, Q)`` int32 its priority (:data:`NO_PRIO`: none).
    tie_TxQ: ``(T, Q)`` bool running tie flag, or None not to track ties.

  Returns:
    The updated ``(best_d (T, Q), best_p (T, Q), tie (T, Q) or None)``.
  """
  track = tie_TxQ is not None
  T, N = mask_TxN.shape
  idx, count, M = _pairs(mask_TxN, budget)

  def body(state):
    c, bd, bp, bt = state
    sl = jax.lax.dynamic_slice_in_dim(idx, c * M, M)
    valid_M = c * M + jnp.arange(M, dtype=jnp.int32) < count
    tile_M, geom_M = sl // N, sl % N
    d_MxQ = jnp.where(valid_M[:, None], hit_fn(tile_M, geom_M), jnp.inf)
    cd = jnp.full(bd.shape, jnp.inf, bd.dtype).at[tile_M].min(d_MxQ)
    cd_MxQ = cd[tile_M]
    p_MxQ = jnp.where((d_MxQ == cd_MxQ) & jnp.isfinite(d_MxQ), prio_N[geom_M][:, None], NO_PRIO)
    cp = jnp.full(bp.shape, NO_PRIO, jnp.int32).at[tile_M].min(p_MxQ)
    take = (cd < bd) | ((cd == bd) & (cp < bp))
    if track:
      n_near = jnp.zeros(bp.shape, jnp.int32).at[tile_M].add(_within_tie(cd_MxQ, d_MxQ).astype(jnp.int32))
      # Another hit near the new best: the loser of this merge, or one near either side's best.
      bt = _within_tie(jnp.minimum(bd, cd), jnp.maximum(bd, cd)) | jnp.where(take, n_near >= 2, bt)
    return c + 1, jnp.where(take, cd, bd), jnp.where(take, cp, bp), bt

  tie0 = tie_TxQ if track else jnp.zeros((), bool)
  _, best_d, best_p, tie = jax.lax.while_loop(lambda s: s[0] * M < count, body,
                                              (jnp.zeros((), jnp.int32), best_d_TxQ, best_p_TxQ, tie0))
  return best_d, best_p, tie if track else None


def refine(flag_P: jax.Array, budget: int, fn: Callable[[jax.Array], tuple[jax.Array, ...]],
           values: tuple[jax.Array, ...]) -> tuple[jax.Array, ...]:
  """Recompute the flagged entries of ``values`` with ``fn``, ``budget`` entries a chunk.

  Args:
    flag_P: ``(P,)`` bool, the entries to recompute.
    budget: entries a chunk (static).
    fn: ``idx (F,) int32 -> tuple of (F,)`` arrays, the new values at ``idx``.
    values: tuple of ``(P,)`` arrays.
  """
  P = flag_P.shape[0]
  F = max(1, min(int(budget), P))
  n_chunks = -(-P // F)
  (idx,) = jnp.nonzero(flag_P, size=n_chunks * F, fill_value=0)
  idx = idx.astype(jnp.int32)
  count = jnp.sum(flag_P, dtype=jnp.int32)

  def body(state):
    c, vals = state
    sl = jax.lax.dynamic_slice_in_dim(idx, c * F, F)
    valid = c * F + jnp.arange(F, dtype=jnp.int32) < count
    new = fn(sl)
    dest = jnp.where(valid, sl, P)  # out of range: dropped
    return c + 1, tuple(v.at[dest].set(n.astype(v.dtype), mode="drop") for v, n in zip(vals, new))

  return jax.lax.while_loop(lambda s: s[0] * F < count, body, (jnp.zeros((), jnp.int32), tuple(values)))[1]


def any_hit(mask_TxN: jax.Array, budget: int, hit_fn: Callable[[jax.Array, jax.Array], jax.Array],
            hit_TxQ: jax.Array) -> jax.Array:
  """``hit_TxQ (T, Q)`` bool, or-ed with whether any candidate pair's ray hits.

  Arguments as :func:`nearest`; ``hit_fn`` returns ``(M, Q)`` hit parameters
  (inf on a miss).
  """
  T, N = mask_TxN.shape
  idx, count, M = _pairs(mask_TxN, budget)

  def body(state):
    c, hit = state
    sl = jax.lax.dynamic_slice_in_dim(idx, c * M, M)
    valid_M = c * M + jnp.arange(M, dtype=jnp.int32) < count
    tile_M, geom_M = sl // N, sl % N
    h_MxQ = (valid_M[:, None] & (hit_fn(tile_M, geom_M) < jnp.inf)).astype(jnp.int32)
    return c + 1, hit | (jnp.zeros(hit.shape, jnp.int32).at[tile_M].max(h_MxQ) > 0)

  return jax.lax.while_loop(lambda s: s[0] * M < count, body, (jnp.zeros((), jnp.int32), hit_TxQ))[1]
