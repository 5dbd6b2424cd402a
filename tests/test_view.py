"""The rollout viewer: anchor projection, mp4 + brax HTML (the demo motion: tests/test_expert_controller.py)."""

import base64
import json
import re
import zlib

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ucag_jax import anchors as anchors_lib
from ucag_jax.experts import hand as hand_lib
from ucag_jax.sim import render
from ucag_jax.sim import scenes
from ucag_jax.sim import view

S = 64  # image side for the projection test (px)


def _home_anchors_and_camera(name):
  """p0, p1 ``(M, 3)`` at the home pose, and the main camera's MuJoCo pose, from C MuJoCo."""
  scene = scenes.get_scene(name)
  d = scene.make_data()
  if scene.family == "human_hand":
    p0, p1 = hand_lib.hand_anchors(hand_lib.hand_actuators(scene), d.qpos)
    p0, p1 = np.asarray(p0)[None], np.asarray(p1)[None]
  else:
    robot = scene.robot_geometry()
    a, _ = anchors_lib.robot_anchors(robot, anchors_lib.state_from_qpos(robot, d.qpos))
    valid = np.asarray(robot.arm_valid)
    p0, p1 = np.asarray(a.p0)[valid], np.asarray(a.p1)[valid]
  cam = scene.camera_ids[0]
  return scene, d, p0, p1, cam


def _project_home(name):
  scene, d, p0, p1, cam = _home_anchors_and_camera(name)
  rm = render.RenderModel.from_mujoco(scene.model)
  T_wc = render.camera_pose(jnp.asarray(d.cam_xpos[cam]), jnp.asarray(d.cam_xmat[cam].reshape(3, 3)))
  K = render.camera_intrinsics(rm, cam, S)
  pts = np.concatenate([p0, p1])
  uv, front = view.project_anchors(K, T_wc, jnp.asarray(pts))
  return scene, d, cam, pts, np.asarray(uv), np.asarray(front)


@pytest.mark.parametrize("name", ["panda", "aloha", "gr1", "human_hand"])
def test_projection_matches_mujoco_camera(name):
  scene, d, cam, pts, uv, front = _project_home(name)
  assert np.all(front)
  # The same pixels from MuJoCo's own camera frame (x right, y up, looking along -z).
  R = d.cam_xmat[cam].reshape(3, 3)
  p_mj = (pts - d.cam_xpos[cam]) @ R
  f = 0.5 * S / np.tan(0.5 * np.deg2rad(scene.model.cam_fovy[cam]))
  uv_ref = np.stack([S / 2 + f * p_mj[:, 0] / -p_mj[:, 2], S / 2 - f * p_mj[:, 1] / -p_mj[:, 2]], axis=-1)
  np.testing.assert_allclose(uv, uv_ref, atol=1e-3)


@pytest.mark.parametrize("name", [
    pytest.param("panda", marks=pytest.mark.xfail(
        strict=True, reason="scene: at the panda home pose the hand (p1 z = 1.24 m) is above the top edge "
                            "of the 'front' camera (v = -12 px of 64); it enters the view once it reaches down")),
    "aloha", "gr1", "human_hand"])
def test_home_anchors_project_inside_main_view(name):
  _, _, _, _, uv, front = _project_home(name)
  assert np.all(front)
  assert np.all((uv > 0) & (uv < S)), uv


def test_main_writes_mp4_html_and_still(tmp_path, capsys):
  import cv2
  out, html, still = tmp_path / "v.mp4", tmp_path / "v.html", tmp_path / "s.png"
  steps, size, scale = 3, 16, 4
  rc = view.main(["--embodiment", "panda", "--steps", str(steps), "--size", str(size), "--scale", str(scale),
                  "--all-views", "--out", str(out), "--html", str(html), "--still", str(still)])
  assert rc == 0
  printed = capsys.readouterr().out
  assert str(out) in printed and f"{steps + 1} frames" in printed

  cap = cv2.VideoCapture(str(out))
  frames = []
  while True:
    ok, f = cap.read()
    if not ok:
      break
    frames.append(f)
  cap.release()
  n_views = len(scenes.get_scene("panda").cameras)
  assert len(frames) == steps + 1
  assert frames[0].shape == (size * scale, n_views * size * scale, 3)
  assert max(f.std() for f in frames) > 1.0  # not blank

  page = html.read_text()
  b64 = re.search(r'var system = "([A-Za-z0-9+/=]+)"', page).group(1)
  system = json.loads(zlib.decompress(base64.b64decode(b64)))
  model = scenes.get_scene("panda").model
  assert len(system["states"]["x"]) == steps + 1
  assert len(system["states"]["x"][0]["pos"]) == model.nbody - 1
  names = set(system["geoms"])
  assert {"cube_red", "cube_green", "world", "robot/hand"} <= names, sorted(names)
  assert cv2.imread(str(still)) is not None


def test_brax_states_are_the_mujoco_body_poses():
  scene = scenes.get_scene("panda")
  d = scene.make_data()
  page = view.brax_html(scene.model, d.xpos[None].copy(), d.xquat[None].copy())
  b64 = re.search(r'var system = "([A-Za-z0-9+/=]+)"', page).group(1)
  x = json.loads(zlib.decompress(base64.b64decode(b64)))["states"]["x"][0]
  np.testing.assert_allclose(np.array(x["pos"]), d.xpos[1:], atol=1e-6)
  np.testing.assert_allclose(np.array(x["rot"]), d.xquat[1:], atol=1e-6)
  # Material colours are baked into the geoms brax draws (the scene colours by material).
  before = scene.model.geom_rgba.copy()
  rgba = view.brax_model(scene.model).geom_rgba
  g = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "cube_red_geom0")
  assert g >= 0
  np.testing.assert_allclose(rgba[g], scene.model.mat_rgba[scene.model.geom_matid[g]])
  np.testing.assert_array_equal(scene.model.geom_rgba, before)  # the scene's model is untouched
