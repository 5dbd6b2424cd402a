"""``bench_eval.py --breakdown``: the closed loop timed apart, and the C backend on every core as the baseline.

See ``bench_eval.py``'s docstring for what is timed and how. Pure arithmetic (:func:`split`,
:func:`c_summary`) is apart from the timing so a test can check it.

Shapes: B environments, K views, k executed steps per re-plan, n_plan re-plans per episode.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import _timing
from ucag_jax import experts
from ucag_jax import families
from ucag_jax.data import generate
from ucag_jax.eval import policies, rollout
from ucag_jax.eval import reset as reset_lib
from ucag_jax.policy import config, model
from ucag_jax.sim import envs, tasks

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: What ``--gpu-defaults`` sets (one H100/H200 of a 16-core host, under ~8 min in one call).
GPU_DEFAULTS = dict(backend="mjx", batches="4096,16384", config="base", size=64, c_batch=8, c_seconds=45.0,
                    budget_s=480.0)
C_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false " if generate.cpu_fusion_flag_known() else "") + (
    "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")


def add_args(ap):
  ap.add_argument("--breakdown", action="store_true", help="time reset/render/policy/physics/loop apart (docstring)")
  ap.add_argument("--gpu-defaults", action="store_true", help="--breakdown with the GPU defaults (where not given): "
                  + ", ".join(f"{k}={v}" for k, v in GPU_DEFAULTS.items()))
  ap.add_argument("--task", default="pick_cube")
  ap.add_argument("--embodiment", default="panda")
  ap.add_argument("--max-steps", type=int, default=None, help="--breakdown: episode length (default: the task's)")
  ap.add_argument("--min-time", type=float, default=0.5, help="--breakdown: seconds each component is timed")
  ap.add_argument("--budget-s", type=float, default=None, help="--breakdown: wall budget of the whole run")
  ap.add_argument("--json", default=None, help="--breakdown: write the results here")
  ap.add_argument("--c-procs", type=int, default=None, help="C baseline processes (default: one per core; 0: none)")
  ap.add_argument("--c-batch", type=int, default=8, help="C baseline: episodes per process and call")
  ap.add_argument("--c-seconds", type=float, default=60.0, help="C baseline: run until this many seconds pass")
  ap.add_argument("--c-worker", default=None, help=argparse.SUPPRESS)


def apply_gpu_defaults(a, ap):
  """``--breakdown`` with :data:`GPU_DEFAULTS` for every option left at its parser default (so
  ``--gpu-defaults --batches 16384`` runs that batch alone)."""
  a.breakdown = True
  for k, v in GPU_DEFAULTS.items():
    if getattr(a, k) == ap.get_default(k):
      setattr(a, k, v)


def make_policy(cfg_name, size, k, overrides=()):
  cfg = config.get_config(cfg_name, image_size=size, **config.parse_overrides(list(overrides)))
  return policies.LearnedPolicy(model.init_policy(jax.random.PRNGKey(0), cfg), cfg, "learned", k=k)


def episode_steps(env, k, max_steps=None):
  """``(n_steps, n_plan, full)``: the steps an episode runs (a multiple of k), its re-plans, and whether
  that is the task's full length."""
  full = families.get(env.task.family).max_steps
  n_plan = math.ceil(int(max_steps or full) / k)
  return n_plan * k, n_plan, n_plan * k >= full


# ---- arithmetic ------------------------------------------------------------------------------------
def split(B: int, k: int, n_plan: int, views: int, t: dict) -> dict:
  """Per-episode seconds, shares and ceilings of the components.

  Args:
    B, k, n_plan, views: batch, steps per re-plan, re-plans per episode, rendered views.
    t: seconds ``reset`` (one call of B episodes), ``render`` / ``policy`` / ``physics`` (one call:
      B observations, B forwards, k control steps of B envs); optional ``e2e`` (one end-to-end call).

  Returns:
    ``{"rows": [...], "parts_s", "e2e_s", "other_s"}``; each row: component, calls per episode,
    seconds per call and per episode, ``share`` of the end-to-end seconds (None without ``e2e``),
    its own throughput and unit, and ``alone_env_steps_per_s`` (B n_plan k / its seconds per episode).
    ``other_s`` = end to end - the parts (setup, transfers, dispatch; negative where the fused loop
    beats the parts run apart).
  """
  steps = B * n_plan * k
  e2e = t.get("e2e")
  own = {"reset": (B / t["reset"], "episodes/s"), "render": (B * views / t["render"], "images/s"),
         "policy": (B / t["policy"], "forwards/s"), "physics": (B * k / t["physics"], "control steps/s")}
  rows, parts = [], 0.0
  for name in ("reset", "render", "policy", "physics"):
    calls = 1 if name == "reset" else n_plan
    ep = calls * t[name]
    parts += ep
    rows.append(dict(component=name, calls=calls, per_call_s=t[name], episode_s=ep,
                     share=None if e2e is None else ep / e2e, throughput=own[name][0], unit=own[name][1],
                     alone_env_steps_per_s=steps / ep))
  return dict(rows=rows, parts_s=parts, e2e_s=e2e, other_s=None if e2e is None else e2e - parts,
              parts_env_steps_per_s=steps / parts, env_steps=steps)


def c_summary(done: list[dict]) -> dict:
  """The C baseline's totals from its workers' reports (``env_steps``, ``episodes``, ``t_start``, ``t_end``:
  wall clock): steps / (last end - first start)."""
  wall = max(d["t_end"] for d in done) - min(d["t_start"] for d in done)
  steps, eps = sum(d["env_steps"] for d in done), sum(d["episodes"] for d in done)
  return dict(procs=len(done), env_steps=steps, episodes=eps, wall_s=wall, env_steps_per_s=steps / wall,
              episodes_per_hour=3600.0 * eps / wall, successes=sum(d["successes"] for d in done))


# ---- one batch size ---------------------------------------------------------------------------------
def measure(env, pol, B: int, n_plan: int, min_time: float, deadline: float | None) -> dict:
  """Compile each piece ahead, time it warm, then one end-to-end ``evaluate`` (skipped past ``deadline``)."""
  k = pol.k
  seeds = np.arange(B)
  shard = functools.partial(rollout.shard_envs, n_envs=B)
  comp, t = {}, {}
  dr = reset_lib.for_env(env)
  _, comp["reset"] = _timing.compile_seconds(dr.fn, *reset_lib.EpisodeSpec.of(seeds).device_args())
  t["reset"] = _timing.seconds_per_call(lambda: rollout.start(env, seeds), min_time=min_time, max_reps=5)
  state, setup, _ = rollout.start(env, seeds)
  setup = shard(setup)
  observe = rollout.observe_fn(env, None)
  obs_args = (setup, *shard(tuple(jnp.asarray(x) for x in (state.qpos,) + tuple(env.poses(state)))))
  _, comp["render"] = _timing.compile_seconds(observe, *obs_args)
  t["render"] = _timing.seconds_per_call(observe, *obs_args, min_time=min_time)
  obs = observe(*obs_args)
  ctx = pol.init(env, state, obs, setup)
  act = rollout.act_fn(pol) if env.backend == "c" else jax.jit(pol.act)
  act_args = (ctx, obs, jnp.asarray(0, jnp.int32), experts.targets_80(env, jnp.asarray(state.ctrl)))
  _, comp["policy"] = _timing.compile_seconds(act, *act_args)
  t["policy"] = _timing.seconds_per_call(act, *act_args, min_time=min_time)
  chunk, mask = act(*act_args)
  if env.backend == "mjx":
    step = jax.vmap(env.step_one)

    def chunk_steps(s, chunk_, mask_):  # the episode's inner scan: k control steps of B envs
      return jax.lax.scan(lambda s_, j: (step(s_, chunk_[:, j], mask_), None), s, jnp.arange(k))[0]

    phys, st = jax.jit(chunk_steps), shard(state)
    _, comp["physics"] = _timing.compile_seconds(phys, st, chunk, mask)
    t["physics"] = _timing.seconds_per_call(lambda: phys(st, chunk, mask).qpos, min_time=min_time)
    del st
    run = rollout.episode_fn(env, pol, None, n_plan, k, 0)
    _, comp["episode"] = _timing.compile_seconds(run, shard(state), setup, ctx)
  else:  # C: the host loop of k env.step calls (mujoco.rollout, threaded), as evaluate runs them
    chunk_np, mask_np = np.asarray(chunk, np.float64), np.asarray(mask)

    def c_steps():
      s = state
      for j in range(k):
        s = env.step(s, chunk_np[:, j], mask_np)
      return s.qpos

    comp["physics"] = 0.0  # nothing ahead to compile (its success check compiles on the warm call)
    t["physics"] = _timing.seconds_per_call(c_steps, min_time=min_time)
  del state, setup, obs, ctx, obs_args, act_args, chunk, mask  # free the device before the end-to-end call
  res = dict(B=B, compile_s=comp, call_s=dict(t), e2e=None)
  estimate = t["reset"] + n_plan * (t["render"] + t["policy"] + t["physics"])
  res["e2e_estimate_s"] = estimate
  if deadline is not None and time.perf_counter() + 1.3 * estimate > deadline:
    res["skipped"] = f"end to end skipped: ~{estimate:.1f} s estimated, {max(deadline - time.perf_counter(), 0):.0f} s left"
    return res
  counter = _timing.Compiles().start()
  timings, t0 = {}, time.perf_counter()
  out = rollout.evaluate(env, pol, seeds, max_steps=n_plan * k, timings=timings)
  e2e = time.perf_counter() - t0
  counter.stop()
  res["e2e"] = dict(seconds=e2e, phases=timings, xla_compiles=counter.n, xla_compile_s=counter.s,
                    successes=int(out.success.sum()))
  return res


# ---- the C baseline ------------------------------------------------------------------------------
def c_worker(spec_json: str):
  """One baseline process: warm up, say READY, wait for GO (a wall-clock deadline), run full-length
  episodes end to end until the deadline, say DONE."""
  spec = json.loads(spec_json)
  if spec.get("cpu") is not None and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {spec["cpu"]})
  env = envs.Env(spec["embodiment"], tasks.get_task(spec["task"]), backend="c", image_size=spec["size"], nthread=1)
  pol = make_policy(spec["config"], spec["size"], spec["k"], spec["set"])
  b, n_steps = spec["batch"], spec["n_steps"]
  t0 = time.perf_counter()
  rollout.evaluate(env, pol, np.arange(b), max_steps=pol.k)  # compiles observe, act, success (one re-plan)
  print("READY " + json.dumps(dict(warm_s=time.perf_counter() - t0)), flush=True)
  deadline = json.loads(sys.stdin.readline())["deadline"]
  done = dict(env_steps=0, episodes=0, successes=0, rounds=0, t_start=time.time())
  while True:
    r0 = time.time()
    seeds = 1_000_000 * (spec["index"] + 1) + done["rounds"] * b + np.arange(b)
    out = rollout.evaluate(env, pol, seeds, max_steps=n_steps)
    done["rounds"] += 1
    done["episodes"] += b
    done["env_steps"] += b * out.n_steps
    done["successes"] += int(out.success.sum())
    if time.time() + (time.time() - r0) > deadline:
      break
  done["t_end"] = time.time()
  print("DONE " + json.dumps(done), flush=True)


def c_baseline(a, n_steps: int) -> dict:
  cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
  P = len(cpus) if a.c_procs is None else a.c_procs
  env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=C_XLA_FLAGS, OMP_NUM_THREADS="1",
             PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                                      if p]))
  env.pop("CUDA_VISIBLE_DEVICES", None)
  # Process 0 compiles first into a persistent compilation cache; the others then load its programs
  # (same shapes and flags) instead of all compiling at once on the same cores.
  cache = tempfile.TemporaryDirectory(prefix="bench_eval_c_cache_")
  env.setdefault("JAX_COMPILATION_CACHE_DIR", cache.name)
  env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
  procs, logs = [], []

  def launch(i):
    spec = dict(index=i, cpu=cpus[i % len(cpus)] if P <= len(cpus) else None, embodiment=a.embodiment, task=a.task,
                size=a.size, config=a.config, set=list(a.set), k=a.k, batch=a.c_batch, n_steps=n_steps)
    logs.append(tempfile.TemporaryFile(mode="w+"))
    procs.append(subprocess.Popen([sys.executable, str(pathlib.Path(__file__).with_name("bench_eval.py")),
                                   "--c-worker", json.dumps(spec)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=logs[-1], text=True, env=env))

  def line(i, tag):
    for ln in procs[i].stdout:
      if ln.startswith(tag + " "):
        return json.loads(ln[len(tag) + 1:])
    procs[i].wait()
    logs[i].seek(0)
    raise RuntimeError(f"C worker {i} exited ({procs[i].returncode}) before {tag}:\n{logs[i].read()[-3000:]}")

  t0 = time.perf_counter()
  launch(0)
  warm = [line(0, "READY")["warm_s"]]
  for i in range(1, P):
    launch(i)
  warm += [line(i, "READY")["warm_s"] for i in range(1, P)]
  warm_wall = time.perf_counter() - t0
  deadline = time.time() + a.c_seconds
  for p in procs:
    p.stdin.write(json.dumps(dict(deadline=deadline)) + "\n")
    p.stdin.flush()
  done = [line(i, "DONE") for i in range(P)]
  for p in procs:
    p.wait()
  cache.cleanup()
  out = c_summary(done)
  out.update(batch_per_proc=a.c_batch, warm_wall_s=warm_wall, warm_s=warm, cores=len(cpus),
             rounds=[d["rounds"] for d in done])
  return out


# ---- the run ------------------------------------------------------------------------------------
def _pct(part, whole):
  return "—" if part is None or not whole else f"{100 * part / whole:.1f}%"


def print_batch(r: dict, k: int, n_plan: int, views: int) -> None:
  B, t, comp = r["B"], r["call_s"], r["compile_s"]
  e2e = r["e2e"]
  s = split(B, k, n_plan, views, dict(t, **({"e2e": e2e["seconds"]} if e2e else {})))
  print(f"\n#### B = {B:,}: {n_plan} re-plans x {k} steps an episode, {s['env_steps']:,} env steps a batch\n")
  print("| component | compile s | per call ms | calls / episode | s / episode | share of end to end | own throughput "
        "| env steps/s if it alone ran |\n|---|---:|---:|---:|---:|---:|---:|---:|")
  names = {"reset": "reset (`rollout.start`, B episodes)", "render": f"render (`observe`, B envs x {views} views)",
           "policy": "policy (`act`, B observations)", "physics": f"physics ({k} control steps x {envs.N_SUBSTEPS} "
           "substeps, B envs)"}
  for row in s["rows"]:
    extra = (f" ({row['throughput'] * envs.N_SUBSTEPS:,.0f} substeps/s)" if row["component"] == "physics" else "")
    print(f"| {names[row['component']]} | {comp[row['component']]:.1f} | {1e3 * row['per_call_s']:,.1f} | "
          f"{row['calls']} | {row['episode_s']:.3f} | {_pct(row['share'], 1.0)} | "
          f"{row['throughput']:,.0f} {row['unit']}{extra} | {row['alone_env_steps_per_s']:,.0f} |")
  print(f"| sum of the four, run apart | {sum(comp[c] for c in ('reset', 'render', 'policy', 'physics')):.1f} | | | "
        f"{s['parts_s']:.3f} | {_pct(s['parts_s'], e2e and e2e['seconds'])} | | "
        f"{s['parts_env_steps_per_s']:,.0f} |")
  if e2e is None:
    print(f"\n{r.get('skipped', 'end to end not run')}")
    return
  ph, steps = e2e["phases"], s["env_steps"]
  ep_comp = f"{comp['episode']:.1f} (the episode)" if "episode" in comp else "— (host loop)"
  print(f"| loop (inside `evaluate`) | {ep_comp} | | 1 | {ph['loop']:.3f} | "
        f"{100 * ph['loop'] / e2e['seconds']:.1f}% | | {steps / ph['loop']:,.0f} |")
  print(f"| setup (first observation, `policy.init`) | | | 1 | {ph['setup']:.3f} | "
        f"{100 * ph['setup'] / e2e['seconds']:.1f}% | | |")
  print(f"| **end to end** (`rollout.evaluate`) | | | | **{e2e['seconds']:.3f}** | 100% | "
        f"{3600 * B / e2e['seconds']:,.0f} episodes/hour | **{steps / e2e['seconds']:,.0f}** |")
  print(f"\nInside `evaluate`: reset {ph['reset']:.3f} s, setup {ph['setup']:.3f} s, loop {ph['loop']:.3f} s; "
        f"other parts of the call (the parts' sum vs end to end) {s['other_s']:+.2f} s. XLA compiles during "
        f"the timed call: {e2e['xla_compiles']} ({e2e['xla_compile_s']:.1f} s). Successes {e2e['successes']}/{B} "
        "(fresh weights).", flush=True)


def run(a, backend):
  t_start = time.perf_counter()
  k = a.k
  pol = make_policy(a.config, a.size, k, a.set)
  env = envs.Env(a.embodiment, tasks.get_task(a.task), backend=backend, image_size=a.size)
  n_steps, n_plan, full = episode_steps(env, k, a.max_steps)
  views = len(env.camera_ids)
  batches = [int(b) for b in (a.batches or ("4096,16384" if backend == "mjx" else "4,16")).split(",")]
  dev = jax.devices()[0]
  cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
  c_on = a.c_procs != 0
  deadline = None if a.budget_s is None else t_start + a.budget_s
  head = dict(backend=backend, device=f"{dev.device_kind} ({dev.platform})", jax=jax.__version__, cpus=cpus,
              host=platform.processor() or platform.machine(), policy=a.config, set=list(a.set), size=a.size,
              views=views, k=k, n_steps=n_steps, n_plan=n_plan, full_length=full, task=f"{a.embodiment}/{a.task}",
              load_average_start=os.getloadavg()[0])
  print(f"# bench_eval --breakdown: {head['task']}, backend {backend} on {head['device']}, jax {jax.__version__}, "
        f"{a.config} policy (fresh weights) {' '.join(a.set)}, {a.size} px x {views} views, k = {k}, episodes of "
        f"{n_steps} steps" + ("" if full else " (SHORTENED: not the task's full length)") +
        f"; host {cpus} CPUs, load average {head['load_average_start']:.1f}")
  results = dict(head=head, batches=[], c=None)

  def save():
    if a.json:
      pathlib.Path(a.json).write_text(json.dumps(results, indent=1))

  if c_on:  # first: the baseline is in every run, and the budget's rest goes to the batch sizes
    print(f"\nC baseline: {a.c_procs or cpus} processes x {a.c_batch} episodes, {a.c_seconds:.0f} s ...", flush=True)
    try:
      results["c"] = c_baseline(a, n_steps)
      c = results["c"]
      print(f"C baseline: {c['env_steps_per_s']:,.0f} env steps/s, {c['episodes_per_hour']:,.0f} episodes/hour "
            f"({c['procs']} processes, warm-up {c['warm_wall_s']:.0f} s)", flush=True)
    except Exception as e:
      results["c"] = dict(failed=f"{type(e).__name__}: {str(e)[-2000:]}")
      print(f"C baseline failed: {results['c']['failed']}")
    save()
  for B in batches:
    if deadline is not None and results["batches"] and time.perf_counter() + _last_cost(results) > deadline:
      print(f"\n#### B = {B:,}: skipped, the budget would not cover it (~{_last_cost(results):.0f} s)")
      results["batches"].append(dict(B=B, skipped="budget"))
      continue
    t0 = time.perf_counter()
    try:
      r = measure(env, pol, B, n_plan, a.min_time, deadline)
    except Exception as e:  # e.g. out of device memory at the largest batch: report, go on
      msg = f"{type(e).__name__}: {str(e).splitlines()[0][:300] if str(e) else ''}"
      print(f"\n#### B = {B:,}: failed ({msg})", flush=True)
      results["batches"].append(dict(B=B, failed=msg))
      save()
      continue
    r["wall_s"] = time.perf_counter() - t0
    results["batches"].append(r)
    print_batch(r, k, n_plan, views)
    save()
  head["wall_s"] = time.perf_counter() - t_start
  head["load_average_end"] = os.getloadavg()[0]
  print_summary(results)
  save()


def _last_cost(results) -> float:
  """Seconds the next batch size needs at least to report its components: the last measured one's
  compiles (they hardly grow with B) and the components' timing (~30 s); its end to end is checked apart."""
  done = [r for r in results["batches"] if "compile_s" in r]
  return 1.1 * sum(done[-1]["compile_s"].values()) + 30.0 if done else 0.0


def print_summary(results) -> None:
  h = results["head"]
  print(f"\n### Summary ({h['task']}, {h['policy']} policy, {h['size']} px x {h['views']} views, episodes of "
        f"{h['n_steps']} steps{'' if h['full_length'] else ', SHORTENED'}; wall {h['wall_s']:.0f} s)\n")
  print("| engine | device | envs | env steps/s end to end | episodes/hour | loop env steps/s | reset s | "
        "compile s (sum, reported apart) |\n|---|---|---:|---:|---:|---:|---:|---:|")
  for r in results["batches"]:
    if "call_s" not in r:
      print(f"| {h['backend']} | {h['device']} | {r['B']:,} | {r.get('failed') or r.get('skipped')} | | | | |")
      continue
    e2e, steps, comp = r["e2e"], r["B"] * h["n_steps"], sum(r["compile_s"].values())
    if e2e is None:
      print(f"| {h['backend']} | {h['device']} | {r['B']:,} | not run ({r.get('skipped')}) | | | "
            f"{r['call_s']['reset']:.2f} | {comp:.1f} |")
      continue
    print(f"| {h['backend']} | {h['device']} | {r['B']:,} | {steps / e2e['seconds']:,.0f} | "
          f"{3600 * r['B'] / e2e['seconds']:,.0f} | {steps / e2e['phases']['loop']:,.0f} | "
          f"{e2e['phases']['reset']:.2f} | {comp:.1f} |")
  c = results["c"]
  if c is not None and "failed" not in c:
    print(f"| C backend, {c['procs']} processes x {c['batch_per_proc']} envs (1 core, 1 XLA thread each) | CPU, "
          f"{c['cores']} cores | {c['procs'] * c['batch_per_proc']:,} | {c['env_steps_per_s']:,.0f} | "
          f"{c['episodes_per_hour']:,.0f} | — | (in the end-to-end) | warm-up {c['warm_wall_s']:.0f} s wall "
          f"(process 0 {c['warm_s'][0]:.0f} s compiling, the others {max(c['warm_s'][1:], default=0):.0f} s at most "
          "from its cache) |")
    print(f"\nC baseline: {c['episodes']} {'full ' if h['full_length'] else 'shortened '}episodes ({c['env_steps']:,} env steps) in {c['wall_s']:.1f} s from the "
          f"common start to the last finish; rounds per process {c['rounds']}; successes {c['successes']}.")
  elif c is not None:
    print(f"| C backend | CPU | | failed | | | | |")
