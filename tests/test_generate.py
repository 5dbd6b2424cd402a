"""The generator's mixtures: which shards a mixture plans, how they are made, and when a shard on disk is reused.

The generator's runs themselves (counts, resume, parallel parts) are tested in tests/test_loader.py.
"""

import dataclasses
import json
import os

import numpy as np
import pytest

from ucag_jax.data import generate


def _counts(jobs):
  out = {}
  for j in jobs:
    key = (j.embodiment, j.task, j.variant)
    out[key] = out.get(key, 0) + j.episodes
  return out


def test_an_int_is_a_uniform_clean_mixture_from_home():
  jobs = generate.plan_jobs(("panda", "human_hand"), 5, 2, tasks=("pick_cube",))
  assert _counts(jobs) == {("panda", "pick_cube", ""): 5, ("human_hand", "pick_cube", ""): 5,
                           ("human_hand", "pick_cube", "nodepth"): 2}
  assert all(j.action_noise_rad == 0 and j.start_noise_rad == 0 for j in jobs)
  assert [j.episodes for j in jobs if j.embodiment == "panda"] == [2, 2, 1]


def test_the_default_mixture_has_random_starts_a_noisy_share_and_panda_pick_cube_first():
  mix = generate.DEFAULT_MIXTURE
  jobs = generate.plan_jobs(generate.DEFAULT_EMBODIMENTS, mix, generate.DEFAULT_PER_SHARD)
  c = _counts(jobs)
  pick = c[("panda", "pick_cube", "")] + c[("panda", "pick_cube", "noise")]
  assert pick >= 60 and pick == mix.episodes_for("panda", "pick_cube")
  assert c[("panda", "pick_cube", "noise")] == round(pick * mix.noisy_share)
  for emb in generate.DEFAULT_EMBODIMENTS:  # every demo task of every embodiment is in it
    from ucag_jax.sim import tasks
    for task in tasks.demo_tasks_for(emb):
      assert c.get((emb, task.name, ""), 0) >= 1, (emb, task.name)
  robot = [j for j in jobs if j.embodiment != "human_hand"]
  assert all(j.start_noise_rad == mix.start_noise_for(j.embodiment) > 0 for j in robot)
  assert mix.start_noise_for("panda") == mix.start_noise_rad and mix.start_noise_for("gr1") < mix.start_noise_rad
  by_task = {}
  for j in jobs:  # one rollout batch size per task (one compile)
    by_task.setdefault((j.embodiment, j.task), set()).add(j.batch)
  assert all(len(b) == 1 for b in by_task.values())
  assert {j.action_noise_rad for j in robot if j.variant == "noise"} == {mix.action_noise_rad}
  assert all(j.action_noise_rad == 0 for j in robot if j.variant != "noise")
  hand = [j for j in jobs if j.embodiment == "human_hand"]
  assert hand and all(j.action_noise_rad == 0 and j.start_noise_rad == 0 and j.variant != "noise" for j in hand)
  assert len({j.shard for j in jobs}) == len(jobs)  # shard names (and so seeds) are distinct
  assert len({j.seed(0) for j in jobs}) == len(jobs)


def test_scale_multiplies_every_count():
  mix = generate.DEFAULT_MIXTURE
  one = _counts(generate.plan_jobs(("panda", "aloha"), mix, 8))
  three = _counts(generate.plan_jobs(("panda", "aloha"), mix, 8, scale=3.0))
  for (emb, task, variant), n in one.items():
    if variant == "":
      total = n + one.get((emb, task, "noise"), 0)
      assert three[(emb, task, "")] + three.get((emb, task, "noise"), 0) == 3 * total
  assert mix.scaled(3.0).episodes_for("panda", "pick_cube") == mix.episodes_for("panda", "pick_cube", 3.0)


def test_mixture_checks_its_settings():
  with pytest.raises(ValueError, match="noisy_share"):
    generate.Mixture(noisy_share=1.5, action_noise_rad=0.01)
  with pytest.raises(ValueError, match="needs action_noise_rad"):
    generate.Mixture(noisy_share=0.5)
  with pytest.raises(ValueError, match="start_noise_rad"):
    generate.Mixture(start_noise_rad=-1.0)
  with pytest.raises(ValueError, match="start_noise_per_embodiment"):
    generate.Mixture(start_noise_per_embodiment=(("gr1", float("nan")),))


def test_command_line_changes_the_default_mixture():
  d = generate.DEFAULT_MIXTURE
  assert generate.mixture_from_args() == d
  m = generate.mixture_from_args(episodes=4)
  assert m.episodes_for("panda", "pick_cube") == 4 and m.noisy_share == d.noisy_share
  assert generate.mixture_from_args(action_noise_rad=0.0).noisy_share == 0.0  # the old "--action-noise 0"
  m = generate.mixture_from_args(action_noise_rad=0.02, noisy_share=1.0, start_noise_rad=0.0)
  assert (m.action_noise_rad, m.noisy_share, m.start_noise_rad) == (0.02, 1.0, 0.0)


def test_a_shard_made_another_way_is_not_resumed(tmp_path):
  """A shard whose statistics say other noise settings (an older recipe under the same name) is made
  again; one given up on with the same settings is done."""
  job = generate.Job("panda", "pick_cube", "", 0, 8, action_noise_rad=0.0, start_noise_rad=0.3)
  path = generate._stats_path(tmp_path, job.shard)
  generate._write_json_atomic(path, dict(stored=0, action_noise_rad=0.0))  # old stats: no start noise
  assert not generate._shard_done(tmp_path, job)
  generate._write_json_atomic(path, dict(stored=0, action_noise_rad=0.0, start_noise_rad=0.3))
  assert generate._shard_done(tmp_path, job)
  assert not generate._shard_done(tmp_path, dataclasses.replace(job, action_noise_rad=0.01))
  assert json.loads(path.read_text())["stored"] == 0


@pytest.mark.slow  # ~1 min: two shards through the C backend
def test_generate_makes_noisy_and_random_start_shards(tmp_path):
  from ucag_jax.data import store
  mix = generate.Mixture(episodes=3, noisy_share=1 / 3, action_noise_rad=0.01, start_noise_rad=0.3)
  stats = generate.generate(tmp_path, embodiments=("panda",), episodes=mix, per_shard=2, backend="c",
                            image_size=16, progress=False, tasks=("pick_cube",))
  by = {s["variant"]: s for s in stats}
  assert set(by) == {"", "noise"} and by["noise"]["action_noise_rad"] == 0.01
  assert all(s["start_noise_rad"] == 0.3 for s in stats)
  eps = list(store.open_dataset(tmp_path))
  assert len(eps) == 3
  home = np.array(eps[0].proprio[0])
  assert any(np.abs(e.proprio[0] - home).max() > 0.05 for e in eps[1:])  # not all from one pose
  assert all(e.meta.named_objects for e in eps)


def _store_arrays(root):
  from ucag_jax.data import store
  return {(e.meta.embodiment, e.meta.task, e.meta.seed): e for e in store.open_dataset(root)}


@pytest.mark.slow  # ~1.5 min: a second process compiles its own programs
def test_worker_processes_fill_the_store_the_serial_generator_fills(tmp_path, capsys):
  """``--workers 2``: this process is part 0, a child process part 1; the store holds the serial
  generator's episodes, array for array. A failing part is named with its log."""
  args = ["--embodiments", "panda", "--tasks", "pick_cube", "--episodes", "2", "--per-shard", "1",
          "--backend", "c", "--image-size", "16", "--start-noise", "0", "--action-noise", "0", "--no-progress"]
  assert generate.main(["--out", str(tmp_path / "par"), "--workers", "2", *args]) == 0
  assert (tmp_path / "par" / "logs" / "part1of2.log").exists()
  assert generate.main(["--out", str(tmp_path / "ser"), "--workers", "1", *args]) == 0
  par, ser = _store_arrays(tmp_path / "par"), _store_arrays(tmp_path / "ser")
  assert sorted(par) == sorted(ser) and len(par) == 2
  for k in par:
    for f in ("command", "proprio", "p1_world", "gripper", "rgb"):
      np.testing.assert_array_equal(getattr(par[k], f), getattr(ser[k], f), err_msg=f"{k} {f}")
  # A child that cannot start: the error names its log; the store is complete all the same (part 0 steals).
  kw = dict(embodiments=("panda",), episodes=generate.mixture_from_args(2, 0.0, None, 0.0), per_shard=1,
            backend="c", image_size=16, tasks=("pick_cube",))
  with pytest.raises(RuntimeError, match=r"part1of2\.log \(exit 2\)"):
    generate.generate_parallel(tmp_path / "par", 2, ["--out", str(tmp_path / "par"), "--no-such-flag"],
                               progress=False, **kw)


def test_workers_and_part_are_exclusive(tmp_path):
  with pytest.raises(SystemExit):
    generate.main(["--out", str(tmp_path), "--part", "0/2", "--workers", "2"])
  with pytest.raises(SystemExit):
    generate.main(["--out", str(tmp_path), "--workers", "0"])
  assert generate.default_workers("mjx") == 1
  assert 1 <= generate.default_workers("c") <= generate.MAX_WORKERS


def test_first_part_numbers_shards_on_and_gives_new_seeds():
  a = generate.plan_jobs(("panda",), 4, 2, ("pick_cube",))
  b = generate.plan_jobs(("panda",), 4, 2, ("pick_cube",), first_part=100)
  assert [j.shard for j in b] == ["panda__pick_cube__100.h5", "panda__pick_cube__101.h5"]
  seeds_a = {j.seed(k) for j in a for k in range(50)}
  assert not seeds_a & {j.seed(k) for j in b for k in range(50)}
  with pytest.raises(ValueError, match="first_part"):
    generate.plan_jobs(("panda",), 4, 2, ("pick_cube",), first_part=-1)


def test_host_only_env_keeps_jax_off_the_accelerator():
  """C generator processes beside a device process: JAX on the CPU, no preallocation, and the CPU
  fusion-emitter flag only where this jaxlib's XLA still parses it (jaxlib 0.11 aborts on it)."""
  env = generate.host_only_env()
  assert env["JAX_PLATFORMS"] == "cpu" and env["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false"
  import jaxlib
  old = tuple(int(x) for x in jaxlib.__version__.split(".")[:2]) < (0, 11)
  assert generate.cpu_fusion_flag_known() == old
  assert ("--xla_cpu_use_fusion_emitters" in env["XLA_FLAGS"]) == (old or "--xla_cpu_use_fusion_emitters" in
                                                                   os.environ.get("XLA_FLAGS", ""))
