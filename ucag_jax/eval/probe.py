"""Held-out probes of a policy: does it look at the named object, or copy the arm?

Two probes, both on seeds that no training data used:

* :func:`grounding_report`: the grounding head on fresh reset-only renders
  (:mod:`ucag_jax.data.grounding`, held-out seeds): error to the named object
  in view 0's camera frame, share within 2 cm, share nearer the named object
  than any other object — per embodiment and task.
* :func:`motion_report`: the motion head on held-out expert episodes at their
  decision frame t (default 0, where only vision and language can say where to
  go): the chunk-end Δp1 error beside two trivial baselines fitted on the
  training episodes (predict the mean; nearest neighbour on the proprio
  state), how often the predicted endpoint lands nearer the named object than
  any other object (beside the same rate for the true chunk end), and how far
  the prediction moves when the image, the instruction or the proprio is
  swapped for another episode's.

Shapes: N episodes, B batch, H horizon, O scene objects.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import jax
import numpy as np

from ucag_jax.data import grounding
from ucag_jax.data import loader as loader_lib
from ucag_jax.data import schema
from ucag_jax.policy import model as model_lib

#: Held-out episode seeds (disjoint from the generator's, the grounding renders' and the suites').
HELDOUT_EPISODE_SEED = 70_000_000
_P1 = slice(3, 6)  # Δp1 of the left manipulator in the 30-d motion layout


def _plain_loader_config(cfg, batch_size: int) -> loader_lib.LoaderConfig:
  return loader_lib.LoaderConfig(batch_size=batch_size, n_views=cfg.n_views, image_size=cfg.image_size,
                                 horizon=cfg.horizon, text_len=cfg.text_len, colour_jitter=0.0, paraphrase_prob=0.0,
                                 view_aug_prob=0.0, shift_px=0, decision_prob=0.0, decision_weight=1.0, min_length=1)


@functools.lru_cache(maxsize=16)
def _apply(cfg, stage: int):
  """A jitted ``policy_apply`` per (config, stage), shared by repeated probes (training-time evaluation)."""
  return jax.jit(lambda p, b: model_lib.policy_apply(p, b, cfg, stage=stage))


def grounding_report(params, cfg, embodiments: Sequence[str], n_per_task: int = 50, batch_size: int = 64,
                     seed_base: int = grounding.HELDOUT_SEED_BASE, cache_dir: str | None = grounding.CACHE_DIR,
                     tasks: Sequence[str] | None = None) -> dict:
  """``{embodiment: {"all": score, task: score, ...}}`` of the grounding head on held-out renders
  (:func:`ucag_jax.data.grounding.score`; the renders are cached on disk after the first call)."""
  apply0 = _apply(cfg, 0)
  pred = lambda p, b: apply0(p, b)["ground_pred"]  # noqa: E731
  out = {}
  for emb in embodiments:
    gs = grounding.render_set(emb, n_per_task, seed_base=seed_base, image_size=cfg.image_size, verbose=False,
                              cache_dir=cache_dir, tasks=tasks)
    ps, ids = [], []
    for b, idx in grounding.eval_batches(gs, batch_size, n_views=cfg.n_views, text_len=cfg.text_len):
      ps.append(np.asarray(pred(params, b))[:len(idx), 0, 2:])
      ids.append(idx)
    p, idx = np.concatenate(ps), np.concatenate(ids)
    rep = {"all": grounding.score(p, gs, idx)}
    for j, t in enumerate(gs.tasks):
      sel = gs.task_index[idx] == j
      rep[t] = grounding.score(p[sel], gs, idx[sel])
    out[emb] = rep
  return out


def heldout_episodes(embodiment: str, task: str, n: int, seed_base: int = HELDOUT_EPISODE_SEED,
                     image_size: int = 64, **run_kw) -> list[schema.Episode]:
  """``n`` successful expert episodes of ``task`` on ``embodiment`` (C backend) from held-out seeds."""
  from ucag_jax import experts  # noqa: PLC0415
  from ucag_jax.sim import envs  # noqa: PLC0415
  from ucag_jax.sim import tasks as tasks_lib  # noqa: PLC0415
  env = envs.Env(embodiment, tasks_lib.get_task(task), backend="c", image_size=image_size)
  seeds = seed_base + np.arange(int(np.ceil(n * 1.3)) + 2)
  res = experts.run(env, experts.seed_keys(seeds), seeds=seeds, **run_kw)
  eps, _ = experts.to_episodes(env, res)
  return eps[:n]


def _end_index(g_mask_BxHx30: np.ndarray) -> np.ndarray:
  """Last valid step of the left Δp1 per sample (the chunk end)."""
  valid = np.asarray(g_mask_BxHx30)[:, :, _P1.start]
  H = valid.shape[1]
  return np.where(valid.any(1), H - 1 - np.argmax(valid[:, ::-1], axis=1), 0)


def _frame_info(ep: schema.Episode, t: int, scene) -> tuple[np.ndarray, np.ndarray, int]:
  """p1 of the left arm and every object's centre in view 0's camera frame at t, and the named row."""
  T_cw = np.linalg.inv(np.asarray(ep.T_world_cam[t, 0], np.float64))
  p1 = T_cw[:3, :3] @ np.asarray(ep.p1_world[t, 0], np.float64) + T_cw[:3, 3]
  objs = np.stack([ep.qpos[t, a:a + 3] for a in scene.static.object_qpos_adr]).astype(np.float64)
  objs = objs @ T_cw[:3, :3].T + T_cw[:3, 3]
  named = ep.meta.named_objects[0] if ep.meta.named_objects else None
  return p1, objs, (scene.objects.index(named) if named in scene.objects else -1)


def motion_report(params, cfg, episodes: Sequence[schema.Episode], train_episodes: Sequence[schema.Episode] = (),
                  t: int = 0, seed: int = 0) -> dict:
  """Held-out decision-frame metrics of the motion head (module docstring).

  Args:
    params, cfg: the policy.
    episodes: held-out episodes (one task; with states and ``meta.named_objects``).
    train_episodes: the training episodes of the same task, for the baselines (mean and
      nearest neighbour on proprio at the same t); empty: leave-one-out mean over ``episodes``.
    t: the frame probed.

  Returns:
    A flat dict: ``n``, ``err_m`` (chunk-end Δp1 error, mean), ``err_mean_baseline_m``,
    ``err_nn_baseline_m``, ``named_rate`` (predicted endpoint nearest the named object),
    ``named_rate_true`` (the same for the true chunk end), ``move_image_m``,
    ``move_text_m``, ``move_proprio_m`` (mean change of the predicted chunk end when that
    input comes from another episode; proprio: zeroed and masked), ``ground_err_m``
    (grounding head on these frames, view 0).
  """
  from ucag_jax.data import views  # noqa: PLC0415
  eps = list(episodes)
  N = len(eps)
  if N < 2:
    raise ValueError(f"motion_report needs at least 2 held-out episodes, got {N}")
  lcfg = _plain_loader_config(cfg, N)
  ld = loader_lib.Loader(loader_lib.index_episodes(eps, lcfg), lcfg, seed=seed)
  rng = np.random.default_rng(seed)
  batch = ld.make_batch([(ep, min(t, ep.length - 1)) for ep in eps], rng)
  run = _apply(cfg, 1)
  out = run(params, batch)
  end = _end_index(batch.g_mask)
  rows = np.arange(N)
  true_end = np.asarray(batch.g)[rows, end, _P1]
  pred_end = np.asarray(out["g_pred"])[rows, end, _P1]
  err = np.linalg.norm(pred_end - true_end, axis=-1)

  # Baselines from the training episodes at the same frame.
  if train_episodes:
    tl = list(train_episodes)
    tcfg = _plain_loader_config(cfg, len(tl))
    tld = loader_lib.Loader(loader_lib.index_episodes(tl, tcfg), tcfg, seed=seed)
    tb = tld.make_batch([(ep, min(t, ep.length - 1)) for ep in tl], rng)
    tend = _end_index(tb.g_mask)
    t_true = np.asarray(tb.g)[np.arange(len(tl)), tend, _P1]
    mean = t_true.mean(0)
    err_mean = np.linalg.norm(true_end - mean, axis=-1)
    d = np.linalg.norm(np.asarray(batch.proprio)[:, None] - np.asarray(tb.proprio)[None], axis=-1)
    err_nn = np.linalg.norm(true_end - t_true[np.argmin(d, axis=1)], axis=-1)
  else:
    loo = (true_end.sum(0)[None] - true_end) / (N - 1)
    err_mean = np.linalg.norm(true_end - loo, axis=-1)
    err_nn = np.full(N, np.nan)

  # Named-object rate.
  scene = views.scene_renderer(eps[0].meta.embodiment, cfg.image_size).scene
  hits, hits_true, known = [], [], []
  for i, ep in enumerate(eps):
    p1, objs, named = _frame_info(ep, min(t, ep.length - 1), scene)
    if named < 0:
      continue
    known.append(i)
    hits.append(np.argmin(np.linalg.norm(objs - (p1 + pred_end[i]), axis=-1)) == named)
    hits_true.append(np.argmin(np.linalg.norm(objs - (p1 + true_end[i]), axis=-1)) == named)

  # Sensitivity: one input from another episode (a cyclic shift pairs episode i with i+1).
  def moved(**swap):
    b2 = dataclasses.replace(batch, **swap)
    return float(np.linalg.norm(np.asarray(run(params, b2)["g_pred"])[rows, end, _P1] - pred_end, axis=-1).mean())

  roll = lambda x: np.roll(np.asarray(x), 1, axis=0)  # noqa: E731
  move_img = moved(rgb=roll(batch.rgb), view_mask=roll(batch.view_mask))
  move_txt = moved(text=roll(batch.text), text_mask=roll(batch.text_mask))
  move_prop = moved(proprio=np.zeros_like(batch.proprio), proprio_mask=np.zeros_like(batch.proprio_mask))
  gm = np.asarray(batch.target_mask)[:, 0]
  gerr = np.linalg.norm(np.asarray(out["ground_pred"])[:, 0, 2:] - np.asarray(batch.target_cam)[:, 0], axis=-1)
  return {"n": N, "t": int(t), "err_m": float(err.mean()), "err_mean_baseline_m": float(err_mean.mean()),
          "err_nn_baseline_m": float(np.nanmean(err_nn)) if np.isfinite(err_nn).any() else float("nan"),
          "named_rate": float(np.mean(hits)) if hits else float("nan"),
          "named_rate_true": float(np.mean(hits_true)) if hits_true else float("nan"),
          "move_image_m": move_img, "move_text_m": move_txt, "move_proprio_m": move_prop,
          "ground_err_m": float(gerr[gm].mean()) if gm.any() else float("nan")}
