"""The UCAG-P policy: backbone → motion head → translator, per training stage (paper §3.3–3.4).

Params are ``{"backbone", "motion_head", "aux_head", "ground_head",
"action_head"}``, plus ``"goal_head"`` with ``cfg.goal_head``; the trainer's
backbone group is all but the last, the action group the last.

Stages (``policy_apply(..., stage=s)``):

0. grounding pre-training: backbone + grounding head on reset-only renders
   (:mod:`ucag_jax.data.grounding`): ``ground_pred``.
1. backbone + motion head + aux pixel head + grounding head (+ goal head):
   ``g_pred``, ``anchor_px_pred``, ``ground_pred`` (, ``goal_pred``).
2. translator alone on the batch's ground-truth ``g`` (masked by ``g_mask``),
   ``state``, ``T_base_cam``, ``J``; no images and no pooled features (the
   pooled tokens are zeros and masked): ``cmd_pred``.
3. everything: the translator consumes the motion head's prediction (masked
   by ``g_mask``, as in stage 2) and pooled backbone features. The gradient
   of L_cmd flows into the motion head and backbone (the paper optimises
   both jointly); ``cfg.stage3_stop_grad=True`` stops it at ``g_pred``.

:func:`predict` is the closed-loop path: observation + embodiment geometry →
``(g_pred, cmd_pred)``.

Shapes: B batch, K views, S image side, L bytes, H horizon.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax.policy import backbone as backbone_lib
from ucag_jax.policy import heads
from ucag_jax.policy import nn
from ucag_jax.policy.config import PolicyConfig

#: Top-level parameter groups.
GROUPS = ("backbone", "motion_head", "aux_head", "ground_head", "goal_head", "action_head")
#: What the trainer's two learning rates apply to.
BACKBONE_GROUP = ("backbone", "motion_head", "aux_head", "ground_head", "goal_head")
ACTION_GROUP = ("action_head",)
STAGES = (0, 1, 2, 3)


def init_policy(key, cfg: PolicyConfig) -> dict:
  """All parameters (float32): ``{"backbone", "motion_head", "aux_head", "ground_head", "action_head"}``
  and, with ``cfg.goal_head``, ``"goal_head"``.

  The three heads come from one random draw (``nn.materialize``), the
  backbone from its own ``init``; eager and jitted init give the same values.
  """
  bb = backbone_lib.get_backbone(cfg)
  d = bb.width(cfg)
  kb, kh = jax.random.split(key)
  head_spec = {"motion_head": heads.motion_head_spec(cfg, d), "aux_head": backbone_lib.aux_head_spec(cfg, d),
               "ground_head": backbone_lib.ground_head_spec(cfg, d), "action_head": heads.action_head_spec(cfg, d)}
  if cfg.goal_head:
    head_spec["goal_head"] = backbone_lib.ground_head_spec(cfg, d)
  return {"backbone": bb.init(kb, cfg), **nn.materialize(head_spec, kh)}


def _check_stage(stage):
  if stage not in STAGES:
    raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")


def policy_apply(params: dict, batch, cfg: PolicyConfig, *, stage: int, train: bool = False,
                 key=None) -> dict:
  """Run the parts of the policy that ``stage`` trains.

  Args:
    params: :func:`init_policy` params.
    batch: a :class:`ucag_jax.data.schema.Batch` (numpy or jax leaves); stage 0
      needs only the :class:`~ucag_jax.policy.backbone.Observation` fields.
    cfg: the config.
    stage: 1, 2 or 3 (module docstring).
    train: dropout on (with ``key``).
    key: PRNG key for dropout.

  Returns:
    ``{"g_pred": (B, H, 30) | None, "cmd_pred": (B, H, 80) | None,
    "anchor_px_pred": (B, K, 2, 2, 2) | None, "ground_pred": (B, K, 5) | None,
    "goal_pred": (B, K, 5) | None}``, float32; None where the stage does not run that part
    (``goal_pred``: also where ``params`` has no ``"goal_head"``).
  """
  _check_stage(stage)
  k_bb, k_act = (None, None) if key is None else jax.random.split(key)
  out = {"g_pred": None, "cmd_pred": None, "anchor_px_pred": None, "ground_pred": None, "goal_pred": None}
  if stage == 0:
    bb = backbone_lib.get_backbone(cfg)
    feats = bb.apply(params["backbone"], cfg, backbone_lib.observation(batch), train=train, key=k_bb)
    out["ground_pred"] = backbone_lib.ground_head_apply(params["ground_head"], cfg, feats)
    return out
  geo = dict(state=batch.state, slot_mask=batch.slot_mask, T_base_cam=batch.T_base_cam, J=batch.J,
             geo_valid=batch.geo_valid, hand_open=getattr(batch, "hand_open", None),
             hand_closed=getattr(batch, "hand_closed", None))
  if stage == 2:
    out["cmd_pred"] = heads.action_head_apply(params["action_head"], cfg, g=batch.g, g_mask=batch.g_mask,
                                              train=train, key=k_act, **geo)
    return out
  bb = backbone_lib.get_backbone(cfg)
  feats = bb.apply(params["backbone"], cfg, backbone_lib.observation(batch), train=train, key=k_bb)
  out["g_pred"] = heads.motion_head_apply(params["motion_head"], cfg, feats.query_feats)
  out["anchor_px_pred"] = backbone_lib.aux_head_apply(params["aux_head"], cfg, feats)
  out["ground_pred"] = backbone_lib.ground_head_apply(params["ground_head"], cfg, feats)
  if "goal_head" in params:
    out["goal_pred"] = backbone_lib.ground_head_apply(params["goal_head"], cfg, feats)
  if stage == 3:
    g_in = jax.lax.stop_gradient(out["g_pred"]) if cfg.stage3_stop_grad else out["g_pred"]
    out["cmd_pred"] = heads.action_head_apply(params["action_head"], cfg, g=g_in, g_mask=batch.g_mask,
                                              hidden=feats.hidden, hidden_mask=feats.hidden_mask,
                                              train=train, key=k_act, **geo)
  return out


def default_motion_mask(slot_mask_Bx80: jax.Array, horizon: int) -> jax.Array:
  """``(B, H, 30)``: the non-pad fields of each arm that has command slots; camera block off.

  Right for fixed cameras; pass ``layout.motion_mask(name, camera_moves=True)``
  to :func:`predict` for a moving one.
  """
  sm = jnp.asarray(slot_mask_Bx80, bool)
  left = jnp.any(sm[:, layout.CMD_BLOCKS["left_arm"]] | sm[:, layout.CMD_BLOCKS["left_hand"]], -1)
  right = jnp.any(sm[:, layout.CMD_BLOCKS["right_arm"]] | sm[:, layout.CMD_BLOCKS["right_hand"]], -1)
  arm_fields = np.ones(layout.BLOCK, bool)
  arm_fields[layout.ARM_FIELDS["pad"]] = False
  zeros = np.zeros(layout.BLOCK, bool)
  m_Bx30 = jnp.concatenate([left[:, None] & arm_fields, right[:, None] & arm_fields,
                            jnp.broadcast_to(zeros, (sm.shape[0], layout.BLOCK))], -1)
  return jnp.broadcast_to(m_Bx30[:, None, :], (sm.shape[0], horizon, layout.MOTION_DIM))


def predict(params: dict, cfg: PolicyConfig, *, rgb, view_mask, text, text_mask, proprio, proprio_mask,
            T_base_cam, J, slot_mask, state=None, motion_mask=None, hand_open=None,
            hand_closed=None) -> tuple[jax.Array, jax.Array]:
  """Closed-loop inference: observation + embodiment geometry → motion and commands.

  Args:
    params: :func:`init_policy` params; cfg: the config.
    rgb: ``(B, K, S, S, 3)`` uint8 (or float in [0, 1]); view_mask ``(B, K)`` bool.
    text: ``(B, L)`` uint8 bytes (``schema.text_bytes``); text_mask ``(B, L)``.
    proprio: ``(B, 80)`` joint positions; proprio_mask ``(B, 80)`` bool.
    T_base_cam: ``(B, 4, 4)`` pose of view 0's camera in the base frame.
    J: ``(B, 2, 9, 80)`` anchor Jacobian at the current state.
    slot_mask: ``(B, 80)`` bool command slots of the embodiment.
    state: ``(B, 80)`` translator reference state (default: ``proprio``).
    motion_mask: ``(30,)``, ``(H, 30)`` or ``(B, H, 30)`` bool motion channels
      the translator may read (default :func:`default_motion_mask`).
    hand_open, hand_closed: ``(80,)`` or ``(B, 80)`` the embodiment's γ → hand
      joint map (``RobotGeometry.hand_open`` / ``hand_closed``) for the
      analytic prior; None: the prior holds the hands at their state.

  Returns:
    ``g_pred (B, H, 30)`` and ``cmd_pred (B, H, 80)`` float32 (zero outside
    ``slot_mask``).
  """
  obs = backbone_lib.Observation(rgb=rgb, view_mask=view_mask, text=text, text_mask=text_mask,
                                 proprio=proprio, proprio_mask=proprio_mask)
  B = obs.rgb.shape[0]
  H = cfg.horizon
  if motion_mask is None:
    motion_mask = default_motion_mask(slot_mask, H)
  motion_mask = jnp.broadcast_to(jnp.asarray(motion_mask, bool), (B, H, layout.MOTION_DIM))
  bb = backbone_lib.get_backbone(cfg)
  feats = bb.apply(params["backbone"], cfg, obs)
  g_pred = heads.motion_head_apply(params["motion_head"], cfg, feats.query_feats)
  maps = {}
  if hand_open is not None and hand_closed is not None:
    maps = {k: jnp.broadcast_to(jnp.asarray(v, jnp.float32), (B, layout.COMMAND_DIM))
            for k, v in (("hand_open", hand_open), ("hand_closed", hand_closed))}
  cmd_pred = heads.action_head_apply(params["action_head"], cfg, g=g_pred, g_mask=motion_mask,
                                     state=proprio if state is None else state, slot_mask=slot_mask,
                                     T_base_cam=T_base_cam, J=J, hidden=feats.hidden,
                                     hidden_mask=feats.hidden_mask, **maps)
  return g_pred, cmd_pred


# ---- sizes -----------------------------------------------------------------------------------
def count_params(params: dict) -> dict[str, int]:
  """Number of scalars per top-level group and ``"total"``."""
  out = {k: int(sum(np.prod(x.shape) for x in jax.tree.leaves(v))) for k, v in params.items()}
  out["total"] = sum(out.values())
  return out


def _layer_flops(n: int, d: int, d_mlp: int) -> int:
  """One pre-norm encoder layer over n tokens (matmuls only, 2 FLOPs per MAC)."""
  return 2 * n * 4 * d * d + 2 * 2 * n * n * d + 2 * 2 * n * d * d_mlp


def _attn_flops(lq: int, lk: int, d: int, d_kv: int) -> int:
  """Cross-attention of lq queries over lk keys (projections + scores + mix)."""
  return 2 * lq * d * d * 2 + 2 * lk * d_kv * d * 2 + 2 * 2 * lq * lk * d


def flops_per_sample(cfg: PolicyConfig) -> dict[str, int]:
  """Analytic matmul FLOPs per sample of the forward pass (2 per multiply-add).

  Norms, softmax, GELU and adds are left out (a few % at these widths); the
  analytic prior's 30 Cholesky solves are counted roughly. A training step
  costs about 3× its forward (``"train_stage{s}"``).

  Returns:
    ``{"backbone", "motion_head", "aux_head", "ground_head", "action_head_stage2",
    "action_head_stage3", "forward_stage{0,1,2,3}", "train_stage{0,1,2,3}"}``.
  """
  d, H, K, P, L = cfg.width, cfg.horizon, cfg.n_views, cfg.patches_per_view, cfg.text_len
  U, G = layout.COMMAND_DIM, layout.MOTION_DIM
  dm = cfg.mlp_ratio * d
  if cfg.backbone == "conv":
    N = K * cfg.n_keypoints + K + 1
    ch, S = tuple(cfg.conv_channels), cfg.image_size
    side = S // 2
    bb = 2 * side * side * 9 * 3 * ch[0]  # stem
    for i, c in enumerate(ch):
      if i > 0:
        side //= 2
        bb += 2 * side * side * 9 * ch[i - 1] * c
      bb += 2 * 2 * side * side * 9 * c * c  # residual block: two 3x3 convs
    bb += 2 * side * side * ch[-1] * cfg.n_keypoints
    bb = K * bb + 2 * (2 * cfg.n_keypoints + ch[-1]) * d * K
    bb += 2 * 2 * L * 3 * cfg.text_width * cfg.text_width
    d_fuse = K * d + d + 2 * U * int(cfg.use_proprio)
    bb += 2 * d_fuse * 2 * d + 2 * 2 * d * d
  else:
    N = cfg.seq_len
    bb = 2 * K * P * (cfg.patch_size ** 2 * 3) * d
    bb += cfg.text_layers * _layer_flops(L, d, dm)
    bb += 2 * 2 * U * d * int(cfg.use_proprio)
    bb += cfg.depth * _layer_flops(N, d, dm)
  dh = cfg.motion_mult * d
  motion = H * (2 * d * dh + 2 * (2 * 2 * dh * dh) + 2 * dh * G)
  # Aux head: keys/values once over all N tokens, 4 queries per view.
  aux = 2 * 2 * N * d * d + K * (2 * 2 * 4 * d * d + 2 * 2 * 4 * N * d + 4 * (2 * d * d + 2 * d * 2))
  da = cfg.action_width
  Q = cfg.n_pool_queries if cfg.vlm_features else 0
  M = H + 2 + U + Q
  act = 2 * H * 2 * G * da + 2 * 12 * da + 2 * 2 * U * da + 2 * U * 19 * da
  act += cfg.action_layers * _layer_flops(M, da, 4 * da) + 2 * H * da * U
  if cfg.prior == "analytic":
    act += 2 * H * U * da  # prior projection
    act += H * (2 * 14 * 14 * U + 14 ** 3 // 3 * 2 + 2 * 2 * 14 * 14 + 2 * 14 * U)  # A Aᵀ, Cholesky, solves, Aᵀy
  pool = (_attn_flops(cfg.n_pool_queries, N, d, d) + 2 * cfg.n_pool_queries * d * da) if cfg.vlm_features else 0
  ground = K * (2 * d * 2 * d + 2 * 2 * d * 5)
  out = {"backbone": bb, "motion_head": motion, "aux_head": aux, "ground_head": ground, "action_head_stage2": act,
         "action_head_stage3": act + pool}
  out["forward_stage0"] = bb + ground
  out["forward_stage1"] = bb + motion + aux + ground
  out["forward_stage2"] = act
  out["forward_stage3"] = bb + motion + aux + ground + act + pool
  for s in STAGES:
    out[f"train_stage{s}"] = 3 * out[f"forward_stage{s}"]
  return {k: int(v) for k, v in out.items()}
