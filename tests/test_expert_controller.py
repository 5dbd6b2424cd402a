"""The experts' controllers: the orientation steps and the motion chunk (robots), the human hand's
direct actuator targets, and the demo motion moving a cube (C backend)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts import controller
from ucag_jax.experts import demo
from ucag_jax.experts import hand as hand_lib
from ucag_jax.experts import script as script_lib
from ucag_jax.sim import envs
from ucag_jax.sim import scenes
from ucag_jax.sim import view


def _rot(axis, angle_rad):
  return geometry.so3_exp(jnp.asarray(axis, jnp.float32) * angle_rad)


def test_tilt_and_orient_steps_turn_the_frame_towards_the_target():
  R = _rot([0.3, -0.2, 1.0], 0.7)
  a = jnp.array([0.0, 0.0, -1.0])
  x = jnp.array([1.0, 0.0, 0.0])
  for step in (lambda R: controller.tilt_step_rad(R, a), lambda R: controller.orient_step_rad(R, a, x)):
    def body(Rk, _):
      w = step(Rk)
      return geometry.so3_exp(w) @ Rk, jnp.linalg.norm(w)

    Rk, norms = jax.lax.scan(body, R, None, length=60)
    assert float(norms.max()) <= controller.MAX_TILT_STEP_RAD + 1e-6
    np.testing.assert_allclose(Rk[:, 2], a, atol=1e-3)
  np.testing.assert_allclose(Rk[:, 0], x, atol=1e-3)  # orient_step also lines the x axis up
  # On target: zero steps, finite gradients.
  R_t = jnp.stack([x, jnp.cross(a, x), a], axis=1)
  np.testing.assert_allclose(controller.tilt_step_rad(R_t, a), 0.0, atol=1e-6)
  np.testing.assert_allclose(controller.orient_step_rad(R_t, a, x), 0.0, atol=1e-5)
  grad = jax.grad(lambda v: jnp.sum(controller.tilt_step_rad(R_t, v)))(a)
  assert np.all(np.isfinite(np.asarray(grad)))


def test_motion_step_with_approach_is_one_rigid_rotation_about_p1():
  """Δp0 - Δp1 = ω × (p0 - p1) and Δψ = ω · a for the ω that turns the approach."""
  R = _rot([0.0, 1.0, 0.0], -np.pi / 2)  # approach (z) along +x, like aloha's left gripper at home
  R_w = jnp.stack([R, R])
  p1 = jnp.array([[-0.2, 0.0, 1.0], [0.2, 0.0, 1.0]])
  p0 = p1 - 0.14 * R_w[:, :, 2]
  script = script_lib.Script(
      target_world=p1[None], gamma=jnp.ones((1, 2)), phase_end=jnp.array([10], jnp.int32),
      active=jnp.array([True, True]), yaw_target_rad=jnp.zeros(2), align=jnp.zeros((1, 2), bool),
      approach_world=jnp.array([[[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]]]))
  T_world_cam = geometry.look_at(jnp.array([0.0, -0.95, 1.4]), jnp.array([0.0, 0.08, 0.8]))
  g, mask = controller.motion_step(script, jnp.asarray(0), p1, R_w, T_world_cam, p0_world=p0)
  assert bool(mask[0, :9].all()) and bool(mask[0, 10:19].all())
  R_wc = T_world_cam[:3, :3]
  dp0, dp1 = R_wc @ g[0, 0:3], R_wc @ g[0, 3:6]
  w = controller.tilt_step_rad(R, jnp.array([0.0, 0.0, -1.0]))
  np.testing.assert_allclose(dp1, 0.0, atol=1e-6)  # p1 on target: it stays, the wrist swings
  np.testing.assert_allclose(dp0, jnp.cross(w, p0[0] - p1[0]), atol=1e-6)
  np.testing.assert_allclose(jnp.arctan2(g[0, 6], g[0, 7]), jnp.dot(w, T_world_cam[:3, 2]), atol=1e-6)


def test_demo_grasp_moves_a_cube_panda():
  env = envs.Env("panda", view.HomeTask(), backend="c", image_size=8)
  ctl = demo.DemoMotion(env)
  state = env.reset_batch(jax.random.PRNGKey(0)[None])
  obs = env.observe(state)
  scripts = ctl.scripts(state, obs)
  i = env.scene.object_index(ctl.plans[0].obj)
  start = np.asarray(env.static.object_poses(state.qpos[0]))[i, :3]
  n = 60  # above (20) + down (18) + close (12) + 10 steps of lift
  for t in range(n):
    state = ctl.step(scripts, state, obs, t)
    obs = env.observe(state)
  end = np.asarray(env.static.object_poses(state.qpos[0]))[i, :3]
  assert np.linalg.norm(end - start) > 0.01, (start, end)
  assert end[2] > start[2] + 0.01  # lifted, not just nudged


def test_hand_ctrl_drives_the_human_hand_anchor_to_its_target():
  scene = scenes.get_scene("human_hand")
  acts = hand_lib.hand_actuators(scene)
  d = scene.make_data()
  _, p1 = hand_lib.hand_anchors(acts, d.qpos)
  goal = np.asarray(p1) + np.array([0.05, -0.04, -0.03])
  script = script_lib.Script(target_world=jnp.asarray(np.stack([goal, goal]))[None], gamma=jnp.ones((1, 2)),
                            phase_end=jnp.array([1], jnp.int32), active=jnp.array([True, False]),
                            yaw_target_rad=jnp.zeros(2), align=jnp.zeros((1, 2), bool))
  for t in range(30):
    _, p1 = hand_lib.hand_anchors(acts, d.qpos)
    d.ctrl[:] = np.asarray(hand_lib.hand_ctrl(acts, script, jnp.asarray(t), jnp.asarray(d.ctrl), p1))
    for _ in range(scenes.N_SUBSTEPS):
      mujoco.mj_step(scene.model, d)
  _, p1 = hand_lib.hand_anchors(acts, d.qpos)
  assert np.linalg.norm(np.asarray(p1) - goal) < 0.005
  # FK anchors agree with MuJoCo's sites (kp00; kp04/kp08 midpoint).
  p0, p1 = hand_lib.hand_anchors(acts, d.qpos)
  mujoco.mj_kinematics(scene.model, d)
  site = lambda n: d.site(scene.robot_prefix + n).xpos
  np.testing.assert_allclose(p0, site("kp00"), atol=1e-5)
  np.testing.assert_allclose(p1, 0.5 * (site("kp04") + site("kp08")), atol=1e-5)
