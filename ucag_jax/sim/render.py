"""Batched ray-cast renderer on ``mjx.ray``: RGB, depth and geom-id images.

Written for one camera and one scene state; ``jax.vmap`` over environments and
views at the call site (see ``tests/test_render.py``). The core takes geom
poses, not an MJX ``Data``, so the same renderer serves both backends:

* MJX: ``render_mjx(rm, cfg, d, cam_id)``, or ``render(rm, cfg, d.geom_xpos,
  d.geom_xmat, T_world_cam, K)`` for any camera;
* C MuJoCo: ``render_mjdata(rm, cfg, mj_data, cam_id)``, or the core with
  ``poses_from_mjdata(mj_data)``.

No ``mjx.put_model`` is needed (it refuses some collision pairs, e.g.
cylinder-box): :class:`RenderModel` holds exactly what ``mjx.ray`` (mujoco-mjx
3.17) reads from a model, and a two-field stand-in replaces ``Data`` (``ray``
reads only ``geom_xpos`` and ``geom_xmat``).

Conventions:

* camera frame is OpenCV (x right, y down, z forward), ``T_world_cam (4, 4)``
  maps camera-frame points to world; intrinsics ``K (3, 3)``;
* pixel ``(i, j)`` (row, column) is sampled at its centre ``uv = (j + 0.5,
  i + 0.5)``, matching :func:`ucag_jax.geometry.intrinsics_from_fovy`;
* depth is metres along the optical axis (camera-frame z), not along the ray;
  ``RenderConfig.far_depth_m`` (default ``inf``) where nothing is hit;
* ``Lights.dir_world`` is the direction light travels (MuJoCo's ``light_dir``).

Images do not test every ray against every geom: the image is cut into
tiles, and each tile's rays meet only the geoms whose bounding spheres can
reach it (:mod:`.render_cull`; shadow rays likewise, per light). Planes and
meshes are tested by every ray. The search is exact (same hits, same
tie-breaks as ``mjx.ray``) and its temporaries scale with the candidate pairs
run per chunk, not with pixels x geoms; ``RenderConfig(cull=False)`` keeps
the exhaustive renderer as the reference.

Shape legend (this module): B batch, K views (not the intrinsics argument
``K``), S image side in pixels, P = S * S pixels, G geoms, L lights, C cameras.

Shading is Lambertian: ``albedo * (ambient + sum_l intensity_l * rgb_l *
max(0, n . -dir_l) * lit_l)``, clipped to [0, 1], with ``lit_l`` from an
optional shadow ray per light. Geom alpha 0 is invisible (as in ``mj_ray``);
other alpha is drawn opaque. Textures are ignored. Geom types: plane, sphere,
capsule, ellipsoid, box and mesh through ``mjx.ray``; cylinders by a ray test
here (``mjx.ray`` 3.17 skips them); heightfields and SDFs are not drawn. Meshes
get a normal facing the ray (flat), since ``mjx.ray`` does not say which face
was hit.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax.sim import render_cull
from ucag_jax.sim import render_primitives as prim

_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)


# ---- configuration ------------------------------------------------------------------
@_pytree.dataclass
class Lights:
  """Directional lights (all leaves, so lighting can be randomised under vmap).

  Attributes:
    dir_world: ``(L, 3)`` unit direction each light travels, world frame.
    rgb: ``(L, 3)`` light colours in [0, 1].
    intensity: ``(L,)`` scale on each light's colour.
    ambient_rgb: ``(3,)`` ambient term added to every lit surface.
  """

  dir_world: jax.Array
  rgb: jax.Array
  intensity: jax.Array
  ambient_rgb: jax.Array

  @staticmethod
  def default() -> "Lights":
    """One white key light from above and behind-left, ambient 0.25. ``L = 1``."""
    return Lights.create(dir_world=np.array([[0.3, 0.3, -1.0]]), rgb=np.ones((1, 3)), intensity=np.array([0.75]),
                         ambient_rgb=np.full(3, 0.25))

  @staticmethod
  def create(dir_world: Any, rgb: Any, intensity: Any, ambient_rgb: Any) -> "Lights":
    """Normalises ``dir_world (L, 3)`` and casts everything to float32."""
    d = np.asarray(dir_world, np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))
    return Lights(dir_world=f32(d), rgb=f32(np.reshape(rgb, (-1, 3))), intensity=f32(np.reshape(intensity, (-1,))),
                  ambient_rgb=f32(np.reshape(ambient_rgb, (3,))))

  @staticmethod
  def from_mujoco(model: mujoco.MjModel, data: mujoco.MjData | None = None) -> "Lights":
    """The model's active lights, each treated as directional along its ``dir``.

    Uses ``data.light_xdir`` when ``data`` is given (moving lights), else
    ``model.light_dir`` (right for lights fixed to the world). Colours are
    ``light_diffuse``; ambient is the headlight's plus every light's
    ``light_ambient``. Spot and point lights become directional (no falloff).
    A model without active lights gets :meth:`default`.
    """
    active = np.asarray(model.light_active, bool).reshape(-1) if model.nlight else np.zeros(0, bool)
    if not active.any():
      return Lights.default()
    dirs = np.asarray(data.light_xdir if data is not None else model.light_dir).reshape(-1, 3)[active]
    ambient = np.asarray(model.vis.headlight.ambient) + np.asarray(model.light_ambient)[active].sum(0)
    return Lights.create(dir_world=dirs, rgb=np.asarray(model.light_diffuse)[active], intensity=np.ones(len(dirs)),
                         ambient_rgb=np.clip(ambient, 0.0, 1.0))


@_pytree.dataclass
class RenderConfig:
  """What to render. Leaves: ``lights``, ``background_rgb``; the rest is static.

  Attributes:
    lights: :class:`Lights`.
    background_rgb: ``(3,)`` colour in [0, 1] where no geom is hit.
    size: image side S in pixels (square images).
    shadows: cast one shadow ray per light and pixel (L more rays a pixel).
    far_depth_m: depth written where no geom is hit.
    shadow_eps_m: shadow rays start this far off the surface, along its normal.
    geomgroup: ``()`` for all geom groups, else 6 flags (1 = draw that group).
    cull: test each tile of rays only against the geoms whose bounding
      spheres can reach it (:mod:`.render_cull`); False tests every ray
      against every geom (the reference; same images).
    tile_px: culling tile side in pixels (the largest divisor of ``size`` up to this).
    pairs_per_tile: culling work per chunk: tiles x this many (tile, geom)
      pairs of each geom type; a view with more candidates runs more chunks,
      so any value gives the same image.
    recast_ties: re-cast exhaustively (as with ``cull=False``) the pixels where
      two hits lie within :data:`.render_cull.TIE_REL` of each other
      (coincident surfaces), so that float rounding picks their geom as it
      does there. On XLA:CPU the culled search already rounds as the
      exhaustive one does (tested); this is for backends where it may not.
      Doubles the compile time.
  """

  lights: Lights = dataclasses.field(default_factory=Lights.default)
  background_rgb: jax.Array = dataclasses.field(default_factory=lambda: jnp.array([0.45, 0.55, 0.7], jnp.float32))
  size: int = _pytree.static_field(default=64)
  shadows: bool = _pytree.static_field(default=False)
  far_depth_m: float = _pytree.static_field(default=float("inf"))
  shadow_eps_m: float = _pytree.static_field(default=1e-4)
  geomgroup: tuple[int, ...] = _pytree.static_field(default=())
  cull: bool = _pytree.static_field(default=True)
  tile_px: int = _pytree.static_field(default=8)
  pairs_per_tile: int = _pytree.static_field(default=2)
  recast_ties: bool = _pytree.static_field(default=False)


class _GeomStatics:
  """Integer geometry tables ``mjx.ray`` indexes with NumPy (tree metadata).

  Hashed and compared by content, so a :class:`RenderModel` can cross ``jit``.
  """

  _FIELDS = ("geom_type", "geom_bodyid", "body_weldid", "geom_group", "geom_dataid", "mesh_faceadr", "mesh_vertadr",
             "mesh_face", "mesh_vert")

  def __init__(self, model: Any):
    for name in self._FIELDS:
      setattr(self, name, np.array(getattr(model, name)))
    self.nmeshface = int(model.nmeshface)
    self.nmeshvert = int(model.nmeshvert)
    self._key = tuple((n, getattr(self, n).dtype.str, getattr(self, n).shape, getattr(self, n).tobytes())
                      for n in self._FIELDS) + (self.nmeshface, self.nmeshvert)
    self._hash = hash(self._key)

  def __hash__(self) -> int:
    return self._hash

  def __eq__(self, other: object) -> bool:
    return isinstance(other, _GeomStatics) and self._key == other._key


@_pytree.dataclass
class RenderModel:
  """What the renderer needs from a MuJoCo model (``MjModel`` or ``mjx.Model``).

  Attributes:
    geom_rgba: ``(G, 4)`` drawn colour: the material's rgba when the geom has a
      material and its own rgba is MuJoCo's default (0.5, 0.5, 0.5, 1), else
      the geom's (MuJoCo's rule). A leaf, so colours can be randomised.
    geom_size: ``(G, 3)`` MuJoCo geom sizes (metres).
    cam_fovy_rad: ``(C,)`` vertical field of view of each model camera.
    statics: integer tables (geom types, bodies, groups, meshes), static.
  """

  geom_rgba: jax.Array
  geom_size: jax.Array
  cam_fovy_rad: jax.Array
  statics: _GeomStatics = _pytree.static_field()

  @staticmethod
  def from_mujoco(model: Any) -> "RenderModel":
    """Build from ``mujoco.MjModel`` or ``mjx.Model`` (anything with those fields)."""
    rgba = np.array(model.geom_rgba, np.float32)
    matid = np.asarray(model.geom_matid).astype(np.int64)
    mat_rgba = np.asarray(model.mat_rgba, np.float32).reshape(-1, 4)
    use_mat = (matid >= 0) & np.all(rgba == _DEFAULT_GEOM_RGBA, axis=-1)
    rgba[use_mat] = mat_rgba[matid[use_mat]]
    return RenderModel(geom_rgba=jnp.asarray(rgba), geom_size=jnp.asarray(np.asarray(model.geom_size, np.float32)),
                       cam_fovy_rad=jnp.asarray(np.deg2rad(np.asarray(model.cam_fovy, np.float32))),
                       statics=_GeomStatics(model))


@_pytree.dataclass
class Frame:
  """One rendered view.

  Attributes:
    rgb: ``(S, S, 3)`` uint8.
    depth_m: ``(S, S)`` float32, camera-frame z in metres; ``far_depth_m`` on a miss.
    geom_id: ``(S, S)`` int32 geom hit at each pixel, -1 on a miss.
  """

  rgb: jax.Array
  depth_m: jax.Array
  geom_id: jax.Array


# ---- rays ---------------------------------------------------------------------------
class _RayModel(NamedTuple):
  """The model fields ``mjx.ray`` (3.17) reads; built inside traced code."""

  geom_type: np.ndarray
  geom_bodyid: np.ndarray
  body_weldid: np.ndarray
  geom_group: np.ndarray
  geom_dataid: np.ndarray
  mesh_faceadr: np.ndarray
  mesh_vertadr: np.ndarray
  mesh_face: np.ndarray
  mesh_vert: np.ndarray
  nmeshface: int
  nmeshvert: int
  geom_size: jax.Array
  geom_rgba: jax.Array
  geom_matid: np.ndarray
  mat_rgba: np.ndarray


class _GeomPoses(NamedTuple):
  """Stands in for ``mjx.Data``: ``mjx.ray`` reads only these two fields."""

  geom_xpos: jax.Array
  geom_xmat: jax.Array


def _ray_model(rm: RenderModel) -> _RayModel:
  st = rm.statics
  ngeom = st.geom_type.shape[0]
  # Colours are already resolved, so no geom has a material; one dummy row keeps
  # mjx.ray's `mat_rgba[geom_matid]` gather in bounds.
  return _RayModel(*(getattr(st, n) for n in _GeomStatics._FIELDS), st.nmeshface, st.nmeshvert,
                   geom_size=rm.geom_size, geom_rgba=rm.geom_rgba, geom_matid=np.full(ngeom, -1),
                   mat_rgba=np.ones((1, 4), np.float32))


def _geom_filter(rm: RenderModel, geomgroup: tuple[int, ...]) -> np.ndarray:
  """Static part of ``mjx.ray``'s geom filter (``flg_static=True``). ``(G,)`` bool."""
  return _filter_mask(rm.statics, geomgroup)


def _filter_mask(st: _GeomStatics, geomgroup: tuple[int, ...]) -> np.ndarray:
  keep = np.ones(st.geom_type.shape[0], bool)
  if geomgroup:
    keep &= np.asarray(geomgroup, bool)[np.clip(st.geom_group, 0, mujoco.mjNGROUP - 1)]
  return keep


def _nearest_dense(rm: RenderModel, geom_xpos: jax.Array, geom_xmat: jax.Array, pnt_world: jax.Array,
                   vec_world: jax.Array, geomgroup: tuple[int, ...],
                   ids: np.ndarray | None = None) -> tuple[jax.Array, jax.Array]:
  """``mjx.ray`` over every geom (or only ``ids (D,)``, static), then the cylinders.

  Returns ``(x (), geom_id ())``, inf / -1 on a miss.
  """
  if ids is None:
    model, poses, to_gid = _ray_model(rm), _GeomPoses(geom_xpos, geom_xmat), None
  else:
    st = rm.statics
    model = _RayModel(st.geom_type[ids], st.geom_bodyid[ids], st.body_weldid, st.geom_group[ids], st.geom_dataid[ids],
                      st.mesh_faceadr, st.mesh_vertadr, st.mesh_face, st.mesh_vert, st.nmeshface, st.nmeshvert,
                      geom_size=rm.geom_size[ids], geom_rgba=rm.geom_rgba[ids], geom_matid=np.full(ids.size, -1),
                      mat_rgba=np.ones((1, 4), np.float32))
    poses, to_gid = _GeomPoses(geom_xpos[ids], geom_xmat[ids]), jnp.asarray(ids, jnp.int32)
  dist, gid = mjx.ray(model, poses, pnt_world, vec_world, geomgroup=geomgroup)
  gid = gid.astype(jnp.int32)
  if to_gid is not None:
    gid = jnp.where(gid >= 0, to_gid[jnp.maximum(gid, 0)], -1)
  dist = jnp.where(gid >= 0, dist, jnp.inf)

  cyl = (rm.statics.geom_type == _CYLINDER) & _geom_filter(rm, geomgroup)
  if ids is not None:
    cyl &= np.isin(np.arange(cyl.size), ids)
  (cyl_ids,) = np.nonzero(cyl)
  if cyl_ids.size:  # mjx.ray 3.17 has no cylinder test
    R = geom_xmat[cyl_ids]
    p_loc = jnp.einsum("nji,nj->ni", R, pnt_world - geom_xpos[cyl_ids])
    v_loc = jnp.einsum("nji,j->ni", R, vec_world)
    cd = jax.vmap(prim.ray_cylinder)(rm.geom_size[cyl_ids], p_loc, v_loc)
    cd = jnp.where(rm.geom_rgba[cyl_ids, 3] != 0, cd, jnp.inf)
    k = jnp.argmin(cd)
    closer = cd[k] < dist
    dist = jnp.where(closer, cd[k], dist)
    gid = jnp.where(closer, jnp.asarray(cyl_ids, jnp.int32)[k], gid)
  return dist, gid


def _surface_normal(rm: RenderModel, geom_xpos: jax.Array, geom_xmat: jax.Array, pnt_world: jax.Array,
                    vec_world: jax.Array, dist: jax.Array, gid: jax.Array) -> jax.Array:
  """Unit world normal ``(3,)`` at the hit ``pnt + dist * vec`` on geom ``gid``, facing the ray; 0 on a miss."""
  hit = gid >= 0
  g = jnp.maximum(gid, 0)
  R = geom_xmat[g]
  p_world = pnt_world + jnp.where(hit, dist, 0.0) * vec_world
  gtype = jnp.asarray(rm.statics.geom_type)[g]
  n_loc = prim.normal_local(gtype, rm.geom_size[g], R.T @ (p_world - geom_xpos[g]), R.T @ vec_world)
  n = R @ n_loc
  n = jnp.where(jnp.dot(n, vec_world) > 0, -n, n)
  return jnp.where(hit, n, 0.0)


def cast_ray(rm: RenderModel, geom_xpos: jax.Array, geom_xmat: jax.Array, pnt_world: jax.Array, vec_world: jax.Array,
             geomgroup: tuple[int, ...] = ()) -> tuple[jax.Array, jax.Array, jax.Array]:
  """First geom hit by the ray ``pnt + x * vec, x >= 0`` (one ray; vmap for more).

  Tests the ray against every geom (images use culled tiles instead, same hits).

  Args:
    rm: :class:`RenderModel`.
    geom_xpos: ``(G, 3)`` geom positions, world frame (metres).
    geom_xmat: ``(G, 3, 3)`` geom rotations ``R_world_geom``.
    pnt_world: ``(3,)`` ray origin.
    vec_world: ``(3,)`` ray direction, need not be unit.
    geomgroup: ``()`` or 6 group flags, static.

  Returns:
    ``x ()`` the ray parameter of the hit in units of ``|vec|`` (inf on a
    miss), ``geom_id ()`` int32 (-1 on a miss), and ``normal_world (3,)`` the
    unit surface normal there, turned to face the ray origin (0 on a miss).
  """
  dist, gid = _nearest_dense(rm, geom_xpos, geom_xmat, pnt_world, vec_world, geomgroup)
  return dist, gid, _surface_normal(rm, geom_xpos, geom_xmat, pnt_world, vec_world, dist, gid)


# ---- culled rays (images) -------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _cull_plan(statics: _GeomStatics, geomgroup: tuple[int, ...]) -> render_cull.CullPlan:
  return render_cull.cull_plan(statics.geom_type, _filter_mask(statics, geomgroup))


def _nearest_culled(rm: RenderModel, cfg: RenderConfig, geom_xpos: jax.Array, geom_xmat: jax.Array,
                    T_world_cam: jax.Array, dir_cam_Px3: jax.Array, vec_Px3: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Same ``(x (P,), geom_id (P,))`` as :func:`_nearest_dense` on every primary ray, by culled tiles.

  With ``cfg.recast_ties``, pixels where a second hit lies within the tie
  tolerance of the nearest (coincident surfaces: float rounding decides which
  one wins) are re-cast against every geom with :func:`_nearest_dense`.
  """
  plan = _cull_plan(rm.statics, cfg.geomgroup)
  S = cfg.size
  if not plan.gid_of_rank.size:  # nothing can be drawn
    return jnp.full(S * S, jnp.inf, vec_Px3.dtype), jnp.full(S * S, -1, jnp.int32)
  t = render_cull.tile_side(S, cfg.tile_px)
  vec_TxQx3 = render_cull.to_tiles(vec_Px3.reshape(S, S, 3), t)
  dir_TxQx3 = render_cull.to_tiles(dir_cam_Px3.reshape(S, S, 3), t)
  T, Q = vec_TxQx3.shape[:2]
  pnt = T_world_cam[:3, 3]
  rank = jnp.asarray(plan.rank)
  best_d = jnp.full((T, Q), jnp.inf, vec_Px3.dtype)
  best_p = jnp.full((T, Q), render_cull.NO_PRIO, jnp.int32)
  tie = jnp.zeros((T, Q), bool) if cfg.recast_ties else None
  if plan.dense_ids.size:
    ray = lambda v: _nearest_dense(rm, geom_xpos, geom_xmat, pnt, v, cfg.geomgroup, plan.dense_ids)
    best_d, gid = jax.vmap(jax.vmap(ray))(vec_TxQx3)
    best_p = jnp.where(gid >= 0, rank[jnp.maximum(gid, 0)], render_cull.NO_PRIO)
  # Ray origins in every geom's frame, computed as mjx.ray computes them (so they round the same).
  pnt_loc_Gx3 = jax.vmap(lambda R, y: R.T @ (pnt - y))(geom_xmat, geom_xpos)
  for gtype, ids in plan.groups:
    ids_j = jnp.asarray(ids)
    xpos_N, xmat_N, size_N = geom_xpos[ids_j], geom_xmat[ids_j], rm.geom_size[ids_j]
    if gtype == _CYLINDER:  # as _nearest_dense computes them
      pnt_N = jnp.einsum("nji,nj->ni", xmat_N, pnt - xpos_N)
    else:
      pnt_N = pnt_loc_Gx3[ids_j]
    pre_fn, test = prim.PAIR_TESTS[gtype]
    pre_N = jax.vmap(pre_fn)(size_N, pnt_N)

    def hits(tile_M, geom_M, xmat_N=xmat_N, size_N=size_N, pnt_N=pnt_N, pre_N=pre_N, test=test):
      vec_loc_MxQx3 = prim.rotate_T(xmat_N[geom_M], vec_TxQx3[tile_M])
      pre_M = jax.tree.map(lambda x: x[geom_M], pre_N)
      return jax.vmap(lambda s, p, c, v: jax.vmap(lambda u: test(s, p, u, c))(v))(size_N[geom_M], pnt_N[geom_M],
                                                                                 pre_M, vec_loc_MxQx3)

    mask_TxN = render_cull.frustum_mask(T_world_cam, xpos_N, render_cull.bounding_radius(gtype, size_N), dir_TxQx3)
    mask_TxN &= render_cull.box_frustum_mask(T_world_cam, xpos_N, xmat_N, render_cull.half_extents(gtype, size_N),
                                             dir_TxQx3)
    mask_TxN &= (rm.geom_rgba[ids_j, 3] != 0)[None]
    budget = T * min(cfg.pairs_per_tile, ids.size)
    best_d, best_p, tie = render_cull.nearest(mask_TxN, budget, hits, rank[ids_j], best_d, best_p, tie)
  found = best_p < render_cull.NO_PRIO
  gid = jnp.where(found, jnp.asarray(plan.gid_of_rank)[jnp.where(found, best_p, 0)], -1)
  dist = jnp.where(found, best_d, jnp.inf)
  dist_P, gid_P = (render_cull.from_tiles(x, S).reshape(-1) for x in (dist, gid))
  if not cfg.recast_ties:
    return dist_P, gid_P
  tie_P = render_cull.from_tiles(tie, S).reshape(-1)
  recast = lambda idx: jax.vmap(lambda v: _nearest_dense(rm, geom_xpos, geom_xmat, pnt, v, cfg.geomgroup))(vec_Px3[idx])
  return render_cull.refine(tie_P, max(16, S * S // 32), recast, (dist_P, gid_P))


def _occluded_culled(rm: RenderModel, cfg: RenderConfig, geom_xpos: jax.Array, geom_xmat: jax.Array,
                     p_Px3: jax.Array, used_P: jax.Array, dir_world_Lx3: jax.Array) -> jax.Array:
  """``(P, L)`` bool: does the ray from ``p`` against each light's direction hit any geom.

  Same answer as ``cast_ray(p, -dir)[1] >= 0`` wherever ``used_P (P,)``;
  unused pixels (misses) get some answer.
  """
  plan = _cull_plan(rm.statics, cfg.geomgroup)
  S = cfg.size
  t = render_cull.tile_side(S, cfg.tile_px)
  p_TxQx3 = render_cull.to_tiles(p_Px3.reshape(S, S, 3), t)
  used_TxQ = render_cull.to_tiles(used_P.reshape(S, S), t)
  T, Q = used_TxQ.shape

  def one_light(dir_3):
    w = -dir_3
    hit_TxQ = jnp.zeros((T, Q), bool)
    if plan.dense_ids.size:
      ray = lambda p: _nearest_dense(rm, geom_xpos, geom_xmat, p, w, cfg.geomgroup, plan.dense_ids)
      hit_TxQ = jax.vmap(jax.vmap(lambda p: ray(p)[1] >= 0))(p_TxQx3)
    for gtype, ids in plan.groups:
      ids_j = jnp.asarray(ids)
      xpos_N, xmat_N, size_N = geom_xpos[ids_j], geom_xmat[ids_j], rm.geom_size[ids_j]
      vec_loc_Nx3 = jax.vmap(lambda R: R.T @ w)(xmat_N)
      test = prim.ray_test(gtype)

      def hits(tile_M, geom_M, xpos_N=xpos_N, xmat_N=xmat_N, size_N=size_N, vec_loc_Nx3=vec_loc_Nx3, test=test):
        pnt_loc_MxQx3 = jax.vmap(lambda R, y, p: jax.vmap(lambda u: R.T @ (u - y))(p))(
            xmat_N[geom_M], xpos_N[geom_M], p_TxQx3[tile_M])
        return jax.vmap(lambda s, p, v: jax.vmap(lambda u: test(s, u, v))(p))(size_N[geom_M], pnt_loc_MxQx3,
                                                                             vec_loc_Nx3[geom_M])

      mask_TxN = render_cull.light_mask(xpos_N, render_cull.bounding_radius(gtype, size_N), p_TxQx3, used_TxQ, w)
      mask_TxN &= (rm.geom_rgba[ids_j, 3] != 0)[None]
      hit_TxQ = render_cull.any_hit(mask_TxN, T * min(cfg.pairs_per_tile, ids.size), hits, hit_TxQ)
    return render_cull.from_tiles(hit_TxQ, S).reshape(-1)

  return jax.vmap(one_light, out_axes=1)(dir_world_Lx3)


def _pixel_dirs_cam(K: jax.Array, size: int) -> jax.Array:
  """Camera-frame directions through every pixel centre, z = 1. ``(3, 3) -> (P, 3)``, row-major pixels."""
  c = jnp.arange(size, dtype=K.dtype) + 0.5
  uv_Px2 = jnp.stack(jnp.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)  # (u = column, v = row)
  return jax.vmap(lambda uv: geometry.unproject(K, uv, jnp.asarray(1.0, K.dtype)))(uv_Px2)


def _primary_rays(T_world_cam: jax.Array, K: jax.Array, size: int) -> jax.Array:
  """World directions through every pixel centre, scaled so camera-frame z = 1.

  With that scale a ray's hit parameter is its depth along the optical axis.
  ``(4, 4), (3, 3) -> (P, 3)``, rows in row-major pixel order.
  """
  return _pixel_dirs_cam(K, size) @ T_world_cam[:3, :3].T


# ---- images -------------------------------------------------------------------------
def _trace(rm, cfg, geom_xpos, geom_xmat, T_world_cam, K):
  dir_cam_Px3 = _pixel_dirs_cam(K, cfg.size)
  vec_Px3 = dir_cam_Px3 @ T_world_cam[:3, :3].T
  pnt = T_world_cam[:3, 3]
  if not cfg.cull:
    depth_P, gid_P, n_Px3 = jax.vmap(lambda v: cast_ray(rm, geom_xpos, geom_xmat, pnt, v, cfg.geomgroup))(vec_Px3)
    return pnt, vec_Px3, depth_P, gid_P, n_Px3
  depth_P, gid_P = _nearest_culled(rm, cfg, geom_xpos, geom_xmat, T_world_cam, dir_cam_Px3, vec_Px3)
  n_Px3 = jax.vmap(lambda v, x, g: _surface_normal(rm, geom_xpos, geom_xmat, pnt, v, x, g))(vec_Px3, depth_P, gid_P)
  return pnt, vec_Px3, depth_P, gid_P, n_Px3


def render(rm: RenderModel, cfg: RenderConfig, geom_xpos: jax.Array, geom_xmat: jax.Array, T_world_cam: jax.Array,
           K: jax.Array) -> Frame:
  """Render one view of one scene state.

  Args:
    rm: :class:`RenderModel` (from the scene's ``MjModel``).
    cfg: :class:`RenderConfig`; ``cfg.size`` is S.
    geom_xpos: ``(G, 3)`` geom positions, world frame (``d.geom_xpos``).
    geom_xmat: ``(G, 3, 3)`` geom rotations (``d.geom_xmat``; reshape a C
      ``MjData``'s ``(G, 9)``).
    T_world_cam: ``(4, 4)`` OpenCV camera pose.
    K: ``(3, 3)`` intrinsics for an S x S image.

  Returns:
    :class:`Frame` with ``rgb (S, S, 3)`` uint8, ``depth_m (S, S)`` float32,
    ``geom_id (S, S)`` int32. Batch with ``jax.vmap``, e.g. over environments
    ``(B, G, 3), (B, G, 3, 3)`` and views ``(K, 4, 4), (K, 3, 3)`` to get
    ``(B, K, S, S, 3)``.
  """
  S, lights = cfg.size, cfg.lights
  pnt, vec_Px3, depth_P, gid_P, n_Px3 = _trace(rm, cfg, geom_xpos, geom_xmat, T_world_cam, K)
  hit_P = gid_P >= 0
  lambert_PxL = jnp.maximum(-(n_Px3 @ lights.dir_world.T), 0.0)
  if cfg.shadows:
    p_Px3 = pnt + jnp.where(hit_P, depth_P, 0.0)[:, None] * vec_Px3 + cfg.shadow_eps_m * n_Px3

    if cfg.cull:
      occluded_PxL = _occluded_culled(rm, cfg, geom_xpos, geom_xmat, p_Px3, hit_P, lights.dir_world)
    else:

      def occluded(p, d):
        return cast_ray(rm, geom_xpos, geom_xmat, p, -d, cfg.geomgroup)[1] >= 0

      occluded_PxL = jax.vmap(lambda p: jax.vmap(lambda d: occluded(p, d))(lights.dir_world))(p_Px3)
    lambert_PxL = jnp.where(occluded_PxL, 0.0, lambert_PxL)
  light_Px3 = lights.ambient_rgb + lambert_PxL @ (lights.intensity[:, None] * lights.rgb)
  albedo_Px3 = rm.geom_rgba[jnp.maximum(gid_P, 0), :3]
  rgb_Px3 = jnp.where(hit_P[:, None], jnp.clip(albedo_Px3 * light_Px3, 0.0, 1.0), cfg.background_rgb)
  rgb = jnp.round(rgb_Px3 * 255.0).astype(jnp.uint8).reshape(S, S, 3)
  depth = jnp.where(hit_P, depth_P, cfg.far_depth_m).astype(jnp.float32).reshape(S, S)
  return Frame(rgb=rgb, depth_m=depth, geom_id=gid_P.reshape(S, S))


def render_geom_ids(rm: RenderModel, cfg: RenderConfig, geom_xpos: jax.Array, geom_xmat: jax.Array,
                    T_world_cam: jax.Array, K: jax.Array) -> jax.Array:
  """Geom-id image (for masks): primary rays only, no shading.

  Same arguments as :func:`render`. Returns ``(S, S)`` int32, -1 on a miss.
  """
  return _trace(rm, cfg, geom_xpos, geom_xmat, T_world_cam, K)[3].reshape(cfg.size, cfg.size)


# ---- cameras and backends -------------------------------------------------------------
def camera_pose(cam_xpos: jax.Array, cam_xmat: jax.Array) -> jax.Array:
  """OpenCV ``T_world_cam (4, 4)`` of a MuJoCo camera: ``(3,), (3, 3) or (9,)``."""
  R = jnp.asarray(cam_xmat).reshape(3, 3)
  return geometry.se3_from_rt(geometry.cv_from_mujoco_camera(R), jnp.asarray(cam_xpos, R.dtype))


def camera_intrinsics(rm: RenderModel, cam_id: int | jax.Array, size: int) -> jax.Array:
  """``K (3, 3)`` of model camera ``cam_id`` for an S x S image, from ``cam_fovy``.

  ``cam_id`` may be traced (vmap over cameras). Cameras given by
  ``sensorsize``/``focal`` are taken at their compiled ``fovy``.
  """
  return geometry.intrinsics_from_fovy(rm.cam_fovy_rad[cam_id], size, size)


def render_mjx(rm: RenderModel, cfg: RenderConfig, d: mjx.Data, cam_id: int | jax.Array) -> Frame:
  """Render model camera ``cam_id`` from an ``mjx.Data`` (after kinematics).

  Reads ``d.geom_xpos (G, 3)``, ``d.geom_xmat (G, 3, 3)``, ``d.cam_xpos (C, 3)``,
  ``d.cam_xmat (C, 3, 3)``. Returns a :class:`Frame` of ``(S, S, ...)`` images.
  """
  T_world_cam = camera_pose(d.cam_xpos[cam_id], d.cam_xmat[cam_id])
  return render(rm, cfg, d.geom_xpos, d.geom_xmat, T_world_cam, camera_intrinsics(rm, cam_id, cfg.size))


def poses_from_mjdata(mj_data: mujoco.MjData) -> tuple[jax.Array, jax.Array]:
  """``(geom_xpos (G, 3), geom_xmat (G, 3, 3))`` float32 from a C ``MjData``."""
  xpos = jnp.asarray(np.asarray(mj_data.geom_xpos, np.float32))
  return xpos, jnp.asarray(np.asarray(mj_data.geom_xmat, np.float32).reshape(-1, 3, 3))


_render_jit = jax.jit(render)


def render_mjdata(rm: RenderModel, cfg: RenderConfig, mj_data: mujoco.MjData, cam_id: int) -> Frame:
  """Render model camera ``cam_id`` from a C ``MjData`` (after ``mj_forward``/``mj_step``).

  The C-backend convenience: converts poses, then calls a jitted :func:`render`.
  Returns a :class:`Frame` of ``(S, S, ...)`` images.
  """
  xpos, xmat = poses_from_mjdata(mj_data)
  T_world_cam = camera_pose(np.asarray(mj_data.cam_xpos[cam_id], np.float32),
                            np.asarray(mj_data.cam_xmat[cam_id], np.float32))
  return _render_jit(rm, cfg, xpos, xmat, T_world_cam, camera_intrinsics(rm, cam_id, cfg.size))
