"""Success rate of a scripted expert over seeds: what ``experiments/`` scripts and sweeps report.

>>> r = success_rate("gr1", "handover_object", np.arange(200), batch=50)
>>> r["successes"], r["rate"], r["failed"]

Seeds are rolled in batches with ``record=False`` (nothing kept but the
outcome; images at a small side: the experts read only geometry); an
episode's outcome does not depend on the batch it runs in (the C backend
steps each environment on its own).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ucag_jax.experts import rollout
from ucag_jax.sim import envs
from ucag_jax.sim import tasks

#: Humanoid tasks: ``choice[0]`` is the object, in this order (:data:`ucag_jax.experts.plans.humanoid.OBJECTS`).
HUMANOID_OBJECTS = ("bread", "carton")


def success_rate(embodiment: str, task_name: str, seeds, batch: int = 50, image_size: int = 8,
                 backend: str = "c", start_noise_rad: float = 0.0, action_noise_rad: float = 0.0,
                 tuning: Any = None) -> dict:
  """Roll the expert of ``task_name`` on ``embodiment`` on every seed.

  Args:
    seeds: ``(N,)`` int seeds (:func:`ucag_jax.experts.seed_keys`).
    batch: environments rolled at once.
    start_noise_rad, action_noise_rad: :func:`ucag_jax.experts.run`'s.
    tuning: a variant of the plan's tuned constants (``Expert``'s ``tuning``).

  Returns:
    ``dict(embodiment, task, episodes, successes, rate, mean_steps, failed,
    wall_s, by_object)``: ``mean_steps`` over the successful episodes (NaN if
    none), ``failed`` the failed seeds, ``by_object`` ``{object: (successes,
    episodes)}`` for the humanoid tasks (else empty).
  """
  seeds = np.asarray(seeds)
  env = envs.Env(embodiment, tasks.get_task(task_name), backend=backend, image_size=image_size)
  expert = rollout.Expert(env, tuning=tuning)
  ok, steps, choice = [], [], []
  t0 = time.time()
  for i in range(0, len(seeds), batch):
    s = seeds[i:i + batch]
    res = rollout.run(env, rollout.seed_keys(s), record=False, seeds=s, expert=expert,
                      start_noise_rad=start_noise_rad, action_noise_rad=action_noise_rad)
    ok.append(res.success)
    steps.append(res.n_steps)
    choice.append(np.asarray(res.params.choice))
  ok, steps, choice = np.concatenate(ok), np.concatenate(steps), np.concatenate(choice)
  return dict(embodiment=embodiment, task=task_name, episodes=len(seeds), successes=int(ok.sum()),
              rate=float(ok.mean()), mean_steps=float(steps[ok].mean()) if ok.any() else float("nan"),
              failed=seeds[~ok].tolist(), wall_s=time.time() - t0, by_object=_by_object(task_name, choice, ok))


def _by_object(task_name: str, choice: np.ndarray, ok: np.ndarray) -> dict:
  """``{object: (successes, episodes)}`` for the humanoid tasks (choice slot 0), else empty."""
  if tasks.get_task(task_name).family != "humanoid":
    return {}
  return {o: (int(ok[choice[:, 0] == k].sum()), int((choice[:, 0] == k).sum()))
          for k, o in enumerate(HUMANOID_OBJECTS)}


def table(rows: list[dict], rate_format: str = ".1%") -> str:
  """A markdown table of :func:`success_rate` rows (a per-object column when any row has one)."""
  by_obj = any(r.get("by_object") for r in rows)
  lines = ["| embodiment | task | episodes | successes | rate | mean steps |" + (" per object |" if by_obj else ""),
           "|---|---|---:|---:|---:|---:|" + ("---|" if by_obj else "")]
  for r in rows:
    cell = ", ".join(f"{o} {k}/{n}" for o, (k, n) in r.get("by_object", {}).items())
    lines.append(f"| {r['embodiment']} | {r['task']} | {r['episodes']} | {r['successes']} | "
                 f"{format(r['rate'], rate_format)} | {r['mean_steps']:.1f} |" + (f" {cell} |" if by_obj else ""))
  return "\n".join(lines)
