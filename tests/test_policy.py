"""Policy modules: shapes, masked attention, patching, config errors, stages, prior, bf16, predict, FLOPs."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ucag_jax
from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.policy import backbone as backbone_lib
from ucag_jax.policy import config as config_lib
from ucag_jax.policy import model
from ucag_jax.policy import nn

import _policy_util as U


# ---- building blocks -----------------------------------------------------------------------
def test_nn_block_shapes():
  k = jax.random.split(jax.random.key(0), 8)
  mat = nn.materialize  # every layer's params from its spec
  x = jax.ShapeDtypeStruct((2, 5, 16), jnp.float32)
  shape = lambda f, *a: jax.eval_shape(f, *a).shape  # noqa: E731
  assert shape(lambda x: nn.dense_apply(mat(nn.dense_spec(16, 7), k[1]), x), x) == (2, 5, 7)
  assert shape(lambda x: nn.layernorm_apply(mat(nn.layernorm_spec(16), k[0]), x), x) == (2, 5, 16)
  assert shape(lambda x: nn.mlp_apply(mat(nn.mlp_spec(16, 32, 3), k[2]), x), x) == (2, 5, 3)
  assert shape(lambda x: nn.residual_block_apply(mat(nn.residual_block_spec(16, 32), k[3]), x), x) == (2, 5, 16)
  kv = jax.ShapeDtypeStruct((2, 9, 12), jnp.float32)
  att = lambda x, kv: nn.attention_apply(mat(nn.attention_spec(16, 12), k[5]), x, kv, None, n_heads=4)  # noqa: E731
  assert shape(att, x, kv) == (2, 5, 16)
  enc = jax.eval_shape(lambda: mat(nn.encoder_spec(3, 16, 64), k[6]))
  assert jax.tree.leaves(enc["layers"])[0].shape[0] == 3
  assert shape(lambda e, x: nn.encoder_apply(e, x, jnp.ones((2, 5), bool), n_heads=4), enc, x) == (2, 5, 16)
  img = jax.ShapeDtypeStruct((2, 3, 32, 32, 3), jnp.float32)
  assert shape(lambda i: nn.patch_embed_apply(mat(nn.patch_embed_spec(8, 16), k[0]), i, 8), img) == (2, 3, 16, 16)
  ids = jax.ShapeDtypeStruct((1, 3), jnp.uint8)
  assert shape(lambda i: nn.embedding_apply(mat(nn.byte_embed_spec(16), k[1]), i), ids) == (1, 3, 16)
  assert jax.eval_shape(lambda: mat(nn.byte_embed_spec(16), k[1]))["table"].shape == (256, 16)
  assert nn.position_apply(mat(nn.position_spec(10, 16, "learned"), k[2]), 10, 16).shape == (10, 16)
  assert nn.position_apply(mat(nn.position_spec(16, 16, "sincos"), k[2]), 16, 16, grid2d=True).shape == (16, 16)


@U.fast_jit
def _norms(x):
  key = jax.random.key(0)  # norms have no random leaves
  ln, rms = nn.materialize(nn.layernorm_spec(16), key), nn.materialize(nn.rmsnorm_spec(16), key)
  return nn.layernorm_apply(ln, x), nn.rmsnorm_apply(rms, x), nn.layernorm_apply(ln, x.astype(jnp.bfloat16))


def test_norms_by_numpy():
  x = np.random.default_rng(0).normal(size=(4, 16)).astype(np.float32) * 3 + 1
  ln, rms, ln16 = _norms(x)
  want = (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + 1e-6)
  np.testing.assert_allclose(ln, want, atol=1e-5)
  np.testing.assert_allclose(rms, x / np.sqrt(np.mean(x ** 2, -1, keepdims=True) + 1e-6), atol=1e-5)
  assert ln16.dtype == jnp.bfloat16
  np.testing.assert_allclose(np.asarray(ln16, np.float32), want, atol=0.05)


def test_patchify_matches_numpy_loop():
  img = np.arange(2 * 8 * 8 * 3, dtype=np.float32).reshape(2, 8, 8, 3)
  out = np.asarray(nn.patchify(jnp.asarray(img), 4))
  assert out.shape == (2, 4, 48)
  for b in range(2):
    for i in range(2):
      for j in range(2):
        np.testing.assert_array_equal(out[b, i * 2 + j], img[b, 4 * i:4 * i + 4, 4 * j:4 * j + 4].reshape(-1))


@U.fast_jit
def _attention_case(key):
  k = jax.random.split(key, 3)
  p = nn.materialize(nn.attention_spec(8), k[0])
  x = jax.random.normal(k[1], (3, 4, 8))
  kv = jax.random.normal(k[2], (3, 6, 8))
  mask = jnp.array([[True] * 6, [True, True, False, False, False, False], [False] * 6])

  def f(p, kv):
    return nn.attention_apply(p, x, kv, mask, n_heads=2)

  kv2 = kv.at[1, 2:].set(1e3).at[2].set(-1e3)
  grads = jax.grad(lambda p, kv: jnp.sum(f(p, kv) ** 2), argnums=(0, 1))(p, kv)
  fused = nn.attention_apply(p, x, kv, mask, n_heads=2, impl="xla")  # jax.nn.dot_product_attention
  return p, f(p, kv), f(p, kv2), grads, fused


def test_attention_masks_keys_and_fully_masked_rows_are_finite():
  p, out, out2, g, fused = _attention_case(jax.random.key(1))
  np.testing.assert_allclose(fused, out, atol=1e-5)
  assert np.isfinite(np.asarray(out)).all()
  # A row without valid keys gets exactly zero attention (only the output bias).
  np.testing.assert_allclose(out[2], jnp.broadcast_to(p["o"]["b"], (4, 8)), atol=0)
  # Masked keys do not matter.
  np.testing.assert_allclose(out2[1:], out[1:], atol=1e-6)
  assert all(np.isfinite(np.asarray(l)).all() for l in jax.tree.leaves(g))
  np.testing.assert_array_equal(g[1][2], 0.0)


# ---- config ------------------------------------------------------------------------------
def test_parse_overrides_from_command_line():
  over = config_lib.parse_overrides(["prior=analytic", "width=64", "dropout=0.1", "use_proprio=False"])
  assert over == {"prior": "analytic", "width": 64, "dropout": 0.1, "use_proprio": False}
  assert config_lib.get_config("tiny", **over).width == 64
  with pytest.raises(ValueError, match="not key=value"):
    config_lib.parse_overrides(["prior"])
  with pytest.raises(ValueError, match="unknown PolicyConfig field"):
    config_lib.get_config("tiny", **config_lib.parse_overrides(["widht=64"]))


def test_config_presets_and_errors():
  tiny, base = config_lib.get_config("tiny"), config_lib.get_config("base")
  assert (tiny.width, tiny.n_views, tiny.image_size, tiny.compute_dtype) == (128, 2, 64, "float32")
  assert (tiny.backbone, tiny.use_proprio) == ("conv", False)  # the grounded default: no proprio shortcut
  assert (base.width, base.depth, base.n_heads, base.image_size, base.compute_dtype) == (256, 5, 4, 64, "bfloat16")
  assert config_lib.get_config("tiny", prior="analytic").prior == "analytic"
  with pytest.raises(ValueError, match="unknown policy config"):
    config_lib.get_config("huge")
  with pytest.raises(ValueError, match="unknown PolicyConfig field"):
    config_lib.get_config("tiny", widht=64)
  with pytest.raises(ValueError, match="prior"):
    config_lib.get_config("tiny", prior="ik")
  with pytest.raises(ValueError, match="divisible"):
    config_lib.get_config("tiny", image_size=60)
  with pytest.raises(ValueError, match="gn_groups"):
    config_lib.get_config("tiny", conv_channels=(12, 32))
  assert config_lib.get_config("tiny", conv_channels=[16, 32]).conv_channels == (16, 32)  # JSON lists
  hash(tiny)  # static argument for jit


# ---- module and stage shapes (traced only) ------------------------------------------------------
@pytest.mark.parametrize("overrides", [{}, {"prior": "analytic", "vlm_features": False},
                                       {"use_proprio": True, "proprio_dropout": 0.5},
                                       {"backbone": "vit"}, {"backbone": "vit", "use_proprio": True},
                                       {"backbone": "vit", "text_layers": 0, "pos_emb": "sincos"},
                                       {"goal_head": True}])
def test_stage_output_shapes(overrides):
  cfg = U.tiny_cfg(**overrides)
  batch = U.random_batch()
  p = jax.eval_shape(lambda k: model.init_policy(k, cfg), jax.random.key(0))
  assert set(p) == set(model.GROUPS) - ({"goal_head"} if not cfg.goal_head else set())
  bb = backbone_lib.get_backbone(cfg)
  feats = jax.eval_shape(lambda p, b: bb.apply(p["backbone"], cfg, backbone_lib.observation(b)), p, batch)
  N = cfg.seq_len if cfg.backbone == "vit" else cfg.n_views * (cfg.n_keypoints + 1) + 1
  assert feats.hidden.shape == (U.B, N, cfg.width) and feats.hidden_mask.shape == (U.B, N)
  assert feats.query_feats.shape == (U.B, 30, cfg.width) and feats.token_view.shape == (N,)
  assert feats.view_feats.shape == (U.B, U.K, cfg.width)
  shapes = {"g_pred": (U.B, 30, 30), "cmd_pred": (U.B, 30, 80), "anchor_px_pred": (U.B, U.K, 2, 2, 2),
            "ground_pred": (U.B, U.K, 5), "goal_pred": (U.B, U.K, 5)}
  goal = ("goal_pred",) if cfg.goal_head else ()
  runs = {0: ("ground_pred",), 1: ("g_pred", "anchor_px_pred", "ground_pred") + goal, 2: ("cmd_pred",),
          3: ("g_pred", "cmd_pred", "anchor_px_pred", "ground_pred") + goal}
  for stage, present in runs.items():
    out = jax.eval_shape(lambda p, b: model.policy_apply(p, b, cfg, stage=stage), p, batch)
    for name, shape in shapes.items():
      if name in present:
        assert out[name].shape == shape and out[name].dtype == jnp.float32, (stage, name)
      else:
        assert out[name] is None, (stage, name)
  with pytest.raises(ValueError, match="stage"):
    model.policy_apply(p, batch, cfg, stage=4)


def test_backbone_rejects_mismatched_views():
  cfg = U.tiny_cfg(image_size=16)
  p = jax.eval_shape(lambda k: model.init_policy(k, cfg), jax.random.key(0))
  with pytest.raises(ValueError, match="config expects"):
    jax.eval_shape(lambda p, b: model.policy_apply(p, b, cfg, stage=1), p, U.random_batch())


# ---- numerics ----------------------------------------------------------------------------
def test_predict_equals_stage3():
  """The closed-loop path equals policy_apply(stage=3) when fed the same masks and state."""
  cfg = U.tiny_cfg()
  params, batch = U.params(), U.random_batch()
  out = U.jit_apply(3)(params, U.as_jax(batch))
  for v in out.values():
    assert v is None or np.isfinite(np.asarray(v)).all()
  predict = U.fast_jit(functools.partial(model.predict, cfg=cfg))
  g, cmd = predict(params, rgb=batch.rgb, view_mask=batch.view_mask, text=batch.text, text_mask=batch.text_mask,
                   proprio=batch.proprio, proprio_mask=batch.proprio_mask, T_base_cam=batch.T_base_cam, J=batch.J,
                   slot_mask=batch.slot_mask, state=batch.state, motion_mask=batch.g_mask)
  np.testing.assert_allclose(g, out["g_pred"], atol=2e-5)
  # predict has no geo_valid: compare the samples with geometry.
  np.testing.assert_allclose(cmd[:2], out["cmd_pred"][:2], atol=2e-5)
  # Inactive slots are exactly zero.
  assert not np.asarray(cmd)[~np.broadcast_to(batch.slot_mask[:, None], cmd.shape)].any()
  m = np.asarray(model.default_motion_mask(batch.slot_mask, 30))
  np.testing.assert_array_equal(m[0, 0], layout.family_motion_mask("single_arm"))
  np.testing.assert_array_equal(m[1, 0], layout.family_motion_mask("bimanual"))


@pytest.mark.parametrize("prior_hands", [True, False])
def test_analytic_prior_path_is_translate_plus_residual(prior_hands):
  params, batch = U.params(prior="analytic"), U.random_batch()
  # With the output layer zeroed the chunk is the analytic translation itself. The hand slots get
  # closed + γ (open - closed) from each sample's hand map (prior_hands), else hold the current state.
  p0 = jax.tree.map(lambda x: x, params)
  p0["action_head"]["out"] = jax.tree.map(jnp.zeros_like, params["action_head"]["out"])
  f = U.jit_apply(2, prior="analytic", prior_hands=prior_hands)
  cmd0 = np.asarray(f(p0, U.as_jax(batch))["cmd_pred"])
  hand = np.zeros(80, bool)
  hand[20:30] = hand[50:60] = True

  def ref(g, m, s, sm, T, J, ho, hc):
    if not prior_hands:
      ho = hc = jnp.zeros_like(ho)
    u = ucag_jax.translate(jnp.where(m, g, 0.0), s, T, J, state_mask=sm, motion_mask=m, hand_open=ho,
                           hand_closed=hc)[0]
    return jnp.where(hand & sm & (ho == hc), s, u)

  u = U.fast_jit(jax.vmap(ref))(batch.g, batch.g_mask, batch.state, batch.slot_mask, batch.T_base_cam, batch.J,
                                batch.hand_open, batch.hand_closed)
  # float32 damped least squares (λ = 5 mm on a rank-7 task) is sensitive to op order.
  np.testing.assert_allclose(cmd0[:2], u[:2], atol=2e-3)
  # The panda's finger slot (20) follows γ (slot 8 of the motion, clipped to [0, 1]) through its 0.04 m map.
  gam = np.where(batch.g_mask[0, :, 8], batch.g[0, :, 8], np.nan)
  want = 0.04 * np.clip(gam, 0, 1) if prior_hands else np.full_like(gam, batch.state[0, 20])
  ok = np.isfinite(want)
  np.testing.assert_allclose(cmd0[0, ok, 20], want[ok], atol=1e-5)
  cmd = np.asarray(f(params, U.as_jax(batch))["cmd_pred"])
  assert np.isfinite(cmd).all() and np.abs(cmd - cmd0).max() > 2e-2


def test_bfloat16_compute_is_finite_and_close():
  cfg = U.tiny_cfg(compute_dtype="bfloat16")
  params, batch = U.params(), U.random_batch()
  out16 = U.jit_apply(3, compute_dtype="bfloat16")(params, U.as_jax(batch))
  out32 = U.jit_apply(3)(params, U.as_jax(batch))
  for k in ("g_pred", "cmd_pred", "anchor_px_pred"):
    assert out16[k].dtype == jnp.float32
    assert np.isfinite(np.asarray(out16[k])).all()
    scale = float(jnp.abs(out32[k]).max())
    assert float(jnp.abs(out16[k] - out32[k]).max()) < 0.1 * scale + 0.05, k


def test_flops_per_sample_matches_xla_cost_analysis():
  """The analytic count vs XLA's count of the lowered program (matmuls + the elementwise rest).

  One layer per encoder and the motion head's blocks unrolled (``scan_layers=False``), because XLA
  counts a scan body once.
  """
  cfg = config_lib.get_config("tiny", depth=1, text_layers=1, action_layers=1, scan_layers=False)
  batch = jax.tree.map(jnp.asarray, schema.empty_batch(1, cfg.n_views, cfg.image_size))
  p = jax.eval_shape(lambda k: model.init_policy(k, cfg), jax.random.key(0))
  ours = model.flops_per_sample(cfg)
  for stage in (1, 2, 3):
    ca = jax.jit(lambda p, b: model.policy_apply(p, b, cfg, stage=stage)).lower(p, batch).cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    assert 1.0 <= ca["flops"] / ours[f"forward_stage{stage}"] < 1.08, stage
  base = model.flops_per_sample(config_lib.get_config("base"))
  assert base["forward_stage3"] > base["forward_stage1"] > base["forward_stage2"] > 0
  assert base["train_stage3"] == 3 * base["forward_stage3"]
