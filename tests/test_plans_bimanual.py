"""Bimanual / humanoid expert plans: finite scripts of static shape under vmap, the orientation
steps they rely on, and one small batch that succeeds (C backend)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax.data import experts
from ucag_jax.data import plans_bimanual
from ucag_jax.sim import envs
from ucag_jax.sim import scenes
from ucag_jax.sim import scripted
from ucag_jax.sim import tasks

B = 2
_EMBODIMENT = {"bimanual": "aloha", "humanoid": "gr1"}


def _start(scene, task, keys):
  """Params, ``p1_world (B, 2, 3)``, ``R_world (B, 2, 3, 3)`` and ``qpos (B, nq)`` at reset, by FK."""
  params = jax.vmap(lambda k: task.sample(k, scene))(keys)
  qpos = np.stack([scene.with_objects(scene.home_qpos, np.asarray(q)) for q in params.object_qpos])
  chain = scene.robot_geometry().chain

  def anchors(q):
    pos, R = kinematics.fk(chain, kinematics.q_from_qpos(chain, q))
    return pos[jnp.array([2, 5])], R[jnp.array([3, 6])]  # the sites Env.observe reads p1 and R_world from

  p1, R = jax.jit(jax.vmap(anchors))(jnp.asarray(qpos, jnp.float32))
  return params, p1, R, jnp.asarray(qpos, jnp.float32)


@pytest.mark.parametrize("name", sorted(plans_bimanual.PLANS))
def test_plans_give_finite_scripts_of_static_shape_under_vmap(name):
  task = tasks.get_task(name)
  family = plans_bimanual.FAMILIES[name][0]
  assert task.family == family
  scene = scenes.get_scene(_EMBODIMENT[family])
  params, p1, R, qpos = _start(scene, task, jax.random.split(jax.random.PRNGKey(0), B))
  plan = plans_bimanual.PLANS[name]
  s = jax.jit(jax.vmap(lambda p, a, b, q: plan(scene, task, p, a, b, q)))(params, p1, R, qpos)
  P = s.target_world.shape[1]
  assert s.target_world.shape == (B, P, 2, 3) and s.gamma.shape == (B, P, 2) and s.align.shape == (B, P, 2)
  assert s.phase_end.shape == (B, P) and s.active.shape == (B, 2) and s.yaw_target_rad.shape == (B, 2)
  for leaf in jax.tree_util.tree_leaves(s):
    assert np.all(np.isfinite(np.asarray(leaf, np.float64))), name
  end = np.asarray(s.phase_end)
  assert np.all(np.diff(end, axis=1) > 0) and np.all(end == end[:1])  # static: the same for every env
  g = np.asarray(s.gamma)
  assert np.all((g >= 0) & (g <= 1))
  for field in ("approach_world", "closing_world"):
    v = getattr(s, field)
    if v is not None:
      assert v.shape == (B, P, 2, 3)
      np.testing.assert_allclose(np.linalg.norm(np.asarray(v), axis=-1), 1.0, atol=1e-4)
  # The targets lie over the table, within reach of the rig (world frame, m).
  t = np.asarray(s.target_world)
  assert np.all(np.abs(t[..., :2]) < 0.5) and np.all(t[..., 2] > scene.table_top_z)
  # Plans are registered with the experts core under their family.
  assert experts.get_plan(name, _EMBODIMENT[family]) is plan


def _rot(axis, angle_rad):
  return geometry.so3_exp(jnp.asarray(axis, jnp.float32) * angle_rad)


def test_tilt_and_orient_steps_turn_the_frame_towards_the_target():
  R = _rot([0.3, -0.2, 1.0], 0.7)
  a = jnp.array([0.0, 0.0, -1.0])
  x = jnp.array([1.0, 0.0, 0.0])
  for step in (lambda R: scripted.tilt_step_rad(R, a), lambda R: scripted.orient_step_rad(R, a, x)):
    def body(Rk, _):
      w = step(Rk)
      return geometry.so3_exp(w) @ Rk, jnp.linalg.norm(w)

    Rk, norms = jax.lax.scan(body, R, None, length=60)
    assert float(norms.max()) <= scripted.MAX_TILT_STEP_RAD + 1e-6
    np.testing.assert_allclose(Rk[:, 2], a, atol=1e-3)
  np.testing.assert_allclose(Rk[:, 0], x, atol=1e-3)  # orient_step also lines the x axis up
  # On target: zero steps, finite gradients.
  R_t = jnp.stack([x, jnp.cross(a, x), a], axis=1)
  np.testing.assert_allclose(scripted.tilt_step_rad(R_t, a), 0.0, atol=1e-6)
  np.testing.assert_allclose(scripted.orient_step_rad(R_t, a, x), 0.0, atol=1e-5)
  grad = jax.grad(lambda v: jnp.sum(scripted.tilt_step_rad(R_t, v)))(a)
  assert np.all(np.isfinite(np.asarray(grad)))


def test_motion_step_with_approach_is_one_rigid_rotation_about_p1():
  """Δp0 - Δp1 = ω × (p0 - p1) and Δψ = ω · a for the ω that turns the approach."""
  R = _rot([0.0, 1.0, 0.0], -np.pi / 2)  # approach (z) along +x, like aloha's left gripper at home
  R_w = jnp.stack([R, R])
  p1 = jnp.array([[-0.2, 0.0, 1.0], [0.2, 0.0, 1.0]])
  p0 = p1 - 0.14 * R_w[:, :, 2]
  script = scripted.Script(
      target_world=p1[None], gamma=jnp.ones((1, 2)), phase_end=jnp.array([10], jnp.int32),
      active=jnp.array([True, True]), yaw_target_rad=jnp.zeros(2), align=jnp.zeros((1, 2), bool),
      approach_world=jnp.array([[[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]]]))
  T_world_cam = geometry.look_at(jnp.array([0.0, -0.95, 1.4]), jnp.array([0.0, 0.08, 0.8]))
  g, mask = scripted.motion_step(script, jnp.asarray(0), p1, R_w, T_world_cam, p0_world=p0)
  assert bool(mask[0, :9].all()) and bool(mask[0, 10:19].all())
  R_wc = T_world_cam[:3, :3]
  dp0, dp1 = R_wc @ g[0, 0:3], R_wc @ g[0, 3:6]
  w = scripted.tilt_step_rad(R, jnp.array([0.0, 0.0, -1.0]))
  np.testing.assert_allclose(dp1, 0.0, atol=1e-6)  # p1 on target: it stays, the wrist swings
  np.testing.assert_allclose(dp0, jnp.cross(w, p0[0] - p1[0]), atol=1e-6)
  np.testing.assert_allclose(jnp.arctan2(g[0, 6], g[0, 7]), jnp.dot(w, T_world_cam[:3, 2]), atol=1e-6)


def test_a_small_batch_of_lift_tray_succeeds_on_aloha():
  env = envs.Env("aloha", tasks.get_task("lift_tray"), backend="c", image_size=8)
  seeds = np.arange(2)
  res = experts.run(env, experts.seed_keys(seeds), record=False, seeds=seeds)
  assert res.success.all(), res.success
  assert np.all(res.n_steps <= 110)
