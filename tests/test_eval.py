"""Closed-loop evaluation: oracle through the loop, determinism, a learned policy end to end, Wilson intervals."""

import dataclasses
import os

import jax
import numpy as np
import pytest

from ucag_jax.eval import policies, report, rollout, suites
from ucag_jax.sim import envs, tasks

SIZE = 16


@pytest.fixture(scope="module")
def env():
  return envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=SIZE)


@pytest.fixture(scope="module")
def tiny_policy():
  from ucag_jax.policy import config, model
  cfg = config.get_config("tiny", width=16, depth=1, n_heads=2, aux_heads=2, action_width=16, action_layers=1,
                          action_heads=2, text_layers=0, motion_mult=1, image_size=SIZE, patch_size=8,
                          n_pool_queries=2)
  return model.init_policy(jax.random.PRNGKey(0), cfg), cfg


def test_oracle_through_the_loop_succeeds(env):
  res = rollout.evaluate(env, policies.OraclePolicy(env), [0, 1], max_steps=60)
  assert res.success.all(), res.first_success_step
  assert (res.first_success_step > 0).all()


def test_learned_policy_runs_deterministic_and_reports(env, tiny_policy, tmp_path):
  params, cfg = tiny_policy
  pol = policies.LearnedPolicy(params, cfg, "learned", k=5)
  a = rollout.evaluate(env, pol, [3, 4], max_steps=10, n_video=1)
  b = rollout.evaluate(env, pol, [3, 4], max_steps=10)
  assert a.n_steps == 10 and a.success.shape == (2,)
  np.testing.assert_array_equal(a.success, b.success)
  assert a.video["rgb"].shape == (1, 2, len(env.camera_ids), SIZE, SIZE, 3)
  assert np.isfinite(a.video["p1"]).all()
  # Same seeds -> same start; the policy is deterministic -> same chunk.
  s1, set1, t1 = rollout.start(env, [3, 4])
  s2, set2, t2 = rollout.start(env, [3, 4])
  np.testing.assert_array_equal(s1.qpos, s2.qpos)
  assert t1 == t2
  row = report.Row("single_arm", "panda", "pick_cube", "none", int(a.success.sum()), 2)
  report.write_video(str(tmp_path / "ep0.mp4"), a.video, 0, a.fps, env.robot.arm_valid, "x")
  path = report.write_report(str(tmp_path), [row], {"mode": "learned"})
  text = open(path).read()
  assert "| panda/pick_cube |" in text and "95 % Wilson" in text
  assert os.path.getsize(tmp_path / "ep0.mp4") > 0 and (tmp_path / "success.png").exists()


def test_analytic_mode_finite(env, tiny_policy):
  params, cfg = tiny_policy
  pol = policies.LearnedPolicy(params, cfg, "analytic", k=5)
  state, setup, _ = rollout.start(env, [0])
  obs = jax.jit(jax.vmap(lambda s, *a: rollout.observe_one(env, s, None, *a)))(
      setup, state.qpos, *env.poses(state))
  ctx = pol.init(env, state, obs, setup)
  chunk, mask = pol.act(ctx, obs, 0, obs.proprio)
  assert chunk.shape == (1, 5, 80) and mask.shape == (1, 80)
  assert np.isfinite(np.asarray(chunk)).all()


@pytest.mark.parametrize("family", ["camera", "robot", "language", "layout", "noise"])
def test_perturbations_change_what_they_change(env, family):
  p = suites.get_suite("perturb").items[0].perturbation
  p = dataclasses.replace(p, family=family)
  s0, e0, t0 = rollout.start(env, [7])
  s1, e1, t1 = rollout.start(env, [7], p)
  changed = {"camera": not np.allclose(e0.cam_delta, e1.cam_delta), "robot": not np.allclose(s0.qpos, s1.qpos),
             "language": t0 != t1, "layout": not np.allclose(s0.qpos, s1.qpos), "noise": True}
  assert changed[family]


def test_suite_items_are_backend_agnostic():
  for s in suites.SUITES.values():
    for it in s.items:
      assert "backend" not in {f.name for f in dataclasses.fields(it)}
      assert it.seeds(3) == suites.get_suite(s.name).items[s.items.index(it)].seeds(3)
  assert len(suites.get_suite("perturb").items) == 7 * len(suites.get_suite("single_arm").items)
  assert suites.get_suite("single_arm").episodes(full=True) == 50
  with pytest.raises(KeyError, match="known"):
    suites.get_suite("nope")


def test_wilson_against_hand_computed():
  lo, hi = report.wilson(5, 10)
  assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
  lo, hi = report.wilson(0, 1)
  assert lo == 0.0 and hi == pytest.approx(3.8415 / 4.8415, abs=1e-4)
  lo, hi = report.wilson(10, 10)
  assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
  for n in (1, 7, 50, 200):  # the near end is the rate itself at 0 and n successes (no -1e-17)
    assert report.wilson(0, n)[0] == 0.0 and report.wilson(n, n)[1] == 1.0


def test_bar_plot_at_zero_and_full_success(tmp_path):
  """0/50 and 50/50 items plot (a rounding-negative error bar once crashed the report)."""
  rows = [report.Row(suite="s", family="none", embodiment="panda", task=t, episodes=50, successes=k)
          for t, k in (("a", 0), ("b", 50), ("c", 17))]
  path = report.bar_plot(rows, str(tmp_path / "success.png"))
  assert os.path.getsize(path) > 0


def test_parts_merge_into_the_suites_order(tmp_path):
  """``--part I/N`` runs share an evaluation; ``--merge`` joins them in the suites' own order.

  Two items of two suites (one per part, the same batch shape, so the second part reuses the first
  one's compiled programs); the parts are merged in reverse, and the rows still come out in the
  suites' order.
  """
  from ucag_jax.eval import __main__ as cli
  from ucag_jax.eval import report, suites
  common = ["--mode", "oracle", "--suite", "single_arm,human_only", "--tasks", "pick_cube,pick_bread",
            "--episodes", "1", "--max-steps", "2", "--videos", "0", "--image-size", "16", "--backend", "c"]
  for i in (0, 1):
    assert cli.main(common + ["--part", f"{i}/2", "--out", str(tmp_path / f"p{i}")]) == 0
  part0, _ = report.read_rows(str(tmp_path / "p0"))
  assert [(r.suite, r.task) for r in part0] == [("single_arm", "pick_cube")]  # the first block
  assert cli.main(["--merge", str(tmp_path / "p1"), str(tmp_path / "p0"), "--out", str(tmp_path / "all")]) == 0
  rows, meta = report.read_rows(str(tmp_path / "all"))
  want = [(s.name, i.task) for s in suites.resolve("single_arm,human_only") for i in s.items
          if i.task in ("pick_cube", "pick_bread")]
  assert want == [("single_arm", "pick_cube"), ("human_only", "pick_bread")]
  assert [(r.suite, r.task) for r in rows] == want and "merged from" in meta
  assert (tmp_path / "all" / "report.md").exists()
  with pytest.raises(SystemExit, match="not an evaluation run directory"):
    cli.main(["--merge", str(tmp_path / "nothing")])
  with pytest.raises(SystemExit, match="expected I/N"):
    cli.parse_part("2")


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_parts_with_claims_take_over_unstarted_items(tmp_path):
  """``--claims``: a part that finishes its block evaluates the others' unstarted items, each once."""
  from ucag_jax import _parts
  from ucag_jax.eval import __main__ as cli
  from ucag_jax.eval import report, suites
  common = ["--mode", "oracle", "--suite", "single_arm,human_only", "--episodes", "1", "--max-steps", "2",
            "--videos", "0", "--image-size", "16", "--backend", "c", "--claims", str(tmp_path / "claims")]
  items = [(s.name, i) for s in suites.resolve("single_arm,human_only") for i in s.items]
  held_name, held_item = _parts.block(items, 0, 2)[0]  # part 0 is busy with its first item
  with _parts.claim(tmp_path / "claims" / f"{cli._file_key(held_name, held_item)}.lock") as held:
    assert held
    assert cli.main(common + ["--part", "1/2", "--out", str(tmp_path / "p1")]) == 0
  rows1, _ = report.read_rows(str(tmp_path / "p1"))
  assert len(rows1) == len(items) - 1  # its own 3, then part 0's other one; not the claimed one
  assert cli.main(common + ["--part", "0/2", "--out", str(tmp_path / "p0")]) == 0
  rows0, _ = report.read_rows(str(tmp_path / "p0"))
  assert [(r.suite, r.task) for r in rows0] == [(held_name, held_item.task)]  # only what was left
  with pytest.raises(SystemExit, match="--claims needs --part"):
    cli.main(common)


_SHARDED_EVAL = """
import jax, numpy as np
from ucag_jax.eval import policies, rollout
from ucag_jax.policy import config, model
from ucag_jax.sim import envs, tasks
assert jax.device_count() == 4, jax.devices()
cfg = config.get_config("tiny", width=16, depth=1, n_heads=2, aux_heads=2, action_width=16, action_layers=1,
                        action_heads=2, text_layers=0, motion_mult=1, image_size=16, patch_size=8, n_pool_queries=2)
params = model.init_policy(jax.random.PRNGKey(0), cfg)
env = envs.Env("panda", tasks.get_task("pick_cube"), backend="c", image_size=16)
pol = policies.LearnedPolicy(params, cfg, "learned", k=5)
assert rollout.env_sharding(4) is not None and rollout.env_sharding(3) is None
four = rollout.evaluate(env, pol, [0, 1, 2, 3], max_steps=10, n_video=4)
one = [rollout.evaluate(env, pol, [s], max_steps=10, n_video=1) for s in range(2)]  # B=1: one device
one += [rollout.evaluate(env, pol, [2, 3], max_steps=10, n_video=2, devices=jax.devices()[:1])]
np.testing.assert_array_equal(four.success, np.concatenate([r.success for r in one]))
p1_four = four.video["p1"]
p1_one = np.concatenate([r.video["p1"] for r in one])
np.testing.assert_allclose(p1_four, p1_one, atol=1e-5)
print("OK", float(np.abs(p1_four[:, -1] - p1_four[:, 0]).max()))
"""


@pytest.mark.slow  # `make test-slow`: kept out of `make test`'s 15-minute budget
def test_rollout_sharded_over_four_devices_matches_one():
  """Environments split over 4 forced host devices run the same closed loops as one at a time."""
  import subprocess
  import sys
  env = dict(os.environ, JAX_PLATFORMS="cpu",
             XLA_FLAGS="--xla_force_host_platform_device_count=4 --xla_cpu_use_fusion_emitters=false")
  r = subprocess.run([sys.executable, "-c", _SHARDED_EVAL], env=env, capture_output=True, text=True, timeout=900)
  assert r.returncode == 0 and "OK" in r.stdout, r.stdout[-2000:] + r.stderr[-4000:]
  assert float(r.stdout.split("OK")[1]) > 1e-4  # the arm moved: the comparison is not of two still frames


@pytest.mark.slow  # the MJX episode scan compiles for ~2 min on a 2-core CPU
def test_mjx_closed_loop_matches_the_c_backend(tiny_policy):
  """The one-scan MJX episode and the C loop run the same closed loop (same policy, same seeds)."""
  params, cfg = tiny_policy
  pol = policies.LearnedPolicy(params, cfg, "learned", k=5)
  runs = {}
  for backend in ("mjx", "c"):
    env_b = envs.Env("panda", tasks.get_task("pick_cube"), backend=backend, image_size=SIZE)
    runs[backend] = rollout.evaluate(env_b, pol, [0, 1], max_steps=10, n_video=2)
  np.testing.assert_array_equal(runs["mjx"].success, runs["c"].success)
  np.testing.assert_allclose(runs["mjx"].video["p1"], runs["c"].video["p1"], atol=1e-4)
  assert np.abs(runs["c"].video["p1"][:, -1] - runs["c"].video["p1"][:, 0]).max() > 1e-4
