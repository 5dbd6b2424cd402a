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
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry

_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_MINVAL = float(mujoco.mjMINVAL)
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
  """

  lights: Lights = dataclasses.field(default_factory=Lights.default)
  background_rgb: jax.Array = dataclasses.field(default_factory=lambda: jnp.array([0.45, 0.55, 0.7], jnp.float32))
  size: int = _pytree.static_field(default=64)
  shadows: bool = _pytree.static_field(default=False)
  far_depth_m: float = _pytree.static_field(default=float("inf"))
  shadow_eps_m: float = _pytree.static_field(default=1e-4)
  geomgroup: tuple[int, ...] = _pytree.static_field(default=())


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
  st = rm.statics
  keep = np.ones(st.geom_type.shape[0], bool)
  if geomgroup:
    keep &= np.asarray(geomgroup, bool)[np.clip(st.geom_group, 0, mujoco.mjNGROUP - 1)]
  return keep


def _ray_cylinder(size: jax.Array, pnt: jax.Array, vec: jax.Array) -> jax.Array:
  """Ray parameter of the first hit with a cylinder in its frame, inf if none.

  ``size (3,)`` = (radius, half-height, -), ``pnt (3,)``, ``vec (3,)`` local.
  Divisions are guarded (``where`` on the denominator) so no branch makes NaN.
  """
  r, h = size[0], size[1]
  a = vec[:2] @ vec[:2]
  b = vec[:2] @ pnt[:2]
  c = pnt[:2] @ pnt[:2] - r * r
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


def _normal_local(gtype: jax.Array, size: jax.Array, p: jax.Array, vec: jax.Array) -> jax.Array:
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


def cast_ray(rm: RenderModel, geom_xpos: jax.Array, geom_xmat: jax.Array, pnt_world: jax.Array, vec_world: jax.Array,
             geomgroup: tuple[int, ...] = ()) -> tuple[jax.Array, jax.Array, jax.Array]:
  """First geom hit by the ray ``pnt + x * vec, x >= 0`` (one ray; vmap for more).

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
  dist, gid = mjx.ray(_ray_model(rm), _GeomPoses(geom_xpos, geom_xmat), pnt_world, vec_world, geomgroup=geomgroup)
  gid = gid.astype(jnp.int32)
  dist = jnp.where(gid >= 0, dist, jnp.inf)

  (cyl_ids,) = np.nonzero((rm.statics.geom_type == _CYLINDER) & _geom_filter(rm, geomgroup))
  if cyl_ids.size:  # mjx.ray 3.17 has no cylinder test
    R = geom_xmat[cyl_ids]
    p_loc = jnp.einsum("nji,nj->ni", R, pnt_world - geom_xpos[cyl_ids])
    v_loc = jnp.einsum("nji,j->ni", R, vec_world)
    cd = jax.vmap(_ray_cylinder)(rm.geom_size[cyl_ids], p_loc, v_loc)
    cd = jnp.where(rm.geom_rgba[cyl_ids, 3] != 0, cd, jnp.inf)
    k = jnp.argmin(cd)
    closer = cd[k] < dist
    dist = jnp.where(closer, cd[k], dist)
    gid = jnp.where(closer, jnp.asarray(cyl_ids, jnp.int32)[k], gid)

  hit = gid >= 0
  g = jnp.maximum(gid, 0)
  R = geom_xmat[g]
  p_world = pnt_world + jnp.where(hit, dist, 0.0) * vec_world
  gtype = jnp.asarray(rm.statics.geom_type)[g]
  n_loc = _normal_local(gtype, rm.geom_size[g], R.T @ (p_world - geom_xpos[g]), R.T @ vec_world)
  n = R @ n_loc
  n = jnp.where(jnp.dot(n, vec_world) > 0, -n, n)
  return dist, gid, jnp.where(hit, n, 0.0)


def _primary_rays(T_world_cam: jax.Array, K: jax.Array, size: int) -> jax.Array:
  """World directions through every pixel centre, scaled so camera-frame z = 1.

  With that scale a ray's hit parameter is its depth along the optical axis.
  ``(4, 4), (3, 3) -> (P, 3)``, rows in row-major pixel order.
  """
  c = jnp.arange(size, dtype=K.dtype) + 0.5
  uv_Px2 = jnp.stack(jnp.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)  # (u = column, v = row)
  dir_cam_Px3 = jax.vmap(lambda uv: geometry.unproject(K, uv, jnp.asarray(1.0, K.dtype)))(uv_Px2)
  return dir_cam_Px3 @ T_world_cam[:3, :3].T


# ---- images -------------------------------------------------------------------------
def _trace(rm, cfg, geom_xpos, geom_xmat, T_world_cam, K):
  vec_Px3 = _primary_rays(T_world_cam, K, cfg.size)
  pnt = T_world_cam[:3, 3]
  depth_P, gid_P, n_Px3 = jax.vmap(lambda v: cast_ray(rm, geom_xpos, geom_xmat, pnt, v, cfg.geomgroup))(vec_Px3)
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
