"""The optimiser of every stage (paper Appendix A.1): AdamW, clipping, warmup + cosine.

One :class:`OptimConfig` builds the optax transformation for one stage:

* AdamW with β = (0.9, 0.95), ε = 1e-8, decoupled weight decay on matrices
  (leaves of rank ≥ 2; biases, norms and embeddings of rank 1 are not decayed);
* global-norm clipping at 1.0, over the parameters the stage trains only
  (frozen gradients are zeroed first, so they neither count in the norm nor
  move anything);
* a linear warmup to the peak rate, then cosine decay to ``end_lr`` = 5e-7 at
  ``total_steps`` (constant afterwards);
* two learning-rate groups: ``"backbone"`` (top-level parameter keys
  ``backbone``, ``motion_head``, ``aux_head``: the VLM side, paper 1e-5) and
  ``"action"`` (``action_head``: the translator, paper 1e-4);
* ``optax.set_to_zero()`` for every parameter whose top-level key the stage
  does not train (label ``"frozen"``): exactly zero updates, no Adam moments.

Parameters are a dict whose top-level keys name the modules (what
:func:`ucag_jax.policy.model.init_policy` returns). Which learning-rate group a
key belongs to is a function ``group_fn(top_key) -> "backbone" | "action"``
(:func:`default_group` by default), so other parameter trees can use the same
optimiser.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import optax

from ucag_jax import _pytree

#: Learning-rate groups, in logging order.
LR_GROUPS = ("backbone", "action")
#: The label of parameters a stage does not train.
FROZEN = "frozen"
#: Top-level policy parameter key → learning-rate group.
MODULE_GROUP = {"backbone": "backbone", "motion_head": "backbone", "aux_head": "backbone",
                "action_head": "action"}

GroupFn = Callable[[str], str]


def default_group(top_key: str) -> str:
  """Learning-rate group of a policy module (``"backbone"`` or ``"action"``)."""
  try:
    return MODULE_GROUP[top_key]
  except KeyError:
    raise ValueError(f"parameter module {top_key!r} has no learning-rate group; known modules: "
                     f"{sorted(MODULE_GROUP)} (pass group_fn= for other parameter trees)") from None


def _top_key(path) -> str:
  k = path[0]
  for attr in ("key", "name", "idx"):
    if hasattr(k, attr):
      return str(getattr(k, attr))
  return str(k)


def param_labels(params: Any, trainable_groups: Sequence[str],
                 group_fn: Optional[GroupFn] = None) -> Any:
  """Label every parameter leaf with its group, or :data:`FROZEN`.

  Args:
    params: a pytree whose top level is a mapping of module names.
    trainable_groups: the top-level keys this stage trains (e.g.
      ``losses.STAGE_TRAINS[stage]``).
    group_fn: top-level key → one of :data:`LR_GROUPS` (default :func:`default_group`).

  Returns:
    A pytree of strings with the structure of ``params``.
  """
  group_fn = group_fn or default_group
  if not isinstance(params, Mapping):
    raise TypeError(f"params must be a mapping of module name -> parameters, got {type(params).__name__}")
  trainable_groups = tuple(trainable_groups)
  unknown = [g for g in trainable_groups if g not in params]
  if unknown:
    raise ValueError(f"trainable groups {unknown} are not parameter modules; the modules are "
                     f"{sorted(params)}")

  def label(path, _):
    top = _top_key(path)
    if top not in trainable_groups:
      return FROZEN
    group = group_fn(top)
    if group not in LR_GROUPS:
      raise ValueError(f"group_fn({top!r}) returned {group!r}; expected one of {LR_GROUPS}")
    return group

  return jax.tree_util.tree_map_with_path(label, params)


def trainable_mask(params: Any, trainable_groups: Sequence[str],
                   group_fn: Optional[GroupFn] = None) -> Any:
  """Pytree of Python bools with the structure of ``params``: True where the stage trains."""
  return jax.tree_util.tree_map(lambda l: l != FROZEN,
                                param_labels(params, trainable_groups, group_fn))


@_pytree.dataclass
class OptimConfig:
  """AdamW with warmup + cosine decay and two learning-rate groups (paper Appendix A.1).

  Attributes:
    lr_backbone: peak rate of the backbone group (backbone, motion head, aux head).
    lr_action: peak rate of the action group (the translator / action head).
    warmup_steps: linear warmup length (paper 1,000; scale down for short runs).
    total_steps: step at which the cosine reaches ``end_lr``.
    end_lr: final rate of both groups (paper 5e-7).
    b1, b2, eps: Adam moments and epsilon (paper 0.9, 0.95, 1e-8).
    weight_decay: decoupled decay on matrices (rank ≥ 2 leaves).
    clip: global gradient-norm bound (paper 1.0); ``0`` disables clipping.
  """

  lr_backbone: float = _pytree.static_field(default=1e-5)
  lr_action: float = _pytree.static_field(default=1e-4)
  warmup_steps: int = _pytree.static_field(default=1000)
  total_steps: int = _pytree.static_field(default=10_000)
  end_lr: float = _pytree.static_field(default=5e-7)
  b1: float = _pytree.static_field(default=0.9)
  b2: float = _pytree.static_field(default=0.95)
  eps: float = _pytree.static_field(default=1e-8)
  weight_decay: float = _pytree.static_field(default=1e-4)
  clip: float = _pytree.static_field(default=1.0)

  def __post_init__(self):
    if int(self.total_steps) < 1:
      raise ValueError(f"total_steps must be >= 1, got {self.total_steps}")
    if not 0 <= int(self.warmup_steps) < int(self.total_steps):
      raise ValueError(f"warmup_steps must be in [0, total_steps={self.total_steps}), got "
                       f"{self.warmup_steps}; scale the warmup down for short runs")
    for name in ("lr_backbone", "lr_action", "end_lr", "eps", "weight_decay", "clip"):
      if float(getattr(self, name)) < 0:
        raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

  def peak_lr(self, group: str) -> float:
    """Peak learning rate of ``group`` (one of :data:`LR_GROUPS`)."""
    if group not in LR_GROUPS:
      raise ValueError(f"unknown learning-rate group {group!r}; expected one of {LR_GROUPS}")
    return float(self.lr_backbone if group == "backbone" else self.lr_action)

  def schedule(self, group: str) -> optax.Schedule:
    """``step -> lr`` of one group: linear warmup from ``peak/(warmup+1)``, cosine to ``end_lr``.

    Starting the warmup above zero (as openpi does) keeps step 0 from being a
    wasted update.
    """
    peak = self.peak_lr(group)
    w, n = int(self.warmup_steps), int(self.total_steps)
    return optax.warmup_cosine_decay_schedule(
        init_value=peak / (w + 1), peak_value=peak, warmup_steps=w, decay_steps=n,
        end_value=float(self.end_lr))

  def schedules(self) -> dict[str, optax.Schedule]:
    """``{group: schedule}`` for every group in :data:`LR_GROUPS` (for logging)."""
    return {g: self.schedule(g) for g in LR_GROUPS}

  def _adamw(self, group: str) -> optax.GradientTransformation:
    decay_mask = lambda p: jax.tree_util.tree_map(lambda x: jnp.ndim(x) >= 2, p)  # noqa: E731
    return optax.adamw(self.schedule(group), b1=float(self.b1), b2=float(self.b2),
                       eps=float(self.eps), weight_decay=float(self.weight_decay), mask=decay_mask)

  def create(self, params: Any, trainable_groups: Sequence[str],
             group_fn: Optional[GroupFn] = None) -> optax.GradientTransformation:
    """The stage's optax transformation.

    Args:
      params: the parameter pytree (only its structure and top-level keys are used).
      trainable_groups: top-level keys this stage trains; every other module is frozen.
      group_fn: top-level key → learning-rate group (default :func:`default_group`).

    Returns:
      ``zero frozen grads → clip_by_global_norm(clip) → per-group AdamW | set_to_zero``.
    """
    labels = param_labels(params, trainable_groups, group_fn)
    mask_frozen = optax.multi_transform(
        {FROZEN: optax.set_to_zero(), **{g: optax.identity() for g in LR_GROUPS}}, labels)
    per_group = optax.multi_transform(
        {FROZEN: optax.set_to_zero(), **{g: self._adamw(g) for g in LR_GROUPS}}, labels)
    clip = optax.clip_by_global_norm(float(self.clip)) if float(self.clip) > 0 else optax.identity()
    return optax.chain(mask_frozen, clip, per_group)
