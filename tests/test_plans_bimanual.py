"""Bimanual / humanoid expert plans: finite scripts of named phases of static shape under vmap, and one
small batch that succeeds (C backend). The orientation steps they rely on: tests/test_expert_controller.py."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import kinematics
from ucag_jax import experts
from ucag_jax.sim import envs
from ucag_jax.sim import scenes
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


_PLANS = [(name, family) for name, family in experts.registered() if family in _EMBODIMENT]


@pytest.mark.parametrize("name, family", _PLANS)
def test_plans_give_finite_scripts_of_static_shape_under_vmap(name, family):
  task = tasks.get_task(name)
  assert task.family == family
  scene = scenes.get_scene(_EMBODIMENT[family])
  params, p1, R, qpos = _start(scene, task, jax.random.split(jax.random.PRNGKey(0), B))
  spec = experts.get(name, _EMBODIMENT[family])
  s = jax.jit(jax.vmap(lambda p, a, b, q: spec.plan(scene, task, p, a, b, q, spec.tuning)))(params, p1, R, qpos)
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
  # Every phase is named, and the phases the spec names exist.
  assert len(s.phase_names) == P and all(s.phase_names) and len(set(s.phase_names)) == P
  for phase in spec.replan_phases + ((spec.end_phase,) if spec.end_phase else ()):
    assert s.phase_index(phase) > 0


def test_a_small_batch_of_lift_tray_succeeds_on_aloha():
  env = envs.Env("aloha", tasks.get_task("lift_tray"), backend="c", image_size=8)
  seeds = np.arange(2)
  res = experts.run(env, experts.seed_keys(seeds), record=False, seeds=seeds)
  assert res.success.all(), res.success
  assert np.all(res.n_steps <= 110)
