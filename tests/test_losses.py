"""Stage losses: the paper's masked L1 by hand, per-stage gradient support, masked targets, human samples."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.train import losses

import _policy_util as U


def _np_masked_l1(pred, target, mask):
  pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
  mask = np.broadcast_to(np.asarray(mask, bool), pred.shape)
  return np.abs(pred - np.where(mask, target, 0.0))[mask].sum() / max(1.0, mask.sum())


def test_masked_l1_by_hand():
  pred = jnp.array([[1.0, -2.0, 3.0], [0.5, 0.0, 4.0]])
  target = jnp.array([[0.0, 1.0, jnp.nan], [0.5, 2.0, -1.0]])
  mask = jnp.array([[True, True, False], [False, True, True]])
  v, c = losses.masked_l1(pred, target, mask)
  assert float(c) == 4.0
  np.testing.assert_allclose(float(v), (1.0 + 3.0 + 2.0 + 5.0) / 4.0, rtol=1e-6)
  v0, c0 = losses.masked_l1(pred, target, jnp.zeros_like(mask))
  assert float(v0) == 0.0 and float(c0) == 0.0  # max(1, 0) in the denominator
  g = jax.grad(lambda p: losses.masked_l1(p, target, mask)[0])(pred)
  np.testing.assert_allclose(g, np.array([[1, -1, 0], [0, -1, 1]]) / 4.0)


def _grads(stage, batch):
  return U.jit_grad(stage)(U.params(), U.as_jax(batch))


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_stage_loss_equals_numpy(stage):
  batch = U.random_batch()
  (loss, metrics), _ = _grads(stage, batch)
  pb = U.as_jax(batch)
  out1 = U.jit_apply(3)(U.params(), pb)  # g_pred / anchor_px_pred equal stage 1's; cmd_pred is stage 3's
  sv = batch.sample_valid
  geo_m = batch.g_mask & sv[:, None, None]
  cmd_m = batch.cmd_mask & batch.slot_mask[:, None] & (batch.geo_valid & sv)[:, None, None]
  aux_m = np.broadcast_to((batch.anchor_px_mask & batch.view_mask[:, :, None, None])[..., None],
                          batch.anchor_px.shape)
  w = np.where(sv, batch.weight, 0.0)

  def wl1(pred, tgt, m):  # the per-sample weighted mean (decision frames weigh more)
    ww = np.broadcast_to(w.reshape((-1,) + (1,) * (m.ndim - 1)), m.shape) * m
    return float((np.abs(np.asarray(pred, np.float64) - tgt) * ww).sum() / max(1.0, ww.sum()))

  geo = wl1(out1["g_pred"], batch.g, geo_m)
  aux = _np_masked_l1(out1["anchor_px_pred"], batch.anchor_px, aux_m)
  gm = np.broadcast_to((batch.target_mask & batch.view_mask)[..., None], batch.target_px.shape[:2] + (5,))
  tgt = np.concatenate([batch.target_px, batch.target_cam], -1)
  ground = (_np_masked_l1(out1["ground_pred"][..., :2], tgt[..., :2], gm[..., :2])
            + _np_masked_l1(out1["ground_pred"][..., 2:], tgt[..., 2:], gm[..., 2:]))
  if stage == 1:
    want = geo + losses.DEFAULT_AUX_WEIGHT * aux + losses.DEFAULT_GROUND_WEIGHT * ground
  elif stage == 2:
    cmd2 = U.jit_apply(2)(U.params(), pb)["cmd_pred"]
    want = wl1(cmd2, batch.cmd, cmd_m)
  else:
    want = (geo + wl1(out1["cmd_pred"], batch.cmd, cmd_m) + losses.DEFAULT_AUX_WEIGHT * aux
            + losses.DEFAULT_GROUND_WEIGHT * ground)
  np.testing.assert_allclose(float(loss), want, rtol=1e-5)
  np.testing.assert_allclose(float(metrics["loss"]), want, rtol=1e-5)
  # Per-domain metrics recombine into the total: Σ_d value_d·count_d = value·count (unit weights;
  # the per-domain metrics are unweighted means).
  (_, metrics), _ = _grads(stage, batch.replace(weight=np.ones_like(batch.weight)))
  for term in {1: ("geo",), 2: ("cmd",), 3: ("geo", "cmd")}[stage]:
    tot = sum(float(metrics[f"{term}_domain/{d}"]) * float(metrics[f"count_{term}_domain/{d}"])
              for d in schema.DOMAINS)
    np.testing.assert_allclose(tot, float(metrics[term]) * float(metrics[f"count_{term}"]), rtol=1e-5)
  if stage != 1:
    # The human sample contributes no command element; its motion does count.
    assert float(metrics["count_cmd_domain/human"]) == 0.0
    assert float(metrics["count_cmd"]) == float(cmd_m.sum()) == float(batch.cmd_mask[:2].sum())
    assert set(f"cmd_block/{b}" for b in layout.CMD_BLOCKS) <= set(metrics)
  if stage != 2:
    assert float(metrics["count_geo_domain/human"]) == float(batch.g_mask[2].sum()) > 0
    assert set(f"geo_block/{b}" for b in layout.MOTION_BLOCKS) <= set(metrics)


#: Conv-backbone params that only the motion head and the translator read (tokens, query MLP).
_TOKEN_ONLY = ("fuse", "fuse_norm", "queries", "kp_tok", "kp_emb", "view_emb", "tok_norm")


@pytest.mark.parametrize("stage", [0, 1, 2, 3])
def test_gradients_only_on_trained_groups(stage):
  _, grads = _grads(stage, U.random_batch())
  for group, tree in grads.items():
    leaves = jax.tree_util.tree_leaves_with_path(tree)
    for path, g in leaves:
      name = group + jax.tree_util.keystr(path)
      g = np.asarray(g)
      assert np.isfinite(g).all(), name
      if group not in losses.STAGE_TRAINS[stage]:
        assert not g.any(), f"stage {stage} must not train {name}"
      elif stage == 2 and name.startswith("action_head['pool']"):
        assert not g.any(), name  # stage 2 has no backbone: the pooled tokens are masked zeros
      elif stage == 0 and any(name.startswith(f"backbone['{k}']") for k in _TOKEN_ONLY):
        assert not g.any(), name  # grounding reads the view vectors, not the tokens or the query MLP
      else:
        assert g.any(), f"stage {stage} gives no gradient to {name}"


@pytest.mark.parametrize("stage", [2, 3])
def test_masked_targets_change_nothing(stage):
  """NaN in every masked g / cmd / anchor_px entry (targets, and the stage-2 motion input): same loss, same grads."""
  (l0, m0), g0 = _grads(stage, U.random_batch())
  (l1, m1), g1 = _grads(stage, U.random_batch(nan_masked=True))
  assert float(l0) == float(l1)
  jax.tree.map(np.testing.assert_array_equal, g0, g1)
  jax.tree.map(np.testing.assert_array_equal, m0, m1)


def test_goal_head_loss_is_the_second_objects_masked_l1():
  """With ``goal_head``, stage 1 adds goal_weight · L_goal on the goal fields; masked goal entries
  (NaN) change nothing; the goal head gets a gradient, and only the stages that train it list it."""
  params = U.params(goal_head=True)
  assert "goal_head" in params and "goal_head" not in U.params()
  assert losses.trained_groups(2, params) == ("action_head",)
  assert "goal_head" in losses.trained_groups(1, params) and "goal_head" not in losses.trained_groups(1, U.params())
  batch = U.random_batch()
  (loss, m), grads = U.jit_grad(1, goal_head=True)(params, U.as_jax(batch))
  out = U.jit_apply(1, goal_head=True)(params, U.as_jax(batch))
  gm = np.broadcast_to((batch.goal_mask & batch.view_mask)[..., None], batch.goal_px.shape[:2] + (5,))
  tgt = np.concatenate([batch.goal_px, batch.goal_cam], -1)
  goal = (_np_masked_l1(out["goal_pred"][..., :2], tgt[..., :2], gm[..., :2])
          + _np_masked_l1(out["goal_pred"][..., 2:], tgt[..., 2:], gm[..., 2:]))
  np.testing.assert_allclose(float(m["goal"]), goal, rtol=1e-5)
  assert float(m["count_goal"]) == float((batch.goal_mask & batch.view_mask).sum())  # views with a label
  want = (float(m["geo"]) + losses.DEFAULT_AUX_WEIGHT * float(m["aux"])
          + losses.DEFAULT_GROUND_WEIGHT * float(m["ground"]) + losses.DEFAULT_GROUND_WEIGHT * goal)
  np.testing.assert_allclose(float(loss), want, rtol=1e-5)
  assert all(np.asarray(g).any() for g in jax.tree.leaves(grads["goal_head"]))
  # The goal head reads the same view vectors as the grounding head, not a copy of it.
  assert not np.allclose(out["goal_pred"], out["ground_pred"])
  (l1, m1), g1 = U.jit_grad(1, goal_head=True)(params, U.as_jax(U.random_batch(nan_masked=True)))
  assert float(l1) == float(loss) and float(m1["goal"]) == float(m["goal"])
  jax.tree.map(np.testing.assert_array_equal, grads, g1)


def test_invalid_samples_and_human_commands_are_ignored():
  base = U.random_batch()
  b = base.replace(sample_valid=np.array([True, True, False]))
  (l0, _), g0 = _grads(3, b)
  # Any target of an invalid sample, and commands of a sample without T/J, do not matter.
  rng = np.random.default_rng(5)
  g = b.g.copy()
  g[2] = rng.normal(size=g[2].shape)
  cmd = b.cmd.copy()
  cmd[2] = 7.0
  cmd_mask = b.cmd_mask.copy()
  cmd_mask[2] = True  # even if a human sample's cmd_mask were set, geo_valid is False
  px = b.anchor_px.copy()
  px[2] = -3.0
  (l1, _), g1 = _grads(3, b.replace(g=g, cmd=cmd, cmd_mask=cmd_mask, anchor_px=px))
  assert float(l0) == float(l1)
  jax.tree.map(np.testing.assert_array_equal, g0, g1)
  # A valid human sample's motion does move the loss.
  g_h = base.g.copy()
  g_h[2] += 0.5
  (l2, _), _ = _grads(3, base.replace(g=g_h))
  (l3, _), _ = _grads(3, base)
  assert float(l2) != float(l3)


def test_translator_jit_equals_eager():
  cfg = U.tiny_cfg()
  batch = U.random_batch()
  jitted = U.jit_apply(2)(U.params(), U.as_jax(batch))["cmd_pred"]
  eager = U.policy_apply_eager(cfg, 2)(U.params(), U.as_jax(batch))["cmd_pred"]
  np.testing.assert_allclose(eager, jitted, rtol=1e-5, atol=1e-5)
  with pytest.raises(ValueError, match="stage"):
    losses.stage_loss(U.params(), U.as_jax(batch), cfg, 4)
