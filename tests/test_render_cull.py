"""The culled renderer draws the same images as the exhaustive one (``RenderConfig(cull=False)``).

Reference: the same ``render`` with ``cull=False`` (every ray against every
geom, the renderer before culling), which ``tests/test_render.py`` checks
against C MuJoCo's ``mj_ray``. Tolerances: geom ids exact, depth 1e-4 m, rgb
exact (uint8). Scenes: the robot families' table scenes through ``envs.Env``
(random layouts, random start poses, every model camera and a perturbed copy
of each; panda here, aloha / gr1 / human_hand and ``Env.observe`` in the slow
set), and the 8-geom render test scene for edge cases (cameras inside a
bounding sphere and inside a geom, grazing and narrow views cutting geoms off,
random layouts, coincident twin geoms, an invisible geom, shadows, several
chunks a view). Culling masks are checked to be conservative against
analytic ray-sphere hits (float64). Each comparison is one compile of both
renderers (~10-20 s on 2 CPU cores).
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ucag_jax import geometry
from ucag_jax.sim import envs
from ucag_jax.sim import render as R
from ucag_jax.sim import render_cull
from ucag_jax.sim import scenes
from ucag_jax.sim import tasks

DEPTH_TOL_M = 1e-4
SIZE = 64


def _views(rm, cfg_culled, cfg_dense):
  """jit(vmap over envs (vmap over views)) of the dense and the culled render, one compile."""
  one = lambda cfg: jax.vmap(jax.vmap(R.render, in_axes=(None, None, None, None, 0, 0)),
                             in_axes=(None, None, 0, 0, 0, 0))
  return jax.jit(lambda rm, gx, gm, T, K: (one(cfg_dense)(rm, cfg_dense, gx, gm, T, K),
                                          one(cfg_culled)(rm, cfg_culled, gx, gm, T, K)))


def _assert_same(ref, new, what):
  ref, new = jax.tree.map(np.asarray, ref), jax.tree.map(np.asarray, new)
  bad = ref.geom_id != new.geom_id
  assert not bad.any(), f"{what}: {bad.sum()} of {bad.size} geom ids differ"
  assert np.array_equal(np.isfinite(ref.depth_m), np.isfinite(new.depth_m)), what
  fin = np.isfinite(ref.depth_m)
  np.testing.assert_allclose(new.depth_m[fin], ref.depth_m[fin], atol=DEPTH_TOL_M, rtol=0, err_msg=what)
  rgb_diff = np.abs(ref.rgb.astype(int) - new.rgb.astype(int)).max()
  assert rgb_diff == 0, f"{what}: rgb differs by up to {rgb_diff}"


def _perturb(key, T, K):
  """A camera moved by up to ~9 deg and 6 cm, focal x0.6-1.5, principal point +-6 px."""
  k1, k2, k3, k4 = jax.random.split(key, 4)
  dR = geometry.so3_exp(jax.random.uniform(k1, (3,), minval=-0.15, maxval=0.15))
  dT = geometry.se3_from_rt(dR, jax.random.uniform(k2, (3,), minval=-0.06, maxval=0.06))
  f = jax.random.uniform(k3, (), minval=0.6, maxval=1.5)
  c = jax.random.uniform(k4, (2,), minval=-6.0, maxval=6.0)
  K = K.at[0, 0].mul(f).at[1, 1].mul(f).at[:2, 2].add(c)
  return T @ dT, K


_SCENES = [("panda", "pick_cube"),
           pytest.param("aloha", "handover_block", marks=pytest.mark.slow),
           pytest.param("gr1", "tray_to_plate", marks=pytest.mark.slow),
           pytest.param("human_hand", "stack_cubes", marks=pytest.mark.slow)]


@pytest.mark.parametrize("embodiment,task", _SCENES)
def test_env_scenes_same_images(embodiment, task):
  """Random layouts and start poses, every model camera plus a perturbed copy of each."""
  env = envs.Env(embodiment, tasks.get_task(task), backend="c", image_size=SIZE)
  B = 3
  keys = jax.random.split(jax.random.PRNGKey(19), B)
  params, qpos, cam_path = jax.jit(jax.vmap(env.initial))(keys)
  ctrl = jnp.broadcast_to(jnp.asarray(env.scene.home_ctrl, jnp.float32), (B, env.model.nu))
  qpos, ctrl = jax.jit(jax.vmap(lambda k, q, c: env.start_pose(k, q, c, 0.3)))(keys, qpos, ctrl)
  state = env.reset_from(params, qpos, cam_path, ctrl)
  gx, gm, cx, cm = (np.asarray(x, np.float32) for x in env.poses(state))
  rm = env.render_model
  cams = env.camera_ids
  T = np.stack([[np.asarray(R.camera_pose(cx[b, c], cm[b, c])) for c in cams] for b in range(B)])
  K = np.stack([np.asarray(R.camera_intrinsics(rm, c, SIZE)) for c in cams])
  K = np.broadcast_to(K, (B, *K.shape))
  keys_BxV = jax.random.split(jax.random.PRNGKey(7), B * len(cams)).reshape(B, len(cams), 2)
  Tp, Kp = (np.asarray(x) for x in jax.jit(jax.vmap(jax.vmap(_perturb)))(keys_BxV, T, K))
  T_all, K_all = np.concatenate([T, Tp], 1), np.concatenate([K, Kp], 1)
  cfg = env.render_config
  dense, culled = _views(rm, cfg, cfg.replace(cull=False))(rm, gx, gm, T_all, K_all)
  _assert_same(dense, culled, embodiment)
  ids = np.asarray(dense.geom_id)
  assert len(np.unique(ids)) > 10  # many geoms are in view


@pytest.mark.slow  # two compiles of the whole observation (~1 min)
def test_env_observe_same_images():
  """``Env.observe`` (culled by default) against an Env rendering exhaustively."""
  task = tasks.get_task("pick_cube")
  env = envs.Env("panda", task, backend="c", image_size=32)
  ref_env = envs.Env("panda", task, backend="c", image_size=32,
                     render_config=R.RenderConfig(size=32, cull=False))
  assert env.render_config.cull and not ref_env.render_config.cull
  keys = jax.random.split(jax.random.PRNGKey(3), 2)
  params, qpos, cam_path = jax.jit(jax.vmap(env.initial))(keys)
  state = env.reset_from(params, qpos, cam_path, np.broadcast_to(env.scene.home_ctrl, (2, env.model.nu)))
  obs, ref = env.observe(state), ref_env.observe(state)
  np.testing.assert_array_equal(np.asarray(obs.rgb), np.asarray(ref.rgb))
  d, d_ref = np.asarray(obs.depth_m), np.asarray(ref.depth_m)
  np.testing.assert_array_equal(np.isfinite(d), np.isfinite(d_ref))
  np.testing.assert_allclose(d[np.isfinite(d)], d_ref[np.isfinite(d)], atol=DEPTH_TOL_M, rtol=0)


# ---- edge cases on the 8-geom test scene ------------------------------------------------------
def _gid(m, name):
  return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _look_at(eye, target, up=(0.0, 0.0, 1.0)):
  """OpenCV ``T_world_cam (4, 4)`` at ``eye`` looking at ``target``."""
  eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
  z = (target - eye) / np.linalg.norm(target - eye)
  x = np.cross(z, up)
  x /= np.linalg.norm(x)
  T = np.eye(4)
  T[:3, :3], T[:3, 3] = np.stack([x, np.cross(z, x), z], 1), eye
  return T.astype(np.float32)


def _edge_views(m, d, rm):
  """Cameras: model cameras, inside the red box's bounding sphere (outside the box), inside the box,
  grazing the floor, looking straight down onto the capsule, and a narrow close-up cutting geoms off."""
  box = _gid(m, "red_box")
  c, s = d.geom_xpos[box], m.geom_size[box]
  eye_sphere = c + np.array([s[0] + 0.3 * (np.linalg.norm(s) - s[0]), 0.0, 0.0])
  assert s[0] < np.linalg.norm(eye_sphere - c) < np.linalg.norm(s)  # inside the sphere, outside the box
  Ts = [np.asarray(R.camera_pose(d.cam_xpos[i], d.cam_xmat[i])) for i in range(m.ncam)]
  Ts += [_look_at(eye_sphere, c), _look_at(eye_sphere, c + np.array([0.0, 1.0, -0.3])),
         _look_at(c + 0.3 * s, c + np.array([1.0, 0.2, 0.1])),
         _look_at((1.5, 0.4, 0.02), (0.0, 0.0, 0.05)),
         _look_at((0.35, -0.3, 1.2), (0.35, -0.3, 0.0), up=(1.0, 0.0, 0.0)),
         _look_at((1.0, 0.0, 0.5), (0.2, 0.0, 0.1))]
  Ks = [np.asarray(R.camera_intrinsics(rm, i, SIZE)) for i in range(m.ncam)]
  Ks += [Ks[0]] * 5 + [np.asarray(geometry.intrinsics_from_fovy(np.deg2rad(15.0), SIZE, SIZE))]
  return np.stack(Ts), np.stack(Ks)


def _layouts(m, d, key, n):
  """``n`` random layouts: every geom but the floor moved by up to 15 cm and turned at random."""
  xpos, xmat = (np.array(x) for x in R.poses_from_mjdata(d))
  k1, k2 = jax.random.split(key)
  move = 0.15 * np.array(jax.random.uniform(k1, (n, *xpos.shape), minval=-1.0))
  turn = np.array(jax.vmap(jax.vmap(geometry.so3_exp))(jax.random.uniform(k2, (n, xpos.shape[0], 3),
                                                                             minval=-np.pi, maxval=np.pi)))
  floor = _gid(m, "floor")
  move[:, floor], turn[:, floor] = 0.0, np.eye(3)
  xpos_B = np.concatenate([xpos[None], xpos + move]).astype(np.float32)
  xmat_B = np.concatenate([xmat[None], turn @ xmat]).astype(np.float32)
  return xpos_B, xmat_B


def _render_both(rm, cfg, xpos_B, xmat_B, T_V, K_V):
  f = _views(rm, cfg, cfg.replace(cull=False))
  B, V = xpos_B.shape[0], T_V.shape[0]
  return f(rm, xpos_B, xmat_B, np.broadcast_to(T_V, (B, *T_V.shape)), np.broadcast_to(K_V, (B, *K_V.shape)))


def _twin_and_invisible(m, rm, xpos_B, xmat_B):
  """The slab made the red box's twin (coincident: an exact tie), the sphere invisible (alpha 0)."""
  red, slab, sphere = _gid(m, "red_box"), _gid(m, "white_slab"), _gid(m, "blue_sphere")
  xpos_B, xmat_B = xpos_B.copy(), xmat_B.copy()
  xpos_B[1:, slab], xmat_B[1:, slab] = xpos_B[1:, red], xmat_B[1:, red]
  size = np.array(rm.geom_size)
  size[slab] = size[red]
  rgba = np.array(rm.geom_rgba)
  rgba[sphere, 3] = 0.0
  return rm.replace(geom_size=jnp.asarray(size), geom_rgba=jnp.asarray(rgba)), xpos_B, xmat_B


def _check_edges(m, ids, twins):
  box, slab, sphere = _gid(m, "red_box"), _gid(m, "white_slab"), _gid(m, "blue_sphere")
  assert np.all(ids[0, 4] == box)  # the camera inside the box sees only the box
  assert (ids[0, 2] == box).mean() > 0.3  # the one inside its bounding sphere sees it large
  narrow = ids[0, 7]
  border = np.concatenate([narrow[0], narrow[-1], narrow[:, 0], narrow[:, -1]])
  assert np.any((border >= 0) & (border != _gid(m, "floor")))  # geoms cut off at the image border
  if twins:  # layouts 1..: twins tie exactly; mjx.ray's first minimum (the lower id) wins
    assert np.any(ids[1:] == min(box, slab)) and not np.any(ids[1:] == max(box, slab))
    assert not np.any(ids[1:] == sphere)


@pytest.mark.parametrize("shadows", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_edge_cameras_layouts_and_ties(render_test_scene, shadows):
  m, d, rm = render_test_scene
  T_V, K_V = _edge_views(m, d, rm)
  rm2, xpos_B, xmat_B = _twin_and_invisible(m, rm, *_layouts(m, d, jax.random.PRNGKey(0), 3))
  cfg = R.RenderConfig(size=SIZE, shadows=shadows)
  cfg = cfg.replace(pairs_per_tile=1)  # so a view runs several chunks
  dense, culled = _render_both(rm2, cfg, xpos_B, xmat_B, T_V, K_V)
  _assert_same(dense, culled, f"shadows={shadows}")
  _check_edges(m, np.asarray(dense.geom_id), twins=True)


@pytest.mark.slow  # three more compiles (~1 min)
def test_odd_tiles_geomgroup_and_recast_ties(render_test_scene):
  """Tiles that do not divide 64 (24 px images, tiles of 4 and of 3), a geom-group filter, and
  ``recast_ties`` (exhaustive re-cast of near-tie pixels) all give the exhaustive images."""
  m, d, _ = render_test_scene
  m = copy.deepcopy(m)  # the fixture's model is shared: edit a copy
  capsule = _gid(m, "yellow_capsule")
  m.geom_group[capsule] = 2  # hidden by the geomgroup filter below
  rm = R.RenderModel.from_mujoco(m)
  T_V, K_V = _edge_views(m, d, rm)
  rm2, xpos_B, xmat_B = _twin_and_invisible(m, rm, *_layouts(m, d, jax.random.PRNGKey(1), 2))
  for cfg in (R.RenderConfig(size=24, tile_px=5, pairs_per_tile=3),  # 24 = 6 tiles of 4
              R.RenderConfig(size=21, tile_px=4, shadows=True),  # 21 = 7 tiles of 3
              R.RenderConfig(size=SIZE, geomgroup=(1, 1, 0, 1, 1, 1), recast_ties=True)):
    K = K_V.copy()
    K[:, :2] *= cfg.size / SIZE  # the same views at this image size
    dense, culled = _render_both(rm2, cfg, xpos_B, xmat_B, T_V, K)
    _assert_same(dense, culled, str(cfg))
    ids = np.asarray(dense.geom_id)
    assert np.any(ids == capsule) != bool(cfg.geomgroup)
    if cfg.size == SIZE:
      _check_edges(m, ids, twins=True)


_MANY_TYPES_XML = """
<mujoco>
  <asset><material name="m" rgba="0.6 0.6 0.6 1"/></asset>
  <worldbody>
    <light dir="0.3 0.3 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="m"/>
    {geoms}
    <camera name="front" pos="1.4 0 0.9" xyaxes="0 1 0 -0.5 0 1"/>
  </worldbody>
</mujoco>"""


@pytest.mark.slow  # one more compile (~40 s): every culled type, with shadows
def test_every_culled_type():
  """Three of each primitive, so every type is culled (not tested densely: ``MIN_GROUP``)."""
  rng = np.random.default_rng(5)
  kinds = {"sphere": "0.06", "capsule": "0.04 0.08", "ellipsoid": "0.08 0.04 0.06", "cylinder": "0.05 0.07",
           "box": "0.07 0.05 0.03"}
  fmt = lambda xs, spec: " ".join(format(x, spec) for x in xs)
  geoms = "\n".join(f'<geom type="{k}" size="{sz}" pos="{fmt(rng.uniform(-0.4, 0.4, 3) + [0, 0, 0.45], ".3f")}" '
                    f'euler="{fmt(rng.uniform(-3, 3, 3), ".2f")}" rgba="{fmt(rng.uniform(0.2, 1, 3), ".2f")} 1"/>'
                    for k, sz in kinds.items() for _ in range(3))
  m = mujoco.MjModel.from_xml_string(_MANY_TYPES_XML.format(geoms=geoms))
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  rm = R.RenderModel.from_mujoco(m)
  assert len(R._cull_plan(rm.statics, ()).groups) == 5
  xpos_B, xmat_B = _layouts(m, d, jax.random.PRNGKey(2), 2)
  T0 = np.asarray(R.camera_pose(d.cam_xpos[0], d.cam_xmat[0]))
  T_V = np.stack([T0, _look_at((0.5, 0.4, 0.5), (0.0, 0.0, 0.4)), _look_at((0.05, 0.0, 0.45), (1.0, 0.3, 0.2))])
  K_V = np.stack([np.asarray(R.camera_intrinsics(rm, 0, SIZE))] * 3)
  dense, culled = _render_both(rm, R.RenderConfig(size=SIZE, shadows=True), xpos_B, xmat_B, T_V, K_V)
  _assert_same(dense, culled, "every type")
  seen = np.asarray(m.geom_type)[np.unique(np.asarray(dense.geom_id))[1:]]
  assert set(seen) >= {2, 3, 4, 5, 6}


# ---- culling is conservative -----------------------------------------------------------------
def _ray_sphere_hit(p, w, c, r):
  """Does ``p + x w, x >= 0`` meet the ball ``|q - c| <= r``? float64, broadcasting."""
  rel = c - p
  x = np.maximum(np.sum(rel * w, -1) / np.sum(w * w, -1), 0.0)
  return np.sum(np.square(p + x[..., None] * w - c), -1) <= r * r


def test_masks_keep_every_sphere_a_ray_can_hit():
  rng = np.random.default_rng(0)
  S, t = 32, 8
  K = np.asarray(geometry.intrinsics_from_fovy(np.deg2rad(60.0), S, S))
  T_wc = _look_at((1.0, 0.3, 0.8), (0.0, 0.0, 0.2))
  dirs_P = np.asarray(R._pixel_dirs_cam(jnp.asarray(K, jnp.float32), S), np.float64)
  dirs_TxQ = np.asarray(render_cull.to_tiles(jnp.asarray(dirs_P.reshape(S, S, 3)), t))
  N = 400
  eye = T_wc[:3, 3]
  c = np.concatenate([rng.uniform(-1.0, 1.5, (N - 2, 3)), [eye + 0.01, [2.0, 0.6, 1.6]]])  # one holds the eye
  r = np.concatenate([rng.uniform(0.005, 0.3, N - 2), [0.05, 0.1]])
  mask = np.asarray(jax.jit(render_cull.frustum_mask)(jnp.asarray(T_wc), jnp.asarray(c, jnp.float32),
                                             jnp.asarray(r, jnp.float32), jnp.asarray(dirs_TxQ, jnp.float32)))
  w = dirs_TxQ @ T_wc[:3, :3].T.astype(np.float64)  # (T, Q, 3)
  hit = _ray_sphere_hit(eye, w[:, :, None], c[None, None], r[None, None]).any(1)  # (T, N)
  assert hit.any() and not np.any(hit & ~mask), np.argwhere(hit & ~mask)[:5]
  assert mask[:, -2].all() and not mask[:, -1].any()  # the eye's sphere everywhere; one behind nowhere
  assert mask.mean() < 2.0 * hit.mean() + 0.05  # and it culls

  # Oriented boxes (flat, long, some around the eye): analytic slab test.
  half = rng.uniform(0.002, 0.3, (N, 3))
  q, r_ = np.linalg.qr(rng.normal(size=(N, 3, 3)))
  rot = q * np.sign(np.diagonal(r_, axis1=1, axis2=2))[:, None]  # random rotations (det +-1 is fine here)
  f32 = lambda x: jnp.asarray(x, jnp.float32)
  mask = np.asarray(jax.jit(render_cull.box_frustum_mask)(f32(T_wc), f32(c), f32(rot), f32(half), f32(dirs_TxQ)))
  p_loc = np.einsum("nji,nj->ni", rot, eye - c)  # eye in each box frame (N, 3)
  w_loc = np.einsum("nji,tqj->tqni", rot, w)  # (T, Q, N, 3)
  with np.errstate(divide="ignore", invalid="ignore"):
    t1, t2 = (-half - p_loc) / w_loc, (half - p_loc) / w_loc
  t_in = np.nanmax(np.minimum(t1, t2), -1)
  t_out = np.nanmin(np.maximum(t1, t2), -1)
  hit = ((t_in <= t_out) & (t_out >= 0)).any(1)  # (T, N)
  assert hit.any() and not np.any(hit & ~mask), np.argwhere(hit & ~mask)[:5]
  assert mask[:, -2].all() and mask.mean() < 0.5

  p = rng.uniform(-0.5, 0.5, (16, 1, 3)) + rng.uniform(-0.03, 0.03, (16, 9, 3))  # 16 tiles of 9 ray origins
  used = rng.uniform(size=(16, 9)) < 0.8
  wl = np.array([-0.3, -0.3, 1.0])
  mask = np.asarray(jax.jit(render_cull.light_mask)(f32(c), f32(r), f32(p), jnp.asarray(used), f32(wl)))
  hit = (_ray_sphere_hit(p[:, :, None], wl, c[None, None], r[None, None]) & used[..., None]).any(1)
  assert hit.any() and not np.any(hit & ~mask)
  assert mask.mean() < 0.5


def test_culling_skips_most_pairs_on_the_panda_scene():
  """The point of it: few (tile, geom) pairs survive in the panda scene's front view."""
  sc = scenes.get_scene("panda")
  m, d = sc.model, mujoco.MjData(sc.model)
  mujoco.mj_forward(m, d)
  rm = R.RenderModel.from_mujoco(m)
  plan = R._cull_plan(rm.statics, ())
  cam = int(sc.camera_ids[0])
  T_wc = R.camera_pose(d.cam_xpos[cam], d.cam_xmat[cam])

  @jax.jit
  def kept_pairs(T_wc, K, xpos, xmat, size):
    dirs = render_cull.to_tiles(R._pixel_dirs_cam(K, SIZE).reshape(SIZE, SIZE, 3), 8)
    n = 0
    for gtype, ids in plan.groups:
      mask = render_cull.frustum_mask(T_wc, xpos[ids], render_cull.bounding_radius(gtype, size[ids]), dirs)
      mask &= render_cull.box_frustum_mask(T_wc, xpos[ids], xmat[ids], render_cull.half_extents(gtype, size[ids]),
                                           dirs)
      n += mask.sum()
    return n

  f32 = lambda x: jnp.asarray(x, jnp.float32)
  kept = int(kept_pairs(T_wc, R.camera_intrinsics(rm, cam, SIZE), f32(d.geom_xpos), f32(d.geom_xmat.reshape(-1, 3, 3)),
                        rm.geom_size))
  total = sum(ids.size for _, ids in plan.groups) * (SIZE // 8) ** 2
  assert kept < 0.1 * total, (kept, total)  # ~5 %: the table top, the cubes, a few links per tile
