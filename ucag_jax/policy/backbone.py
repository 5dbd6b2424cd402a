"""The observation encoder (paper §3.3 "shared camera-centric policy"), behind a small interface.

The paper's backbone is Qwen3-VL-4B; here it is a small ViT over K view slots
with a byte-level text encoder, which trains on a CPU. Anything that maps an
:class:`Observation` to a :class:`BackboneOutput` can replace it: wrap its
init/apply in a :class:`Backbone` and :func:`register` it under a name that
``PolicyConfig.backbone`` selects.

ViT sequence (N = K·P + L + [1] + H tokens, in this order)::

  K·P patch tokens  (P = (S/p)² per view; + patch position + view embedding;
                     keys masked by the view mask)
  L byte tokens     (byte embedding + position, ``text_layers`` own layers;
                     keys masked by the text mask)
  1 proprio token   (if ``use_proprio``: dense of [proprio·mask, mask] (160,);
                     masked when the sample has no proprio slot)
  H action queries  (learnable; their final states are ``query_feats``)

The auxiliary head (stage 1) localises p0/p1 of each arm in each view from the
final hidden states of that view's tokens: ``(B, K, 2 arms, 2 anchors, uv)``
in units of the image side, as ``Batch.anchor_px``.

Shapes: B batch, K views, S image side, P patches per view, L bytes,
H horizon, N tokens, D width.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax.policy import nn
from ucag_jax.policy.config import PolicyConfig


class Observation(NamedTuple):
  """What the backbone sees (a subset of :class:`ucag_jax.data.schema.Batch`).

  Attributes:
    rgb: ``(B, K, S, S, 3)`` uint8 (or float in [0, 1]) view slots.
    view_mask: ``(B, K)`` bool.
    text: ``(B, L)`` uint8 instruction bytes; text_mask ``(B, L)`` bool.
    proprio: ``(B, 80)`` float32; proprio_mask ``(B, 80)`` bool.
  """

  rgb: jax.Array
  view_mask: jax.Array
  text: jax.Array
  text_mask: jax.Array
  proprio: jax.Array
  proprio_mask: jax.Array


def observation(batch) -> Observation:
  """The :class:`Observation` fields of a ``Batch`` (or anything with those attributes)."""
  return Observation(*(getattr(batch, f) for f in Observation._fields))


class BackboneOutput(NamedTuple):
  """Attributes:
    hidden: ``(B, N, D)`` last-layer hidden states (after the final norm).
    hidden_mask: ``(B, N)`` bool, tokens that are real (valid keys).
    query_feats: ``(B, H, D)`` the action queries' final states.
    token_view: ``(N,)`` int32 view index of each token, -1 for non-image tokens.
  """

  hidden: jax.Array
  hidden_mask: jax.Array
  query_feats: jax.Array
  token_view: jax.Array


class Backbone(NamedTuple):
  """A backbone implementation.

  Attributes:
    init: ``(key, cfg) -> params`` (a pretrained model would load its weights here).
    apply: ``(params, cfg, obs: Observation, *, train, key) -> BackboneOutput``.
    width: ``cfg -> D`` the width of ``hidden`` (what the heads are built for).
  """

  init: Callable[[Any, PolicyConfig], dict]
  apply: Callable[..., BackboneOutput]
  width: Callable[[PolicyConfig], int]


# ---- ViT backbone ------------------------------------------------------------------
def vit_spec(cfg: PolicyConfig) -> dict:
  """Param spec of the ViT backbone (see module docstring for the sequence)."""
  d, P = cfg.width, cfg.patches_per_view
  p = {
      "patch": nn.patch_embed_spec(cfg.patch_size, d),
      "patch_pos": nn.position_spec(P, d, cfg.pos_emb),
      "view_emb": nn.embedding_spec(cfg.n_views, d),
      "byte_emb": nn.byte_embed_spec(d),
      "text_pos": nn.position_spec(cfg.text_len, d, cfg.pos_emb),
      "queries": nn.embedding_spec(cfg.horizon, d),
      "encoder": nn.encoder_spec(cfg.depth, d, cfg.mlp_ratio * d),
  }
  if cfg.text_layers:
    p["text_encoder"] = nn.encoder_spec(cfg.text_layers, d, cfg.mlp_ratio * d)
  if cfg.use_proprio:
    p["proprio"] = nn.dense_spec(2 * layout.COMMAND_DIM, d)
  return p


def init_vit(key, cfg: PolicyConfig) -> dict:
  """Params of the ViT backbone: :func:`vit_spec` materialised."""
  return nn.materialize(vit_spec(cfg), key)


def _images_float(rgb):
  rgb = jnp.asarray(rgb)
  if rgb.dtype == jnp.uint8:
    return rgb.astype(jnp.float32) * (2.0 / 255.0) - 1.0
  return rgb.astype(jnp.float32) * 2.0 - 1.0


def token_view(cfg: PolicyConfig) -> np.ndarray:
  """``(N,)`` int32: the view of each ViT token (-1 for text, proprio and queries)."""
  views = np.repeat(np.arange(cfg.n_views, dtype=np.int32), cfg.patches_per_view)
  rest = np.full(cfg.text_len + int(cfg.use_proprio) + cfg.horizon, -1, np.int32)
  return np.concatenate([views, rest])


def vit_apply(params: dict, cfg: PolicyConfig, obs: Observation, *, train: bool = False,
              key=None) -> BackboneOutput:
  """Encode views, instruction bytes and proprio into the hidden sequence.

  Args:
    params: :func:`init_vit` params.
    cfg: the config (``n_views``, ``image_size``, ``text_len`` must match obs).
    obs: an :class:`Observation` with leading batch B.
    train: enable dropout (needs ``key``).
    key: PRNG key for dropout.

  Returns:
    :class:`BackboneOutput` with ``hidden (B, N, D)``, ``hidden_mask (B, N)``,
    ``query_feats (B, H, D)``, ``token_view (N,)``.
  """
  dt = cfg.dtype
  B, K, S = obs.rgb.shape[:3]
  if (K, S) != (cfg.n_views, cfg.image_size) or obs.text.shape[1] != cfg.text_len:
    raise ValueError(f"observation has K={K} views of side {S} and {obs.text.shape[1]} text bytes; the "
                     f"config expects K={cfg.n_views}, S={cfg.image_size}, L={cfg.text_len}")
  d, P = cfg.width, cfg.patches_per_view
  k_text, k_main = (None, None) if (key is None or not train) else jax.random.split(key)

  img_BxKxSxSx3 = _images_float(obs.rgb)
  patch_BxKxPxD = nn.patch_embed_apply(params["patch"], img_BxKxSxSx3, cfg.patch_size, dt)
  patch_BxKxPxD = (patch_BxKxPxD + nn.position_apply(params["patch_pos"], P, d, dt, grid2d=True)
                   + params["view_emb"]["table"].astype(dt)[:, None, :])
  view_mask_BxK = jnp.asarray(obs.view_mask, bool)
  tokens = [patch_BxKxPxD.reshape(B, K * P, d)]
  masks = [jnp.repeat(view_mask_BxK, P, axis=1)]

  text_mask_BxL = jnp.asarray(obs.text_mask, bool)
  text_BxLxD = (nn.embedding_apply(params["byte_emb"], obs.text, dt)
                + nn.position_apply(params["text_pos"], cfg.text_len, d, dt))
  if cfg.text_layers:
    text_BxLxD = text_BxLxD.astype(jnp.float32)
    text_BxLxD = nn.encoder_apply(params["text_encoder"], text_BxLxD, text_mask_BxL, n_heads=cfg.n_heads,
                                  dtype=dt, impl=cfg.attention, dropout=cfg.dropout, key=k_text)
  tokens.append(text_BxLxD)
  masks.append(text_mask_BxL)

  if cfg.use_proprio:
    pm_Bx80 = jnp.asarray(obs.proprio_mask, bool)
    # where, not multiply: a masked slot may hold anything (even NaN) in the batch.
    x_Bx160 = jnp.concatenate([jnp.where(pm_Bx80, jnp.asarray(obs.proprio, jnp.float32), 0.0),
                               pm_Bx80.astype(jnp.float32)], axis=-1)
    tokens.append(nn.dense_apply(params["proprio"], x_Bx160, dt)[:, None, :])
    masks.append(jnp.any(pm_Bx80, axis=-1, keepdims=True))

  tokens.append(jnp.broadcast_to(params["queries"]["table"].astype(dt), (B, cfg.horizon, d)))
  masks.append(jnp.ones((B, cfg.horizon), bool))

  # The residual stream stays float32; matmuls run in the compute dtype.
  x_BxNxD = jnp.concatenate([t.astype(jnp.float32) for t in tokens], axis=1)
  mask_BxN = jnp.concatenate(masks, axis=1)
  hidden_BxNxD = nn.encoder_apply(params["encoder"], x_BxNxD, mask_BxN, n_heads=cfg.n_heads, dtype=dt,
                                  impl=cfg.attention, dropout=cfg.dropout, key=k_main)
  return BackboneOutput(hidden=hidden_BxNxD, hidden_mask=mask_BxN,
                        query_feats=hidden_BxNxD[:, -cfg.horizon:], token_view=jnp.asarray(token_view(cfg)))


VIT = Backbone(init=init_vit, apply=vit_apply, width=lambda cfg: cfg.width)

#: Backbone implementations by ``PolicyConfig.backbone`` name.
BACKBONES: dict[str, Backbone] = {"vit": VIT}


def register(name: str, backbone: Backbone) -> None:
  """Make ``backbone`` selectable as ``PolicyConfig(backbone=name)``."""
  if not isinstance(backbone, Backbone):
    raise TypeError(f"expected a Backbone(init, apply, width), got {type(backbone).__name__}")
  BACKBONES[name] = backbone


def get_backbone(cfg: PolicyConfig) -> Backbone:
  """The backbone that ``cfg.backbone`` names."""
  try:
    return BACKBONES[cfg.backbone]
  except KeyError:
    raise ValueError(f"unknown backbone {cfg.backbone!r}; registered: {sorted(BACKBONES)}") from None


# ---- auxiliary pixel head (stage 1) -------------------------------------------------------
N_AUX = 4  # 2 arms × 2 anchors (p0, p1)


def aux_head_spec(cfg: PolicyConfig, d: int) -> dict:
  """4 learned queries (arm × anchor), one cross-attention over a view's tokens, an MLP to uv."""
  return {"queries": nn.embedding_spec(N_AUX, d), "norm": nn.layernorm_spec(d), "attn": nn.attention_spec(d),
          "out_norm": nn.layernorm_spec(d), "mlp": nn.mlp_spec(d, d, 2)}


def init_aux_head(key, cfg: PolicyConfig, d: int) -> dict:
  """:func:`aux_head_spec` materialised."""
  return nn.materialize(aux_head_spec(cfg, d), key)


def aux_head_apply(params: dict, cfg: PolicyConfig, out: BackboneOutput) -> jax.Array:
  """p0/p1 pixel positions per view and arm from the backbone's hidden states.

  Args:
    params: :func:`init_aux_head` params.
    cfg: the config (``n_views``, ``aux_heads``, compute dtype).
    out: the backbone output (uses ``hidden``, ``hidden_mask``, ``token_view``).

  Returns:
    ``(B, K, 2, 2, 2)`` float32 ``[view, arm, anchor (p0, p1), (u, v)]`` in
    units of the image side (0.5 = image centre at init).
  """
  dt = cfg.dtype
  hidden_BxNxD = nn.layernorm_apply(params["norm"], out.hidden)
  B, _, d = hidden_BxNxD.shape
  K = cfg.n_views
  view_mask_BxKxN = (out.hidden_mask[:, None, :]
                     & (out.token_view[None, None, :] == jnp.arange(K, dtype=jnp.int32)[None, :, None]))
  q_BxAxD = jnp.broadcast_to(params["queries"]["table"].astype(dt), (B, N_AUX, d))

  def one_view(mask_BxN):
    return nn.attention_apply(params["attn"], q_BxAxD, hidden_BxNxD, mask_BxN, n_heads=cfg.aux_heads, dtype=dt,
                              impl=cfg.attention)

  att_BxKxAxD = jax.vmap(one_view, in_axes=1, out_axes=1)(view_mask_BxKxN)
  uv_BxKxAx2 = nn.mlp_apply(params["mlp"], nn.layernorm_apply(params["out_norm"], q_BxAxD[:, None] + att_BxKxAxD),
                            dt).astype(jnp.float32) + 0.5
  return uv_BxKxAx2.reshape(B, K, 2, 2, 2)
