"""Benchmark: translate's 14x14 factorisation in jnp ops (today) against jaxlib's LAPACK kernels (before).

    python experiments/bench_factor.py [--batches 1,64,128,1024,4096] [--lapack-max-batch 128]

``translate`` factors a 14x14 damped Gram matrix per call (per step when the steps keep different
rows). It used ``lax.linalg.cholesky`` and ``triangular_solve``; on a CPU those are jaxlib's LAPACK
kernels, which deadlocked at about 150 vmapped calls on this 2-core machine (see
``ucag_jax/translation.py``). Today's version is a ``fori_loop`` of elementwise ops. For each batch
size this times, in one process on the same inputs (gr1, H = 30, a motion mask whose rows differ
between steps, so both branches run), both versions: the XLA compile of the vmapped, jitted call
(seconds) and one call (µs, best of 10 windows of 20 calls), with the ratio. ("jnp" is the loop
``translate`` uses on a CPU; on a GPU ``translate`` itself keeps LAPACK's place, ``lax.linalg``.) The LAPACK version is
run only up to ``--lapack-max-batch`` on a CPU (above it, it may hang there); on a GPU it runs at
every size.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors as A
from ucag_jax import translation as TR


def _lapack_cholesky(M):
  return jax.lax.linalg.cholesky(M, symmetrize_input=False)


def _lapack_cho_solve(L, b):
  y = jax.lax.linalg.triangular_solve(L, b, left_side=True, lower=True)
  return jax.lax.linalg.triangular_solve(L, y, left_side=True, lower=True, transpose_a=True)


IMPLS = {"jnp (today)": (TR._cholesky_loop, TR._cho_solve_loop), "LAPACK (before)": (_lapack_cholesky, _lapack_cho_solve)}
TODAY = (TR._cholesky, TR._cho_solve)


def _build(impl, geom, B):
  """Compile the vmapped translate with ``impl``'s factorisation; returns (fn, args, compile s)."""
  TR._cholesky, TR._cho_solve = IMPLS[impl]
  try:
    state = jnp.zeros(80, jnp.float32)
    J = TR.anchor_jacobian(geom.chain, A.chain_q(geom, state), geom).astype(jnp.float32)
    T = jnp.eye(4, dtype=jnp.float32)
    m = jnp.ones((30, 30), bool).at[20:].set(False).at[5, 3].set(False)
    g = jnp.full((B, 30, 30), 0.01, jnp.float32) * (1 + jnp.arange(B, dtype=jnp.float32) / B)[:, None, None]
    fn = jax.jit(jax.vmap(lambda g_, s, T_, J_, m_: TR.translate(g_, s, T_, J_, robot=geom, motion_mask=m_),
                          in_axes=(0, None, None, None, None)))
    args = (g, state, T, J, m)
    t0 = time.perf_counter()
    fn = fn.lower(*args).compile()
    return fn, args, time.perf_counter() - t0
  finally:
    TR._cholesky, TR._cho_solve = TODAY


def _best_us(fn, args, calls=20, windows=10):
  jax.block_until_ready(fn(*args))
  best = np.inf
  for _ in range(windows):
    t0 = time.perf_counter()
    for _ in range(calls):
      out = fn(*args)
    jax.block_until_ready(out)
    best = min(best, (time.perf_counter() - t0) / calls)
  return best * 1e6


def main():
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--batches", default="1,64,128,1024,4096")
  ap.add_argument("--lapack-max-batch", type=int, default=128, help="CPU: largest batch the LAPACK version runs")
  a = ap.parse_args()
  geom = A.robot_geometry("gr1")
  cpu = jax.devices()[0].platform == "cpu"
  # One output agreement check first: the two factorisations give the same commands.
  (f0, args0, _), (f1, _, _) = (_build(k, geom, 4) for k in ("jnp (today)", "LAPACK (before)"))
  diff = max(float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
             for x, y in zip(jax.tree_util.tree_leaves(f0(*args0)), jax.tree_util.tree_leaves(f1(*args0))))
  print(f"device {jax.devices()[0].device_kind}; gr1, H = 30, float32; max |jnp - LAPACK| over the outputs "
        f"at B = 4: {diff:.2e}\n")
  print("| batch | compile s, jnp | compile s, LAPACK | call µs, jnp | call µs, LAPACK | call LAPACK / jnp |")
  print("|---:|---:|---:|---:|---:|---:|")
  for B in (int(b) for b in a.batches.split(",")):
    fn, args, c_new = _build("jnp (today)", geom, B)
    t_new = _best_us(fn, args)
    if cpu and B > a.lapack_max_batch:
      print(f"| {B} | {c_new:.2f} | — | {t_new:,.0f} | not run (may deadlock on a CPU) | — |", flush=True)
      continue
    fn, args, c_old = _build("LAPACK (before)", geom, B)
    t_old = _best_us(fn, args)
    print(f"| {B} | {c_new:.2f} | {c_old:.2f} | {t_new:,.0f} | {t_old:,.0f} | {t_old / t_new:.2f}x |", flush=True)


if __name__ == "__main__":
  main()
