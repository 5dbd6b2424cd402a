"""Policies the closed loop (:mod:`ucag_jax.eval.rollout`) can run.

A policy has ``k`` (control steps executed per chunk), ``init(env, state, obs,
setup) -> ctx`` (host side, once per batch; ``ctx`` is a pytree) and a pure
``act(ctx, obs, t, targets_80) -> (chunk (B, k, 80), mask (B, 80))``: ``obs`` the
batched :class:`~ucag_jax.sim.envs.Obs`, ``t`` the control step, ``targets_80``
``(B, 80)`` the joint targets in force.

* :class:`LearnedPolicy` — the UCAG-P model (``mode="learned"``: its
  translator; ``mode="analytic"``: the motion head's g through
  ``ucag_jax.translate``).
* :class:`OraclePolicy` — the scripted expert (:mod:`ucag_jax.experts`),
  one step per chunk (k = 1), so a low learned score is the policy's, not the
  harness's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax import translation
from ucag_jax.policy import model as model_lib

MODES = ("learned", "analytic")


def _views(x, n):
  """Pad or cut axis 1 (views) of ``x (B, K, ...)`` to ``n``."""
  K = x.shape[1]
  if K >= n:
    return x[:, :n]
  pad = [(0, 0), (0, n - K)] + [(0, 0)] * (x.ndim - 2)
  return jnp.pad(x, pad)


class LearnedPolicy:
  """The UCAG-P policy in closed loop.

  Args:
    params: :func:`~ucag_jax.policy.model.init_policy` params.
    cfg: its :class:`~ucag_jax.policy.config.PolicyConfig` (``image_size`` must
      match the env's).
    mode: ``"learned"`` or ``"analytic"``.
    k: chunk steps executed before re-planning.
  """

  def __init__(self, params, cfg, mode: str = "learned", k: int = 5):
    if mode not in MODES:
      raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if not 1 <= int(k) <= cfg.horizon:
      raise ValueError(f"k must be in [1, {cfg.horizon}], got {k}")
    self.params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    self.cfg, self.mode, self.k = cfg, mode, int(k)
    self.name = mode

  def init(self, env, state, obs, setup):
    if env.image_size != self.cfg.image_size:
      raise ValueError(f"env image_size {env.image_size} != policy image_size {self.cfg.image_size}")
    return {"params": self.params, "text": jnp.asarray(setup.text), "text_mask": jnp.asarray(setup.text_mask),
            "robot": env.robot}

  def act(self, ctx, obs, t, targets_80):
    del t
    cfg = self.cfg
    robot = ctx["robot"]
    B = obs.proprio.shape[0]
    slot = jnp.broadcast_to(jnp.asarray(robot.command_mask), (B, layout.COMMAND_DIM))
    g, cmd = model_lib.predict(
        ctx["params"], cfg, rgb=_views(obs.rgb, cfg.n_views), view_mask=_views(obs.view_mask, cfg.n_views),
        text=ctx["text"], text_mask=ctx["text_mask"], proprio=obs.proprio, proprio_mask=obs.proprio_mask,
        T_base_cam=obs.T_base_cam[:, 0], J=obs.J, slot_mask=slot, hand_open=robot.hand_open,
        hand_closed=robot.hand_closed)
    if self.mode == "analytic":
      mm = model_lib.default_motion_mask(slot, cfg.horizon)
      cmd, _ = jax.vmap(lambda g_, s, T, J, m: translation.translate(g_, (s, robot.command_mask), T, J,
                                                                      motion_mask=m, robot=robot))(
          g, obs.proprio, obs.T_base_cam[:, 0], obs.J, mm)
    return cmd[:, :self.k], slot


class OraclePolicy:
  """The scripted expert through the same loop (k = 1).

  Its scripts are planned once from the start state; a plan registered with
  a ``replan_phase`` (gr1 ``handover_object``) is re-planned by the data
  generator (:func:`ucag_jax.experts.run`) but not here, so the oracle
  runs its first plan to the end. Each step's command is the expert controller's
  (:func:`ucag_jax.experts.robot_command`).

  Raises:
    KeyError: the env's task has no plan on its embodiment.
    ValueError: a human hand (no command slots).
  """

  k = 1
  name = "oracle"

  def __init__(self, env):
    from ucag_jax import experts  # noqa: PLC0415
    if env.scene.family_record.human:
      raise ValueError("the oracle drives robots only (the human hand has no command slots)")
    self.expert = experts.Expert(env)
    ctl = self.expert.controller
    robot, view, step_m = env.robot, ctl.view, ctl.max_step_m
    frozen = experts.frozen_slots(env.scene.embodiment)
    self._cmd = jax.vmap(lambda s, t, o, u: experts.robot_command(s, robot, t, o, u, view, step_m, frozen),
                         in_axes=(0, None, 0, 0))

  def init(self, env, state, obs, setup):
    return {"scripts": self.expert.scripts(state, obs)}

  def act(self, ctx, obs, t, targets_80):
    cmd, mask = self._cmd(ctx["scripts"], jnp.asarray(t, jnp.int32), obs, targets_80)
    return cmd[:, None], mask


def load_checkpoint(path: str):
  """``(params, cfg, path)`` from a checkpoint file or directory (its saved policy config).

  Raises:
    CheckpointError: the file is missing, damaged, or holds no usable policy
      config (the message names the file); the CLIs report it in one line.
  """
  import dataclasses  # noqa: PLC0415
  from ucag_jax.policy import config as config_lib  # noqa: PLC0415
  from ucag_jax.train import checkpoint as ckpt_lib  # noqa: PLC0415
  ck = ckpt_lib.restore(path, hint="run `make train STAGE=3` or pass CKPT=")
  saved = (ck.config or {}).get("policy")
  if not isinstance(saved, dict):
    raise ckpt_lib.CheckpointError(f"{ck.path} stores no policy config (config['policy']); cannot rebuild "
                                   "the model")
  fields = {f.name for f in dataclasses.fields(config_lib.PolicyConfig)}
  saved = {"prior_hands": False, **saved}  # made before the field: its translator was trained without the map
  try:
    cfg = config_lib.PolicyConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in saved.items()
                                     if k in fields})
  except (TypeError, ValueError) as e:
    raise ckpt_lib.CheckpointError(f"{ck.path}: its saved policy config does not build a PolicyConfig "
                                   f"({type(e).__name__}: {e})") from None
  return ck.params, cfg, ck.path
