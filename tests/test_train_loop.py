"""Optimiser, checkpoints, sharding and the training loop, on a tiny MLP of the test's own.

The loop is generic over ``loss_fn(params, batch, key)``; these tests use
random :class:`~ucag_jax.data.schema.Batch` es and a four-module MLP with the
policy's top-level keys, so they do not depend on the policy or the data.
"""

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax.data import schema
from ucag_jax.train import checkpoint as ckpt
from ucag_jax.train import loop
from ucag_jax.train import optim
from ucag_jax.train import sharding

B, H, F = 8, 4, 8  # batch, horizon, input features


def init_mlp(key, width=16):
  """``{"backbone", "motion_head", "aux_head", "action_head"}`` params of a tiny MLP."""
  k = jax.random.split(key, 4)
  n = lambda kk, s: 0.3 * jax.random.normal(kk, s)  # noqa: E731
  return {"backbone": {"w": n(k[0], (F, width)), "b": jnp.zeros(width)},
          "motion_head": {"w": n(k[1], (width, H * 30))},
          "aux_head": {"w": n(k[2], (width, 2))},
          "action_head": {"w": n(k[3], (width, 80)), "b": jnp.zeros(80)}}


def mlp_loss(params, batch, key):
  """Masked L1 on g and cmd plus a small aux term; per-domain geo losses in metrics."""
  x = batch.proprio[:, :F]
  h = jnp.tanh(x @ params["backbone"]["w"] + params["backbone"]["b"])
  h = h + 1e-3 * jax.random.normal(key, h.shape)  # the key matters (checks fold_in on resume)
  g = (h @ params["motion_head"]["w"]).reshape(x.shape[0], H, 30)
  u = (h @ params["action_head"]["w"] + params["action_head"]["b"])[:, None, :]
  gm, um = batch.g_mask.astype(jnp.float32), batch.cmd_mask.astype(jnp.float32)
  l_geo_B = (jnp.abs(g - batch.g) * gm).sum((1, 2)) / jnp.maximum(gm.sum((1, 2)), 1.0)
  l_cmd = (jnp.abs(u - batch.cmd) * um).sum() / jnp.maximum(um.sum(), 1.0)
  l_aux = 1e-2 * jnp.mean((h @ params["aux_head"]["w"]) ** 2)
  loss = l_geo_B.mean() + l_cmd + l_aux
  metrics = {"loss_geo": l_geo_B.mean(), "loss_cmd": l_cmd}
  for i, d in enumerate(schema.DOMAINS):
    m = (batch.domain == i).astype(jnp.float32)
    metrics[f"loss_geo/{d}"] = (l_geo_B * m).sum() / jnp.maximum(m.sum(), 1.0)
  return loss, metrics


class FakeLoader:
  """``batch(step)`` a pure function of ``(seed, step)``; NaN proprio at ``nan_steps``."""

  def __init__(self, seed=0, batch_size=B, nan_steps=()):
    self.seed, self.batch_size, self.nan_steps = seed, batch_size, set(nan_steps)
    self.stats = {"episodes": {"single_arm": 3}, "seed": seed}
    self.n_episodes = 3

  def batch(self, step):
    rng = np.random.default_rng([self.seed, step])
    b = schema.empty_batch(self.batch_size, 1, 8, horizon=H)
    f32 = lambda *s: rng.normal(size=s).astype(np.float32)  # noqa: E731
    proprio = f32(self.batch_size, 80)
    if step in self.nan_steps:
      proprio[0, 0] = np.nan
    return b.replace(proprio=proprio, g=0.1 * f32(self.batch_size, H, 30), cmd=f32(self.batch_size, H, 80),
                     g_mask=np.ones_like(b.g_mask), cmd_mask=rng.random(b.cmd_mask.shape) < 0.3,
                     domain=rng.integers(0, 4, self.batch_size).astype(np.int32))


def _np(tree):
  return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def _fit(tmp_path, name, steps, total=6, loader=None, **kw):
  params = init_mlp(jax.random.PRNGKey(0))
  ocfg = optim.OptimConfig(lr_backbone=1e-2, lr_action=3e-2, warmup_steps=2, total_steps=total)
  groups = ("backbone", "motion_head", "aux_head", "action_head")
  fcfg = loop.FitConfig(name=name, steps=steps, run_root=str(tmp_path), log_every=1, ckpt_every=0,
                        keep=2, progress=False, tensorboard=False, **kw)
  return loop.fit(mlp_loss, params, ocfg.create(params, groups), loader or FakeLoader(), fcfg,
                  key=jax.random.PRNGKey(7), trainable=optim.trainable_mask(params, groups),
                  lr_schedules=ocfg.schedules(), config={"test": name})


# ----------------------------------------------------------------------------- optimiser


def test_schedule_warmup_then_cosine_to_end_lr():
  cfg = optim.OptimConfig(lr_backbone=1e-3, lr_action=1e-2, warmup_steps=10, total_steps=100)
  for group, peak in (("backbone", 1e-3), ("action", 1e-2)):
    s = cfg.schedule(group)
    lr = np.array([float(s(i)) for i in range(0, 201)])
    np.testing.assert_allclose(lr[0], peak / 11, rtol=1e-6)
    np.testing.assert_allclose(lr[5], peak / 11 + 0.5 * (peak - peak / 11), rtol=1e-6)  # linear
    np.testing.assert_allclose(lr[10], peak, rtol=1e-6)
    assert np.all(np.diff(lr[:11]) > 0) and np.all(np.diff(lr[10:101]) < 0)
    np.testing.assert_allclose(lr[55], 5e-7 + 0.5 * (peak - 5e-7), rtol=1e-5)  # cosine midpoint
    np.testing.assert_allclose(lr[100:], 5e-7, rtol=1e-6)
  assert set(cfg.schedules()) == set(optim.LR_GROUPS)
  with pytest.raises(ValueError, match="warmup_steps"):
    optim.OptimConfig(warmup_steps=100, total_steps=100)


def test_frozen_groups_get_exactly_zero_updates():
  params = init_mlp(jax.random.PRNGKey(1))
  cfg = optim.OptimConfig(lr_backbone=1e-2, lr_action=1e-2, warmup_steps=0, total_steps=10)
  tx = cfg.create(params, ("action_head",))
  grads = jax.tree_util.tree_map(jnp.ones_like, params)
  updates, _ = tx.update(grads, tx.init(params), params)
  for k in ("backbone", "motion_head", "aux_head"):
    assert all(np.all(np.asarray(u) == 0) for u in jax.tree_util.tree_leaves(updates[k]))
  assert all(np.any(np.asarray(u) != 0) for u in jax.tree_util.tree_leaves(updates["action_head"]))
  # Through the jitted step: frozen params bit-identical after training steps.
  step = loop.make_train_step(mlp_loss, tx, trainable=optim.trainable_mask(params, ("action_head",)))
  state = loop.init_state(jax.tree_util.tree_map(jnp.copy, params), tx, jax.random.PRNGKey(0))
  loader = FakeLoader()
  for i in range(3):
    state, m = step(state, loader.batch(i))
  new = _np(state.params)
  for k in ("backbone", "motion_head", "aux_head"):
    jax.tree_util.tree_map(np.testing.assert_array_equal, new[k], _np(params[k]))
  assert not np.array_equal(new["action_head"]["w"], np.asarray(params["action_head"]["w"]))
  with pytest.raises(ValueError, match="not parameter modules"):
    cfg.create(params, ("translator",))


def test_clipping_at_global_norm_one_over_trained_params():
  params = init_mlp(jax.random.PRNGKey(2))
  cfg = optim.OptimConfig(warmup_steps=0, total_steps=10, weight_decay=0.0)
  tx = cfg.create(params, ("backbone", "motion_head", "aux_head"))

  def first_moment_norm(scale):
    grads = jax.tree_util.tree_map(lambda p: scale * jnp.ones_like(p), params)
    grads["action_head"] = jax.tree_util.tree_map(lambda p: 1e6 * jnp.ones_like(p), params["action_head"])
    _, st = tx.update(grads, tx.init(params), params)
    mu = [x for path, x in jax.tree_util.tree_flatten_with_path(st)[0]
          if any(getattr(k, "name", None) == "mu" for k in path)]
    trained_norm = scale * np.sqrt(sum(np.size(p) for k in ("backbone", "motion_head", "aux_head")
                                       for p in jax.tree_util.tree_leaves(params[k])))
    return float(jnp.sqrt(sum(jnp.sum(m ** 2) for m in mu))), trained_norm

  got, norm = first_moment_norm(1.0)  # ‖g‖ ≫ 1 → clipped to 1 (frozen 1e6 grads do not count)
  assert norm > 10
  np.testing.assert_allclose(got, (1 - cfg.b1) * 1.0, rtol=1e-5)
  got, norm = first_moment_norm(1e-3)  # ‖g‖ < 1 → untouched
  assert norm < 1
  np.testing.assert_allclose(got, (1 - cfg.b1) * norm, rtol=1e-5)


# ----------------------------------------------------------------------------- NaN guard


def test_nan_guard_skips_update_and_counts(tmp_path):
  params = init_mlp(jax.random.PRNGKey(3))
  cfg = optim.OptimConfig(lr_backbone=1e-2, lr_action=1e-2, warmup_steps=0, total_steps=10)
  tx = cfg.create(params, ("backbone", "motion_head", "aux_head", "action_head"))
  step = loop.make_train_step(mlp_loss, tx)
  state = loop.init_state(params, tx, jax.random.PRNGKey(0))
  before = _np(state)
  state, m = step(state, FakeLoader(nan_steps={0}).batch(0))
  assert int(m["skipped"]) == 1 and not np.isfinite(float(m["loss"]))
  assert int(state.step) == 1
  jax.tree_util.tree_map(np.testing.assert_array_equal, _np(state.params), before.params)
  jax.tree_util.tree_map(np.testing.assert_array_equal, _np(state.opt_state), before.opt_state)
  state, m = step(state, FakeLoader().batch(1))
  assert int(m["skipped"]) == 0 and np.isfinite(float(m["loss"]))

  res = _fit(tmp_path, "one_bad", 6, loader=FakeLoader(nan_steps={2}))
  assert res.skipped_total == 1 and res.history["skipped"] == [0, 0, 1, 0, 0, 0]
  log = loop.read_log(res.run_dir)
  assert log["skipped_total"][-1] == 1
  with pytest.raises(loop.DivergenceError, match="3 consecutive steps"):
    _fit(tmp_path, "diverges", 6, loader=FakeLoader(nan_steps={1, 2, 3}), max_bad_steps=3)


# ----------------------------------------------------------------------------- checkpoints


def _state(seed=0):
  params = init_mlp(jax.random.PRNGKey(seed))
  params["layers"] = [{"w": jnp.full((2,), 1.5)}, {"w": jnp.arange(3.0)}]
  cfg = optim.OptimConfig(warmup_steps=0, total_steps=10)
  tx = cfg.create(params, ("backbone", "action_head"),
                  group_fn=lambda k: "backbone" if k != "action_head" else "action")
  st = loop.init_state(params, tx, jax.random.PRNGKey(seed))
  grads = jax.tree_util.tree_map(jnp.ones_like, params)
  _, opt_state = tx.update(grads, st.opt_state, params)  # non-trivial moments
  return st.replace(opt_state=opt_state, step=jnp.asarray(5, jnp.int32))


def test_checkpoint_round_trip_float32(tmp_path):
  st = _state()
  path = ckpt.save(str(tmp_path), st.params, step=5, opt_state=st.opt_state, key=st.key,
                   config={"name": "tiny", "lr": 1e-3}, data_stats={"episodes": 12}, extra={"skipped_total": 2})
  assert path == ckpt.latest(str(tmp_path)) and os.path.basename(path) == "step_00000005.npz"
  like = _state(seed=1)
  ck = ckpt.restore(str(tmp_path), target_like=like)
  assert ck.step == 5 and ck.config == {"name": "tiny", "lr": 1e-3} and ck.data_stats == {"episodes": 12}
  assert ck.extra["skipped_total"] == 2 and not ck.params_only
  for a, b in ((ck.params, st.params), (ck.opt_state, st.opt_state), (ck.key, st.key)):
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    jax.tree_util.tree_map(lambda x, y: (np.testing.assert_array_equal(x, y),
                                         np.testing.assert_equal(x.dtype, y.dtype)), a, _np(b))
  free = ckpt.restore(path)  # no template: nested dicts and lists from the paths
  assert isinstance(free.params["layers"], list) and free.opt_state is None
  jax.tree_util.tree_map(np.testing.assert_array_equal, free.params, _np(st.params))
  bad = {**_np(st.params), "backbone": {"w": np.zeros((3, 3), np.float32), "b": np.zeros(16, np.float32)}}
  with pytest.raises(ckpt.CheckpointError, match="shape"):
    ckpt.restore(path, target_like={"params": bad})


def test_checkpoint_bfloat16_params_for_shipping(tmp_path):
  st = _state()
  f32 = ckpt.save(str(tmp_path / "f32"), st.params, step=1)
  bf = ckpt.export_params(str(tmp_path / "ship" / "reference.npz"), st.params, config={"name": "tiny"})
  assert ckpt.latest(str(tmp_path / "ship")) is None  # a shipped file is not a training checkpoint
  assert os.path.getsize(bf) < 0.8 * os.path.getsize(f32)
  for ck in (ckpt.restore(bf), ckpt.restore(bf, target_like={"params": st.params})):
    assert ck.params_only and ck.opt_state is None
    for x, y in zip(jax.tree_util.tree_leaves(ck.params), jax.tree_util.tree_leaves(_np(st.params))):
      assert x.dtype == np.float32
      np.testing.assert_allclose(x, y, rtol=2 ** -8, atol=1e-30)
  meta = ckpt.read_meta(bf)
  assert meta["leaves"]["params/backbone/w"]["stored"] == "bfloat16"


def test_export_cli_ships_the_newest_checkpoint(tmp_path):
  from ucag_jax.train import export
  st = _state()
  run = str(tmp_path / "stage3")
  ckpt.save(run, st.params, step=4, opt_state=st.opt_state, config={"policy": {"name": "tiny"}},
            data_stats={"episodes": {"human": 2}})
  newest = ckpt.save(run, st.params, step=5, opt_state=st.opt_state, config={"policy": {"name": "tiny"}},
                     data_stats={"episodes": {"human": 2}})
  out = str(tmp_path / "ship.npz")
  assert export.main([run, out]) == 0
  ck = ckpt.restore(out)
  assert ck.params_only and ck.step == 5 and ck.config["exported_from"] == newest
  assert ck.config["policy"] == {"name": "tiny"} and ck.data_stats == {"episodes": {"human": 2}}
  assert ckpt.read_meta(out)["leaves"]["params/backbone/w"]["stored"] == "bfloat16"
  assert export.main([str(tmp_path / "nothing"), out]) == 1
  assert export.main([newest, newest]) == 1
  # The mode eval defaults to, with its reason; an unknown mode is refused by the CLI.
  assert export.main([run, out, "--eval-mode", "analytic", "--why", "no translator yet"]) == 0
  assert ckpt.read_meta(out)["config"]["eval_mode"] == {"mode": "analytic", "why": "no translator yet"}
  with pytest.raises(SystemExit):
    export.main([run, out, "--eval-mode", "oracle"])


def test_checkpoint_missing_and_corrupt_give_clear_errors(tmp_path):
  with pytest.raises(ckpt.CheckpointError, match=r"no checkpoint under .*stage1: run `make train STAGE=1` first"):
    ckpt.restore(str(tmp_path / "stage1"), hint="run `make train STAGE=1` first")
  os.makedirs(tmp_path / "stage1")
  with pytest.raises(ckpt.CheckpointError, match="no checkpoint under"):
    ckpt.restore(str(tmp_path / "stage1"))
  st = _state()
  good = ckpt.save(str(tmp_path / "c"), st.params, step=1, keep=None)
  path = ckpt.save(str(tmp_path / "c"), st.params, step=2, keep=None)
  data = open(path, "rb").read()
  open(path, "wb").write(data[: len(data) // 2])  # truncated
  with pytest.raises(ckpt.CheckpointError, match=r"corrupt or truncated.*step_00000001\.npz"):
    ckpt.restore(str(tmp_path / "c"))
  flipped = bytearray(data)
  flipped[len(data) // 3] ^= 0xFF  # bit rot inside a leaf: the zip CRC catches it
  open(path, "wb").write(bytes(flipped))
  with pytest.raises(ckpt.CheckpointError, match="corrupt"):
    ckpt.restore(path)
  open(path, "wb").write(b"not a zip at all")
  with pytest.raises(ckpt.CheckpointError, match="corrupt"):
    ckpt.restore(path)
  assert ckpt.restore(good).step == 1


def test_checkpoint_keeps_last_n(tmp_path):
  st = _state()
  d = str(tmp_path)
  open(os.path.join(d, ".step_00000009.npz.tmp.123"), "wb").write(b"partial")  # a crashed writer
  for s in range(1, 6):
    ckpt.save(d, st.params, step=s, keep=2)
  assert [s for s, _ in ckpt.all_checkpoints(d)] == [4, 5]
  assert ckpt.restore(d).step == 5


# ----------------------------------------------------------------------------- resume


def test_resume_reproduces_uninterrupted_losses(tmp_path):
  full = _fit(tmp_path, "full", 6)
  first = _fit(tmp_path, "split", 3)
  assert os.path.basename(first.checkpoint) == "step_00000003.npz"
  second = _fit(tmp_path, "split", 6)  # resumes from step 3
  assert second.history["step"] == [3, 4, 5]
  assert first.history["loss"] + second.history["loss"] == full.history["loss"]
  jax.tree_util.tree_map(np.testing.assert_array_equal, _np(second.state.params), _np(full.state.params))
  log = loop.read_log(second.run_dir)
  np.testing.assert_array_equal(log["step"], np.arange(1, 7))
  assert {"loss", "loss_geo/single_arm", "lr_backbone", "lr_action", "grad_norm", "samples_per_s",
          "skipped"} <= set(log)
  assert [s for s, _ in ckpt.all_checkpoints(second.run_dir)] == [3, 6]


def test_time_limit_stops_with_a_checkpoint_and_resumes_exactly(tmp_path):
  full = _fit(tmp_path, "full", 6)
  cut = _fit(tmp_path, "cut", 6, time_limit_s=1e-9)  # the limit passes during the first step
  assert cut.stopped_early and cut.step == 1 and os.path.basename(cut.checkpoint) == "step_00000001.npz"
  rest = _fit(tmp_path, "cut", 6)
  assert not rest.stopped_early and rest.step == 6
  assert cut.history["loss"] + rest.history["loss"] == full.history["loss"]
  with pytest.raises(ValueError, match="time_limit_s"):
    loop.FitConfig(time_limit_s=-1.0)


# ----------------------------------------------------------------------------- sharding

_MULTI_DEVICE = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    import test_train_loop as t
    from ucag_jax.train import loop, optim, sharding
    assert jax.device_count() == 4, jax.devices()
    params = t.init_mlp(jax.random.PRNGKey(0))
    groups = ("backbone", "motion_head", "aux_head", "action_head")
    tx = optim.OptimConfig(lr_backbone=1e-2, lr_action=1e-2, warmup_steps=0, total_steps=5).create(params, groups)
    loader = t.FakeLoader()
    key = jax.random.PRNGKey(3)
    one = jax.devices()[:1]
    runs = {}
    for name, devs in (("single", one), ("four", jax.devices())):
      mesh = sharding.make_mesh(devs)
      step = loop.make_train_step(t.mlp_loss, tx, mesh=mesh)
      state = sharding.replicate(loop.init_state(params, tx, key), mesh)
      losses = []
      for i in range(3):
        b = sharding.shard_batch(loader.batch(i), mesh)
        if name == "four":
          assert len(b.proprio.sharding.device_set) == 4
          assert b.proprio.addressable_shards[0].data.shape[0] == t.B // 4
        state, m = step(state, b)
        losses.append([float(m["loss"]), float(m["grad_norm"])])
      runs[name] = (np.array(losses), jax.device_get(state.params))
    # Same losses and gradient norms; params to Adam's amplification of float noise
    # on near-zero gradient entries (m / sqrt(v) of a ~1e-9 gradient is O(1)).
    np.testing.assert_allclose(runs["four"][0], runs["single"][0], rtol=1e-6, atol=1e-7)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, atol=1e-3),
                           runs["four"][1], runs["single"][1])
    try:
      sharding.shard_batch(t.FakeLoader(batch_size=6).batch(0), sharding.make_mesh())
      raise SystemExit("no error for batch 6 on 4 devices")
    except ValueError as e:
      assert "not divisible by the 4 devices" in str(e), e
    print("OK", runs["four"][0])
""")


def test_four_host_devices_match_single_device():
  env = dict(os.environ, JAX_PLATFORMS="cpu",
             XLA_FLAGS="--xla_force_host_platform_device_count=4 --xla_cpu_use_fusion_emitters=false",
             PYTHONPATH=os.pathsep.join([os.path.dirname(__file__), os.environ.get("PYTHONPATH", "")]))
  r = subprocess.run([sys.executable, "-c", _MULTI_DEVICE], env=env, capture_output=True, text=True,
                     timeout=120)
  assert r.returncode == 0 and "OK" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]


def test_shard_batch_single_device_and_distributed_noop(monkeypatch):
  monkeypatch.delenv("JAX_COORDINATOR_ADDRESS", raising=False)
  assert sharding.maybe_init_distributed() is False
  mesh = sharding.make_mesh()
  b = sharding.shard_batch(FakeLoader().batch(0), mesh)
  assert b.proprio.shape == (B, 80) and mesh.axis_names == ("data",)
  with pytest.raises(ValueError, match="same leading batch axis"):
    sharding.shard_batch({"a": np.zeros((4, 2)), "b": np.zeros((3,))}, mesh)


# ----------------------------------------------------------------------------- stages

def test_stage_config_overrides_and_defaults():
  from ucag_jax.train import stages
  cfg = stages.parse_overrides(stages.TrainConfig(stage=2, config="tiny"),
                               ["steps=40", "width=64", "policy.depth=2", "data.colour_jitter=0.0",
                                "lr_action=1e-3"])
  assert cfg.steps == 40 and dict(cfg.policy) == {"depth": 2, "width": 64}
  assert dict(cfg.data) == {"colour_jitter": 0.0}
  r = cfg.resolved()
  d2, d1 = stages.DEFAULTS[(2, "tiny")], stages.DEFAULTS[(1, "tiny")]
  assert (r.lr_action, r.lr_backbone, r.batch_size, r.warmup_steps) == (1e-3, d2.lr_backbone, d2.batch_size, 4)
  assert r.run_dir == os.path.join("runs/train", "stage2")
  prev = cfg.for_stage(1).resolved()  # stage 1 keeps the overrides but its own defaults
  assert (prev.steps, prev.lr_backbone, prev.batch_size) == (40, d1.lr_backbone, d1.batch_size)
  lc = r.loader_config()
  pc = r.policy_config()
  assert (lc.batch_size, lc.n_views, lc.image_size, lc.horizon, lc.colour_jitter) == (
      d2.batch_size, pc.n_views, pc.image_size, pc.horizon, 0.0)
  assert r.optim_config().total_steps == 40
  # The preset's domain weights unless the command line names its own; base keeps the loader's.
  assert lc.domain_weights == stages.TINY_DOMAINS
  own = (("single_arm", 1.0),)
  assert stages.parse_overrides(cfg, [f"data.domain_weights={own!r}"]).loader_config().domain_weights == own
  from ucag_jax.data import loader as loader_lib
  base = stages.TrainConfig(stage=1, config="base").loader_config()
  assert base.domain_weights == loader_lib.LoaderConfig().domain_weights
  assert stages.TrainConfig(data_workers=3).workers() == 3 and stages.TrainConfig(data_workers=0).workers() == 0
  assert 0 <= stages.TrainConfig().workers() <= 4
  with pytest.raises(ValueError, match="unknown override 'bogus'"):
    stages.parse_overrides(cfg, ["bogus=1"])
  with pytest.raises(ValueError, match="not key=value"):
    stages.parse_overrides(cfg, ["steps"])
  with pytest.raises(ValueError, match="override batch_size= instead"):
    stages.parse_overrides(cfg, ["data.batch_size=4"]).loader_config()


_SMALL_POLICY = ["width=32", "depth=1", "n_heads=2", "text_layers=0", "image_size=16", "action_width=32",
                 "action_heads=4", "aux_heads=2", "n_pool_queries=2", "motion_mult=1"]


@pytest.mark.slow
def test_stage_chain_end_to_end(tmp_path):
  """Stage 2 on a synthetic store trains stage 1 first; stage 2 leaves the backbone bit-identical."""
  from _episodes import make_episode
  from ucag_jax.data import store
  from ucag_jax.train import stages
  eps = [make_episode(T=40, K=2, S=16, seed=i) for i in range(3)]
  store.write_shard(str(tmp_path / "data"), store.shard_name(0), eps)
  over = ["steps=2", "batch_size=2", "ckpt_every=1", f"run_root={tmp_path / 'runs'}",
          f"data_root={tmp_path / 'data'}", "grounding=False", "eval_every=0",
          "data.view_aug_prob=0"] + _SMALL_POLICY  # synthetic episodes: no scene to re-render
  cfg = stages.parse_overrides(stages.TrainConfig(stage=2), over)
  path = stages.run_stage(cfg, progress=False, tensorboard=False)
  s1 = ckpt.restore(str(tmp_path / "runs" / "stage1"))
  s2 = ckpt.restore(path)
  assert s1.step == 2 and s2.step == 2 and s2.config["parent"] == s1.path
  for k in ("backbone", "motion_head", "aux_head"):
    jax.tree_util.tree_map(np.testing.assert_array_equal, s2.params[k], s1.params[k])
  assert stages.run_stage(cfg, progress=False, tensorboard=False) == path  # already trained
  with pytest.raises(ckpt.CheckpointError, match="already trained with other settings"):
    stages.run_stage(stages.parse_overrides(cfg, ["steps=3"]), progress=False, tensorboard=False)
  # The loader's cache sizes change memory, not batches: they never block a resume.
  assert stages.run_stage(stages.parse_overrides(cfg, ["data.cache_mb=64", "data.cache_episodes=2"]),
                          progress=False, tensorboard=False) == path
  with pytest.raises(ckpt.CheckpointError, match="already trained with other settings"):
    stages.run_stage(stages.parse_overrides(cfg, ["data.colour_jitter=0.3"]), progress=False, tensorboard=False)


def test_resume_ignores_only_the_loaders_cache_sizes(monkeypatch):
  """An unfinished run resumes across ``data.cache_mb`` / ``data.cache_episodes`` (memory, not batches),
  and still refuses any other change of the data settings."""
  from ucag_jax.train import stages
  base = stages.parse_overrides(stages.TrainConfig(stage=1), ["data.cache_episodes=1200"])
  monkeypatch.setattr(stages, "_saved", lambda path: stages._norm(dataclasses.asdict(base)))
  same = stages.parse_overrides(base, ["data.cache_episodes=4096", "data.cache_mb=16000"])
  assert stages._settings_diff("ckpt", same) == ""
  other = stages.parse_overrides(base, ["data.colour_jitter=0.3"])
  assert "colour_jitter" in stages._settings_diff("ckpt", other)
  assert "steps" in stages._settings_diff("ckpt", stages.parse_overrides(base, ["steps=7"]))


def test_resume_reads_a_setting_the_checkpoint_predates_as_its_default(monkeypatch):
  """A checkpoint written before ``goal_weight`` existed was trained with its default: the run resumes
  at the default and refuses another value."""
  from ucag_jax.train import stages
  base = stages.TrainConfig(stage=1)
  old = {k: v for k, v in stages._norm(dataclasses.asdict(base)).items() if k != "goal_weight"}
  monkeypatch.setattr(stages, "_saved", lambda path: old)
  assert stages._settings_diff("ckpt", base) == ""
  assert "goal_weight: 0.5 -> 1.0" in stages._settings_diff("ckpt", stages.parse_overrides(base, ["goal_weight=1.0"]))
