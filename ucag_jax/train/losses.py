"""The paper's masked objectives (§3.5) and the loss of each training stage (§3.4).

``L_geo = Σ m^g |ĝ - g| / max(1, Σ m^g)``, ``L_cmd`` the same over commands,
``L = L_geo + λ_cmd L_cmd``. Masks used here (all per element):

* geometry: ``g_mask ∧ sample_valid``;
* commands: ``cmd_mask ∧ slot_mask ∧ geo_valid ∧ sample_valid`` — a human
  sample's ``cmd_mask`` is all False, so it supervises motion only (and
  without ``T``/``J`` no command can be learned anyway);
* aux pixels: ``anchor_px_mask ∧ view_mask ∧ sample_valid``, both of u and v.

Stage 1: ``L_geo + aux_weight·L_aux``; stage 2: ``L_cmd``; stage 3:
``L_geo + λ_cmd L_cmd + aux_weight·L_aux``. Parameters a stage does not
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
    1: ("backbone", "motion_head", "aux_head"),
    2: ("action_head",),
    3: ("backbone", "motion_head", "aux_head", "action_head"),
}
DEFAULT_AUX_WEIGHT = 0.1


def masked_l1(pred: jax.Array, target: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
  """``Σ |pred - target| · mask / max(1, Σ mask)`` (the paper's L_geo / L_cmd).

  Args:
    pred, target: same shape ``(*)``; mask: bool broadcastable to it.

  Returns:
    ``(value, count)`` float32 scalars; count = Σ mask.
  """
  mask = jnp.broadcast_to(jnp.asarray(mask, bool), jnp.shape(pred))
  # where, not multiply: a masked target may hold anything (even NaN) and must
  # contribute neither value nor gradient.
  err = jnp.where(mask, jnp.abs(pred.astype(jnp.float32) - jnp.asarray(target, jnp.float32)), 0.0)
  count = mask.sum(dtype=jnp.float32)
  return err.sum() / jnp.maximum(1.0, count), count


def _per_group(prefix, pred, target, mask, metrics, domain_B, slices: dict):
  for i, name in enumerate(schema.DOMAINS):
    dm = mask & (domain_B == i)[:, None, None]
    metrics[f"{prefix}_domain/{name}"], metrics[f"count_{prefix}_domain/{name}"] = masked_l1(pred, target, dm)
  for name, sl in slices.items():
    metrics[f"{prefix}_block/{name}"], _ = masked_l1(pred[..., sl], target[..., sl], mask[..., sl])


def loss_masks(batch) -> dict[str, jax.Array]:
  """The effective per-element masks: ``geo (B, H, 30)``, ``cmd (B, H, 80)``, ``aux (B, K, 2, 2, 2)``."""
  sv = jnp.asarray(batch.sample_valid, bool)
  geo = jnp.asarray(batch.g_mask, bool) & sv[:, None, None]
  cmd = (jnp.asarray(batch.cmd_mask, bool) & jnp.asarray(batch.slot_mask, bool)[:, None, :]
         & (jnp.asarray(batch.geo_valid, bool) & sv)[:, None, None])
  aux = (jnp.asarray(batch.anchor_px_mask, bool) & jnp.asarray(batch.view_mask, bool)[:, :, None, None]
         & sv[:, None, None, None])
  return {"geo": geo, "cmd": cmd, "aux": jnp.broadcast_to(aux[..., None], aux.shape + (2,))}


def stage_loss(params: dict, batch, cfg: PolicyConfig, stage: int, lambda_cmd: float = 1.0,
               aux_weight: float = DEFAULT_AUX_WEIGHT, key=None) -> tuple[jax.Array, dict]:
  """The stage's objective, for ``jax.value_and_grad(stage_loss, has_aux=True)``.

  Args:
    params: :func:`ucag_jax.policy.init_policy` params.
    batch: a :class:`ucag_jax.data.schema.Batch`.
    cfg: the policy config.
    stage: 1, 2 or 3.
    lambda_cmd: λ_cmd (stage 3).
    aux_weight: weight of the aux pixel loss (stages 1 and 3; 0 disables).
    key: PRNG key; given, the policy runs in train mode (dropout).

  Returns:
    ``(loss, metrics)``: scalar float32 loss and a flat dict of float32 scalars.
  """
  if stage not in STAGE_TRAINS:
    raise ValueError(f"stage must be one of {tuple(STAGE_TRAINS)}, got {stage!r}")
  trained = STAGE_TRAINS[stage]
  params = {k: (v if k in trained else jax.lax.stop_gradient(v)) for k, v in params.items()}
  out = model_lib.policy_apply(params, batch, cfg, stage=stage, train=key is not None, key=key)
  masks = loss_masks(batch)
  domain_B = jnp.asarray(batch.domain, jnp.int32)
  metrics = {}
  loss = jnp.zeros((), jnp.float32)
  if stage in (1, 3):
    g = jnp.asarray(batch.g, jnp.float32)
    geo, metrics["count_geo"] = masked_l1(out["g_pred"], g, masks["geo"])
    metrics["geo"] = geo
    _per_group("geo", out["g_pred"], g, masks["geo"], metrics, domain_B, dict(layout.MOTION_BLOCKS))
    aux, metrics["count_aux"] = masked_l1(out["anchor_px_pred"], batch.anchor_px, masks["aux"])
    metrics["aux"] = aux
    loss = loss + geo + aux_weight * aux
  if stage in (2, 3):
    u = jnp.asarray(batch.cmd, jnp.float32)
    cmd, metrics["count_cmd"] = masked_l1(out["cmd_pred"], u, masks["cmd"])
    metrics["cmd"] = cmd
    _per_group("cmd", out["cmd_pred"], u, masks["cmd"], metrics, domain_B, dict(layout.CMD_BLOCKS))
    loss = loss + (lambda_cmd if stage == 3 else 1.0) * cmd
  metrics["loss"] = loss
  return loss, metrics
