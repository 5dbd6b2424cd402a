"""Environment API on both backends: reset/step/observe, determinism, parity."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import layout
from ucag_jax.sim import envs


class HoldTask:
  """A minimal task: objects at their home placement; success = red cube lifted 5 cm."""

  name = "hold"

  def sample(self, key, scene):
    qpos = np.asarray(scene.home_qpos)
    obj = np.stack([qpos[scene.object_qpos_adr(n):scene.object_qpos_adr(n) + 7] for n in scene.objects])
    jitter = jax.random.uniform(key, (len(scene.objects), 2), minval=-0.01, maxval=0.01)
    return {"object_qpos": jnp.asarray(obj).at[:, :2].add(jitter)}

  def success(self, static, params, qpos):
    z = static.object_poses(qpos)[0, 2]
    return z > static.table_top_z + 0.05

  def instruction(self, params, idx, heldout=False):
    return "hold still"


@pytest.fixture(scope="module")
def c_env():
  return envs.Env("panda", _Task(), backend="c", image_size=16)


class _Task(HoldTask):
  def sample(self, key, scene):
    return _Params(**super().sample(key, scene))


import dataclasses  # noqa: E402
from ucag_jax import _pytree  # noqa: E402


@_pytree.dataclass
class _Params:
  object_qpos: jax.Array


def test_backend_choice_is_reported(monkeypatch):
  assert envs.default_backend() == "c"  # CPU here
  monkeypatch.setenv("UCAG_SIM_BACKEND", "mjx")
  assert envs.default_backend() == "mjx"
  monkeypatch.setenv("UCAG_SIM_BACKEND", "warp")
  with pytest.raises(ValueError, match="expected one of"):
    envs.default_backend()


def test_c_reset_step_observe(c_env):
  keys = jax.random.split(jax.random.PRNGKey(0), 3)
  s = c_env.reset_batch(keys)
  assert "backend='c'" in repr(c_env)
  assert s.qpos.shape == (3, c_env.model.nq) and not np.any(s.success)
  cmd = np.zeros((3, 80))
  mask = np.broadcast_to(layout.command_mask("panda"), (3, 80))
  cmd[:, :7] = s.qpos[:, [c_env.model.jnt_qposadr[c_env.model.joint(f"robot/joint{i}").id] for i in range(1, 8)]]
  cmd[:, 0] += 0.2  # turn the base joint
  for _ in range(20):
    s = c_env.step_batch(s, cmd, mask)
  assert np.all(np.isfinite(s.qpos)) and np.all(s.step == 20)
  j1 = s.qpos[:, c_env.model.jnt_qposadr[c_env.model.joint("robot/joint1").id]]
  np.testing.assert_allclose(j1, cmd[:, 0], atol=0.02)  # position target tracked within 1 s
  obs = c_env.observe(s)
  K = len(c_env.scene.cameras)
  assert obs.rgb.shape == (3, K, 16, 16, 3) and obs.rgb.dtype == jnp.uint8
  assert obs.J.shape == (3, 2, 9, 80) and obs.T_base_cam.shape == (3, K, 4, 4)
  np.testing.assert_array_equal(obs.proprio_mask[0], layout.command_mask("panda"))
  assert obs.proprio[0, 0] == pytest.approx(j1[0])


def test_reset_is_deterministic_by_seed(c_env):
  k = jax.random.split(jax.random.PRNGKey(1), 2)
  a, b = c_env.reset_batch(k), c_env.reset_batch(k)
  np.testing.assert_array_equal(a.qpos, b.qpos)
  c = c_env.reset_batch(jax.random.split(jax.random.PRNGKey(2), 2))
  assert not np.allclose(a.qpos, c.qpos)


def test_masked_slots_keep_their_targets(c_env):
  s = c_env.reset_batch(jax.random.split(jax.random.PRNGKey(3), 1))
  before = s.ctrl.copy()
  s2 = c_env.step_batch(s, np.full((1, 80), 0.3), np.zeros((1, 80), bool))
  np.testing.assert_array_equal(s2.ctrl, before)
  with pytest.raises(ValueError, match=r"\(B, 80\)"):
    c_env.step_batch(s, np.zeros((1, 79)), np.zeros((1, 79), bool))


def test_mjx_and_c_agree():
  """Parity: the same scene and command sequence on both backends.

  Tolerance: robot joints within 2e-3 rad and object positions within 2e-3 m
  over 10 control steps (0.5 s, 100 physics steps); MJX runs in float32.
  """
  task = _Task()
  env_c = envs.Env("panda", task, backend="c", image_size=16)
  env_m = envs.Env("panda", task, backend="mjx", image_size=16)
  keys = jax.random.split(jax.random.PRNGKey(4), 1)
  sc, sm = env_c.reset_batch(keys), env_m.reset_batch(keys)
  np.testing.assert_allclose(np.asarray(sm.qpos), sc.qpos, atol=1e-5)
  mask = np.broadcast_to(layout.command_mask("panda"), (1, 80))
  for t in range(10):
    cmd = np.zeros((1, 80))
    cmd[0, :7] = np.asarray(sc.ctrl)[0, env_c.slot_act[:7]] + 0.01 * np.sin(np.arange(7) + t)
    sc = env_c.step_batch(sc, cmd, mask)
    sm = env_m.step_batch(sm, jnp.asarray(cmd, jnp.float32), jnp.asarray(mask))
  arm = [env_c.model.jnt_qposadr[env_c.model.joint(f"robot/joint{i}").id] for i in range(1, 8)]
  np.testing.assert_allclose(np.asarray(sm.qpos)[:, arm], sc.qpos[:, arm], atol=2e-3)
  objs = [env_c.scene.object_qpos_adr(n) for n in env_c.scene.objects]
  for a in objs:
    np.testing.assert_allclose(np.asarray(sm.qpos)[:, a:a + 3], sc.qpos[:, a:a + 3], atol=2e-3)


def test_egocentric_camera_moves_smoothly():
  env = envs.Env("human_hand", _Task(), backend="c", image_size=8)
  s = env.reset_batch(jax.random.split(jax.random.PRNGKey(5), 2))
  cam = env.scene.cameras.index("ego")
  poses = []
  for _ in range(4):
    poses.append(np.asarray(env.observe(s).T_world_cam)[:, cam])
    s = env.step_batch(s, np.zeros((2, 80)), np.zeros((2, 80), bool))
  steps = [np.linalg.norm(poses[i + 1][:, :3, 3] - poses[i][:, :3, 3], axis=-1) for i in range(3)]
  assert all(np.all(d > 1e-5) for d in steps)  # it moves every step ...
  assert all(np.all(d < 0.02) for d in steps)  # ... smoothly (< 2 cm per 50 ms)
  assert not np.allclose(poses[1][0], poses[1][1])  # paths differ per episode


def test_human_hand_anchors_follow_the_keypoints():
  from ucag_jax import anchors
  env = envs.Env("human_hand", _Task(), backend="c", image_size=8)
  s = env.reset_batch(jax.random.split(jax.random.PRNGKey(6), 1))
  d = env.scene.make_data()
  m = env.model
  adr = m.jnt_qposadr[m.joint("robot/hand_tx").id]
  qpos = np.array(s.qpos)
  qpos[0, adr] += 0.05  # slide the wrist 5 cm
  phys = np.array(s.physics)
  mujoco = __import__("mujoco")
  mujoco.mj_setState(m, d, phys[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
  d.qpos[:] = qpos[0]
  mujoco.mj_getState(m, d, phys[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
  s2 = s.replace(qpos=qpos, physics=phys)
  o1, o2 = env.observe(s), env.observe(s2)
  moved = np.asarray(o2.p0_world - o1.p0_world)[0, 0]
  assert np.linalg.norm(moved) == pytest.approx(0.05, abs=1e-6)
  mujoco.mj_kinematics(m, d)
  kp = np.stack([d.site(f"robot/kp{i:02d}").xpos for i in range(21)])
  np.testing.assert_allclose(o2.p1_world[0, 0], (kp[4] + kp[8]) / 2, atol=1e-5)
