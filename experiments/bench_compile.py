"""Benchmark: compile time of the real training step, per policy config and stage.

The step is the trainer's own (``ucag_jax.train.loop.make_train_step`` around
``losses.stage_loss``, the stage's optimiser and frozen groups, donated state),
lowered and compiled ahead of time on abstract inputs (``jax.ShapeDtypeStruct``;
nothing runs unless ``--steps``): ``trace+lower s`` is ``jax.jit(...).lower(...)``,
``compile s`` is ``.compile()``, HLO ops the instructions of the optimised module.
Every row compiles in a fresh Python process, so no in-process XLA state (or
GPU autotuning result) of an earlier row helps a later one.

``--variants`` compares PolicyConfig overrides in one run (``scan_layers=False``:
the repeated layers unrolled), ``--compiler-options`` XLA option sets.
``--cache``: each row compiles into a fresh persistent compilation cache
(configured as the entry points do, ``ucag_jax._jaxcache``), then once more in a
second process on that cache: the cache hit a later recipe process sees.

    python experiments/bench_compile.py --configs tiny,base --stages 1,3 \
        --variants "scan_layers=False;scan_layers=True" --cache

CPU compile times are a proxy for the GPU's (XLA:GPU adds its own passes and
GEMM autotuning); the differences between variants are what carries over.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time


def _configure_cache(path):
  if path:  # as the training and evaluation entry points do
    from ucag_jax import _jaxcache  # noqa: PLC0415
    _jaxcache.configure(path)


def compile_row(config: str, stage: int, B: int, overrides: dict, compiler_options: dict, steps: int = 0) -> dict:
  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415

  from ucag_jax.data.synthetic import random_batch  # noqa: PLC0415
  from ucag_jax.policy import config as pconfig  # noqa: PLC0415
  from ucag_jax.policy import model as model_lib  # noqa: PLC0415
  from ucag_jax.train import loop  # noqa: PLC0415

  import _train_step  # noqa: PLC0415  (experiments/: the benchmarks' train step)

  cfg = pconfig.get_config(config, **overrides)
  params = jax.eval_shape(lambda k: model_lib.init_policy(k, cfg), jax.random.PRNGKey(0))
  step, tx = _train_step.stage_step(cfg, stage, params)
  state = jax.eval_shape(lambda p: loop.init_state(p, tx, jnp.zeros((2,), jnp.uint32)), params)
  batch = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), random_batch(B, cfg))
  t0 = time.perf_counter()
  lowered = step.lower(state, batch)
  t1 = time.perf_counter()
  compiled = lowered.compile(compiler_options or None)
  t2 = time.perf_counter()
  text = compiled.as_text() or ""
  n_ops = sum(1 for ln in text.splitlines() if " = " in ln and not ln.lstrip().startswith("//"))
  step_ms = None
  if steps:  # run the compiled step on real arrays (a compile option must not cost step time)
    real = model_lib.init_policy(jax.random.PRNGKey(0), cfg)
    st = loop.init_state(real, tx, jax.random.PRNGKey(1))
    b = jax.device_put(random_batch(B, cfg))
    st, m = compiled(st, b)
    st, m, s = _train_step.seconds_per_step(compiled, st, b, steps)
    step_ms = 1e3 * s
  return dict(config=config, stage=stage, batch=B, overrides=overrides, compiler_options=compiler_options,
              lower_s=t1 - t0, compile_s=t2 - t1, hlo_ops=n_ops, step_ms=step_ms,
              device=jax.devices()[0].device_kind)


def _parse_sets(text: str, parse) -> list[dict]:
  """``"a=1,b=2;a=3"`` -> ``[{a: 1, b: 2}, {a: 3}]`` (``""``: one empty set)."""
  if not text:
    return [{}]
  return [parse([x for x in v.split(",") if x.strip()]) for v in text.split(";")]


def _fmt(v):
  return ", ".join(f"{k}={v2}" for k, v2 in v.items()) or "(preset)"


#: Variables the row processes get that this one's environment does not say (set by :func:`main`).
_CHILD_ENV: dict = {}


def _child(row: dict, cache_dir) -> dict:
  """Compile one row in a fresh Python process (no in-process XLA or autotuning state carried over)."""
  cmd = [sys.executable, os.path.abspath(__file__), "--row", json.dumps(row)]
  if cache_dir:
    cmd += ["--cache-dir", cache_dir]
  # Cold unless told: no cache the caller's environment (make, the recipe) may name.
  env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
  env.update(_CHILD_ENV)
  t0 = time.perf_counter()
  res = subprocess.run(cmd, capture_output=True, text=True, env=env)
  if res.returncode:
    raise RuntimeError(f"row {row} failed:\n{res.stderr[-4000:]}")
  out = json.loads(res.stdout.strip().splitlines()[-1])
  out["process_s"] = time.perf_counter() - t0
  return out


def main(argv=None):
  ap = argparse.ArgumentParser()
  ap.add_argument("--configs", default="tiny,base")
  ap.add_argument("--stages", default="1,3")
  ap.add_argument("--batch", type=int, default=128)
  ap.add_argument("--variants", default="", help="';'-separated PolicyConfig overrides, each 'k=v,k=v'")
  ap.add_argument("--compiler-options", default="",
                  help="';'-separated XLA option sets for .compile(compiler_options=...), e.g. "
                       "'xla_gpu_autotune_level=0;' (an empty set: the defaults)")
  ap.add_argument("--cache", action="store_true",
                  help="each row compiles into a fresh persistent cache, then again in a second process (cache hit)")
  ap.add_argument("--steps", type=int, default=0, help="also time this many executed steps (step ms)")
  ap.add_argument("--row", default=None, help=argparse.SUPPRESS)  # child: one row as JSON
  ap.add_argument("--cache-dir", default=None, help=argparse.SUPPRESS)
  ap.add_argument("--json", default=None)
  args = ap.parse_args(argv)

  if args.row is not None:  # child process
    _configure_cache(args.cache_dir)
    r = json.loads(args.row)
    json.dump(compile_row(r["config"], r["stage"], r["batch"], r["overrides"], r["compiler_options"],
                          r.get("steps", 0)), sys.stdout)
    return

  # This process only names the device: it must not take the accelerator's memory (XLA preallocates
  # 75 %) from the rows, whose GEMM autotuning then ran out of it on an H100. The rows get the
  # caller's setting back.
  _CHILD_ENV.update({"XLA_PYTHON_CLIENT_PREALLOCATE": os.environ.get("XLA_PYTHON_CLIENT_PREALLOCATE", "true")})
  os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
  import jax  # noqa: PLC0415

  from ucag_jax.policy import config as pconfig  # noqa: PLC0415
  print(f"# bench_compile  device={jax.devices()[0].device_kind} ({platform.machine()}, {os.cpu_count()} cores)"
        f"  jax={jax.__version__}  XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")
  print("# each row: a fresh process" + (", a fresh cache dir, then a second process on that cache" if args.cache
                                        else ""))
  print()
  hdr = "| config | variant | compiler options | stage | batch | trace+lower s | compile s | HLO ops |"
  if args.steps:
    hdr += " step ms |"
  if args.cache:
    hdr += " 2nd process compile s (cache hit) |"
  print(hdr)
  print("|" + "---|" * (hdr.count("|") - 1))
  rows = []
  for config in args.configs.split(","):
    for stage in [int(s) for s in args.stages.split(",") if s]:
      for over in _parse_sets(args.variants, pconfig.parse_overrides):
        for copts in _parse_sets(args.compiler_options, pconfig.parse_overrides):
          row = dict(config=config, stage=stage, batch=args.batch, overrides=over, compiler_options=copts,
                     steps=args.steps)
          cache_dir = tempfile.mkdtemp(prefix="bench_compile_cache_") if args.cache else None
          r = _child(row, cache_dir)
          line = (f"| {config} | {_fmt(over)} | {_fmt(copts) if copts else '(defaults)'} | {stage} | {args.batch} "
                  f"| {r['lower_s']:.1f} | {r['compile_s']:.1f} | {r['hlo_ops']} |")
          if args.steps:
            line += f" {r['step_ms']:.1f} |"
          if args.cache:
            hit = _child(row, cache_dir)
            r["cache_hit_compile_s"] = hit["compile_s"]
            r["cache_entries"] = len(os.listdir(cache_dir))
            line += f" {hit['compile_s']:.2f} |"
            shutil.rmtree(cache_dir, ignore_errors=True)
          rows.append(r)
          print(line, flush=True)
  if args.json:
    with open(args.json, "w") as f:
      json.dump(rows, f, indent=1)


if __name__ == "__main__":
  main()
