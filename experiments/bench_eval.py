"""Closed-loop evaluation throughput: env steps/s with rendering and the policy, episodes per hour.

  python experiments/bench_eval.py [--batches 1,4,16] [--backend c|mjx] [--steps 40] [--size 32]

CPU: the C backend at batch 1..16; GPU: MJX at 256.. (``--backend mjx --batches 256,1024``).
A fresh policy of ``--config`` (throughput does not depend on its weights); the first run
of each batch size is a warm-up (compile) and is not timed. Columns: ``env steps/s`` is the
whole ``rollout.evaluate`` call (host-side reset and setup included); ``reset s`` is that host
setup (``rollout.start``) timed on its own afterwards, and ``loop env steps/s`` the closed loop
without it (what a longer episode approaches).
"""

import argparse
import time

import jax

from ucag_jax.eval import policies, rollout
from ucag_jax.policy import config, model
from ucag_jax.sim import envs, tasks


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--batches", default=None)
  ap.add_argument("--backend", default=None, choices=("c", "mjx"))
  ap.add_argument("--steps", type=int, default=40)
  ap.add_argument("--size", type=int, default=32)
  ap.add_argument("--k", type=int, default=5)
  ap.add_argument("--config", default="tiny", help="policy preset (fresh weights): tiny | base")
  ap.add_argument("--set", nargs="*", default=[], help="PolicyConfig overrides key=value (e.g. prior=analytic)")
  a = ap.parse_args()
  backend = a.backend or envs.default_backend()
  batches = [int(b) for b in (a.batches or ("1,4,16" if backend == "c" else "256,1024")).split(",")]
  cfg = config.get_config(a.config, image_size=a.size, **config.parse_overrides(a.set))
  params = model.init_policy(jax.random.PRNGKey(0), cfg)
  env = envs.Env("panda", tasks.get_task("pick_cube"), backend=backend, image_size=a.size)
  pol = policies.LearnedPolicy(params, cfg, "learned", k=a.k)
  ep_len = rollout.MAX_STEPS["single_arm"]
  print(f"backend {backend}, device {jax.devices()[0].device_kind}, {a.config} policy {' '.join(a.set)}, {a.size}px x "
        f"{len(env.camera_ids)} views, k={a.k}, {a.steps} steps timed, episode = {ep_len} steps")
  print("| batch | env steps/s | episodes/hour | reset s | loop env steps/s |\n|---:|---:|---:|---:|---:|")
  for B in batches:
    seeds = list(range(B))
    rollout.evaluate(env, pol, seeds, max_steps=a.steps)  # warm-up (compile; MJX compiles per scan length)
    t0 = time.perf_counter()
    rollout.evaluate(env, pol, seeds, max_steps=a.steps)
    dt = time.perf_counter() - t0
    sps = B * a.steps / dt
    t0 = time.perf_counter()
    jax.block_until_ready(rollout.start(env, seeds)[0])
    t_reset = time.perf_counter() - t0
    loop_sps = B * a.steps / max(dt - t_reset, 1e-9)
    print(f"| {B} | {sps:.1f} | {3600 * sps / ep_len:.0f} | {t_reset:.1f} | {loop_sps:.1f} |", flush=True)


if __name__ == "__main__":
  main()
