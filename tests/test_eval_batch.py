"""One compile per embodiment: a suite as one batch = the per-item path (issue 19, item 2)."""

import dataclasses

import jax
import numpy as np
import pytest

from ucag_jax.eval import batch, policies, reset, rollout, suites
from ucag_jax.sim import envs, scenes, tasks

SIZE = 16
PANDA_TASKS = ("pick_cube", "place_cube_on_plate", "push_cube", "stack_cubes", "pick_bread")


@pytest.fixture(scope="module")
def suite_env():
  return batch.suite_env("panda", backend="c", image_size=SIZE)


@pytest.fixture(scope="module")
def tiny_policy():
  from ucag_jax.policy import config, model
  cfg = config.get_config("tiny", width=16, depth=1, n_heads=2, aux_heads=2, action_width=16, action_layers=1,
                          action_heads=2, text_layers=1, motion_mult=1, image_size=SIZE, patch_size=8,
                          n_pool_queries=2)
  return policies.LearnedPolicy(model.init_policy(jax.random.PRNGKey(0), cfg), cfg, "learned", k=5)


def _item(task, family=None, base_seed=0):
  p = None if family is None else suites.get_suite("perturb").items[0].perturbation
  p = None if p is None else dataclasses.replace(p, family=family)
  return suites.SuiteItem("panda", task, p, base_seed)


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_task_switch_samples_and_checks_each_task_as_itself():
  scene = scenes.get_scene("panda")
  sw = tasks.TaskSwitch.of(PANDA_TASKS[:3])
  keys = jax.random.split(jax.random.PRNGKey(3), 4)
  tid = np.array([0, 1, 2, 1], np.int32)
  got = jax.jit(jax.vmap(lambda k, t: sw.sample(k, scene, task_id=t)))(keys, tid)
  np.testing.assert_array_equal(got.task_id, tid)
  for i, t in enumerate(sw.tasks):
    want = jax.jit(jax.vmap(lambda k: t.sample(k, scene)))(keys)
    mine = tid == i
    np.testing.assert_array_equal(got.choice[mine], want.choice[mine])
    # Another program (the switch's) may round the layout's float32 arithmetic differently: within an ulp.
    np.testing.assert_allclose(got.object_qpos[mine], want.object_qpos[mine], rtol=0, atol=1e-6)
  # Success: each task's solved state passes its own check through the switch, and the switch answers every
  # task's check on every state exactly as the task does.
  p0 = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], got)
  states = [tasks.place_success_state(t, p0.inner(), scene) for t in sw.tasks]
  check = jax.jit(lambda p, q: sw.success(scene, p, q))
  for i, t in enumerate(sw.tasks):
    assert bool(check(p0.replace(task_id=np.int32(i)), states[i])), t.name
    for q in states:
      assert bool(check(p0.replace(task_id=np.int32(i)), q)) == bool(t.success(scene, p0.inner(), q))
  with pytest.raises(ValueError, match="one task family"):
    tasks.TaskSwitch.of(["pick_cube", "lift_tray"])
  with pytest.raises(ValueError, match="not one of"):
    sw.index("lift_tray")


def test_switch_reset_equals_each_task_reset(suite_env):
  """Same seeds and perturbations -> the same start, setup and instructions as the task's own env."""
  seeds = np.arange(6) + 40
  fam = np.array([reset.perturb_lib.FAMILIES.index(f) for f in ("noise", "camera", "robot", "layout", "language",
                                                                "light")], np.int32)
  sev = np.array([0.0, 0.5, 0.5, 0.75, 0.5, 0.25])
  spec = reset.EpisodeSpec(seeds, seeds + 7, fam, sev)
  for name in ("place_cube_on_plate", "push_cube"):
    env = envs.Env("panda", tasks.get_task(name), backend="c", image_size=SIZE)
    s1, e1, t1 = reset.reset(env, spec)
    s2, e2, t2 = reset.reset(suite_env, spec.with_task(suite_env.task.index(name)))
    assert t1 == t2
    np.testing.assert_array_equal(s1.qpos, s2.qpos)
    np.testing.assert_array_equal(s1.ctrl, s2.ctrl)
    np.testing.assert_array_equal(s1.task.object_qpos, s2.task.object_qpos)
    np.testing.assert_array_equal(s1.task.choice, s2.task.choice)
    np.testing.assert_array_equal(s1.success, s2.success)
    for a, b in zip(jax.tree_util.tree_leaves(e1), jax.tree_util.tree_leaves(e2)):
      np.testing.assert_array_equal(a, b)
  with pytest.raises(ValueError, match="with_task"):
    reset.reset(suite_env, spec)
  with pytest.raises(ValueError, match="task indices must be <"):
    reset.reset(suite_env, spec.with_task(len(PANDA_TASKS)))


def _per_item(items, limits, policy, n, backend="c"):
  out = []
  for it, ms in zip(items, limits):
    env = envs.Env("panda", tasks.get_task(it.task), backend=backend, image_size=SIZE)
    out.append(rollout.evaluate(env, policy, it.seeds(n), perturbation=it.perturbation, max_steps=ms, n_video=n))
  return out


def _compare(items, one, per, atol_p1=0.0, exact_rgb=True):
  for it, a, b in zip(items, one, per):
    np.testing.assert_array_equal(a.seeds, b.seeds)
    np.testing.assert_array_equal(a.success, b.success, err_msg=it.name)
    np.testing.assert_array_equal(a.final_success, b.final_success, err_msg=it.name)
    np.testing.assert_array_equal(a.first_success_step, b.first_success_step, err_msg=it.name)
    assert a.n_steps == b.n_steps and a.instructions == b.instructions, it.name
    assert a.video["rgb"].shape == b.video["rgb"].shape, it.name
    np.testing.assert_allclose(a.video["p1"], b.video["p1"], rtol=0, atol=atol_p1, err_msg=it.name)
    np.testing.assert_array_equal(a.video["rgb"][:, 0], b.video["rgb"][:, 0], err_msg=it.name)  # the start
    if exact_rgb:
      np.testing.assert_array_equal(a.video["rgb"], b.video["rgb"], err_msg=it.name)


def test_chunks_are_fixed_size_and_padded():
  assert [c.tolist() for c in batch.chunks(5, 2)] == [[0, 1], [2, 3], [4, 4]]
  assert [c.tolist() for c in batch.chunks(3, 8)] == [[0, 1, 2]]
  with pytest.raises(ValueError, match="chunk size"):
    batch.chunks(3, 0)


def test_one_batch_equals_per_item_learned_c(suite_env, tiny_policy):
  """Two tasks, the two post-render families and two step limits in one batch: bit for bit the per-item
  path's outcomes, instructions and anchors and images at every re-planning point.

  The chunk is an item's size here: the policy's matmuls round differently at another batch size (the
  per-item path at B = 4 differs from itself at B = 2 by ~6e-5 m in p1 after one chunk), which
  ``test_one_batch_straddling_chunks_c`` checks at a tolerance."""
  items = [_item("stack_cubes", "noise"), _item("place_cube_on_plate", "background", 5)]
  limits = [10, 5]
  res = batch.evaluate_suite(suite_env, tiny_policy, items, 2, max_steps=limits, chunk_size=2, n_video=2)
  _compare(items, res, _per_item(items, limits, tiny_policy, 2))
  moved = np.abs(res[0].video["p1"][:, -1] - res[0].video["p1"][:, 0]).max()
  assert moved > 1e-4  # the arm moved: not a comparison of still frames


@pytest.mark.slow  # ~90 s on 2 cores
def test_one_batch_straddling_chunks_c(suite_env, tiny_policy):
  """Items straddling chunks of 3, the last padded; language and layout too: the per-item outcomes, and its
  anchors within the batch-size rounding of the policy (1e-3 m)."""
  items = [_item("pick_cube"), _item("push_cube", "language", 5), _item("stack_cubes", "noise"),
           _item("pick_cube", "layout", 9)]
  limits = [10, 10, 5, 10]
  res = batch.evaluate_suite(suite_env, tiny_policy, items, 2, max_steps=limits, chunk_size=3, n_video=2)
  _compare(items, res, _per_item(items, limits, tiny_policy, 2), atol_p1=1e-3, exact_rgb=False)


def test_one_batch_compiles_once_for_every_chunk_and_suite(suite_env, tiny_policy):
  """A second call with other tasks and perturbations (same chunk size and limit) compiles nothing; chunks of
  3 over 4 and 6 episodes: padded, items straddling chunks."""
  n = []
  jax.monitoring.register_event_duration_secs_listener(
      lambda event, *_a, **_k: n.append(event) if event == "/jax/core/compile/backend_compile_duration" else None)
  items = [_item("pick_bread"), _item("push_cube", "camera")]
  batch.evaluate_suite(suite_env, tiny_policy, items, 2, max_steps=5, chunk_size=3)
  assert n  # the first call compiled (the reset at B = 3 at least)
  n.clear()
  items = [_item("stack_cubes", "light"), _item("pick_cube", "robot", 3), _item("place_cube_on_plate", "layout")]
  batch.evaluate_suite(suite_env, tiny_policy, items, 2, max_steps=5, chunk_size=3)
  assert not n, n


def test_one_batch_refuses_bad_input(suite_env, tiny_policy):
  with pytest.raises(ValueError, match="once per embodiment"):
    batch.evaluate_suite(suite_env, tiny_policy, [_item("pick_cube"), suites.SuiteItem("aloha", "lift_tray")], 1)
  with pytest.raises(ValueError, match="unknown task names"):
    batch.evaluate_suite(suite_env, tiny_policy, [_item("pick_cubes")], 1)
  with pytest.raises(ValueError, match="suite_env"):
    batch.evaluate_suite(suite_env, tiny_policy, [suites.SuiteItem("aloha", "lift_tray")], 1)
  with pytest.raises(ValueError, match="not one of"):
    batch.evaluate_suite(suite_env, tiny_policy, [_item("lift_tray")], 1)
  with pytest.raises(ValueError, match="SwitchOracle"):
    env1 = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=SIZE)
    batch.evaluate_suite(suite_env, policies.OraclePolicy(env1), [_item("pick_cube")], 1)
  with pytest.raises(ValueError, match="TaskSwitch"):
    batch.evaluate_suite(env1, tiny_policy, [_item("pick_cube")], 1)
  with pytest.raises(ValueError, match="entries for"):
    batch.evaluate_suite(suite_env, tiny_policy, [_item("pick_cube")], 1, max_steps=[5, 5])
  with pytest.raises(ValueError, match="n_episodes"):
    batch.evaluate_suite(suite_env, tiny_policy, [_item("pick_cube")], 0)


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_one_batch_oracle_equals_per_item_with_successes(suite_env):
  """The scripted expert over a switch: the same successes (some) and first-success steps as per item."""
  items = [_item("pick_cube"), _item("pick_cube", base_seed=0), _item("place_cube_on_plate", "noise")]
  limits = [60, 20, 30]
  res = batch.evaluate_suite(suite_env, batch.SwitchOracle(suite_env), items, 2, max_steps=limits, chunk_size=4)
  for it, ms, a in zip(items, limits, res):
    env = envs.Env("panda", tasks.get_task(it.task), backend="c", image_size=SIZE)
    b = rollout.evaluate(env, policies.OraclePolicy(env), it.seeds(2), perturbation=it.perturbation, max_steps=ms)
    np.testing.assert_array_equal(a.success, b.success, err_msg=it.name)
    np.testing.assert_array_equal(a.first_success_step, b.first_success_step, err_msg=it.name)
    np.testing.assert_array_equal(a.final_success, b.final_success, err_msg=it.name)
  assert res[0].success.all() and not res[1].success.any()  # frozen at 20 steps: the lift comes later


@pytest.mark.slow  # the MJX episode scan compiles for minutes on a 2-core CPU
def test_one_batch_equals_per_item_mjx(tiny_policy):
  env = batch.suite_env("panda", backend="mjx", image_size=SIZE)
  items = [_item("pick_cube"), _item("stack_cubes", "noise")]
  res = batch.evaluate_suite(env, tiny_policy, items, 2, max_steps=[10, 5], chunk_size=2, n_video=2)
  _compare(items, res, _per_item(items, [10, 5], tiny_policy, 2, backend="mjx"), atol_p1=1e-5, exact_rgb=False)


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_cli_one_batch_rows_equal_the_per_item_rows(tmp_path):
  """``python -m ucag_jax.eval`` (one batch, the default): the ``--per-item`` run's rows (oracle, two suites of panda)."""
  from ucag_jax.eval import __main__ as cli
  from ucag_jax.eval import report
  common = ["--mode", "oracle", "--suite", "single_arm,human_only", "--tasks", "pick_cube,pick_bread",
            "--episodes", "2", "--max-steps", "3", "--videos", "1", "--image-size", str(SIZE), "--backend", "c"]
  assert cli.main(common + ["--per-item", "--out", str(tmp_path / "items")]) == 0
  assert cli.main(common + ["--one-batch", "--chunk", "3", "--out", str(tmp_path / "one")]) == 0
  a, _ = report.read_rows(str(tmp_path / "items"))
  b, meta = report.read_rows(str(tmp_path / "one"))
  key = lambda r: (r.suite, r.embodiment, r.task, r.family, r.successes, r.final_successes, r.episodes)  # noqa: E731
  assert [key(r) for r in a] == [key(r) for r in b] and len(a) == 2 and "batching" in meta
  videos = {d: sorted(p.name for p in (tmp_path / d).glob("*.mp4")) for d in ("items", "one")}
  assert videos["one"] == videos["items"] and videos["one"]
  with pytest.raises(SystemExit, match="--claims"):
    cli.main(common + ["--one-batch", "--part", "0/2", "--claims", str(tmp_path / "c")])
  with pytest.raises(SystemExit, match="exclude each other"):
    cli.main(common + ["--one-batch", "--per-item"])
  with pytest.raises(SystemExit, match="--chunk"):
    cli.main(common + ["--per-item", "--chunk", "4"])
