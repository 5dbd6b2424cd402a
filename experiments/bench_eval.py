"""Closed-loop evaluation throughput: env steps/s with rendering and the policy, episodes per hour.

  python experiments/bench_eval.py [--batches 1,4,16] [--backend c|mjx] [--steps 40] [--size 32]

CPU: the C backend at batch 1..16; GPU: MJX at 256.. (``--backend mjx --batches 256,1024``).
A fresh policy of ``--config`` (throughput does not depend on its weights); the first run
of each batch size is a warm-up (compile) and is not timed. Columns: ``env steps/s`` is the
whole ``rollout.evaluate`` call (host-side reset and setup included); ``reset s`` is that host
setup (``rollout.start``) timed on its own afterwards, and ``loop env steps/s`` the closed loop
without it (what a longer episode approaches).

  python experiments/bench_eval.py --suite-compare single_arm,perturb [--episodes 2] [--steps 10] [--items N]

compares, on the same items and seeds, the per-item path (``rollout.evaluate`` per item) with one batch
per embodiment (``batch.evaluate_suite``, ``--chunk`` episodes per call): XLA compiles counted
(``/jax/core/compile/backend_compile_duration`` events) and their seconds, wall seconds (the first run
of each path in this process, compiles included: what a fresh process pays; with
``JAX_COMPILATION_CACHE_DIR`` set a second process loads them instead), and the success counts, which
must agree.

  python experiments/bench_eval.py --breakdown [--backend mjx] [--batches 4096,16384] [--json out.json]
  python experiments/bench_eval.py --gpu-defaults [--json out.json]     # the GPU run, under ~8 min
  python experiments/bench_eval.py --breakdown --backend c --batches 2 --size 16 --config tiny \
      --max-steps 10 --c-procs 2 --c-batch 2 --c-seconds 10                # a CPU smoke run, < 3 min

times apart, for each batch size B, on full-length episodes (the task's ``max_steps``; ``--max-steps``
shortens them for a smoke run and the output says so), each piece compiled ahead (lower + compile,
reported apart) and timed warm to ``block_until_ready``: the reset (``rollout.start``: the device
reset of B episodes and its host part), render (the batched observation of B envs, every view),
policy (``act`` on B observations), physics (k control steps of B envs, ``N_SUBSTEPS`` physics
substeps each) and, on MJX, the episode's compile; then one ``rollout.evaluate`` call end to end,
its reset, setup and loop timed inside it (``timings=``), with the XLA compiles it triggered counted
(0 when the ahead-of-time compiles served it). Per component: its seconds per episode, its share of
the end-to-end time, its own throughput, and the env steps/s it alone would allow (the ceiling it
sets; share = end-to-end rate / that ceiling). The baseline in the same run: the C backend on every
core of this host (``--c-procs``, default one process per core, each pinned to its core with one
XLA thread and one MuJoCo thread, ``--c-batch`` episodes per call), every process running
full-length episodes end to end (reset included) after a warm-up, until ``--c-seconds`` have
passed: env steps/s and episodes/hour of all of them together (total steps / wall from the common
start to the last finish); it runs first, so every run has it. ``--budget-s`` bounds the whole run:
a batch size, or its end-to-end call, is skipped (and the table says so) when what is left would not
cover it. With ``JAX_COMPILATION_CACHE_DIR`` set a second run loads the compiles. The
end-to-end call is the compiled episode's first run (a warm run first would cost a second full
episode). On a CPU use ``--backend c``: MJX there compiles for minutes (~8 min in all at B = 2 on the
loaded 2-core CPU).
"""

import argparse
import time

import jax

import _timing
import _eval_breakdown as breakdown_lib
from ucag_jax.eval import batch as batch_lib
from ucag_jax.eval import policies, rollout, suites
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
  ap.add_argument("--suite-compare", default=None, metavar="SUITES",
                  help="per-item vs one batch per embodiment on these suites (see the module docstring)")
  ap.add_argument("--episodes", type=int, default=2, help="--suite-compare: episodes per item")
  ap.add_argument("--items", type=int, default=None, help="--suite-compare: only the first N items")
  ap.add_argument("--chunk", type=int, default=batch_lib.DEFAULT_CHUNK, help="--suite-compare: episodes per call")
  breakdown_lib.add_args(ap)
  a = ap.parse_args()
  if a.c_worker:
    return breakdown_lib.c_worker(a.c_worker)
  if a.gpu_defaults:
    breakdown_lib.apply_gpu_defaults(a, ap)
  backend = a.backend or envs.default_backend()
  if a.breakdown:
    return breakdown_lib.run(a, backend)
  if a.suite_compare:
    return suite_compare(a, backend)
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



def suite_compare(a, backend):
  """Per-item vs one batch per embodiment on the same items: compiles, wall, success counts."""
  cfg = config.get_config(a.config, image_size=a.size, **config.parse_overrides(a.set))
  pol = policies.LearnedPolicy(model.init_policy(jax.random.PRNGKey(0), cfg), cfg, "learned", k=a.k)
  items = [i for s in suites.resolve(a.suite_compare) for i in s.items][:a.items]
  n_emb = len(batch_lib.by_embodiment(items))
  print(f"backend {backend}, device {jax.devices()[0].device_kind}, {a.config} policy, {a.size}px, k={a.k}, "
        f"suites {a.suite_compare}: {len(items)} items on {n_emb} embodiment(s) x {a.episodes} episodes, "
        f"{a.steps} steps, chunk {a.chunk}")
  print("| path | calls | XLA compiles | compile s | wall s | successes |\n|---|---:|---:|---:|---:|---:|")
  counter = _timing.Compiles()
  counter.start()
  t0 = time.perf_counter()
  per = []
  for it in items:
    env = envs.Env(it.embodiment, tasks.get_task(it.task), backend=backend, image_size=a.size)
    per.append(rollout.evaluate(env, pol, it.seeds(a.episodes), perturbation=it.perturbation, max_steps=a.steps))
  wall = time.perf_counter() - t0
  per_ok = [int(r.success.sum()) for r in per]
  print(f"| per item | {len(items)} | {counter.n} | {counter.s:.1f} | {wall:.1f} | {sum(per_ok)} |", flush=True)
  counter.start()
  t0 = time.perf_counter()
  one_ok, calls = [0] * len(items), 0
  groups: dict = {}
  for n, it in enumerate(items):
    groups.setdefault(it.embodiment, []).append(n)
  for emb, idx in groups.items():
    env = batch_lib.suite_env(emb, backend=backend, image_size=a.size)
    res = batch_lib.evaluate_suite(env, pol, [items[n] for n in idx], a.episodes, max_steps=a.steps,
                                   chunk_size=a.chunk)
    for n, r in zip(idx, res):
      one_ok[n] = int(r.success.sum())
    calls += len(batch_lib.chunks(len(idx) * a.episodes, a.chunk))
  wall = time.perf_counter() - t0
  print(f"| one batch per embodiment | {calls} | {counter.n} | {counter.s:.1f} | {wall:.1f} | {sum(one_ok)} |")
  print(f"success counts per item equal: {per_ok == one_ok}")


if __name__ == "__main__":
  main()
