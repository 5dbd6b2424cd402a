"""The trainer's own jitted step for one policy config and stage, as the training benchmarks time it.

``stage_step(cfg, stage, params)`` builds ``ucag_jax.train.loop.make_train_step``
around ``losses.stage_loss`` with the stage's trainable groups and a fixed
optimiser schedule (warm-up 10, 1,000 steps), so ``bench_train`` (real
parameters) and ``bench_compile`` (abstract ones, ``jax.eval_shape``) time
the same program.
"""

from __future__ import annotations

import time

import jax

from ucag_jax.train import loop, losses, optim

#: The schedule both benchmarks compile (its constants are part of the program).
BENCH_OPTIM = optim.OptimConfig(lr_backbone=1e-4, lr_action=1e-4, warmup_steps=10, total_steps=1000)


def stage_step(cfg, stage: int, params):
  """``(step, tx)``: the donated train step of ``stage`` for ``cfg`` and its optax transform.

  Args:
    cfg: a :class:`ucag_jax.policy.config.PolicyConfig`.
    stage: 0-3 (:data:`ucag_jax.train.losses.STAGE_TRAINS`).
    params: the policy's parameters, real arrays or ``jax.ShapeDtypeStruct`` leaves.
  """
  groups = losses.trained_groups(stage, params)
  tx = BENCH_OPTIM.create(params, groups)

  def loss_fn(p, batch, key):
    return losses.stage_loss(p, batch, cfg, stage, key=key)

  return loop.make_train_step(loss_fn, tx, trainable=optim.trainable_mask(params, groups)), tx


def seconds_per_step(step, state, batch, steps: int):
  """``(state, metrics, s)``: ``steps`` warm calls of ``step`` timed to ``block_until_ready``, ``s`` per call.

  The caller has already run ``step`` once (its compile); one more untimed call comes first.
  """
  state, m = step(state, batch)
  jax.block_until_ready(m["loss"])
  t0 = time.perf_counter()
  for _ in range(steps):
    state, m = step(state, batch)
  jax.block_until_ready(m["loss"])
  return state, m, (time.perf_counter() - t0) / steps
