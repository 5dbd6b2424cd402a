"""Properties of the LIBERO-Plus perturbations (``ucag_jax.sim.perturb``), float32.

Each family: changes what it should and nothing else; severity 0 is the
identity bit for bit; the change grows with severity; same seed -> same
output, other seed -> other output; ``jit`` and ``vmap`` over keys agree with
one eager call. Image checks render ``render_test.xml`` at 32 x 32 (one jitted
batch of 9 renders, shared by the light and background tests). References:
OpenCV's ``GaussianBlur`` (float, 1e-3 levels) and ``imencode(".jpg")`` at 4:4:4
(mean difference < 3 levels, error within 10 % of libjpeg's).
"""

from __future__ import annotations

import math
import pathlib

import cv2
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ucag_jax import geometry
from ucag_jax.layout import COMMAND_DIM
from ucag_jax.sim import perturb as P
from ucag_jax.sim import render as R

SCENE = pathlib.Path(__file__).resolve().parents[1] / "assets" / "scenes" / "render_test.xml"
SIZE = 32
SEVERITIES = (0.0, 0.5, 1.0)
N_KEYS = 3
KEYS = jax.random.split(jax.random.PRNGKey(7), N_KEYS)


@pytest.fixture(autouse=True)
def _no_rank_promotion():
  with jax.numpy_rank_promotion("raise"):
    yield


@pytest.fixture(scope="module")
def scene():
  """Model, render model, poses, camera 0 and one jitted batch renderer."""
  m = mujoco.MjModel.from_xml_path(str(SCENE))
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  rm = R.RenderModel.from_mujoco(m)
  xpos, xmat = R.poses_from_mjdata(d)
  T = R.camera_pose(d.cam_xpos[0], d.cam_xmat[0])
  K = R.camera_intrinsics(rm, 0, SIZE)
  lights = R.Lights.from_mujoco(m)

  @jax.jit
  def render_batch(geom_rgba_B, lights_B):
    def one(rgba, lt):
      f = R.render(rm.replace(geom_rgba=rgba), R.RenderConfig(size=SIZE, lights=lt), xpos, xmat, T, K)
      return f.rgb, f.geom_id
    return jax.vmap(one)(geom_rgba_B, lights_B)

  return dict(m=m, rm=rm, T=T, K=K, lights=lights, render_batch=render_batch)


def _grid(fn):
  """``fn(key, s)`` over ``SEVERITIES x KEYS`` with one jitted vmap -> leaves ``(len(SEVERITIES), N_KEYS, ...)``."""
  s_B = jnp.repeat(jnp.asarray(SEVERITIES, jnp.float32), N_KEYS)
  k_B = jnp.tile(KEYS, (len(SEVERITIES), 1))
  out = jax.jit(jax.vmap(fn))(k_B, s_B)
  return jax.tree.map(lambda x: np.asarray(x).reshape((len(SEVERITIES), N_KEYS) + x.shape[1:]), out)


def _strictly_increasing(x):
  return bool(np.all(np.diff(np.asarray(x)) > 0))


@pytest.fixture(scope="module")
def light_renders(scene):
  lights_B = _grid(lambda k, s: P.perturb_lights(k, scene["lights"], s))
  flat = jax.tree.map(lambda x: jnp.asarray(x.reshape((-1,) + x.shape[2:])), lights_B)
  rgba_B = jnp.broadcast_to(scene["rm"].geom_rgba, (flat.intensity.shape[0],) + scene["rm"].geom_rgba.shape)
  return lights_B, scene["render_batch"](rgba_B, flat)


@pytest.fixture(scope="module")
def background_renders(scene):
  ids = np.asarray(P.geom_ids_by_prefix(scene["m"], ("floor",)), np.int32)
  rgba_B = _grid(lambda k, s: P.perturb_background(k, scene["rm"], ids, s).geom_rgba)
  n = rgba_B.shape[0] * rgba_B.shape[1]
  lights_B = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), scene["lights"])
  return ids, rgba_B, scene["render_batch"](jnp.asarray(rgba_B.reshape((n,) + rgba_B.shape[2:])), lights_B)


# ---- the Perturbation record ---------------------------------------------------------
def test_perturbation_record():
  assert P.Perturbation.from_level("light", 2, seed=3) == P.Perturbation("light", 0.5, 3)
  assert P.Perturbation.from_level("noise", 4).severity == 1.0
  for bad in (lambda: P.Perturbation("weather", 0.5), lambda: P.Perturbation("light", 1.5),
              lambda: P.Perturbation.from_level("light", 5)):
    with pytest.raises(ValueError):
      bad()
  keys = {tuple(np.asarray(P.Perturbation(f, 1.0, 0).key()).tolist()) for f in P.FAMILIES}
  assert len(keys) == len(P.FAMILIES)  # independent streams per family
  np.testing.assert_array_equal(P.Perturbation("camera", 1.0, 5).key(), P.Perturbation("camera", 0.2, 5).key())


# ---- camera --------------------------------------------------------------------------
def _rot_angle(R_):
  """Rotation angle (rad), float64: atan2 of the skew part's norm and the trace (exact near 0)."""
  R_ = np.asarray(R_, np.float64)
  w = np.array([R_[2, 1] - R_[1, 2], R_[0, 2] - R_[2, 0], R_[1, 0] - R_[0, 1]])
  return float(np.arctan2(0.5 * np.linalg.norm(w), 0.5 * (np.trace(R_) - 1)))


def test_camera_magnitudes_and_grading(scene):
  T0, K0 = scene["T"], scene["K"]
  T_B, K_B = _grid(lambda k, s: P.perturb_camera(k, T0, K0, s))
  T0, K0 = np.asarray(T0), np.asarray(K0)
  for a, s in enumerate(SEVERITIES):
    for b in range(N_KEYS):
      T, K = T_B[a, b], K_B[a, b]
      assert np.linalg.norm(T[:3, 3] - T0[:3, 3]) == pytest.approx(s * P.CAMERA_SHIFT_M, abs=1e-6)
      assert _rot_angle(T0[:3, :3].T @ T[:3, :3]) == pytest.approx(s * P.CAMERA_ROT_RAD, abs=1e-4)
      np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
      f = K[0, 0] / K0[0, 0]
      assert f == pytest.approx(P.CAMERA_FOCAL_SCALE ** s, rel=1e-5) or f == pytest.approx(
          P.CAMERA_FOCAL_SCALE ** -s, rel=1e-5)
      assert K[1, 1] / K0[1, 1] == pytest.approx(f, rel=1e-6)
      np.testing.assert_array_equal(K[:, 2], K0[:, 2])  # principal point kept
      np.testing.assert_array_equal(T[3], T0[3])
  np.testing.assert_array_equal(T_B[0], np.broadcast_to(T0, T_B[0].shape))  # s = 0: exact identity
  np.testing.assert_array_equal(K_B[0], np.broadcast_to(K0, K_B[0].shape))
  assert len({tuple(np.round(T_B[2, b, :3, 3], 6)) for b in range(N_KEYS)}) == N_KEYS  # keys differ


def _project_np(T_world_cam, K, p_world):
  """Pixel ``uv (2,)`` and camera-frame direction ``(3,)`` of a world point, NumPy float64."""
  T, K = np.asarray(T_world_cam, np.float64), np.asarray(K, np.float64)
  p_cam = T[:3, :3].T @ (np.asarray(p_world, np.float64) - T[:3, 3])
  uv = (K @ (p_cam / p_cam[2]))[:2]
  return uv, p_cam / np.linalg.norm(p_cam), p_cam[2] > 0


def test_camera_keeps_target_in_view(scene):
  T0, K0 = scene["T"], scene["K"]
  target = jnp.array([0.0, 0.0, 0.0], jnp.float32)
  fn = lambda k, s: P.perturb_camera(k, T0, K0, s, target_world=target)
  T_B, K_B = _grid(fn)
  single = jax.jit(fn)(KEYS[1], 1.0)
  np.testing.assert_allclose(single[0], T_B[2, 1], atol=1e-6)  # jit == jit(vmap)
  np.testing.assert_allclose(single[1], K_B[2, 1], atol=1e-6)
  np.testing.assert_array_equal(T_B[0], np.broadcast_to(np.asarray(T0), T_B[0].shape))
  _, ray0, _ = _project_np(T0, K0, target)
  for b in range(N_KEYS):
    T, K = T_B[2, b], K_B[2, b]
    uv, ray, in_front = _project_np(T, K, target)
    assert in_front and np.all((uv > 0) & (uv < SIZE))
    # Re-aiming keeps the target's camera-frame direction; only the 10 deg random turn moves it.
    assert float(np.arccos(np.clip(np.dot(ray0, ray), -1, 1))) <= P.CAMERA_ROT_RAD + 1e-4
    assert np.linalg.norm(T[:3, 3] - np.asarray(T0)[:3, 3]) == pytest.approx(P.CAMERA_SHIFT_M, abs=1e-6)


# ---- robot initial state ---------------------------------------------------------------
def test_init_state_noise_masked_clipped_graded():
  rng = np.random.default_rng(0)
  state = jnp.asarray(rng.uniform(-1, 1, COMMAND_DIM), jnp.float32)
  mask = jnp.asarray(np.arange(COMMAND_DIM) < 7)  # a 7-joint arm
  lo, hi = state - 0.05, state + 0.3  # tight lower limit: clipping must show
  out = _grid(lambda k, s: P.perturb_init_state(k, state, mask, s, lo, hi))
  st, m = np.asarray(state), np.asarray(mask)
  np.testing.assert_array_equal(out[0], np.broadcast_to(st, out[0].shape))
  np.testing.assert_array_equal(out[:, :, ~m], np.broadcast_to(st[~m], out[:, :, ~m].shape))
  assert np.all(out >= np.asarray(lo) - 1e-7) and np.all(out <= np.asarray(hi) + 1e-7)
  assert np.any(out[2][:, m] == np.asarray(lo)[m])  # some values clipped
  change = np.abs(out - st)[:, :, m].mean(axis=(1, 2))
  assert _strictly_increasing(change)
  np.testing.assert_allclose(P.perturb_init_state(KEYS[1], state, mask, 1.0, lo, hi), out[2, 1], atol=1e-6)  # eager
  free = P.perturb_init_state(KEYS[0], state, mask, 1.0)  # no limits: std 0.10 rad
  assert 0.02 < float(np.abs(np.asarray(free) - st)[m].mean()) < 0.2
  np.testing.assert_array_equal(free, P.perturb_init_state(KEYS[0], state, mask, 1.0))
  assert not np.array_equal(free, P.perturb_init_state(KEYS[1], state, mask, 1.0))
  with pytest.raises(ValueError):
    P.perturb_init_state(KEYS[0], state[:10], mask[:10], 1.0)


# ---- language ----------------------------------------------------------------------
INSTR = "Put the red cube on the blue plate."
HELDOUT = ("place the red cube onto the blue plate", "move the red block to the blue plate",
           "set the red cube down on the blue plate")


def test_instruction_levels():
  assert P.perturb_instruction(INSTR, HELDOUT, 0.0, seed=1) == INSTR
  for seed in range(6):
    assert P.perturb_instruction(INSTR, HELDOUT, 0.25, seed) in HELDOUT
    two = P.perturb_instruction(INSTR, HELDOUT, 0.5, seed)
    three = P.perturb_instruction(INSTR, HELDOUT, 0.75, seed)
    four = P.perturb_instruction(INSTR, HELDOUT, 1.0, seed)
    assert any(two.endswith(c) for c in P.TRAILING_CLAUSES)
    assert any(four.endswith(c) for c in P.TRAILING_CLAUSES)
    leads = [c.split("{obj}")[0] for c in P.LEADING_CLAUSES]
    for text in (three, four):
      assert any(text.lower().startswith(l.lower()) for l in leads), text
      assert any(n in text and n not in INSTR.lower() for n in P.DISTRACTOR_NOUNS)  # names another object
      assert any(h in text for h in HELDOUT)  # the task itself is still there
    assert len(four) > len(three) > len(HELDOUT[0]) // 2
    assert P.perturb_instruction(INSTR, HELDOUT, 1.0, seed) == four  # deterministic
  outs = {P.perturb_instruction(INSTR, HELDOUT, 1.0, seed) for seed in range(10)}
  assert len(outs) > 3
  assert P.perturb_instruction(INSTR, (), 0.25, 0) == INSTR.rstrip(".")  # no held-out list: the instruction


# ---- light ---------------------------------------------------------------------------
def test_light_parameters_graded(scene, light_renders):
  lights_B, _ = light_renders
  base = jax.tree.map(np.asarray, scene["lights"])
  for a, s in enumerate(SEVERITIES):
    cos = np.sum(lights_B.dir_world[a] * base.dir_world, -1)
    np.testing.assert_allclose(np.arccos(np.clip(cos, -1, 1)), s * P.LIGHT_DIR_RAD, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(lights_B.dir_world[a], axis=-1), 1.0, atol=1e-5)
  for leaf in ("dir_world", "rgb", "intensity", "ambient_rgb"):
    np.testing.assert_array_equal(getattr(lights_B, leaf)[0], np.broadcast_to(getattr(base, leaf),
                                                                              getattr(lights_B, leaf)[0].shape))
  log_int = np.abs(np.log(lights_B.intensity / base.intensity)).mean(axis=(1, 2))
  assert _strictly_increasing(log_int)
  assert _strictly_increasing(np.abs(lights_B.rgb - base.rgb).mean(axis=(1, 2, 3)))
  assert not np.allclose(lights_B.intensity[2, 0], lights_B.intensity[2, 1])  # keys differ


def test_light_changes_shading_not_geometry(light_renders):
  _, (rgb_B, gid_B) = light_renders
  rgb = np.asarray(rgb_B, float).reshape(len(SEVERITIES), N_KEYS, SIZE, SIZE, 3)
  gid = np.asarray(gid_B)
  assert np.all(gid == gid[0])  # the same geoms are seen everywhere
  hit = gid[0] >= 0
  mad = np.abs(rgb - rgb[0, 0])[..., hit, :].mean(axis=(1, 2, 3))
  assert mad[0] == 0 and _strictly_increasing(mad)
  np.testing.assert_array_equal(rgb[..., ~hit, :], np.broadcast_to(rgb[0, 0][~hit], rgb[..., ~hit, :].shape))


# ---- background ------------------------------------------------------------------------
def test_background_colours_only(scene, background_renders):
  ids, rgba_B, (rgb_B, gid_B) = background_renders
  base = np.asarray(scene["rm"].geom_rgba)
  other = np.setdiff1d(np.arange(base.shape[0]), ids)
  np.testing.assert_array_equal(rgba_B[..., other, :], np.broadcast_to(base[other], rgba_B[..., other, :].shape))
  np.testing.assert_array_equal(rgba_B[..., 3], np.broadcast_to(base[:, 3], rgba_B[..., 3].shape))  # alpha kept
  np.testing.assert_array_equal(rgba_B[0], np.broadcast_to(base, rgba_B[0].shape))
  change = np.abs(rgba_B[..., ids, :3] - base[ids, :3]).mean(axis=(1, 2, 3))
  assert _strictly_increasing(change)

  rgb = np.asarray(rgb_B, int).reshape(len(SEVERITIES), N_KEYS, SIZE, SIZE, 3)
  gid = np.asarray(gid_B)[0]
  bg = np.isin(gid, ids)
  assert 50 < bg.sum() < SIZE * SIZE - 50
  np.testing.assert_array_equal(rgb[..., ~bg, :], np.broadcast_to(rgb[0, 0][~bg], rgb[..., ~bg, :].shape))
  assert np.all(np.any(rgb[2][:, bg] != rgb[0, 0][bg], axis=-1).mean(axis=-1) > 0.5)  # the floor recoloured
  img_change = np.abs(rgb - rgb[0, 0])[..., bg, :].mean(axis=(1, 2, 3))
  assert _strictly_increasing(img_change)


def test_background_pattern(scene, background_renders):
  ids, _, (rgb_B, gid_B) = background_renders
  rgb0, gid = rgb_B[0], gid_B[0]
  out = _grid(lambda k, s: P.pattern_background(k, rgb0, gid, ids, s))
  bg = np.isin(np.asarray(gid), ids)
  np.testing.assert_array_equal(out[..., ~bg, :], np.broadcast_to(np.asarray(rgb0)[~bg], out[..., ~bg, :].shape))
  np.testing.assert_array_equal(out[0], np.broadcast_to(np.asarray(rgb0), out[0].shape))
  darkened = np.all(out[2] < np.asarray(rgb0), axis=-1)[:, bg].mean(axis=-1)
  assert np.all((darkened > 0.2) & (darkened < 0.8))  # a two-valued pattern, not a uniform shift
  assert np.all(out[2] <= np.asarray(rgb0))
  mse = ((out.astype(float) - np.asarray(rgb0, float)) ** 2).mean(axis=(1, 2, 3, 4))
  assert _strictly_increasing(mse)
  assert not np.array_equal(out[2, 0], out[2, 1])


# ---- sensor noise ------------------------------------------------------------------------
def test_noise_identity_graded_jit_vmap(background_renders):
  _, _, (rgb_B, _) = background_renders
  img = rgb_B[0]
  per_kind = {kind: _grid(lambda k, s, kind=kind: P.perturb_image(k, img, s, kinds=(kind,))) for kind in P.NOISE_KINDS}
  per_kind["all"] = _grid(lambda k, s: P.perturb_image(k, img, s))
  for kind, out in per_kind.items():
    assert out.dtype == np.uint8 and out.shape[2:] == (SIZE, SIZE, 3)
    np.testing.assert_array_equal(out[0], np.broadcast_to(np.asarray(img), out[0].shape), err_msg=kind)
    mse = ((out.astype(float) - np.asarray(img, float)) ** 2).mean(axis=(1, 2, 3, 4))
    assert _strictly_increasing(mse), (kind, mse)
  eager = P.perturb_image(KEYS[1], img, 1.0, kinds=("gaussian",))
  np.testing.assert_array_equal(per_kind["gaussian"][2, 1], eager)  # jit(vmap) == one eager call
  np.testing.assert_array_equal(per_kind["all"][2, 1], jax.jit(P.perturb_image)(KEYS[1], img, 1.0))
  assert not np.array_equal(per_kind["gaussian"][2, 0], per_kind["gaussian"][2, 1])  # keys differ
  np.testing.assert_array_equal(per_kind["blur"][2, 0], per_kind["blur"][2, 1])  # blur has no randomness
  with pytest.raises(ValueError):
    P.perturb_image(KEYS[0], img, 1.0, kinds=("rain",))


def test_blur_and_jpeg_match_opencv(background_renders):
  x = np.random.default_rng(0).uniform(0, 255, (SIZE, SIZE, 3)).astype(np.float32)
  for sigma in (0.6, 1.5):
    ref = cv2.GaussianBlur(x, (11, 11), sigma, borderType=cv2.BORDER_REPLICATE)
    np.testing.assert_allclose(P.gaussian_blur(jnp.asarray(x), sigma), ref, atol=1e-3)
  img = np.asarray(background_renders[2][0][0])
  jpeg = jax.jit(P.jpeg_compress)
  for q in (90, 50, 10):
    ours = np.asarray(jpeg(img, q), float)
    params = [cv2.IMWRITE_JPEG_QUALITY, q, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", img[..., ::-1], params)
    assert ok
    ref = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].astype(float)
    assert np.abs(ours - ref).mean() < 3.0, q
    err, err_ref = np.abs(ours - img).mean(), np.abs(ref - img).mean()
    assert abs(err - err_ref) < 0.1 * err_ref, (q, err, err_ref)
  np.testing.assert_array_equal(P.jpeg_compress(img[:29, :27], 50).shape, (29, 27, 3))  # padded, cropped


# ---- layout --------------------------------------------------------------------------
REGION = (0.2, 0.6, -0.3, 0.3)
MIN_DIST = 0.08


def _layout_inputs():
  task_xy = np.array([[0.45, 0.05], [0.35, -0.1], [0.45, -0.15], [0.35, 0.12]])
  parked_xy = np.array([[1.5, 0.0], [1.5, 0.3], [1.5, -0.3]])
  n_task, n = len(task_xy), len(task_xy) + len(parked_xy)
  qpos = np.zeros((n, 7))
  qpos[:, :2] = np.concatenate([task_xy, parked_xy])
  qpos[:n_task, 2] = 0.77
  qpos[n_task:, 2] = 0.02
  yaw = np.linspace(0, 1, n)
  qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
  dmask = np.arange(n) >= n_task
  rest = np.where(dmask, 0.78, 0.77)
  return jnp.asarray(qpos, jnp.float32), jnp.asarray(dmask), jnp.asarray(rest, jnp.float32)


def test_layout_properties():
  qpos, dmask, rest = _layout_inputs()
  fn = lambda k, s: P.perturb_layout(k, qpos, REGION, s, dmask, rest, MIN_DIST)
  levels = (0.0, 0.25, 0.5, 0.75, 1.0)
  s_B = jnp.repeat(jnp.asarray(levels, jnp.float32), N_KEYS)
  out = np.asarray(jax.jit(jax.vmap(fn))(jnp.tile(KEYS, (len(levels), 1)), s_B)).reshape(len(levels), N_KEYS, -1, 7)
  q0, dm = np.asarray(qpos), np.asarray(dmask)
  np.testing.assert_array_equal(out[0], np.broadcast_to(q0, out[0].shape))
  centre = np.array([(REGION[0] + REGION[1]) / 2, (REGION[2] + REGION[3]) / 2])
  placed_counts = []
  for a, s in enumerate(levels):
    for b in range(N_KEYS):
      q = out[a, b]
      # Task objects: z and orientation kept, offsets scaled by one per-axis factor >= 1.
      np.testing.assert_array_equal(q[~dm, 2:], q0[~dm, 2:])
      k = (q[~dm, :2] - centre) / (q0[~dm, :2] - centre)
      np.testing.assert_allclose(k, np.broadcast_to(k[0], k.shape), rtol=1e-4)
      assert np.all(k >= 1 - 1e-6) and np.all(k <= 1 + s * P.LAYOUT_SPREAD + 1e-5)
      # Distractors: either parked as they were, or on the table, upright.
      placed = dm & (np.abs(q[:, 2] - np.asarray(rest)) < 1e-6) & (q[:, 0] < 1.0)
      np.testing.assert_array_equal(q[dm & ~placed], q0[dm & ~placed])
      assert placed.sum() == math.ceil(s * dm.sum() - 1e-6)
      np.testing.assert_allclose(np.linalg.norm(q[placed, 3:], axis=-1), 1.0, atol=1e-6)
      np.testing.assert_array_equal(q[placed, 4:6], 0.0)  # yaw only
      on_table = ~dm | placed
      xy = q[on_table, :2]
      assert np.all((xy[:, 0] >= REGION[0]) & (xy[:, 0] <= REGION[1]) & (xy[:, 1] >= REGION[2]) &
                    (xy[:, 1] <= REGION[3]))
      dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
      assert dist.min() >= MIN_DIST - 1e-6
      placed_counts.append(placed)
    if a:
      prev = np.asarray(placed_counts[-2 * N_KEYS:-N_KEYS])
      assert np.all(prev <= np.asarray(placed_counts[-N_KEYS:]))  # placed sets are nested in s
  spread = np.abs(out[:, :, ~dm, :2] - q0[~dm, :2]).mean(axis=(1, 2, 3))
  assert _strictly_increasing(spread)
  assert not np.allclose(out[4, 0], out[4, 1])  # keys differ
  np.testing.assert_allclose(jax.jit(fn)(KEYS[2], 1.0), out[4, 2], atol=1e-6)  # jit == jit(vmap)


# ---- the entry points -------------------------------------------------------------------
def test_apply_changes_only_its_family(scene):
  qpos, dmask, rest = _layout_inputs()
  rng = np.random.default_rng(1)
  setup = P.EpisodeSetup(T_world_cam=scene["T"], K=scene["K"],
                         init_state=jnp.asarray(rng.uniform(-1, 1, COMMAND_DIM), jnp.float32),
                         state_mask=jnp.asarray(np.arange(COMMAND_DIM) < 7), obj_qpos=qpos, lights=scene["lights"],
                         render_model=scene["rm"], instruction=INSTR, heldout_paraphrases=HELDOUT)
  info = P.SceneInfo(background_geom_ids=P.geom_ids_by_prefix(scene["m"], ("floor",)), region_xy=REGION,
                     rest_z_m=tuple(np.asarray(rest).tolist()), distractor_mask=tuple(np.asarray(dmask).tolist()),
                     min_dist_m=MIN_DIST, target_world=(0.0, 0.0, 0.0))
  fields = {"camera": {"T_world_cam", "K"}, "robot": {"init_state"}, "language": {"instruction"},
            "light": {"lights"}, "background": {"render_model"}, "noise": set(), "layout": {"obj_qpos"}}
  img = jnp.asarray(rng.integers(0, 256, (SIZE, SIZE, 3)), jnp.uint8)
  gid = jnp.zeros((SIZE, SIZE), jnp.int32)  # every pixel is the floor (geom 0)
  for family in P.FAMILIES:
    for s in (0.0, 1.0):
      p = P.Perturbation(family, s, seed=4)
      new = P.apply(p, setup, info)
      for name in ("T_world_cam", "K", "init_state", "state_mask", "obj_qpos", "lights", "render_model",
                   "instruction", "heldout_paraphrases"):
        same = jax.tree.map(lambda a, b: np.array_equal(np.asarray(a), np.asarray(b)), getattr(new, name),
                            getattr(setup, name))
        same = all(jax.tree.leaves(same)) if not isinstance(same, bool) else same
        assert same == (s == 0 or name not in fields[family]), (family, s, name)
      frame = np.asarray(P.apply_to_frame(p, img, gid, info))
      assert np.array_equal(frame, img) == (s == 0 or family not in ("background", "noise")), (family, s)
  with pytest.raises(ValueError):
    P.apply(P.Perturbation("layout", 1.0), setup, P.SceneInfo(distractor_mask=tuple(np.asarray(dmask).tolist())))


def test_batch_keys_equal_each_perturbations_key():
  # the generator's seeds (shard hash x 10,000 + attempt) pass 2**32
  seeds = [0, 1, 7, 12_345, 2**31 + 5, 2**32 - 1, 2**32, 16_351_300_001, -1, -2**40]
  fams = [i % len(P.FAMILIES) for i in range(len(seeds))]
  got = np.asarray(P.batch_keys(seeds, fams))
  want = np.stack([np.asarray(P.Perturbation(P.FAMILIES[f], 0.5, s).key()) for s, f in zip(seeds, fams)])
  np.testing.assert_array_equal(got, want)


def test_background_no_hit_marker_recolours_no_geom():
  """The ``-1`` that ``SceneInfo.background_geom_ids`` carries for the pattern's miss pixels names no geom:
  the model's last geom keeps its colour (it once wrapped around to it)."""
  rgba = jnp.asarray(np.linspace(0.1, 0.9, 5 * 4, dtype=np.float32).reshape(5, 4))
  rm = R.RenderModel.from_mujoco(mujoco.MjModel.from_xml_string(
      "<mujoco><worldbody>" + "".join(f'<geom name="g{i}" size=".1"/>' for i in range(5))
      + "</worldbody></mujoco>")).replace(geom_rgba=rgba)
  out = np.asarray(P.perturb_background(jax.random.PRNGKey(0), rm, np.array([0, 2, -1]), 1.0).geom_rgba)
  np.testing.assert_array_equal(out[[1, 3, 4]], np.asarray(rgba)[[1, 3, 4]])
  assert np.all(out[[0, 2], :3] != np.asarray(rgba)[[0, 2], :3])
  np.testing.assert_array_equal(out[:, 3], np.asarray(rgba)[:, 3])
