"""The observation encoders (paper §3.3 "shared camera-centric policy"), behind a small interface.

The paper's backbone is Qwen3-VL-4B, pre-trained. Here backbones train from
scratch on a few thousand layouts, so the default is a small conv net with a
locality bias; a ViT stays as an option. Anything that maps an
:class:`Observation` to a :class:`BackboneOutput` can replace them: wrap its
init/apply in a :class:`Backbone` and :func:`register` it under a name that
``PolicyConfig.backbone`` selects.

``"conv"`` (default; robomimic / BC-Z style). Per view slot: a stride-2 stem,
then per stage of ``conv_channels`` a stride-2 downsampling conv (after the
first) and a residual block (conv3×3 → GroupNorm → FiLM → ReLU → conv3×3 →
GroupNorm → FiLM, + skip, ReLU). FiLM (γ, β per channel) comes from the
instruction embedding at every block, so the maps can light up the named
object. A 1×1 conv makes ``n_keypoints`` maps whose spatial softmax gives
expected (x, y) keypoints; with the global-average-pooled features they form
the view's feature vector. The instruction is encoded from its UTF-8 bytes:
byte embedding plus a byte-position embedding (word order matters: which
cube goes on which) → two width-3 1-D convs (character n-grams) → masked
max-pool, so paraphrases and unseen words still give an embedding. Tokens
(``hidden``): per view ``n_keypoints`` keypoint tokens (dense of (x, y) + a
keypoint and a view embedding) and one view token; one instruction token.
``query_feats``: an MLP of [view vectors, instruction (, proprio)] plus the H
query embeddings.

``"vit"``. Sequence (N = K·P + L + [1] + H tokens, in this order)::

  K·P patch tokens  (P = (S/p)² per view; + patch position + view embedding;
                     keys masked by the view mask)
  L byte tokens     (byte embedding + position, ``text_layers`` own layers;
                     keys masked by the text mask)
  1 proprio token   (if ``use_proprio``: dense of [proprio·mask, mask] (160,);
                     masked when the sample has no proprio slot)
  H action queries  (learnable; their final states are ``query_feats``)

Proprioception is off by default (``use_proprio=False``): with it, the motion
head learned to extrapolate the arm's own state (every demonstration starts
at one home pose) and never looked at the objects. ``proprio_dropout`` zeroes
it for a share of training samples when it is on.

Heads that read the backbone (stage 0/1 auxiliaries):

* the pixel head localises p0/p1 of each arm in each view:
  ``(B, K, 2 arms, 2 anchors, uv)`` in units of the image side, as ``Batch.anchor_px``;
* the grounding head localises the instruction's named object in each view
  from that view's feature vector: ``(B, K, 5)`` = (u, v) / S and the
  camera-frame xyz (m), as ``Batch.target_px`` / ``Batch.target_cam``.

Shapes: B batch, K views, S image side, P patches per view, L bytes,
H horizon, N tokens, D width, C channels.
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
    view_feats: ``(B, K, D)`` one feature vector per view slot (zero where the
      view is masked): what the grounding head reads.
  """

  hidden: jax.Array
  hidden_mask: jax.Array
  query_feats: jax.Array
  token_view: jax.Array
  view_feats: jax.Array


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


def _proprio_in(cfg: PolicyConfig, obs: "Observation", train: bool, key) -> jax.Array:
  """``(B, 160)`` [proprio·mask, mask]; slots outside ``cfg.proprio_blocks`` (when given) masked;
  with ``proprio_dropout`` in training, whole samples zeroed."""
  pm_Bx80 = jnp.asarray(obs.proprio_mask, bool)
  if cfg.proprio_blocks:
    pm_Bx80 = pm_Bx80 & jnp.asarray(layout.command_block_mask(cfg.proprio_blocks))
  if train and key is not None and cfg.proprio_dropout > 0:
    keep_B = jax.random.uniform(key, pm_Bx80.shape[:1]) >= cfg.proprio_dropout
    pm_Bx80 = pm_Bx80 & keep_B[:, None]
  # where, not multiply: a masked slot may hold anything (even NaN) in the batch.
  return jnp.concatenate([jnp.where(pm_Bx80, jnp.asarray(obs.proprio, jnp.float32), 0.0),
                          pm_Bx80.astype(jnp.float32)], axis=-1)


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
  k_text, k_main, k_prop = (None, None, None) if (key is None or not train) else jax.random.split(key, 3)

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
                                  dtype=dt, impl=cfg.attention, dropout=cfg.dropout, key=k_text,
                                  scan=cfg.scan_layers)
  tokens.append(text_BxLxD)
  masks.append(text_mask_BxL)

  if cfg.use_proprio:
    x_Bx160 = _proprio_in(cfg, obs, train, k_prop)
    tokens.append(nn.dense_apply(params["proprio"], x_Bx160, dt)[:, None, :])
    masks.append(jnp.any(x_Bx160[:, layout.COMMAND_DIM:] > 0, axis=-1, keepdims=True))

  tokens.append(jnp.broadcast_to(params["queries"]["table"].astype(dt), (B, cfg.horizon, d)))
  masks.append(jnp.ones((B, cfg.horizon), bool))

  # The residual stream stays float32; matmuls run in the compute dtype.
  x_BxNxD = jnp.concatenate([t.astype(jnp.float32) for t in tokens], axis=1)
  mask_BxN = jnp.concatenate(masks, axis=1)
  hidden_BxNxD = nn.encoder_apply(params["encoder"], x_BxNxD, mask_BxN, n_heads=cfg.n_heads, dtype=dt,
                                  impl=cfg.attention, dropout=cfg.dropout, key=k_main,
                                  scan=cfg.scan_layers)
  # Per-view vector: the masked mean of the view's patch states.
  patch_BxKxPxD = hidden_BxNxD[:, :K * P].reshape(B, K, P, d)
  view_BxKxD = jnp.where(view_mask_BxK[..., None], patch_BxKxPxD.mean(2), 0.0)
  return BackboneOutput(hidden=hidden_BxNxD, hidden_mask=mask_BxN,
                        query_feats=hidden_BxNxD[:, -cfg.horizon:], token_view=jnp.asarray(token_view(cfg)),
                        view_feats=view_BxKxD)


VIT = Backbone(init=init_vit, apply=vit_apply, width=lambda cfg: cfg.width)


# ---- conv backbone ----------------------------------------------------------------
def _film_spec(d: int, c: int) -> dict:
  # Near the identity at init (γ ≈ 1, β ≈ 0), small but nonzero so the instruction gets a gradient.
  return {"w": nn.Init((d, 2 * c), std=0.1 / np.sqrt(d)), "b": nn.Init((2 * c,))}


def _film_apply(p: dict, x_BxHxWxC: jax.Array, e_BxD: jax.Array) -> jax.Array:
  gb = (e_BxD.astype(jnp.float32) @ p["w"] + p["b"])[:, None, None, :]
  g, b = jnp.split(gb, 2, axis=-1)
  return x_BxHxWxC * (1.0 + g).astype(x_BxHxWxC.dtype) + b.astype(x_BxHxWxC.dtype)


def _res_block_spec(c: int, d: int) -> dict:
  return {"conv1": nn.conv_spec(c, c), "gn1": nn.groupnorm_spec(c), "film1": _film_spec(d, c),
          "conv2": nn.conv_spec(c, c, scale=0.5), "gn2": nn.groupnorm_spec(c), "film2": _film_spec(d, c)}


def _res_block_apply(p: dict, x, e_BxD, groups: int, dt):
  h = nn.conv_apply(p["conv1"], x, dtype=dt)
  h = jax.nn.relu(_film_apply(p["film1"], nn.groupnorm_apply(p["gn1"], h, groups), e_BxD))
  h = nn.conv_apply(p["conv2"], h, dtype=dt)
  h = _film_apply(p["film2"], nn.groupnorm_apply(p["gn2"], h, groups), e_BxD)
  return jax.nn.relu(x + h)


TEXT_CONV_WIDTH = 3


def conv_spec(cfg: PolicyConfig) -> dict:
  """Param spec of the conv backbone (module docstring)."""
  d, ch, nk, K = cfg.width, tuple(cfg.conv_channels), cfg.n_keypoints, cfg.n_views
  dt_ = cfg.text_width
  p = {
      "text": {"byte_emb": nn.embedding_spec(256, dt_, std=1.0), "pos": {"table": nn.Init((cfg.text_len, dt_))},
               # the byte position (word order); zero at init: a checkpoint without it is the same model
               "conv1": nn.dense_spec(TEXT_CONV_WIDTH * dt_, dt_), "conv2": nn.dense_spec(TEXT_CONV_WIDTH * dt_, dt_),
               "out": nn.dense_spec(dt_, d), "norm": nn.layernorm_spec(d)},
      "stem": nn.conv_spec(3, ch[0]), "stem_gn": nn.groupnorm_spec(ch[0]),
      "down": [nn.conv_spec(ch[i - 1], ch[i]) for i in range(1, len(ch))],
      "down_gn": [nn.groupnorm_spec(ch[i]) for i in range(1, len(ch))],
      "blocks": [_res_block_spec(c, d) for c in ch],
      "kp": nn.conv_spec(ch[-1], nk, k=1),
      "kp_log_temp": nn.Init((nk,), value=float(np.log(4.0))),  # sharper maps from the start
      "view": {"dense": nn.dense_spec(2 * nk + ch[-1], d), "norm": nn.layernorm_spec(d)},
      "kp_tok": nn.dense_spec(2, d), "kp_emb": nn.embedding_spec(nk, d), "view_emb": nn.embedding_spec(K, d),
      "tok_norm": nn.layernorm_spec(d),
      "fuse": nn.mlp_spec(K * d + d + (2 * layout.COMMAND_DIM if cfg.use_proprio else 0), 2 * d, d),
      "fuse_norm": nn.layernorm_spec(d),
      "queries": nn.embedding_spec(cfg.horizon, d),
  }
  return p


def init_conv(key, cfg: PolicyConfig) -> dict:
  """Params of the conv backbone: :func:`conv_spec` materialised."""
  return nn.materialize(conv_spec(cfg), key)


def text_embedding(params: dict, cfg: PolicyConfig, text_BxL: jax.Array, text_mask_BxL: jax.Array) -> jax.Array:
  """``(B, D)`` instruction embedding of the conv backbone (bytes + positions → n-gram convs → masked
  max-pool). The byte positions keep word order ("stack the red cube on the green cube" is not the
  same as the other way round); params without ``pos`` (checkpoints from before it) run without."""
  dt = cfg.dtype
  m_BxL = jnp.asarray(text_mask_BxL, bool)
  x = nn.embedding_apply(params["byte_emb"], text_BxL, jnp.float32)
  if "pos" in params:
    x = x + params["pos"]["table"][None, :x.shape[1]]
  x = jnp.where(m_BxL[..., None], x, 0.0)
  x = jax.nn.gelu(nn.conv1d_same(x, params["conv1"], TEXT_CONV_WIDTH, dt).astype(jnp.float32))
  x = jax.nn.gelu(nn.conv1d_same(x, params["conv2"], TEXT_CONV_WIDTH, dt).astype(jnp.float32))
  # Masked max over bytes; an empty instruction gives zeros (no -inf leaks).
  pooled = jnp.max(jnp.where(m_BxL[..., None], x, -1e9), axis=1)
  pooled = jnp.where(jnp.any(m_BxL, -1, keepdims=True), pooled, 0.0)
  return nn.layernorm_apply(params["norm"], nn.dense_apply(params["out"], pooled, dt).astype(jnp.float32))


def conv_token_view(cfg: PolicyConfig) -> np.ndarray:
  """``(N,)`` int32: the view of each conv-backbone token (keypoints, then view tokens; -1 for text)."""
  kp = np.repeat(np.arange(cfg.n_views, dtype=np.int32), cfg.n_keypoints)
  return np.concatenate([kp, np.arange(cfg.n_views, dtype=np.int32), np.full(1, -1, np.int32)])


def conv_apply(params: dict, cfg: PolicyConfig, obs: Observation, *, train: bool = False,
               key=None) -> BackboneOutput:
  """Encode views (FiLM-conditioned on the instruction) into keypoint tokens and query features.

  Args:
    params: :func:`init_conv` params.
    cfg: the config (``n_views``, ``image_size``, ``text_len`` must match obs).
    obs: an :class:`Observation` with leading batch B.
    train: training mode (proprio dropout, with ``key``).
    key: PRNG key.

  Returns:
    :class:`BackboneOutput`: ``hidden (B, N, D)`` with N = K·n_keypoints + K + 1,
    ``hidden_mask (B, N)``, ``query_feats (B, H, D)``, ``token_view (N,)``,
    ``view_feats (B, K, D)``.
  """
  dt = cfg.dtype
  B, K, S = obs.rgb.shape[:3]
  if (K, S) != (cfg.n_views, cfg.image_size) or obs.text.shape[1] != cfg.text_len:
    raise ValueError(f"observation has K={K} views of side {S} and {obs.text.shape[1]} text bytes; the "
                     f"config expects K={cfg.n_views}, S={cfg.image_size}, L={cfg.text_len}")
  d, nk, G = cfg.width, cfg.n_keypoints, cfg.gn_groups
  e_BxD = text_embedding(params["text"], cfg, obs.text, obs.text_mask)
  e_VxD = jnp.repeat(e_BxD, K, axis=0)  # one row per (sample, view)

  x = _images_float(obs.rgb).reshape(B * K, S, S, 3)
  x = jax.nn.relu(nn.groupnorm_apply(params["stem_gn"], nn.conv_apply(params["stem"], x, stride=2, dtype=dt), G))
  for i, blk in enumerate(params["blocks"]):
    if i > 0:
      x = nn.conv_apply(params["down"][i - 1], x, stride=2, dtype=dt)
      x = jax.nn.relu(nn.groupnorm_apply(params["down_gn"][i - 1], x, G))
    x = _res_block_apply(blk, x, e_VxD, G, dt)
  kp_maps = nn.conv_apply(params["kp"], x, dtype=dt)
  xy_VxNKx2, _ = nn.spatial_softmax(kp_maps, params["kp_log_temp"])
  pooled_VxC = x.astype(jnp.float32).mean((1, 2))

  view_mask_BxK = jnp.asarray(obs.view_mask, bool)
  v_in = jnp.concatenate([xy_VxNKx2.reshape(B * K, 2 * nk), pooled_VxC], -1)
  view_BxKxD = nn.layernorm_apply(params["view"]["norm"],
                                  nn.dense_apply(params["view"]["dense"], v_in, dt).astype(jnp.float32))
  view_BxKxD = jnp.where(view_mask_BxK[..., None], view_BxKxD.reshape(B, K, d), 0.0)

  kp_tok = (nn.dense_apply(params["kp_tok"], xy_VxNKx2, dt).astype(jnp.float32).reshape(B, K, nk, d)
            + params["kp_emb"]["table"][None, None] + params["view_emb"]["table"][None, :, None])
  view_tok = view_BxKxD + params["view_emb"]["table"][None]
  tokens = jnp.concatenate([kp_tok.reshape(B, K * nk, d), view_tok, e_BxD[:, None]], axis=1)
  hidden = nn.layernorm_apply(params["tok_norm"], tokens)
  hidden_mask = jnp.concatenate([jnp.repeat(view_mask_BxK, nk, axis=1), view_mask_BxK,
                                 jnp.any(jnp.asarray(obs.text_mask, bool), -1, keepdims=True)], axis=1)

  fuse_in = [view_BxKxD.reshape(B, K * d), e_BxD]
  if cfg.use_proprio:
    fuse_in.append(_proprio_in(cfg, obs, train, key))
  z_BxD = nn.layernorm_apply(params["fuse_norm"],
                             nn.mlp_apply(params["fuse"], jnp.concatenate(fuse_in, -1), dt).astype(jnp.float32))
  query_BxHxD = z_BxD[:, None, :] + params["queries"]["table"][None]
  return BackboneOutput(hidden=hidden, hidden_mask=hidden_mask, query_feats=query_BxHxD,
                        token_view=jnp.asarray(conv_token_view(cfg)), view_feats=view_BxKxD)


CONV = Backbone(init=init_conv, apply=conv_apply, width=lambda cfg: cfg.width)

#: Backbone implementations by ``PolicyConfig.backbone`` name.
BACKBONES: dict[str, Backbone] = {"conv": CONV, "vit": VIT}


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


# ---- grounding head (stage 0, auxiliary in 1 and 3) -------------------------------------------
N_GROUND = 5  # (u, v) / S and camera-frame xyz (m) of the named object


def ground_head_spec(cfg: PolicyConfig, d: int) -> dict:
  """An MLP per view: view vector ``(D,)`` → (u, v, x, y, z)."""
  return {"norm": nn.layernorm_spec(d), "mlp": nn.mlp_spec(d, 2 * d, N_GROUND)}


def ground_head_apply(params: dict, cfg: PolicyConfig, out: BackboneOutput) -> jax.Array:
  """Named-object position per view: ``(B, K, 5)`` float32 = (u, v) in units of the image side
  (0.5 = centre at init) and xyz in that view's camera frame (m; z ≈ 0.8 m at init)."""
  y = nn.mlp_apply(params["mlp"], nn.layernorm_apply(params["norm"], out.view_feats), cfg.dtype).astype(jnp.float32)
  return y + jnp.array([0.5, 0.5, 0.0, 0.0, 0.8], jnp.float32)
