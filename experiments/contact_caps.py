"""Do MJX's contact caps drop touching contacts? Active contacts (dist < 0) of MJX collision on the states
of C expert episodes, for the scenes' settings uncapped and with each (max_geom_pairs, max_contact_points).

    python experiments/contact_caps.py --embodiments panda,aloha,gr1 --seeds 5 --caps 24/48,24/32,48/48

Per task: states, the most / p99 / mean active contacts uncapped, and per cap the share of states that
lose any active contact and the most lost (``experiments/results/bench_contacts_cpu.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from ucag_jax import experts
from ucag_jax.experts import rollout
from ucag_jax.sim import envs, tasks
from ucag_jax.sim.scenes import compose


def episode_qpos(emb: str, task: str, n_seeds: int) -> np.ndarray:
  """``(N, nq)`` qpos of every frame of the expert's episodes on seeds 0..n_seeds-1 (C backend)."""
  env = envs.Env(emb, tasks.get_task(task), backend="c", image_size=8)
  seeds = np.arange(n_seeds)
  res = rollout.run(env, rollout.seed_keys(seeds), record=True, seeds=seeds)
  q = res.frames["qpos"]
  return np.concatenate([q[b, :res.n_frames[b]] for b in range(n_seeds)])


def active_counter(emb: str, contacts: compose.ContactSettings):
  """A jitted ``(N, nq) -> (N,)`` count of active MJX contacts under these settings."""
  mx = mjx.put_model(compose.compile_model(emb, contacts))
  d0 = mjx.make_data(mx)

  def one(q):
    d = mjx.collision(mx, mjx.kinematics(mx, d0.replace(qpos=q)))
    return jnp.sum(d._impl.contact.dist < 0)

  return jax.jit(jax.vmap(one))


def main():
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("--embodiments", default="panda,aloha,gr1")
  ap.add_argument("--seeds", type=int, default=5)
  ap.add_argument("--caps", default="24/48,24/32,48/48", help="max_geom_pairs/max_contact_points, comma-separated")
  args = ap.parse_args()
  caps = [(-1, -1)] + [tuple(int(x) for x in c.split("/")) for c in args.caps.split(",")]
  for emb in args.embodiments.split(","):
    names = [t.name for t in tasks.tasks_for(emb) if experts.has_plan(t.name, emb)]
    qs = [episode_qpos(emb, n, args.seeds) for n in names]
    counts = {}
    for gp, cp in caps:
      t0 = time.time()
      f = active_counter(emb, dataclasses.replace(compose.CONTACTS, max_geom_pairs=gp, max_contact_points=cp))
      counts[gp, cp] = [np.concatenate([np.asarray(f(jnp.asarray(c, jnp.float32)))
                                        for c in np.array_split(q, max(1, len(q) // 2000))]) for q in qs]
      print(f"{emb} caps {gp}/{cp}: {time.time() - t0:.0f} s", flush=True)
    for i, n in enumerate(names):
      a = counts[-1, -1][i]
      line = f"  {emb}/{n}: states {len(a)} active max {a.max()} p99 {np.percentile(a, 99):.0f} mean {a.mean():.1f}"
      for c in caps[1:]:
        lost = a - counts[c][i]
        line += f" | {c[0]}/{c[1]}: states losing {np.mean(lost > 0) * 100:.2f} %, most lost {lost.max()}"
      print(line, flush=True)


if __name__ == "__main__":
  main()
