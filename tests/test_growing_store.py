"""A store that grows while training reads it, and training that accumulates across runs.

Stores are written by the real writer (``store.write_shard``) with synthetic,
schema-valid episodes; each shard's task is in its instruction, so a batch's
text says which shards it sampled.
"""

import json
import os
import shutil
import warnings

import jax
import numpy as np
import pytest

from ucag_jax.data import loader, store
from ucag_jax.train import checkpoint as ckpt
from ucag_jax.train import loop

from _episodes import make_episode

#: No augmentation that moves labels, no paraphrases: a sample's text is its episode's instruction.
PLAIN = dict(view_aug_prob=0.0, shift_px=0, decision_prob=0.0, decision_weight=1.0, paraphrase_prob=0.0,
             colour_jitter=0.0)
S = 16


def _cfg(every: int, batch_size: int = 8) -> loader.LoaderConfig:
  return loader.LoaderConfig(**PLAIN, batch_size=batch_size, n_views=2, image_size=S, reindex_every=every)


def _episodes(task: str, seed0: int, n: int = 2):
  return [make_episode(T=12, S=S, seed=seed0 + i, task=task) for i in range(n)]


def _write(root, i: int, task: str, seed0: int, n: int = 2) -> store.ShardInfo:
  return store.write_shard(root, store.shard_name(i), _episodes(task, seed0, n))


def _tasks(batch) -> set[str]:
  """The tasks a batch sampled (from its instructions, ``"<task> please"``)."""
  return {bytes(t[m]).decode().removesuffix(" please").replace(" ", "_")
          for t, m in zip(batch.text, batch.text_mask)}


def _assert_same(a, b, step):
  for f in ("rgb", "proprio", "g", "g_mask", "cmd", "cmd_mask", "text", "view_mask", "domain", "weight"):
    np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"{f} of step {step}")


# ---- the growing store ------------------------------------------------------------------------


def test_shards_written_after_the_loader_started_join_at_the_reindex_step(tmp_path, capsys):
  root = tmp_path / "ds"
  _write(root, 0, "pick_cube", 0)
  ld = loader.Loader(str(root), _cfg(every=4), seed=0)
  _write(root, 1, "stack", 100)  # finished while "training" runs, before the re-index point 4
  early = [ld.batch(s) for s in range(4)]
  assert set().union(*map(_tasks, early)) == {"pick_cube"} and ld.n_episodes == 2
  late = [ld.batch(s) for s in range(4, 8)]
  assert "stack" in set().union(*map(_tasks, late)) and ld.n_episodes == 4
  assert "[data] step 4: 1 new shard(s) joined the mixture, +2 episodes" in capsys.readouterr().err
  hist = ld.stats["store"]
  assert [(j["step"], j["shards"], j["episodes"]) for j in hist["joins"]] == [
      (0, [["shard_00000.h5"]], 2), (4, [["shard_00001.h5"]], 2)]
  assert hist["reindexed_to"] == 4 and hist["reindex_every"] == 4
  # A step before the join still gets its own mixture: the batch is a function of (seed, step, history).
  _assert_same(ld.batch(2), early[2], 2)
  # The statistics name every shard (with its hash) and each shard's seed range.
  shards = {r[1]: r for r in ld.stats["shards"]}
  assert shards["shard_00001.h5"][3] == 2 and len(shards["shard_00001.h5"][2]) == 16
  assert ld.stats["seeds"] == {"panda:pick_cube": [[0, 1]], "panda:stack": [[100, 101]]}


def test_reindexing_off_reads_the_store_once(tmp_path):
  root = tmp_path / "ds"
  _write(root, 0, "pick_cube", 0)
  ld = loader.Loader(str(root), _cfg(every=0), seed=0)
  _write(root, 1, "stack", 100)
  assert all(_tasks(ld.batch(s)) == {"pick_cube"} for s in (0, 4, 8)) and "store" not in ld.stats
  with pytest.raises(ValueError, match="reindex_every > 0"):
    loader.Loader(str(root), _cfg(every=0), history={"joins": []})
  with pytest.raises(ValueError, match="reindex_every must be an int >= 0"):
    _cfg(every=-1)
  with pytest.raises(ValueError, match="needs store roots"):
    loader.Loader(loader.index_episodes(_episodes("pick_cube", 0), _cfg(0)), _cfg(every=4))


def _uninterrupted(root, every=4, seed=1):
  """A run whose store grows: shard 1 lands before step 4, shard 2 after the checkpoint at step 6.

  Returns (batches of steps 0..9, the store history a checkpoint at step 6 holds, the final history).
  """
  ld = loader.Loader(str(root), _cfg(every), seed=seed)
  batches = {s: ld.batch(s) for s in range(4)}
  _write(root, 1, "stack", 100)
  batches.update({s: ld.batch(s) for s in range(4, 6)})
  at_6 = json.loads(json.dumps(ld.stats["store"]))  # as the checkpoint's JSON metadata holds it
  _write(root, 2, "push_cube", 200)  # after the checkpoint, before the re-index point 8
  batches.update({s: ld.batch(s) for s in range(6, 10)})
  return batches, at_6, ld.stats["store"]


def test_resume_after_a_reindex_gives_the_uninterrupted_runs_batches(tmp_path):
  root = tmp_path / "ds"
  _write(root, 0, "pick_cube", 0)
  ref, at_6, final = _uninterrupted(root)
  assert "push_cube" not in set().union(*(_tasks(ref[s]) for s in (6, 7)))  # the store had it; not yet joined
  assert "push_cube" in set().union(*(_tasks(ref[s]) for s in (8, 9)))
  # Resumed at step 6 (the store now holds shard 2 too): steps 6, 7 sample shards 0 and 1 only, as the
  # uninterrupted run did; shard 2 joins at 8 again.
  resumed = loader.Loader(str(root), _cfg(4), seed=1, history=at_6)
  for s in range(6, 10):
    _assert_same(resumed.batch(s), ref[s], s)
  assert resumed.stats["store"]["joins"] == final["joins"]
  # Without the history the run would not reproduce: all three shards would be there from step 0.
  fresh = loader.Loader(str(root), _cfg(4), seed=1)
  assert not all(np.array_equal(fresh.batch(s).text, ref[s].text) for s in (6, 7))


def test_resume_with_worker_processes_follows_the_recorded_history(tmp_path):
  from ucag_jax.data import prefetch
  root = tmp_path / "ds"
  _write(root, 0, "pick_cube", 0)
  ref, at_6, _ = _uninterrupted(root)
  with prefetch.ParallelLoader(str(root), _cfg(4), seed=1, workers=1, ahead=2, history=at_6) as par:
    for s in range(6, 10):
      _assert_same(par.batch(s), ref[s], s)
    assert [j["step"] for j in par.stats["store"]["joins"]] == [0, 4, 8]


def test_half_written_and_unlisted_shards_are_not_read(tmp_path):
  root = tmp_path / "ds"
  _write(root, 0, "pick_cube", 0)
  ld = loader.Loader(str(root), _cfg(every=2), seed=0)
  during = []

  def episodes_then_reindex():
    """The writer's episodes; between the two, a re-index point runs while the shard is half written."""
    yield make_episode(T=12, S=S, seed=100, task="stack")
    assert any(p.name.endswith(".tmp") for p in root.iterdir())  # the writer's temporary file
    during.append(ld.batch(2))
    yield make_episode(T=12, S=S, seed=101, task="stack")

  store.write_shard(root, store.shard_name(1), episodes_then_reindex())
  assert _tasks(during[0]) == {"pick_cube"} and ld.n_episodes == 2
  assert _tasks(ld.batch(3)) == {"pick_cube"}  # complete now, but 3 is no re-index point
  # Renamed into place but not yet in the index (the writer's last step), and a partial file under a real
  # name: orphans, never read.
  shutil.copy(root / store.shard_name(1), root / store.shard_name(2))
  (root / store.shard_name(3)).write_bytes((root / store.shard_name(1)).read_bytes()[:1000])
  assert "stack" in set().union(*(_tasks(ld.batch(s)) for s in (4, 5)))
  assert ld.stats["store"]["joins"][1]["shards"] == [["shard_00001.h5"]] and ld.n_episodes == 4
  assert ld.growing.datasets[0].report.orphans == ["shard_00002.h5", "shard_00003.h5"]
  # Listed in the index but damaged (truncated): skipped, named once, counted, not checked again.
  _write(root, 4, "push_cube", 300)
  with open(root / store.shard_name(4), "r+b") as f:
    f.truncate(2000)
  with pytest.warns(UserWarning, match="skipping shard .*shard_00004.h5"):
    ld.batch(6)
  assert ld.n_episodes == 4 and sum(n for r, n in ld.index.excluded.items() if r.startswith("unreadable")) == 1
  with warnings.catch_warnings():
    warnings.simplefilter("error", UserWarning)
    assert "push_cube" not in _tasks(ld.batch(8))


# ---- training that accumulates across runs ------------------------------------------------------

F = 8  # features of the tiny model


def _init(key):
  k1, k2 = jax.random.split(key)
  return {"backbone": {"w": 0.3 * jax.random.normal(k1, (F, 16))},
          "motion_head": {"w": 0.3 * jax.random.normal(k2, (16, 30 * 30))}}


def _loss(params, batch, key):
  h = jax.numpy.tanh(batch.proprio[:, :F] @ params["backbone"]["w"])
  g = (h @ params["motion_head"]["w"]).reshape(-1, 30, 30)
  m = batch.g_mask.astype(np.float32)
  return (jax.numpy.abs(g - batch.g) * m).sum() / jax.numpy.maximum(m.sum(), 1.0), {}


def _fit(run_root, data, params, steps, lineage, lr=1e-2, name="stage1"):
  import optax
  ld = loader.Loader(str(data), _cfg(every=0, batch_size=4), seed=0)
  fc = loop.FitConfig(name=name, steps=steps, run_root=str(run_root), log_every=1, ckpt_every=0,
                      progress=False, tensorboard=False)
  return loop.fit(_loss, params, optax.adam(lr), ld, fc, key=jax.random.PRNGKey(0), lineage=lineage)


def test_continuing_from_a_checkpoint_adds_up_updates_demonstrations_and_seeds(tmp_path):
  from ucag_jax.train import export, stages
  first, second = tmp_path / "round1", tmp_path / "round2"
  _write(first, 0, "pick_cube", 0, n=3)
  _write(second, 0, "pick_cube", 500, n=2)  # the same shard name, new seeds: other bytes
  _write(second, 1, "stack", 600, n=2)
  a = _fit(tmp_path / "a", first, _init(jax.random.PRNGKey(1)), steps=3, lineage=None)
  ca = ckpt.cumulative(a.checkpoint)
  assert (ca["updates"], ca["samples"], ca["episodes"], len(ca["runs"]), ca["complete"]) == (3, 12, 3, 1, True)
  # Run b starts from a's parameters (grafted: every leaf matches), fresh optimiser, lr 0: they stay a's.
  params = stages.graft(_init(jax.random.PRNGKey(2)), a.checkpoint)
  b = _fit(tmp_path / "b", second, params, steps=2, lineage=ca, lr=0.0)
  jax.tree_util.tree_map(np.testing.assert_array_equal, ckpt.restore(b.checkpoint).params,
                         ckpt.restore(a.checkpoint).params)
  cb = ckpt.cumulative(b.checkpoint)
  assert cb["updates"] == 3 + 2 and cb["samples"] == 12 + 8
  assert cb["episodes"] == 3 + 4 and len(cb["shards"]) == 3
  assert cb["seeds"] == {"panda:pick_cube": [[0, 2], [500, 501]], "panda:stack": [[600, 601]]}
  assert [r["updates"] for r in cb["runs"]] == [3, 2] and cb["runs"][1]["from"] == a.checkpoint
  assert cb["runs"][1]["new_episodes"] == 4 and cb["runs"][1]["data"] == [str(second)]
  assert ckpt.restore(b.checkpoint).extra["parent_cumulative"]["updates"] == 3
  # The exported (shippable) file keeps the record, and a run continuing it counts on from there; the same
  # shards again add updates, not demonstrations.
  out = export.export(str(tmp_path / "b" / "stage1"), str(tmp_path / "shipped.npz"))
  shipped = ckpt.cumulative(out)
  assert {k: v for k, v in shipped.items() if k != "checkpoint"} == {
      k: v for k, v in cb.items() if k != "checkpoint"}
  c = _fit(tmp_path / "c", second, stages.graft(_init(jax.random.PRNGKey(3)), out), steps=1, lineage=shipped)
  cc = ckpt.cumulative(c.checkpoint)
  assert (cc["updates"], cc["episodes"], len(cc["runs"])) == (6, 7, 3) and cc["runs"][2]["new_episodes"] == 0


def test_resumed_run_keeps_its_lineage_and_old_checkpoints_get_a_derived_record(tmp_path):
  data = tmp_path / "ds"
  _write(data, 0, "pick_cube", 0, n=2)
  parent = {"updates": 10, "samples": 40, "renders": 0, "episodes": 5, "shards": [["x", "y.h5", "0" * 16, 5]],
            "seeds": {}, "runs": [{"name": "old"}], "complete": True, "checkpoint": "p.npz"}
  _fit(tmp_path / "r", data, _init(jax.random.PRNGKey(1)), steps=2, lineage=parent)
  res = _fit(tmp_path / "r", data, _init(jax.random.PRNGKey(1)), steps=4, lineage=None)  # resumes at 2
  cum = ckpt.cumulative(res.checkpoint)
  assert (cum["updates"], cum["episodes"], len(cum["runs"])) == (14, 7, 2) and cum["runs"][1]["from"] == "p.npz"
  # A checkpoint from before cumulative records: its own run, marked incomplete.
  old = ckpt.save(str(tmp_path / "old"), _init(jax.random.PRNGKey(0)), step=7,
                  data_stats={"episodes": {"single_arm": 4}, "config": {"batch_size": 2}})
  rec = ckpt.cumulative(old)
  assert (rec["updates"], rec["samples"], rec["episodes"], rec["complete"]) == (7, 14, 4, False)
  with pytest.raises(TypeError, match="checkpoint path"):
    ckpt.cumulative(3)
  assert os.path.exists(old)


# ---- both, through the stage runner (the real policy; slow: two compiles) ------------------------

_SMALL_POLICY = ["width=32", "depth=1", "n_heads=2", "text_layers=0", "image_size=16", "action_width=32",
                 "action_heads=4", "aux_heads=2", "n_pool_queries=2", "motion_mult=1"]


@pytest.mark.slow
def test_a_stage_continues_a_checkpoint_on_a_growing_store_and_resumes_exactly(tmp_path, monkeypatch, capsys):
  """Stage 1 from a shipped-style file (params + cumulative record) on a store that grows during step 1;
  interrupted after its step-3 checkpoint and resumed with one more shard in the store: the same params."""
  from ucag_jax.data import growing
  from ucag_jax.policy import config as pconfig
  from ucag_jax.policy import model
  from ucag_jax.train import stages
  over = {k: v for k, v in (s.split("=") for s in _SMALL_POLICY)}
  pcfg = pconfig.get_config("tiny", **{k: pconfig.parse_value(v) for k, v in over.items()})
  earlier = ckpt.accumulate(None, ckpt.run_record(
      name="stage1", run_dir="elsewhere", updates=7, batch_size=2,
      data_stats={"shards": [["old", "shard_00000.h5", "f" * 16, 3]], "seeds": {"panda:pick_cube": [[900, 902]]}}))
  shipped = ckpt.export_params(str(tmp_path / "shipped.npz"), model.init_policy(jax.random.PRNGKey(5), pcfg),
                               step=7, extra={"cumulative": earlier})
  data = tmp_path / "data"
  store.write_shard(data, store.shard_name(0), [make_episode(T=40, S=S, seed=i) for i in range(2)])
  advance = growing.GrowingStore.advance

  def generator_finishes_during_step_1(self, step):
    if step == 1 and not store.shard_complete(data, store.shard_name(1)):
      store.write_shard(data, store.shard_name(1), [make_episode(T=40, S=S, seed=100 + i, task="stack")
                                                    for i in range(2)])
    return advance(self, step)

  monkeypatch.setattr(growing.GrowingStore, "advance", generator_finishes_during_step_1)
  cfg = stages.parse_overrides(stages.TrainConfig(stage=1), [
      "steps=4", "ckpt_every=3", "batch_size=2", "eval_every=0", f"init_from={shipped}", f"data_root={data}",
      f"run_root={tmp_path / 'runs'}", "data.reindex_every=2", "data.view_aug_prob=0.0"] + _SMALL_POLICY)
  final = stages.run_stage(cfg, progress=False, tensorboard=False)
  err = capsys.readouterr().err
  n = len(jax.tree_util.tree_leaves(model.init_policy(jax.random.PRNGKey(0), pcfg)))
  assert f"{n} of {n} parameter arrays copied" in err and "[data] step 2: 1 new shard(s) joined" in err
  uninterrupted = ckpt.restore(final)
  cum = ckpt.cumulative(final)
  assert (cum["updates"], cum["samples"], cum["episodes"], len(cum["runs"])) == (7 + 4, 14 + 8, 3 + 4, 2)
  assert cum["runs"][1]["from"] == shipped and cum["complete"]
  assert cum["seeds"] == {"panda:pick_cube": [[0, 1], [900, 902]], "panda:stack": [[100, 101]]}
  # Interrupted after the step-3 checkpoint; meanwhile another shard was finished. Resuming replays the
  # recorded joins (shard 2 is not in step 3's mixture) and ends on the same params and record.
  store.write_shard(data, store.shard_name(2), [make_episode(T=40, S=S, seed=200 + i, task="push_cube")
                                                for i in range(2)])
  os.remove(final)
  assert stages.run_stage(cfg, progress=False, tensorboard=False) == final
  resumed = ckpt.restore(final)
  jax.tree_util.tree_map(np.testing.assert_array_equal, resumed.params, uninterrupted.params)
  assert resumed.data_stats["store"]["joins"] == uninterrupted.data_stats["store"]["joins"]
  assert ckpt.cumulative(final)["updates"] == 11 and ckpt.cumulative(final)["episodes"] == 7
