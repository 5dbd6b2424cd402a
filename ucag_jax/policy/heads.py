"""The motion head and the geometry-conditioned action head (paper Appendix A.2, Figs. A.1–A.2).

Motion head: each action-query feature ``(D,)`` → LayerNorm → dense to
``motion_mult·D`` → two pre-norm residual MLP blocks → LayerNorm → dense to
30: ``g_pred (B, H, 30)``.

Action head (the learned translator). Every input is normalised and projected
to width ``d_a`` (dense after a fixed input scale, then LayerNorm), and the
tokens are fused by a ``action_layers``-layer, ``action_heads``-head pre-norm
Transformer encoder::

  H step tokens    [g_h·m_h (30), m_h (30)] (+ the analytic prior's
                   Δu_h = prior_h - state (80), own projection) + step position
  1 camera token   T_base_cam[:3, :4] rows (12,)             masked by geo_valid
  1 state token    [state·slot_mask (80), slot_mask (80)]     masked if no slot
  80 slot tokens   geometry tokens z_geo: per command slot s, [J[:, :, s] (18),
                   state_s (1)] + a learned slot embedding    masked by slot_mask
  8 pooled tokens  (if ``vlm_features``) 8 learnable queries attention-pool the
                   backbone's last hidden states             masked when absent

The step tokens' outputs go through a dense to 80: the chunk is
``base + Δ`` with ``base = state`` ("none" prior) or ``base = translate(g,
state, T, J)`` ("analytic" prior), zero outside ``slot_mask``.

Shapes: B batch, H horizon, N backbone tokens, D backbone width, d_a action width.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from ucag_jax import layout
from ucag_jax import translation
from ucag_jax.policy import nn
from ucag_jax.policy.config import PolicyConfig

#: Fixed input scales before projection: Jacobian entries (m/rad, rad/rad) and
#: camera translation are O(1) for table-top robots; joint positions O(1) rad.
J_SCALE = 1.0
T_SCALE = 1.0
STATE_SCALE = 1.0
#: Token types of the action head's sequence.
_TYPES = ("step", "camera", "state", "slot", "pool")
#: Init scale of the output layers (small, nonzero: the chunk starts near its
#: base, and every parameter still gets a gradient at step 0).
_OUT_SCALE = 0.1


# ---- motion head --------------------------------------------------------------------------
def motion_head_spec(cfg: PolicyConfig, d: int) -> dict:
  """Param spec for query features of width ``d`` (hidden ``motion_mult·d``)."""
  dh = cfg.motion_mult * d
  return {"in_norm": nn.layernorm_spec(d), "proj": nn.dense_spec(d, dh),
          "blocks": [nn.residual_block_spec(dh, dh) for _ in range(2)],
          "out_norm": nn.layernorm_spec(dh), "out": nn.dense_spec(dh, layout.MOTION_DIM, scale=_OUT_SCALE)}


def init_motion_head(key, cfg: PolicyConfig, d: int) -> dict:
  """:func:`motion_head_spec` materialised."""
  return nn.materialize(motion_head_spec(cfg, d), key)


def motion_head_apply(params: dict, cfg: PolicyConfig, query_feats_BxHxD: jax.Array) -> jax.Array:
  """``(B, H, D)`` action-query features → ``g_pred (B, H, 30)`` float32."""
  dt = cfg.dtype
  x = nn.dense_apply(params["proj"], nn.layernorm_apply(params["in_norm"], query_feats_BxHxD), dt)
  x = x.astype(jnp.float32)  # float32 residual stream, compute-dtype matmuls
  # Identical blocks: stacked here (the params stay a list, as checkpoints hold them) and scanned.
  x = nn.scan_layers(lambda blk, h, _: nn.residual_block_apply(blk, h, dt), x, nn.stack_layers(params["blocks"]),
                     scan=cfg.scan_layers)
  return nn.dense_apply(params["out"], nn.layernorm_apply(params["out_norm"], x), dt).astype(jnp.float32)


# ---- analytic prior ------------------------------------------------------------------------
def analytic_prior(g_BxHx30, g_mask_BxHx30, state_Bx80, slot_mask_Bx80, T_Bx4x4, J_Bx2x9x80,
                   hand_open_Bx80=None, hand_closed_Bx80=None) -> jax.Array:
  """``ucag_jax.translate`` over the batch, with ``slot_mask`` as the embodiment mask.

  With ``hand_open`` / ``hand_closed`` (each sample's γ → hand-joint map,
  ``anchors.hand_maps``), the hand slots get ``closed + γ (open - closed)``
  as in ``translate(..., robot=...)``; a hand slot whose map is empty
  (open == closed) and every hand slot without the maps hold the current
  state, as in the "none" prior. No joint limits are applied. The learned
  residual adds what the prior misses and the limits.

  Returns:
    ``(B, H, 80)`` float32, zero outside ``slot_mask``.
  """
  hand = jnp.asarray(layout.command_block_mask(("left_hand", "right_hand")))
  f32 = jnp.float32
  B = state_Bx80.shape[0]
  if hand_open_Bx80 is None:
    hand_open_Bx80 = hand_closed_Bx80 = jnp.zeros((B, layout.COMMAND_DIM), f32)

  def one(g, m, s, sm, T, J, ho, hc):
    mapped = hand & sm & (ho != hc)
    u, _ = translation.translate(g, s, T, J, state_mask=sm, motion_mask=m, hand_open=ho, hand_closed=hc)
    return jnp.where(hand & sm & ~mapped, s, u)

  return jax.vmap(one)(g_BxHx30.astype(f32), g_mask_BxHx30, state_Bx80.astype(f32), slot_mask_Bx80,
                       T_Bx4x4.astype(f32), J_Bx2x9x80.astype(f32), jnp.asarray(hand_open_Bx80, f32),
                       jnp.asarray(hand_closed_Bx80, f32))


# ---- action head ---------------------------------------------------------------------------
def _proj_spec(d_in, d):
  return {"dense": nn.dense_spec(d_in, d), "norm": nn.layernorm_spec(d)}


def _proj_apply(p, x, dt):
  return nn.layernorm_apply(p["norm"], nn.dense_apply(p["dense"], x, dt))


def action_head_spec(cfg: PolicyConfig, d: int) -> dict:
  """Param spec of the translator for backbone width ``d`` (its own width is ``cfg.action_width``)."""
  da, H, U, G = cfg.action_width, cfg.horizon, layout.COMMAND_DIM, layout.MOTION_DIM
  p = {
      "motion": _proj_spec(2 * G, da),
      "step_pos": nn.embedding_spec(H, da),
      "camera": _proj_spec(12, da),
      "state": _proj_spec(2 * U, da),
      "slot": _proj_spec(19, da),
      "slot_emb": nn.embedding_spec(U, da),
      "type_emb": nn.embedding_spec(len(_TYPES), da),
      "encoder": nn.encoder_spec(cfg.action_layers, da, 4 * da),
      "out": nn.dense_spec(da, U, scale=_OUT_SCALE),
  }
  if cfg.prior == "analytic":
    p["prior"] = _proj_spec(U, da)
  if cfg.vlm_features:
    p["pool"] = {"queries": nn.embedding_spec(cfg.n_pool_queries, d), "norm": nn.layernorm_spec(d),
                 "attn": nn.attention_spec(d), "proj": _proj_spec(d, da)}
  return p


def init_action_head(key, cfg: PolicyConfig, d: int) -> dict:
  """:func:`action_head_spec` materialised."""
  return nn.materialize(action_head_spec(cfg, d), key)


def pool_features(params: dict, cfg: PolicyConfig, hidden_BxNxD: jax.Array, hidden_mask_BxN: jax.Array) -> jax.Array:
  """``n_pool_queries`` learnable queries attention-pool the hidden states: ``(B, Q, d_a)``."""
  dt = cfg.dtype
  pp = params["pool"]
  B, _, d = hidden_BxNxD.shape
  q_BxQxD = jnp.broadcast_to(pp["queries"]["table"].astype(dt), (B, cfg.n_pool_queries, d))
  pooled_BxQxD = nn.attention_apply(pp["attn"], q_BxQxD, nn.layernorm_apply(pp["norm"], hidden_BxNxD),
                                    hidden_mask_BxN, n_heads=cfg.n_heads, dtype=dt, impl=cfg.attention)
  return _proj_apply(pp["proj"], q_BxQxD + pooled_BxQxD, dt)


def action_head_apply(params: dict, cfg: PolicyConfig, *, g: jax.Array, g_mask: jax.Array, state: jax.Array,
                      slot_mask: jax.Array, T_base_cam: jax.Array, J: jax.Array,
                      geo_valid: Optional[jax.Array] = None, hidden: Optional[jax.Array] = None,
                      hidden_mask: Optional[jax.Array] = None, hand_open: Optional[jax.Array] = None,
                      hand_closed: Optional[jax.Array] = None, train: bool = False, key=None) -> jax.Array:
  """Motion chunk + embodiment geometry (+ pooled context) → command chunk.

  Args:
    params: :func:`init_action_head` params.
    cfg: the config (prior, vlm_features, sizes).
    g: ``(B, H, 30)`` motion (ground truth in stage 2, predicted in stage 3);
      entries outside ``g_mask`` are ignored (replaced by zero).
    g_mask: ``(B, H, 30)`` bool valid motion entries.
    state: ``(B, 80)`` joint positions at t; slots outside ``slot_mask`` ignored.
    slot_mask: ``(B, 80)`` bool command slots of each sample's embodiment.
    T_base_cam: ``(B, 4, 4)``; J: ``(B, 2, 9, 80)`` (columns outside
      ``slot_mask`` ignored).
    geo_valid: ``(B,)`` bool, T and J exist (default all True).
    hidden, hidden_mask: ``(B, N, D)``, ``(B, N)`` backbone states to pool;
      None (stage 2) gives zero pooled tokens that are masked out.
    hand_open, hand_closed: ``(B, 80)`` γ → hand-joint maps for the analytic
      prior (used when ``cfg.prior_hands``; None: hands hold their state).
    train, key: dropout in the fusion encoder.

  Returns:
    ``cmd_pred (B, H, 80)`` float32, zero outside ``slot_mask``.
  """
  dt = cfg.dtype
  f32 = jnp.float32
  B, H, _ = g.shape
  da = cfg.action_width
  g_mask = jnp.asarray(g_mask, bool)
  slot_mask_Bx80 = jnp.asarray(slot_mask, bool)
  geo_valid_B = jnp.ones((B,), bool) if geo_valid is None else jnp.asarray(geo_valid, bool)
  # where, not multiply: masked entries may hold anything and must not reach the output.
  g_BxHx30 = jnp.where(g_mask, jnp.asarray(g, f32), 0.0)
  state_Bx80 = jnp.where(slot_mask_Bx80, jnp.asarray(state, f32), 0.0)
  J_Bx2x9x80 = jnp.where(slot_mask_Bx80[:, None, None, :] & geo_valid_B[:, None, None, None],
                         jnp.asarray(J, f32), 0.0)
  T_Bx4x4 = jnp.where(geo_valid_B[:, None, None], jnp.asarray(T_base_cam, f32), jnp.eye(4, dtype=f32))
  type_Tx1xd = params["type_emb"]["table"].astype(dt)[:, None, :]

  step_BxHxd = _proj_apply(params["motion"], jnp.concatenate([g_BxHx30, g_mask.astype(f32)], -1), dt)
  step_BxHxd = step_BxHxd + params["step_pos"]["table"].astype(dt)[:H]
  base_BxHx80 = jnp.broadcast_to(state_Bx80[:, None, :], (B, H, layout.COMMAND_DIM))
  if cfg.prior == "analytic":
    maps = (hand_open, hand_closed) if cfg.prior_hands and hand_open is not None else (None, None)
    base_BxHx80 = analytic_prior(g_BxHx30, g_mask, state_Bx80, slot_mask_Bx80, T_Bx4x4, J_Bx2x9x80, *maps)
    dprior_BxHx80 = jnp.where(slot_mask_Bx80[:, None, :], base_BxHx80 - state_Bx80[:, None, :], 0.0)
    step_BxHxd = step_BxHxd + _proj_apply(params["prior"], dprior_BxHx80 / STATE_SCALE, dt)
  tokens = [step_BxHxd + type_Tx1xd[0]]
  masks = [jnp.ones((B, H), bool)]

  cam_Bx12 = T_Bx4x4[:, :3, :4].reshape(B, 12) / T_SCALE
  tokens.append(_proj_apply(params["camera"], cam_Bx12, dt)[:, None] + type_Tx1xd[1])
  masks.append(geo_valid_B[:, None])

  st_Bx160 = jnp.concatenate([state_Bx80 / STATE_SCALE, slot_mask_Bx80.astype(f32)], -1)
  tokens.append(_proj_apply(params["state"], st_Bx160, dt)[:, None] + type_Tx1xd[2])
  masks.append(jnp.any(slot_mask_Bx80, -1, keepdims=True))

  Jcol_Bx80x18 = jnp.moveaxis(J_Bx2x9x80.reshape(B, 18, layout.COMMAND_DIM), 1, 2) / J_SCALE
  slot_in_Bx80x19 = jnp.concatenate([Jcol_Bx80x18, state_Bx80[..., None] / STATE_SCALE], -1)
  slot_Bx80xd = _proj_apply(params["slot"], slot_in_Bx80x19, dt) + params["slot_emb"]["table"].astype(dt)
  tokens.append(slot_Bx80xd + type_Tx1xd[3])
  masks.append(slot_mask_Bx80)

  if cfg.vlm_features:
    Q = cfg.n_pool_queries
    if hidden is None:
      tokens.append(jnp.zeros((B, Q, da), dt))
      masks.append(jnp.zeros((B, Q), bool))
    else:
      tokens.append(pool_features(params, cfg, hidden, hidden_mask) + type_Tx1xd[4])
      masks.append(jnp.broadcast_to(jnp.any(hidden_mask, -1, keepdims=True), (B, Q)))

  x_BxMxd = jnp.concatenate([t.astype(f32) for t in tokens], axis=1)  # float32 residual stream
  mask_BxM = jnp.concatenate(masks, axis=1)
  y_BxMxd = nn.encoder_apply(params["encoder"], x_BxMxd, mask_BxM, n_heads=cfg.action_heads, dtype=dt,
                             impl=cfg.attention, dropout=cfg.dropout, key=key if train else None,
                             scan=cfg.scan_layers)
  delta_BxHx80 = nn.dense_apply(params["out"], y_BxMxd[:, :H], dt).astype(f32)
  return jnp.where(slot_mask_Bx80[:, None, :], base_BxHx80 + delta_BxHx80, 0.0)
