"""The evaluation reset as it was before issue 19: a host Python loop over episodes (reference only).

:func:`start` is ``rollout.start`` at commit 9278550, kept verbatim (but for
where :class:`~ucag_jax.eval.reset.EvalSetup` and :func:`scene_info` now live)
as the oracle of ``tests/test_device_reset.py`` and the baseline of
``experiments/bench_reset.py``. Nothing in the package calls it: evaluation
resets on the device (:mod:`ucag_jax.eval.reset`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import experts
from ucag_jax import geometry
from ucag_jax.data import schema
from ucag_jax.eval.reset import EvalSetup, episode_perturbation, scene_info
from ucag_jax.sim import perturb as perturb_lib
from ucag_jax.sim import render


def _distractors(info: perturb_lib.SceneInfo, obj_qpos: np.ndarray) -> tuple[bool, ...]:
  """Objects parked off the task region (unused by the task) count as distractors."""
  x0, x1, y0, y1 = info.region_xy
  x, y = obj_qpos[:, 0], obj_qpos[:, 1]
  inside = (x > x0 - 0.25) & (x < x1 + 0.25) & (y > y0 - 0.25) & (y < y1 + 0.25) & (obj_qpos[:, 2] > 0.0)
  return tuple(bool(v) for v in ~inside)


def _view0(env, qpos_b):
  """View 0's ``T_world_cam (4, 4)`` and ``K (3, 3)`` at the reset pose (host, C MuJoCo)."""
  m, d = env.model, mujoco.MjData(env.model)
  d.qpos[:] = qpos_b
  mujoco.mj_kinematics(m, d)
  mujoco.mj_camlight(m, d)
  c = int(env.camera_ids[0])
  T = render.camera_pose(jnp.asarray(d.cam_xpos[c]), jnp.asarray(d.cam_xmat[c].reshape(3, 3)))
  K = render.camera_intrinsics(env.render_model, c, env.image_size)
  return np.asarray(T), np.asarray(K)


def start(env, seeds, perturbation=None, instructions: list[str] | None = None):
  """Reset a batch of episodes with their perturbations applied (the pre-issue-19 host loop).

  Same arguments and results as :func:`ucag_jax.eval.rollout.start`.
  """
  seeds = [int(s) for s in seeds]
  keys = jnp.asarray(experts.seed_keys(seeds))
  params, qpos, cam_path = jax.vmap(env.initial)(keys)
  params = jax.tree_util.tree_map(np.asarray, params)
  qpos, cam_path = np.array(qpos, np.float64), np.asarray(cam_path, np.float64)
  B = len(seeds)
  ctrl = np.broadcast_to(env.scene.home_ctrl, (B, env.model.nu)).astype(np.float64).copy()
  info = scene_info(env)
  T0, K0 = _view0(env, env.scene.home_qpos)
  T0_inv = np.asarray(geometry.se3_inverse(jnp.asarray(T0)))  # once: host-side work is per env below
  cfg = env.render_config
  rm = env.render_model
  setups, texts = [], []
  robot = env.robot
  adr = np.asarray(robot.slot_qpos_adr)
  cmask = np.asarray(robot.command_mask)
  obj_adr = list(env.static.object_qpos_adr)
  eps_p = [episode_perturbation(perturbation, s) for s in seeds]
  keyed = [p or perturb_lib.Perturbation("noise", 0.0, s) for p, s in zip(eps_p, seeds)]
  post_keys = np.asarray(perturb_lib.batch_keys(  # every episode's Perturbation.key() in one call
      np.asarray([q.seed for q in keyed], np.int64), np.asarray([perturb_lib.FAMILIES.index(q.family) for q in keyed])))
  for b in range(B):
    p = eps_p[b]
    one = jax.tree_util.tree_map(lambda x: x[b], params)
    task_text = env.task.instruction(one, 0) if instructions is None else instructions[b]
    es = perturb_lib.EpisodeSetup(
        T_world_cam=jnp.asarray(T0), K=jnp.asarray(K0),
        init_state=jnp.asarray(np.where(cmask, qpos[b][adr], 0.0)), state_mask=jnp.asarray(cmask),
        obj_qpos=jnp.asarray(np.asarray(one.object_qpos, np.float64)), lights=cfg.lights, render_model=rm,
        instruction=task_text, heldout_paraphrases=env.task.instructions(one, heldout=True))
    if p is not None:
      pinfo = info
      if p.family == "layout":
        pinfo = dataclasses.replace(info, distractor_mask=_distractors(info, np.asarray(one.object_qpos)))
      es = perturb_lib.apply(p, es, pinfo)
      if p.family == "robot":
        s80 = np.asarray(es.init_state, np.float64)
        qpos[b][adr[cmask]] = s80[cmask]
        ctrl[b] = np.asarray(env.targets(jnp.asarray(ctrl[b]), jnp.asarray(s80), jnp.asarray(cmask)))
      if p.family == "layout":
        oq = np.asarray(es.obj_qpos, np.float64)
        params = params.replace(object_qpos=params.object_qpos.copy())
        params.object_qpos[b] = oq
        for i, a in enumerate(obj_adr):
          qpos[b][a:a + 7] = oq[i]
    text, tmask = schema.text_bytes(es.instruction)
    texts.append(es.instruction)
    delta = T0_inv @ np.asarray(es.T_world_cam, np.float64)
    setups.append(EvalSetup(cam_delta=delta.astype(np.float32), K0=np.asarray(es.K, np.float32),
                            lights=jax.tree_util.tree_map(np.asarray, es.lights),
                            geom_rgba=np.asarray(es.render_model.geom_rgba, np.float32),
                            text=np.asarray(text), text_mask=np.asarray(tmask), post_key=post_keys[b]))
  setup = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *setups)
  return env.reset_from(params, qpos, cam_path, ctrl), setup, texts

