"""Properties of the tabletop tasks (``ucag_jax.sim.tasks``).

Layouts are sampled batched (``vmap(task.sample)``, eagerly: op-by-op
dispatch reuses compiled primitives across tasks, where ``jit`` would compile
a program per task) once per task and shared by the tests; a few tests check
that ``jit`` gives the same results. Overlap is checked with an exact separating-axis test on
the objects' oriented footprints (independent of the sampler's own
axis-aligned test), and physically with C MuJoCo: no object-object contact at
reset, and nothing moves more than 5 mm in 0.5 s of physics.
"""

from __future__ import annotations

import functools
import itertools
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ucag_jax.sim import scenes
from ucag_jax.sim import tasks

BATCH = 64
EMBODIMENTS = scenes.SCENE_EMBODIMENTS
TASK_SCENES = [(t.name, e) for e in EMBODIMENTS for t in tasks.tasks_for(e)]


@functools.lru_cache(maxsize=None)
def _batch(name: str) -> tasks.TaskParams:
  task = tasks.get_task(name)
  keys = jax.random.split(jax.random.key(7), BATCH)
  return jax.tree.map(np.asarray, jax.vmap(task.sample)(keys))


def _one(params: tasks.TaskParams, i: int) -> tasks.TaskParams:
  return jax.tree.map(lambda x: x[i], params)


# ---- registry and language ---------------------------------------------------------------------------


def test_registry():
  assert len(set(tasks.names())) == len(tasks.names())
  for e in EMBODIMENTS:
    assert len(tasks.tasks_for(e)) >= 4
  assert [t.name for t in tasks.tasks_for("aloha")] == [t.name for t in tasks.tasks_for("arx")]
  assert "pick_bread" in [t.name for t in tasks.tasks_for("panda")]  # evaluated on the robot ...
  assert "pick_bread" not in [t.name for t in tasks.demo_tasks_for("panda")]  # ... demonstrated only by
  assert "pick_bread" in [t.name for t in tasks.demo_tasks_for("human_hand")]  # the human hand
  assert tasks.demo_tasks_for("arx") == ()  # zero-shot transfer target
  with pytest.raises(KeyError, match="pick_cube"):
    tasks.get_task("juggle")


@pytest.mark.parametrize("name", tasks.names())
def test_paraphrase_sets(name):
  task = tasks.get_task(name)
  assert task.paraphrases[0] == task.template
  assert len(task.paraphrases) >= 5 and len(task.heldout_paraphrases) >= 3
  assert not set(task.paraphrases) & set(task.heldout_paraphrases)
  assert len(set(task.paraphrases)) == len(task.paraphrases)
  fields = set(re.findall(r"{(\w+)}", task.template))
  for p in task.paraphrases + task.heldout_paraphrases:
    assert set(re.findall(r"{(\w+)}", p)) <= fields | {"other"}, p
  # Every choice combination that sampling produces renders, and names its object/colour/side.
  params = _batch(name)
  seen = set()
  for i in range(BATCH):
    p = _one(params, i)
    seen.add(tuple(p.choice))
    for heldout in (False, True):
      for text in task.instructions(p, heldout):
        for word in task.keywords(p):
          assert word in text, (text, word)
  assert task.instruction(_one(params, 0), 7) == task.instruction(_one(params, 0), 7 % len(task.paraphrases))
  n_options = {"pick_cube": 2, "place_cube_on_plate": 4, "push_cube": 4, "stack_cubes": 2, "handover_block": 2,
               "place_cube_side_plate": 4, "tray_to_plate": 4, "lift_object": 4, "object_in_box": 4,
               "handover_object": 4}
  assert len(seen) == n_options.get(name, len(seen)), seen  # the batch covers every choice


# ---- layouts ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", tasks.names())
def test_sample_is_deterministic_and_batched(name):
  task = tasks.get_task(name)
  params = _batch(name)
  st = scenes.get_scene(task.reference_embodiment).static
  assert params.object_qpos.shape == (BATCH, len(st.object_names), 7)
  assert params.choice.shape == (BATCH, tasks.MAX_CHOICES) and params.choice.dtype == np.int32
  key = jax.random.split(jax.random.key(7), BATCH)[3]
  one = task.sample(key, scenes.get_scene(task.reference_embodiment))  # no vmap: the same params
  np.testing.assert_allclose(one.object_qpos, params.object_qpos[3], atol=1e-6)
  np.testing.assert_array_equal(one.choice, params.choice[3])
  np.testing.assert_array_equal(task.sample(key).object_qpos, one.object_qpos)  # same key, same layout
  # Different keys, different layouts.
  xy = params.object_qpos[:, :, :2].reshape(BATCH, -1)
  assert len({tuple(np.round(r, 6)) for r in xy}) == BATCH


@pytest.mark.parametrize("name", ["tray_to_plate"])
def test_sample_and_success_jit(name):
  """jit(vmap(sample)) and jit(vmap(success)) agree with the eager results."""
  task = tasks.get_task(name)
  scene = scenes.get_scene(task.reference_embodiment)
  keys = jax.random.split(jax.random.key(7), BATCH)[:8]
  jitted = jax.jit(jax.vmap(task.sample))(keys)
  np.testing.assert_allclose(jitted.object_qpos, _batch(name).object_qpos[:8], atol=1e-6)
  np.testing.assert_array_equal(jitted.choice, _batch(name).choice[:8])
  qpos = np.stack([tasks.place_success_state(task, _one(jitted, i), scene) if i % 2 else
                   task.reset_qpos(scene, _one(jitted, i)) for i in range(8)])
  ok = jax.jit(jax.vmap(lambda p, q: task.success(scene.static, p, q)))(jitted, qpos)
  np.testing.assert_array_equal(ok, np.arange(8) % 2 == 1)


def _corners(xy, yaw, half_xy):
  c, s = np.cos(yaw), np.sin(yaw)
  R = np.array([[c, -s], [s, c]])
  signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]])  # in order around the box
  return xy + (signs * half_xy) @ R.T


def _footprints_overlap(a, b) -> bool:
  """Separating-axis test for two convex polygons (4 corners each)."""
  for poly in (a, b):
    for k in range(4):
      edge = poly[(k + 1) % 4] - poly[k]
      axis = np.array([-edge[1], edge[0]])
      pa, pb = a @ axis, b @ axis
      if pa.max() <= pb.min() or pb.max() <= pa.min():
        return False
  return True


def _yaw(quat):
  return 2.0 * np.arctan2(quat[3], quat[0])


@pytest.mark.parametrize("name", tasks.names())
def test_layouts_are_on_the_table_and_do_not_overlap(name):
  task = tasks.get_task(name)
  scene = scenes.get_scene(task.reference_embodiment)
  st = scene.static
  params = _batch(name)
  half = np.asarray(st.obj_half)
  (xlo, ylo), (xhi, yhi) = scene.table_xy
  for i in range(BATCH):
    q = params.object_qpos[i]
    np.testing.assert_allclose(q[:, 4:6], 0.0, atol=1e-7)  # upright: yaw only
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:], axis=-1), 1.0, atol=1e-6)
    feet = [_corners(q[k, :2], _yaw(q[k, 3:]), half[k, :2]) for k in range(len(q))]
    z_bottom = q[:, 2] - half[:, 2]
    for k in range(len(q)):
      assert np.all((feet[k][:, 0] > xlo) & (feet[k][:, 0] < xhi) & (feet[k][:, 1] > ylo) & (feet[k][:, 1] < yhi))
      on_table = abs(z_bottom[k] - scene.table_top_z) < 1e-5
      supports = [j for j in range(len(q)) if j != k and abs(z_bottom[k] - (q[j, 2] + st.obj_support_z[j])) < 1e-5
                  and _footprints_overlap(feet[k], feet[j])]
      assert on_table or supports, (name, i, st.object_names[k])
    for a, b in itertools.combinations(range(len(q)), 2):
      same_level = abs(z_bottom[a] - z_bottom[b]) < 1e-5
      if same_level:
        assert not _footprints_overlap(feet[a], feet[b]), (name, i, st.object_names[a], st.object_names[b])


@pytest.mark.parametrize("name", tasks.names())
def test_reset_layouts_are_physically_at_rest(name):
  """C MuJoCo from the reset state: no object interpenetrates another, nothing slides or tips."""
  task = tasks.get_task(name)
  scene = scenes.get_scene(task.reference_embodiment)
  m = scene.model
  obj_bodies = {scene.object_body_id(o) for o in scene.objects}
  params = _batch(name)
  for i in range(3):
    d = mujoco.MjData(m)
    d.qpos[:] = task.reset_qpos(scene, _one(params, i))
    d.ctrl[:] = scene.home_ctrl
    mujoco.mj_forward(m, d)
    for c in d.contact[:d.ncon]:
      b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
      if b1 in obj_bodies and b2 in obj_bodies:
        assert c.dist > -1e-4, (name, i, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1),
                                mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2))
    start = d.qpos.copy()
    for _ in range(100):
      mujoco.mj_step(m, d)
    for o in scene.objects:
      a = scene.object_qpos_adr(o)
      assert np.linalg.norm(d.qpos[a:a + 3] - start[a:a + 3]) < 5e-3, (name, i, o)


# ---- success -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_success_false_at_reset_true_when_placed(embodiment):
  """Every task of the scene, 4 layouts each, in one jitted program (vmap over layouts);
  float32 qpos like MJX data.qpos, and eagerly NumPy float64 like C MuJoCo's."""
  scene = scenes.get_scene(embodiment)
  task_list = tasks.tasks_for(embodiment)
  params = [jax.tree.map(lambda x: x[:4], _batch(t.name)) for t in task_list]
  reset = [np.stack([t.reset_qpos(scene, _one(p, i)) for i in range(4)]) for t, p in zip(task_list, params)]
  done = [np.stack([tasks.place_success_state(t, _one(p, i), scene) for i in range(4)])
          for t, p in zip(task_list, params)]

  @jax.jit
  def check(params, qpos):
    return [jax.vmap(lambda p, q, t=t: t.success(scene.static, p, q))(p, q) for t, p, q in zip(task_list, params, qpos)]

  f32 = lambda qs: [jnp.asarray(q, jnp.float32) for q in qs]
  for t, at_reset, placed in zip(task_list, check(params, f32(reset)), check(params, f32(done))):
    np.testing.assert_array_equal(at_reset, False, err_msg=t.name)
    np.testing.assert_array_equal(placed, True, err_msg=t.name)
  t = task_list[0]
  assert bool(t.success(scene, _one(params[0], 0), done[0][0]))
  assert not bool(t.success(scene, _one(params[0], 0), reset[0][0]))


_PLACEMENT_TASKS = [(n, e) for n, e in TASK_SCENES if n in (
    "place_cube_on_plate", "push_cube", "stack_cubes", "place_cube_side_plate", "cubes_in_box", "tray_to_plate",
    "object_in_box")]


@pytest.mark.parametrize("name,embodiment", [(n, e) for n, e in _PLACEMENT_TASKS if e in ("panda", "aloha", "gr1")])
def test_placed_states_are_physically_stable(name, embodiment):
  """Placed objects settle where they are put (C MuJoCo, 0.5 s): still a success, now with qvel."""
  task = tasks.get_task(name)
  scene = scenes.get_scene(embodiment)
  p = _one(_batch(name), 1)
  placed, reset = tasks.place_success_state(task, p, scene), task.reset_qpos(scene, p)
  d = mujoco.MjData(scene.model)
  d.qpos[:] = placed
  d.ctrl[:] = scene.home_ctrl
  for _ in range(100):
    mujoco.mj_step(scene.model, d)
  assert bool(task.success(scene, p, d.qpos, d.qvel))
  adr = scene.object_qpos_adr
  moved = max(scene.objects, key=lambda o: np.linalg.norm(placed[adr(o):adr(o) + 3] - reset[adr(o):adr(o) + 3]))
  sliding = d.qvel.copy()
  sliding[scene.object_dof_adr(moved)] = 0.3  # the placed object still moving: not at rest yet
  assert not bool(task.success(scene, p, d.qpos, sliding))
