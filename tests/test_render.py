"""Properties of the ray-cast renderer (``ucag_jax.sim.render``), float32.

Reference: C MuJoCo's ``mj_ray`` (float64) on rays built here from the camera's
``cam_xmat`` and ``fovy`` in MuJoCo's own camera frame, independently of
``geometry``'s OpenCV helpers. Tolerances: depth 1e-4 m, normals 1e-4 (cosine),
uint8 colours exact or within 1 level where float rounding may differ.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np
import pytest

from ucag_jax import geometry
from ucag_jax.sim import render as R

DEPTH_TOL_M = 1e-4
_render = jax.jit(R.render)


def _gid(m, name):
  return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _camera(rm, d, cam_id, size):
  return R.camera_pose(d.cam_xpos[cam_id], d.cam_xmat[cam_id]), R.camera_intrinsics(rm, cam_id, size)


def _frame(rm, cfg, d, cam_id):
  xpos, xmat = R.poses_from_mjdata(d)
  return jax.tree.map(np.asarray, _render(rm, cfg, xpos, xmat, *_camera(rm, d, cam_id, cfg.size)))


def _mj_pixel_rays(m, d, cam_id, size):
  """Unit world rays through pixel centres, MuJoCo camera frame (x right, y up, -z forward)."""
  f = 0.5 * size / np.tan(0.5 * np.deg2rad(m.cam_fovy[cam_id]))
  c = (np.arange(size) + 0.5 - 0.5 * size) / f
  x, y = np.meshgrid(c, c, indexing="xy")  # x grows with column j, y with row i (down)
  dir_mjcam = np.stack([x, -y, -np.ones_like(x)], -1).reshape(-1, 3)
  dir_world = dir_mjcam @ d.cam_xmat[cam_id].reshape(3, 3).T
  dir_world /= np.linalg.norm(dir_world, axis=-1, keepdims=True)
  axis_world = -d.cam_xmat[cam_id].reshape(3, 3)[:, 2]
  return dir_world, dir_world @ axis_world  # (P, 3), cos to the optical axis (P,)


def _mj_ray(m, d, pnt, vec):
  gid, normal = np.zeros(1, np.int32), np.zeros(3)
  dist = mujoco.mj_ray(m, d, pnt, vec, None, 1, -1, gid, normal)
  return dist, int(gid[0]), normal


@pytest.mark.parametrize("cam_id", [0, 1])
def test_depth_and_ids_match_mj_ray(render_test_scene, cam_id):
  m, d, rm = render_test_scene
  size = 32
  frame = _frame(rm, R.RenderConfig(size=size), d, cam_id)
  dirs, cos_axis = _mj_pixel_rays(m, d, cam_id, size)
  ref = [_mj_ray(m, d, d.cam_xpos[cam_id], v) for v in dirs]
  dist = np.array([r[0] for r in ref])
  ids = np.array([r[1] for r in ref]).reshape(size, size)
  depth_ref = np.where(ids.reshape(-1) >= 0, dist * cos_axis, np.inf).reshape(size, size)

  np.testing.assert_array_equal(frame.geom_id, ids)
  assert (ids < 0).sum() > 10 and (ids >= 0).sum() > 100  # both misses and hits are checked
  assert set(np.unique(ids)) >= {-1, 0}
  assert np.all(np.isinf(frame.depth_m[ids < 0]))
  np.testing.assert_allclose(frame.depth_m[ids >= 0], depth_ref[ids >= 0], atol=DEPTH_TOL_M, rtol=0)


def test_cast_ray_normals_match_mj_ray(render_test_scene):
  m, d, rm = render_test_scene
  pnt = d.cam_xpos[1]
  dirs, _ = _mj_pixel_rays(m, d, 1, 24)
  xpos, xmat = R.poses_from_mjdata(d)
  cast = jax.jit(jax.vmap(R.cast_ray, in_axes=(None, None, None, None, 0)))
  x, gid, n = jax.tree.map(np.asarray, cast(rm, xpos, xmat, jnp.asarray(pnt, jnp.float32),
                                            jnp.asarray(dirs, jnp.float32)))
  ref = [_mj_ray(m, d, pnt, v) for v in dirs]
  ids = np.array([r[1] for r in ref])
  np.testing.assert_array_equal(gid, ids)
  hit = ids >= 0
  np.testing.assert_allclose(x[hit], np.array([r[0] for r in ref])[hit], atol=DEPTH_TOL_M, rtol=0)
  n_ref = np.stack([r[2] for r in ref])[hit]
  cos = np.sum(n[hit] * n_ref, -1)
  # Box edges: which face a corner ray "hit" is ambiguous within float error.
  assert np.mean(cos > 1 - 1e-4) > 0.99, np.sort(cos)[:5]
  assert np.all(n[~hit] == 0)
  assert set(np.asarray(rm.statics.geom_type)[ids[hit]]) >= {0, 2, 3, 4, 5, 6}  # all primitive types seen


# Points on each object's surface (top-face centres) or inside it (centres of
# convex geoms project onto the geom itself) and the geom expected there.
_POINTS = {
    "red_box": (0.35, 0.2, 0.2),
    "blue_sphere": (-0.2, -0.3, 0.1),
    "yellow_capsule": (0.35, -0.3, 0.05),
    "magenta_ellipsoid": (0.1, 0.55, 0.08),
    "cyan_cylinder": (-0.5, 0.0, 0.1),
    "white_slab": (-0.1, -0.1, 0.47),
    "floor": (0.0, -0.6, 0.0),
}


def _pixel_of(rm, d, cam_id, size, p_world):
  T_world_cam, K = _camera(rm, d, cam_id, size)
  uv, in_front = geometry.project(K, geometry.se3_apply(geometry.se3_inverse(T_world_cam), jnp.asarray(p_world)))
  assert bool(in_front)
  j, i = np.floor(np.asarray(uv)).astype(int)
  assert 0 <= i < size and 0 <= j < size
  return i, j


@pytest.mark.parametrize("cam_id", [0, 1])
def test_projected_points_have_object_colour_and_id(render_test_scene, cam_id):
  m, d, rm = render_test_scene
  size = 64
  frame = _frame(rm, R.RenderConfig(size=size), d, cam_id)
  ids = jax.jit(R.render_geom_ids)(rm, R.RenderConfig(size=size), *R.poses_from_mjdata(d), *_camera(rm, d, cam_id, size))
  np.testing.assert_array_equal(np.asarray(ids), frame.geom_id)
  albedo = np.asarray(rm.geom_rgba[:, :3])
  np.testing.assert_allclose(albedo[_gid(m, "floor")], m.mat_rgba[0, :3])  # material colour used
  for name, p in _POINTS.items():
    i, j = _pixel_of(rm, d, cam_id, size, p)
    g = _gid(m, name)
    assert frame.geom_id[i, j] == g, (name, frame.geom_id[i, j])
    rgb, a = frame.rgb[i, j].astype(int), albedo[g]
    assert np.all(rgb[a == 0] == 0), (name, rgb)
    lit = rgb[a > 0]
    assert np.all(lit > 0) and np.all(lit == lit[0]), (name, rgb)  # same hue as the albedo


def _expected_u8(albedo, n_world, lights, lit=True):
  lam = np.maximum(-np.asarray(lights.dir_world) @ n_world, 0) * lit
  light = np.asarray(lights.ambient_rgb) + lam @ (np.asarray(lights.intensity)[:, None] * np.asarray(lights.rgb))
  return np.round(np.clip(albedo * light, 0, 1) * 255).astype(int)


def test_lambert_shading_and_shadows(render_test_scene):
  m, d, rm = render_test_scene
  size = 64
  cfg = R.RenderConfig(size=size)
  plain = _frame(rm, cfg, d, 0)
  shadowed = _frame(rm, cfg.replace(shadows=True), d, 0)
  red = np.asarray(rm.geom_rgba[_gid(m, "red_box"), :3])

  # Red box: top face (normal +z) faces the light, +x face (towards the camera) faces away.
  top, side = _pixel_of(rm, d, 0, size, (0.35, 0.2, 0.2)), _pixel_of(rm, d, 0, size, (0.45, 0.2, 0.1))
  assert plain.geom_id[top] == plain.geom_id[side] == _gid(m, "red_box")
  assert plain.rgb[top][0] > plain.rgb[side][0]
  np.testing.assert_allclose(plain.rgb[top], _expected_u8(red, np.array([0, 0, 1.0]), cfg.lights), atol=1)
  np.testing.assert_allclose(plain.rgb[side], _expected_u8(red, np.array([1.0, 0, 0]), cfg.lights), atol=1)

  # Floor point under the slab, along the light: darker with shadows, ambient only.
  slab = np.array([-0.1, -0.1, 0.45])
  dir_l = np.asarray(cfg.lights.dir_world[0])
  under = _pixel_of(rm, d, 0, size, slab + (slab[2] / -dir_l[2]) * dir_l)
  floor_rgb = np.asarray(rm.geom_rgba[_gid(m, "floor"), :3])
  assert plain.geom_id[under] == shadowed.geom_id[under] == _gid(m, "floor")
  assert np.all(shadowed.rgb[under] < plain.rgb[under])
  np.testing.assert_allclose(shadowed.rgb[under], _expected_u8(floor_rgb, np.array([0, 0, 1.0]), cfg.lights, False),
                             atol=1)
  # Shadows only take light away, and leave lit surfaces (no self-shadowing) alone.
  assert np.all(shadowed.rgb <= plain.rgb)
  np.testing.assert_array_equal(shadowed.rgb[top], plain.rgb[top])
  np.testing.assert_array_equal(shadowed.depth_m, plain.depth_m)
  assert 0.02 < np.mean(np.any(shadowed.rgb < plain.rgb, -1)) < 0.3


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_jit_matches_eager(render_test_scene):
  m, d, rm = render_test_scene
  cfg = R.RenderConfig(size=8)  # eager compiles every op once (~10 s): keep it to one small call
  args = (rm, cfg, *R.poses_from_mjdata(d), *_camera(rm, d, 1, 8))
  eager = R.render(*args)
  jitted = jax.jit(R.render)(*args)
  np.testing.assert_array_equal(np.asarray(jitted.geom_id), np.asarray(eager.geom_id))
  np.testing.assert_allclose(np.asarray(jitted.depth_m), np.asarray(eager.depth_m), atol=DEPTH_TOL_M, rtol=0)
  assert np.abs(np.asarray(jitted.rgb, int) - np.asarray(eager.rgb, int)).max() <= 1


def test_vmap_over_states_and_cameras(render_test_scene):
  m, d, rm = render_test_scene
  size = 16
  cfg = R.RenderConfig(size=size)
  xpos, xmat = R.poses_from_mjdata(d)
  g = _gid(m, "red_box")
  xpos_B = jnp.stack([xpos, xpos.at[g].add(jnp.array([-0.2, -0.2, 0.05]))])  # B = 2 scene states
  xmat_B = jnp.stack([xmat, xmat.at[g].set(jnp.asarray(geometry.so3_exp(jnp.array([0, 0, 0.6]))))])
  cams = [_camera(rm, d, c, size) for c in (0, 1)]
  T_K, K_K = jnp.stack([c[0] for c in cams]), jnp.stack([c[1] for c in cams])  # K = 2 views
  over_views = jax.vmap(R.render, in_axes=(None, None, None, None, 0, 0))
  batched = jax.jit(jax.vmap(over_views, in_axes=(None, None, 0, 0, None, None)))(rm, cfg, xpos_B, xmat_B, T_K, K_K)
  assert batched.rgb.shape == (2, 2, size, size, 3) and batched.depth_m.shape == (2, 2, size, size)
  for b in range(2):
    for k in range(2):
      one = _render(rm, cfg, xpos_B[b], xmat_B[b], T_K[k], K_K[k])
      np.testing.assert_array_equal(np.asarray(batched.geom_id[b, k]), np.asarray(one.geom_id))
      np.testing.assert_allclose(np.asarray(batched.depth_m[b, k]), np.asarray(one.depth_m), atol=DEPTH_TOL_M, rtol=0)
      assert np.abs(np.asarray(batched.rgb[b, k], int) - np.asarray(one.rgb, int)).max() <= 1
  assert not np.array_equal(np.asarray(batched.geom_id[0, 0]), np.asarray(batched.geom_id[1, 0]))  # states differ


def test_render_mjx_matches_c_backend_and_vmaps_cameras(render_test_scene):
  m, d, rm = render_test_scene
  cfg = R.RenderConfig(size=16)
  dx = mjx.put_data(m, d)
  frames = jax.jit(jax.vmap(R.render_mjx, in_axes=(None, None, None, 0)))(rm, cfg, dx, jnp.arange(2))
  for cam_id in range(2):
    ref = R.render_mjdata(rm, cfg, d, cam_id)
    np.testing.assert_array_equal(np.asarray(frames.geom_id[cam_id]), np.asarray(ref.geom_id))
    np.testing.assert_allclose(np.asarray(frames.depth_m[cam_id]), np.asarray(ref.depth_m), atol=DEPTH_TOL_M, rtol=0)
    assert np.abs(np.asarray(frames.rgb[cam_id], int) - np.asarray(ref.rgb, int)).max() <= 1


@pytest.mark.parametrize("size", [16, 64])
def test_any_square_size_and_dtypes(render_test_scene, size):
  m, d, rm = render_test_scene
  frame = R.render_mjdata(rm, R.RenderConfig(size=size, far_depth_m=10.0), d, 0)
  assert frame.rgb.shape == (size, size, 3) and frame.rgb.dtype == jnp.uint8
  assert frame.depth_m.shape == (size, size) and frame.depth_m.dtype == jnp.float32
  assert frame.geom_id.shape == (size, size) and frame.geom_id.dtype == jnp.int32
  miss = np.asarray(frame.geom_id) < 0
  assert miss.any() and np.all(np.asarray(frame.depth_m)[miss] == 10.0)
  background_u8 = np.round(np.asarray(R.RenderConfig().background_rgb) * 255)
  assert np.all(np.asarray(frame.rgb)[miss] == background_u8)


def test_lights_from_mujoco(render_test_scene):
  m, d, _ = render_test_scene
  lights = R.Lights.from_mujoco(m)
  dir_ref = np.array([0.3, 0.3, -1.0]) / np.linalg.norm([0.3, 0.3, -1.0])
  np.testing.assert_allclose(np.asarray(lights.dir_world), dir_ref[None], atol=1e-6)
  np.testing.assert_allclose(np.asarray(lights.rgb), m.light_diffuse, atol=1e-6)
  np.testing.assert_allclose(np.asarray(lights.ambient_rgb), m.vis.headlight.ambient, atol=1e-6)
