"""Benchmark: FK + site Jacobians and translate(), JAX vs MuJoCo C, one table.

For each embodiment (and for all of them stacked, vmapped in one call) this
measures anchor-site FK + Jacobian evaluations per second at batch sizes
1 … 65,536 on the default JAX device, beside MuJoCo C in the same process
(``mj_kinematics`` + ``mj_jacSite`` for every anchor site, in a Python loop
over samples: the natural single-threaded baseline), and the ratio. Then
``translate`` calls per second, single and batched.

    python experiments/bench_geometry.py [--max-batch 65536] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import ucag_jax
from ucag_jax import anchors as A
from ucag_jax import embodiments
from ucag_jax import kinematics as K
from ucag_jax import translation as TR

ROBOTS = ["panda", "aloha", "arx", "gr1", "human_hand"]


def _time(fn, *args, min_time=0.3, max_reps=200):
  out = fn(*args)
  jax.block_until_ready(out)  # compile + warm up
  out = fn(*args)
  jax.block_until_ready(out)
  reps, t0 = 0, time.perf_counter()
  while True:
    jax.block_until_ready(fn(*args))
    reps += 1
    dt = time.perf_counter() - t0
    if dt > min_time or reps >= max_reps:
      return dt / reps


def _c_rate(name, n=2000):
  emb = embodiments.get(name)
  m = emb.model()
  d = mujoco.MjData(m)
  sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in A.anchor_site_names(emb)]
  jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
  rng = np.random.default_rng(0)
  qs = rng.uniform(-1, 1, (n, m.nq))
  t0 = time.perf_counter()
  for i in range(n):
    d.qpos[:] = qs[i]
    mujoco.mj_kinematics(m, d)
    for s in sites:
      mujoco.mj_jacSite(m, d, jp, jr, s)
  return n / (time.perf_counter() - t0)


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--max-batch", type=int, default=65536)
  ap.add_argument("--json", default=None)
  args = ap.parse_args()
  dev = jax.devices()[0]
  print(f"# bench_geometry  device={dev.device_kind} ({dev.platform})  jax={jax.__version__}  "
        f"mujoco={mujoco.__version__}  host={platform.processor() or platform.machine()}  dtype=float32")
  batches = [b for b in (1, 16, 256, 4096, 65536, 1048576) if b <= args.max_batch]
  geoms = {n: A.robot_geometry(n) for n in ROBOTS}
  rows = []
  c_rates = {n: _c_rate(n) for n in ROBOTS}
  print("\n## FK + Jacobian of all anchor sites (evaluations/s)\n")
  print("| embodiment | J | sites | " + " | ".join(f"B={b}" for b in batches) + " | MuJoCo C | best ratio |")
  print("|---|---|---|" + "---|" * len(batches) + "---|---|")
  for n in ROBOTS:
    chain = geoms[n].chain  # numpy, closed over: static topology (the usual use)
    f = jax.jit(jax.vmap(lambda q, c=chain: K.fk_and_jacobian(c, q)))
    rates = []
    for b in batches:
      q = jax.random.uniform(jax.random.PRNGKey(b), (b, chain.nq), minval=-1.0, maxval=1.0)
      rates.append(b / _time(f, q))
    best = max(rates)
    rows.append({"embodiment": n, "rates": dict(zip(batches, rates)), "c_rate": c_rates[n]})
    print(f"| {n} | {chain.nq} | {chain.num_sites} | " + " | ".join(f"{r:,.0f}" for r in rates)
          + f" | {c_rates[n]:,.0f} | {best / c_rates[n]:,.1f}x |")

  # All five stacked: one vmapped call over (embodiment, batch); the chains
  # are data here (traced), so the tree walk is a fori_loop.
  stacked = jax.tree_util.tree_map(jnp.asarray, A.stack_geometries([geoms[n] for n in ROBOTS]).chain)
  E, nq = len(ROBOTS), stacked.q_valid.shape[-1]
  fk_st = jax.jit(jax.vmap(jax.vmap(K.fk_and_jacobian, in_axes=(None, 0)), in_axes=(0, 0)))
  rates = []
  for b in batches:
    per = max(1, b // E)
    q = jax.random.uniform(jax.random.PRNGKey(b), (E, per, nq), minval=-1.0, maxval=1.0)
    rates.append(E * per / _time(fk_st, stacked, q))
  c_mix = len(ROBOTS) / sum(1.0 / c_rates[n] for n in ROBOTS)
  rows.append({"embodiment": "stacked", "rates": dict(zip(batches, rates)), "c_rate": c_mix})
  print(f"| all 5 stacked | {nq} (pad) | {stacked.num_sites} | " + " | ".join(f"{r:,.0f}" for r in rates)
        + f" | {c_mix:,.0f} | {max(rates) / c_mix:,.1f}x |")

  # translate: anchor Jacobian given, chunk of 30 steps.
  print("\n## translate(g, state, T, J), H = 30 (calls/s)\n")
  geom = geoms["gr1"]
  state = jnp.zeros(80, jnp.float32)
  J = TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom).astype(jnp.float32)
  T = jnp.eye(4, dtype=jnp.float32)
  tr = jax.jit(jax.vmap(lambda g, s, T_, J_: ucag_jax.translate(g, s, T_, J_, robot=geom),
                        in_axes=(0, None, None, None)))
  tr1 = jax.jit(lambda g, s, T_, J_: ucag_jax.translate(g, s, T_, J_, robot=geom))
  print("| batch | calls/s |")
  print("|---|---|")
  g1 = jnp.full((30, 30), 0.01, jnp.float32)
  single = 1.0 / _time(tr1, g1, state, T, J)
  print(f"| 1 (unbatched) | {single:,.0f} |")
  trows = {"1": single}
  for b in [b for b in batches if b > 1 and b <= 65536]:
    g = jnp.full((b, 30, 30), 0.01, jnp.float32)
    r = b / _time(tr, g, state, T, J)
    trows[str(b)] = r
    print(f"| {b} | {r:,.0f} |")
  if args.json:
    with open(args.json, "w") as f:
      json.dump({"device": dev.device_kind, "fk": rows, "translate": trows}, f, indent=1)


if __name__ == "__main__":
  main()
