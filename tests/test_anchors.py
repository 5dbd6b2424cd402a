"""Anchors and the motion chunk, on hand-computed trajectories."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import anchors as A
from ucag_jax import geometry as G
from ucag_jax import kinematics as K
from ucag_jax import layout
from _util import random_qpos

pytestmark = pytest.mark.usefixtures("x64")


def _rz(a):
  return np.array(G.so3_exp(jnp.array([0.0, 0.0, a])))


def _track(T=5):
  """Left arm: p0 moves +0.01 m/step along world x, frame turns 0.1 rad/step about z."""
  p0 = np.zeros((T, 2, 3))
  p0[:, 0, 0] = 0.01 * np.arange(T)
  p0[:, 0, 2] = 1.0
  p1 = p0 + np.array([0.0, 0.0, -0.1])
  R = np.stack([np.stack([_rz(0.1 * t), np.eye(3)]) for t in range(T)])
  grip = np.stack([np.linspace(1.0, 0.0, T), np.zeros(T)], axis=1)
  return p0, p1, R, grip


def test_motion_chunk_hand_computed_fixed_camera():
  T, H = 5, 4
  p0, p1, R, grip = _track(T)
  # Camera at (0, 0, 2) rotated 90° about world z: cam x = world y, cam y = -world x,
  # cam z = world z. A world displacement (d, 0, 0) reads (0, -d, 0) in the camera.
  T_wc = np.eye(4)
  T_wc[:3, :3] = _rz(np.pi / 2)
  T_wc[:3, 3] = [0, 0, 2.0]
  T_wc = np.broadcast_to(T_wc, (T, 4, 4))
  g, m = A.motion_chunk(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(R), jnp.asarray(grip),
                        jnp.asarray(T_wc), 1, arm_valid=jnp.array([True, False]), horizon=H)
  assert g.shape == (H, 30) and m.shape == (H, 30)
  for h in range(1, H + 1):
    row, valid = g[h - 1], 1 + h < T
    if valid:
      np.testing.assert_allclose(row[0:3], [0.0, -0.01 * h, 0.0], atol=1e-12)  # Δp0
      np.testing.assert_allclose(row[3:6], [0.0, -0.01 * h, 0.0], atol=1e-12)  # Δp1 (rigid offset)
      np.testing.assert_allclose(row[6:8], [np.sin(0.1 * h), np.cos(0.1 * h)], atol=1e-12)
      np.testing.assert_allclose(row[8], grip[1 + h, 0], atol=1e-12)
      assert m[h - 1, :9].all()
    else:  # past the episode end
      assert not m[h - 1].any() and np.all(row == 0)
  assert not m[:, 9].any() and not m[:, 10:20].any()  # pad and unused right arm
  assert not m[:, 20:].any() and np.all(g[:, 20:] == 0)  # fixed camera


def test_motion_chunk_moving_camera_block_and_frame():
  T, H = 6, 3
  p0, p1, R, grip = _track(T)
  p0[:] = p0[0]  # a world-stationary wrist
  p1[:] = p1[0]
  R[:] = R[0]
  T_wc = np.stack([np.asarray(G.se3_from_rt(_rz(0.05 * t), jnp.array([0.02 * t, 0.0, 2.0])))
                   for t in range(T)])
  g, m = A.motion_chunk(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(R), jnp.asarray(grip),
                        jnp.asarray(T_wc), 0, arm_valid=jnp.array([True, False]),
                        camera_moves=True, horizon=H)
  # Displacements are in the camera frame at t: a stationary point does not move.
  np.testing.assert_allclose(g[:, 0:6], 0.0, atol=1e-12)
  np.testing.assert_allclose(g[:, 6:8], np.tile([0.0, 1.0], (H, 1)), atol=1e-12)
  for h in range(1, H + 1):
    rel = np.linalg.inv(T_wc[0]) @ T_wc[h]
    np.testing.assert_allclose(g[h - 1, 20:23], rel[:3, 3], atol=1e-12)
    np.testing.assert_allclose(g[h - 1, 23:29], np.concatenate([rel[:3, 0], rel[:3, 1]]), atol=1e-12)
  assert m[:, 20:29].all() and not m[:, 29].any()


def test_motion_chunk_channel_and_step_validity():
  T = 5
  p0, p1, R, grip = _track(T)
  step_valid = np.array([True, True, True, False, True])
  ch = np.ones((T, 2, 3), bool)
  ch[:, 0, 0] = False  # no depth: xyz channels masked
  g, m = A.motion_chunk(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(R), jnp.asarray(grip),
                        jnp.asarray(np.broadcast_to(np.eye(4), (T, 4, 4))), 0,
                        arm_valid=jnp.array([True, True]), step_valid=jnp.asarray(step_valid),
                        channel_valid=jnp.asarray(ch), horizon=4)
  assert not m[:, 0:6].any() and m[[0, 1, 3], 6:9].all()
  assert not m[2].any()  # frame 3 is invalid
  assert m[[0, 1, 3], 16:19].all()  # right arm valid here


def test_motion_chunk_traced_t_and_jit():
  p0, p1, R, grip = _track(8)
  T_wc = jnp.asarray(np.broadcast_to(np.eye(4), (8, 4, 4)))
  f = jax.jit(lambda t: A.motion_chunk(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(R),
                                       jnp.asarray(grip), T_wc, t, arm_valid=jnp.array([True, False]),
                                       horizon=3))
  g_all, m_all = jax.vmap(f)(jnp.arange(8))
  assert g_all.shape == (8, 3, 30)
  np.testing.assert_allclose(g_all[2, 0, 0], 0.01, atol=1e-12)
  assert not m_all[7].any()


def test_motion_chunk_shape_errors():
  with pytest.raises(ValueError, match="p1_world must have shape"):
    A.motion_chunk(jnp.zeros((4, 2, 3)), jnp.zeros((4, 3)), jnp.zeros((4, 2, 3, 3)), jnp.zeros((4, 2)),
                   jnp.zeros((4, 4, 4)), 0, arm_valid=jnp.array([True, False]))


def test_human_anchors():
  kp = np.zeros((21, 3))
  kp[0] = [0.0, 0.0, 0.5]
  kp[9] = [0.0, -0.09, 0.5]  # middle MCP above the wrist in the image
  kp[5] = [0.02, -0.085, 0.5]
  kp[17] = [-0.03, -0.07, 0.5]
  kp[4] = [0.05, -0.10, 0.5]
  kp[8] = [0.01, -0.16, 0.52]
  p0, p1, R, gamma = A.human_anchors(jnp.asarray(kp))
  np.testing.assert_allclose(p0, kp[0])
  np.testing.assert_allclose(p1, (kp[4] + kp[8]) / 2)
  np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
  np.testing.assert_allclose(R[:, 2], [0, -1, 0], atol=1e-12)  # wrist -> middle MCP
  d = np.linalg.norm(kp[4] - kp[8])
  expect = np.clip((d - A.HUMAN_GRIP_CLOSED_M) / (A.HUMAN_GRIP_OPEN_M - A.HUMAN_GRIP_CLOSED_M), 0, 1)
  assert float(gamma) == pytest.approx(expect)
  kp[8] = kp[4]  # pinch: closed
  assert float(A.human_anchors(jnp.asarray(kp))[3]) == 0.0
  with pytest.raises(ValueError, match=r"\(21, 3\)"):
    A.human_anchors(jnp.zeros((20, 3)))


@pytest.mark.parametrize("name", ["panda", "aloha", "gr1"])
def test_robot_anchors_match_sites(name):
  from ucag_jax import embodiments
  import mujoco
  emb = embodiments.get(name)
  geom = A.robot_geometry(name)
  m = emb.model()
  d = mujoco.MjData(m)
  rng = np.random.default_rng(0)
  d.qpos[:] = random_qpos(m, rng)
  mujoco.mj_kinematics(m, d)
  state = A.state_from_qpos(geom, jnp.asarray(d.qpos))
  anchors, T_wb = A.robot_anchors(geom, state)
  for i, man in enumerate(emb.manipulators):
    np.testing.assert_allclose(anchors.p0[i], d.site(man.p0_site).xpos, atol=1e-9)
    np.testing.assert_allclose(anchors.p1[i], d.site(man.p1_site).xpos, atol=1e-9)
    np.testing.assert_allclose(anchors.R[i].reshape(9), d.site(man.rot_site).xmat, atol=1e-9)
    assert 0.0 <= float(anchors.gripper[i]) <= 1.0
  np.testing.assert_allclose(T_wb[:3, 3], d.site(emb.base_site).xpos, atol=1e-9)
  assert list(np.asarray(anchors.valid)) == [True, len(emb.manipulators) == 2]


def test_gripper_openness_endpoints():
  geom = A.robot_geometry("panda")
  state = jnp.zeros(80)
  assert float(A.gripper_openness(geom, state.at[20].set(0.04))[0]) == pytest.approx(1.0)
  assert float(A.gripper_openness(geom, state.at[20].set(0.0))[0]) == pytest.approx(0.0)
  assert float(A.gripper_openness(geom, state.at[20].set(0.02))[0]) == pytest.approx(0.5)
