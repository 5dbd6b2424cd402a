"""The paper's masked objectives (§3.5) and the loss of each training stage (§3.4).

``L_geo = Σ w m^g |ĝ - g| / max(1, Σ w m^g)``, ``L_cmd`` the same over
commands, ``L = L_geo + λ_cmd L_cmd``; ``w`` is the batch's per-sample
``weight`` (1 for an ordinary frame, more for the decision frames at an
episode's start; the paper's equations are the case w = 1). Masks used here
(all per element):

* geometry: ``g_mask ∧ sample_valid``;
* commands: ``cmd_mask ∧ slot_mask ∧ geo_valid ∧ sample_valid`` — a human
  sample's ``cmd_mask`` is all False, so it supervises motion only (and
  without ``T``/``J`` no command can be learned anyway);
* aux pixels: ``anchor_px_mask ∧ view_mask ∧ sample_valid``, both of u and v;
* grounding: ``target_mask ∧ view_mask ∧ sample_valid``: (u, v) and the
  camera-frame xyz of the named object, ``L_ground = L1(uv) + L1(xyz)``;
* goal (a policy with ``goal_head``): ``goal_mask ∧ view_mask ∧
  sample_valid``, ``L_goal`` the same for the second named object.

Stage 0: ``L_ground``; stage 1: ``L_geo + aux_weight·L_aux +
ground_weight·L_ground (+ goal_weight·L_goal)``; stage 2: ``L_cmd``; stage 3:
``L_geo + λ_cmd L_cmd + aux_weight·L_aux + ground_weight·L_ground (+
goal_weight·L_goal)``. Parameters a stage does not
train (:data:`STAGE_TRAINS`) sit behind ``stop_gradient``, so their gradient
is exactly zero.

Metrics: ``loss``, ``geo``/``cmd``/``aux`` with ``count_*`` (valid
elements), per domain ``geo_domain/<d>``, ``cmd_domain/<d>`` (with
``count_..``), per block ``geo_block/{left,right,camera}`` and
``cmd_block/<layout.CMD_BLOCKS name>``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.policy import model as model_lib
from ucag_jax.policy.config import PolicyConfig

#: Parameter groups each stage trains (the rest get exactly zero gradient).
STAGE_TRAINS = {
    0: ("backbone", "ground_head"),
    1: ("backbone", "motion_head", "aux_head", "ground_head", "goal_head"),
    2: ("action_head",),
    3: ("backbone", "motion_head", "aux_head", "ground_head", "goal_head", "action_head"),
}


def trained_groups(stage: int, params) -> tuple[str, ...]:
  """The parameter groups of ``params`` that ``stage`` trains (:data:`STAGE_TRAINS`; an optional
  group such as ``goal_head`` only where ``params`` has it)."""
  return tuple(g for g in STAGE_TRAINS[stage] if g in params)


DEFAULT_AUX_WEIGHT = 0.1
DEFAULT_GROUND_WEIGHT = 0.5


def masked_l1(pred: jax.Array, target: jax.Array, mask: jax.Array,
              weight: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
  """``Σ w |pred - target| · mask / max(1, Σ w mask)`` (the paper's L_geo / L_cmd at w = 1).

  Args:
    pred, target: same shape ``(*)``; mask: bool broadcastable to it.
    weight: optional per-sample ``(B,)`` weights ≥ 0 over the leading axis.

  Returns:
    ``(value, count)`` float32 scalars; count = Σ mask (unweighted).
  """
  mask = jnp.broadcast_to(jnp.asarray(mask, bool), jnp.shape(pred))
  # where, not multiply: a masked target may hold anything (even NaN) and must
  # contribute neither value nor gradient.
  err = jnp.where(mask, jnp.abs(pred.astype(jnp.float32) - jnp.asarray(target, jnp.float32)), 0.0)
  count = mask.sum(dtype=jnp.float32)
  if weight is None:
    return err.sum() / jnp.maximum(1.0, count), count
  w = jnp.asarray(weight, jnp.float32).reshape((-1,) + (1,) * (err.ndim - 1))
  w = jnp.where(mask, w, 0.0)
  return (err * w).sum() / jnp.maximum(1.0, w.sum()), count


def _per_group(prefix, pred, target, mask, metrics, domain_B, slices: dict):
  for i, name in enumerate(schema.DOMAINS):
    dm = mask & (domain_B == i)[:, None, None]
    metrics[f"{prefix}_domain/{name}"], metrics[f"count_{prefix}_domain/{name}"] = masked_l1(pred, target, dm)
  for name, sl in slices.items():
    metrics[f"{prefix}_block/{name}"], _ = masked_l1(pred[..., sl], target[..., sl], mask[..., sl])


def loss_masks(batch) -> dict[str, jax.Array]:
  """The effective per-element masks: ``geo (B, H, 30)``, ``cmd (B, H, 80)``, ``aux (B, K, 2, 2, 2)``,
  ``ground (B, K, 5)``, ``goal (B, K, 5)``."""
  sv = jnp.asarray(batch.sample_valid, bool)
  vm = jnp.asarray(batch.view_mask, bool) & sv[:, None]
  ground = jnp.asarray(batch.target_mask, bool) & vm
  goal = jnp.asarray(batch.goal_mask, bool) & vm
  geo = jnp.asarray(batch.g_mask, bool) & sv[:, None, None]
  cmd = (jnp.asarray(batch.cmd_mask, bool) & jnp.asarray(batch.slot_mask, bool)[:, None, :]
         & (jnp.asarray(batch.geo_valid, bool) & sv)[:, None, None])
  aux = (jnp.asarray(batch.anchor_px_mask, bool) & jnp.asarray(batch.view_mask, bool)[:, :, None, None]
         & sv[:, None, None, None])
  return {"geo": geo, "cmd": cmd, "aux": jnp.broadcast_to(aux[..., None], aux.shape + (2,)),
          "ground": jnp.broadcast_to(ground[..., None], ground.shape + (5,)),
          "goal": jnp.broadcast_to(goal[..., None], goal.shape + (5,))}


def ground_loss(ground_pred_BxKx5: jax.Array, batch, mask_BxKx5: jax.Array, prefix: str = "ground",
                which: str = "target") -> tuple[jax.Array, dict]:
  """``L1(uv) + L1(xyz)`` of a named object (masked means) and metrics ``<prefix>_px``,
  ``<prefix>_xyz``, ``count_<prefix>``, ``<prefix>_err_m`` (mean Euclidean error in view 0, m).

  ``which``: the batch fields compared against, ``"target"`` (``target_px``, ``target_cam``; the
  object acted on) or ``"goal"`` (``goal_px``, ``goal_cam``; where it goes)."""
  tgt = jnp.concatenate([jnp.asarray(getattr(batch, f"{which}_px"), jnp.float32),
                         jnp.asarray(getattr(batch, f"{which}_cam"), jnp.float32)], -1)
  px, count = masked_l1(ground_pred_BxKx5[..., :2], tgt[..., :2], mask_BxKx5[..., :2])
  xyz, _ = masked_l1(ground_pred_BxKx5[..., 2:], tgt[..., 2:], mask_BxKx5[..., 2:])
  m0 = mask_BxKx5[:, 0, 0]
  d0 = jnp.sqrt(jnp.sum(jnp.square(jnp.where(m0[:, None], ground_pred_BxKx5[:, 0, 2:] - tgt[:, 0, 2:], 0.0)), -1))
  err_m = jnp.sum(jnp.where(m0, d0, 0.0)) / jnp.maximum(1.0, m0.sum())
  return px + xyz, {f"{prefix}_px": px, f"{prefix}_xyz": xyz, f"count_{prefix}": count / 2.0,
                    f"{prefix}_err_m": err_m}


def stage_loss(params: dict, batch, cfg: PolicyConfig, stage: int, lambda_cmd: float = 1.0,
               aux_weight: float = DEFAULT_AUX_WEIGHT, ground_weight: float = DEFAULT_GROUND_WEIGHT,
               goal_weight: float = DEFAULT_GROUND_WEIGHT, key=None) -> tuple[jax.Array, dict]:
  """The stage's objective, for ``jax.value_and_grad(stage_loss, has_aux=True)``.

  Args:
    params: :func:`ucag_jax.policy.init_policy` params.
    batch: a :class:`ucag_jax.data.schema.Batch`.
    cfg: the policy config.
    stage: 0, 1, 2 or 3 (0: a :class:`ucag_jax.data.grounding.GroundBatch` is enough).
    lambda_cmd: λ_cmd (stage 3).
    aux_weight: weight of the aux pixel loss (stages 1 and 3; 0 disables).
    ground_weight: weight of the grounding loss in stages 1 and 3 (stage 0: 1).
    goal_weight: weight of the goal loss in stages 1 and 3 (params with ``goal_head``).
    key: PRNG key; given, the policy runs in train mode (dropout).

  Returns:
    ``(loss, metrics)``: scalar float32 loss and a flat dict of float32 scalars.
  """
  if stage not in STAGE_TRAINS:
    raise ValueError(f"stage must be one of {tuple(STAGE_TRAINS)}, got {stage!r}")
  trained = STAGE_TRAINS[stage]
  params = {k: (v if k in trained else jax.lax.stop_gradient(v)) for k, v in params.items()}
  out = model_lib.policy_apply(params, batch, cfg, stage=stage, train=key is not None, key=key)
  metrics = {}
  if stage == 0:
    sv = jnp.asarray(batch.sample_valid, bool)
    m = jnp.asarray(batch.target_mask, bool) & jnp.asarray(batch.view_mask, bool) & sv[:, None]
    loss, metrics = ground_loss(out["ground_pred"], batch, jnp.broadcast_to(m[..., None], m.shape + (5,)))
    metrics["loss"] = loss
    return loss, metrics
  masks = loss_masks(batch)
  domain_B = jnp.asarray(batch.domain, jnp.int32)
  w_B = jnp.where(jnp.asarray(batch.sample_valid, bool), jnp.asarray(batch.weight, jnp.float32), 0.0)
  loss = jnp.zeros((), jnp.float32)
  if stage in (1, 3):
    g = jnp.asarray(batch.g, jnp.float32)
    geo, metrics["count_geo"] = masked_l1(out["g_pred"], g, masks["geo"], w_B)
    metrics["geo"] = geo
    _per_group("geo", out["g_pred"], g, masks["geo"], metrics, domain_B, dict(layout.MOTION_BLOCKS))
    aux, metrics["count_aux"] = masked_l1(out["anchor_px_pred"], batch.anchor_px, masks["aux"])
    metrics["aux"] = aux
    ground, gm = ground_loss(out["ground_pred"], batch, masks["ground"])
    metrics.update(ground=ground, **gm)
    loss = loss + geo + aux_weight * aux + ground_weight * ground
    if out["goal_pred"] is not None:
      goal, gm = ground_loss(out["goal_pred"], batch, masks["goal"], prefix="goal", which="goal")
      metrics.update(goal=goal, **gm)
      loss = loss + goal_weight * goal
  if stage in (2, 3):
    u = jnp.asarray(batch.cmd, jnp.float32)
    cmd, metrics["count_cmd"] = masked_l1(out["cmd_pred"], u, masks["cmd"], w_B)
    metrics["cmd"] = cmd
    _per_group("cmd", out["cmd_pred"], u, masks["cmd"], metrics, domain_B, dict(layout.CMD_BLOCKS))
    loss = loss + (lambda_cmd if stage == 3 else 1.0) * cmd
  metrics["loss"] = loss
  return loss, metrics
