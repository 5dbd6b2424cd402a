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
  ``backbone``, ``motion_head``, ``aux_head``, ``ground_head``: the VLM side, paper 1e-5) and
  ``"action"`` (``action_head``: the translator, paper 1e-4);
* ``optax.set_to_zero()`` for every parameter whose top-level key the stage
  does not train (label ``"frozen"``): exactly zero updates, no Adam moments.

The transformation runs on a few flat vectors, one per (group, decayed?,
dtype) segment, not on the ~120 leaves of the policy (:func:`flat_segments`:
XLA:CPU compile time of clip + AdamW goes from minutes to seconds); the
updates it returns are per leaf as usual.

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
import numpy as np
import optax

from ucag_jax import _pytree

#: Learning-rate groups, in logging order.
LR_GROUPS = ("backbone", "action")
#: The label of parameters a stage does not train.
FROZEN = "frozen"
#: Top-level policy parameter key → learning-rate group.
MODULE_GROUP = {"backbone": "backbone", "motion_head": "backbone", "aux_head": "backbone",
                "ground_head": "backbone", "goal_head": "backbone", "action_head": "action"}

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
    return optax.adamw(self.schedule(group), b1=float(self.b1), b2=float(self.b2), eps=float(self.eps),
                       weight_decay=float(self.weight_decay), mask=_decay_mask)

  def create(self, params: Any, trainable_groups: Sequence[str],
             group_fn: Optional[GroupFn] = None) -> optax.GradientTransformation:
    """The stage's optax transformation.

    Args:
      params: the parameter pytree (only its structure, shapes, dtypes and
        top-level keys are used).
      trainable_groups: top-level keys this stage trains; every other module is frozen.
      group_fn: top-level key → learning-rate group (default :func:`default_group`).

    Returns:
      ``zero frozen grads → clip_by_global_norm(clip) → per-group AdamW | set_to_zero``
      (``optax.multi_transform``), run on one flat vector per (group, decayed?,
      dtype) segment of the parameters: see :func:`flat_segments`.
    """
    labels = param_labels(params, trainable_groups, group_fn)
    seg_keys = jax.tree_util.tree_map(
        lambda l, x: _segment_key(l, jnp.ndim(x) >= 2, jnp.result_type(x)), labels, params)
    seg_labels = {k: k.split("|")[0] for k in set(jax.tree_util.tree_leaves(seg_keys))}
    mask_frozen = optax.multi_transform(
        {FROZEN: optax.set_to_zero(), **{g: optax.identity() for g in LR_GROUPS}}, seg_labels)
    per_group = optax.multi_transform(
        {FROZEN: optax.set_to_zero(), **{g: self._adamw(g) for g in LR_GROUPS}}, seg_labels)
    clip = optax.clip_by_global_norm(float(self.clip)) if float(self.clip) > 0 else optax.identity()
    return flat_segments(optax.chain(mask_frozen, clip, per_group), seg_keys)


def _segment_key(label: str, decay: bool, dtype) -> str:
  return f"{label}|{'decay' if decay else 'nodecay'}|{jnp.dtype(dtype).name}"


def _decay_mask(segments: Mapping[str, Any]) -> dict[str, bool]:
  """Weight decay on segments of matrices (rank ≥ 2 leaves) only."""
  return {k: k.split("|")[1] == "decay" for k in segments}


def flat_segments(inner: optax.GradientTransformation, seg_keys: Any) -> optax.GradientTransformation:
  """Run ``inner`` on ``{segment: flat vector}`` instead of the leaves of the tree.

  Every leaf whose ``seg_keys`` entry is ``k`` is raveled into segment ``k``
  (one concatenated vector per key, in leaf order); ``inner``'s updates are
  cut back into leaves. Why: XLA:CPU compile time grows badly with per-leaf
  optimiser ops under a global norm (a policy's ~120 leaves: 1-2 minutes for
  clip + AdamW; a handful of segments: seconds), and one fused vector op per
  segment is at least as fast at run time on every backend. The optimiser
  state therefore holds per-segment vectors (checkpointed as such).

  Args:
    inner: a transformation of ``{segment: (n,)}`` dicts.
    seg_keys: pytree of strings with the structure of the params.
  """
  keys_flat, treedef = jax.tree_util.tree_flatten(seg_keys)
  order = sorted(set(keys_flat))

  def split(tree):
    leaves = treedef.flatten_up_to(tree)
    return {k: jnp.concatenate([jnp.ravel(x) for x, kk in zip(leaves, keys_flat) if kk == k])
            for k in order}

  def merge(segs, like):
    leaves = treedef.flatten_up_to(like)
    offset = {k: 0 for k in order}
    out = []
    for x, k in zip(leaves, keys_flat):
      n = int(np.prod(np.shape(x), dtype=np.int64))
      out.append(segs[k][offset[k]:offset[k] + n].reshape(np.shape(x)))
      offset[k] += n
    return jax.tree_util.tree_unflatten(treedef, out)

  def init(params):
    return inner.init(split(params))

  def update(updates, state, params=None):
    u, state = inner.update(split(updates), state, None if params is None else split(params))
    return merge(u, updates), state

  return optax.GradientTransformation(init, update)
