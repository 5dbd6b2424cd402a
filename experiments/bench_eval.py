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

  python experiments/bench_eval.py --suite-time all [--ckpt assets/checkpoints/reference.npz] [--episodes 50]

times whole suites as ``make eval-mjx FULL=1 ONE_BATCH=1`` runs them, with a checkpoint's policy (its
recorded mode): each embodiment's items as one batch (``batch.evaluate_suite``, ``--chunk`` episodes a
call), run twice in this process. The first run pays the compiles (counted, with their seconds); the
second is the suite after compile. Per embodiment and in total: episodes, env steps (episodes x the
family's full length), both walls, env steps/s after compile, successes of both runs (equal: the
seeds fix every episode). ``--suite-per-item SUITES`` also runs those suites' items one at a time
(``rollout.evaluate``) on the same seeds and says whether the success counts match. ``--report-dir
DIR`` writes the warm run's per-item table there (``report.md``, ``rows.json``, the eval CLI's format).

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
from ucag_jax.eval import report as report_lib
from ucag_jax.policy import config, model
from ucag_jax.sim import envs, tasks
from ucag_jax.train import checkpoint as ckpt_lib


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
  ap.add_argument("--episodes", type=int, default=None,
                  help="episodes per item (--suite-compare: default 2; --suite-time: 50)")
  ap.add_argument("--items", type=int, default=None, help="--suite-compare: only the first N items")
  ap.add_argument("--chunk", type=int, default=batch_lib.DEFAULT_CHUNK, help="--suite-compare/-time: episodes per call")
  ap.add_argument("--suite-time", default=None, metavar="SUITES",
                  help="full suites with a checkpoint, one batch per embodiment, cold and warm (docstring)")
  ap.add_argument("--ckpt", default="assets/checkpoints/reference.npz", help="--suite-time: the policy")
  ap.add_argument("--suite-per-item", default=None, metavar="SUITES",
                  help="--suite-time: also run these suites per item and compare success counts")
  ap.add_argument("--report-dir", default=None, metavar="DIR",
                  help="--suite-time: write the warm run's per-item table there (report.md, rows.json), "
                       "as python -m ucag_jax.eval does")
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
  if a.suite_time:
    return suite_time(a, backend)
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
  a.episodes = a.episodes or 2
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


def suite_time(a, backend):
  """Whole suites with a checkpoint's policy, one batch per embodiment, run cold then warm."""
  params, cfg, path = policies.load_checkpoint(a.ckpt)
  rec = (ckpt_lib.read_meta(path).get("config") or {}).get("eval_mode", {})
  mode = rec.get("mode", "learned") if isinstance(rec, dict) else "learned"  # as `python -m ucag_jax.eval` does
  pol = policies.LearnedPolicy(params, cfg, mode, k=a.k)
  n_ep = a.episodes or suites.FULL_EPISODES
  named = [(s.name, i) for s in suites.resolve(a.suite_time) for i in s.items][:a.items]
  items = [i for _, i in named]
  groups = batch_lib.by_embodiment(items)
  print(f"backend {backend}, device {jax.devices()[0].device_kind}, checkpoint {path} ({mode}, {cfg.image_size}px, "
        f"k={a.k}), suites {a.suite_time}: {len(items)} items x {n_ep} episodes, chunk {a.chunk}")
  print("| embodiment | items | episodes | env steps | XLA compiles | compile s | cold wall s | warm wall s "
        "| env steps/s (warm) | successes cold / warm |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
  counter = _timing.Compiles()
  tot = dict(items=0, episodes=0, steps=0, n=0, cs=0.0, cold=0.0, warm=0.0, ok=[0, 0])
  one_ok, finals = {}, {}
  for emb, its in groups.items():
    env = batch_lib.suite_env(emb, backend=backend, image_size=cfg.image_size)
    walls, oks = [], []
    for run in range(2):
      counter.start()
      t0 = time.perf_counter()
      res = batch_lib.evaluate_suite(env, pol, its, n_ep, chunk_size=a.chunk)
      walls.append(time.perf_counter() - t0)
      oks.append([int(r.success.sum()) for r in res])
      if run == 0:
        n_comp, comp_s = counter.n, counter.s
    one_ok.update({(it.embodiment, it.task, str(it.perturbation)): ok for it, ok in zip(its, oks[1])})
    for it, r in zip(its, res):
      finals[id(it)] = (int(r.success.sum()), int(r.final_success.sum()), walls[1] / len(its))
    steps = sum(n_ep * rollout.MAX_STEPS[tasks.get_task(it.task).family] for it in its)
    print(f"| {emb} | {len(its)} | {len(its) * n_ep} | {steps} | {n_comp} | {comp_s:.1f} | {walls[0]:.1f} "
          f"| {walls[1]:.1f} | {steps / walls[1]:,.0f} | {sum(oks[0])} / {sum(oks[1])} |", flush=True)
    for k, v in dict(items=len(its), episodes=len(its) * n_ep, steps=steps, n=n_comp, cs=comp_s,
                     cold=walls[0], warm=walls[1]).items():
      tot[k] += v
    tot["ok"] = [tot["ok"][0] + sum(oks[0]), tot["ok"][1] + sum(oks[1])]
  print(f"| **all** | {tot['items']} | {tot['episodes']} | {tot['steps']} | {tot['n']} | {tot['cs']:.1f} "
        f"| {tot['cold']:.1f} | {tot['warm']:.1f} | {tot['steps'] / max(tot['warm'], 1e-9):,.0f} "
        f"| {tot['ok'][0]} / {tot['ok'][1]} |")
  if a.report_dir:
    rows = []
    for name, it in named:
      ok, final, sec = finals[id(it)]
      rows.append(report_lib.Row(name, it.embodiment, it.task, it.family, ok, n_ep, final, sec))
    meta = {"checkpoint": str(path), "mode": mode, "backend": backend, "device": jax.devices()[0].device_kind,
            "episodes per item": n_ep, "k (steps per chunk)": a.k, "image size": cfg.image_size,
            "batching": f"one batch per embodiment, chunk {a.chunk} (the warm run of bench_eval.py --suite-time)"}
    print(f"per-item table: {report_lib.write_report(a.report_dir, rows, meta)}")
  if a.suite_per_item:
    same, n = True, 0
    t0 = time.perf_counter()
    for it in [i for s in suites.resolve(a.suite_per_item) for i in s.items]:
      key = (it.embodiment, it.task, str(it.perturbation))
      if key not in one_ok:
        continue
      env = envs.Env(it.embodiment, tasks.get_task(it.task), backend=backend, image_size=cfg.image_size)
      ok = int(rollout.evaluate(env, pol, it.seeds(n_ep), perturbation=it.perturbation).success.sum())
      same &= ok == one_ok[key]
      n += 1
      print(f"per item {it.embodiment} {it.task} {it.perturbation}: {ok} (one batch {one_ok[key]})", flush=True)
    print(f"per-item success counts equal the one batch's on {n} items: {same} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
  main()
