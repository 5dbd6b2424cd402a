"""Benchmark: training throughput and model FLOP utilisation per stage.

For each policy config and stage: one jitted, donated ``train_step`` (the
library's own, ``ucag_jax.train.loop.make_train_step``, with the stage's
optimiser and frozen groups) on a batch of the real shapes filled with
random values; samples/s over timed steps after compilation; FLOPs per
sample counted analytically (``ucag_jax.policy.model.flops_per_sample``:
matmuls, 2 per multiply-add, training = 3x forward); model FLOP utilisation
against the peak given with ``--peak-tflops`` (default: the device's dense
bf16/fp32 peak where known, see ``PEAKS``). With ``--data ROOT`` the host
loader's batch rate is measured too (the input pipeline must keep up); with
``--cache-mb 0,4096`` too, the in-process loader is timed at each cache bound
both ways a sample can read a store episode: the frame it needs (the loader's
path: the episode's light arrays cached, that frame's images read) and the
whole episode, images included (the path before, the baseline). Cache 0 is a
store far larger than the cache: every sample misses.

    python experiments/bench_train.py --stages "" --data runs/data --batch 32 --cache-mb 0,4096

    python experiments/bench_train.py --configs tiny --batch 16              # CPU
    python experiments/bench_train.py --configs tiny,base --batch 128        # GPU
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp

from ucag_jax.data.synthetic import random_batch
from ucag_jax.policy import config as pconfig
from ucag_jax.policy import model as model_lib
from ucag_jax.train import loop

import _train_step  # experiments/: the benchmarks' train step

#: Dense peak TFLOP/s by device kind and compute dtype (vendor figures, no sparsity).
PEAKS = {("NVIDIA H100 80GB HBM3", "bfloat16"): 989.0, ("NVIDIA H100 80GB HBM3", "float32"): 66.9,
         ("NVIDIA H200", "bfloat16"): 989.0, ("NVIDIA H200", "float32"): 66.9}


def bench(config: str, stage: int, B: int, steps: int, overrides: dict) -> dict:
  cfg = pconfig.get_config(config, **overrides)
  params = model_lib.init_policy(jax.random.PRNGKey(0), cfg)
  step, tx = _train_step.stage_step(cfg, stage, params)
  state = loop.init_state(params, tx, jax.random.PRNGKey(1))
  batch = jax.device_put(random_batch(B, cfg))
  t0 = time.perf_counter()
  state, m = step(state, batch)
  jax.block_until_ready(m["loss"])
  compile_s = time.perf_counter() - t0
  state, m, dt = _train_step.seconds_per_step(step, state, batch, steps)
  flops = model_lib.flops_per_sample(cfg)[f"train_stage{stage}"]
  n_params = model_lib.count_params(params)["total"]
  return dict(config=config, stage=stage, batch=B, compile_s=compile_s, step_ms=1e3 * dt, samples_s=B / dt,
              gflop_sample=flops / 1e9, tflops=flops * B / dt / 1e12, params_m=n_params / 1e6,
              dtype=str(cfg.compute_dtype), loss=float(m["loss"]))


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("--configs", default="tiny")
  ap.add_argument("--stages", default="1,2,3")
  ap.add_argument("--batch", type=int, default=16)
  ap.add_argument("--steps", type=int, default=5)
  ap.add_argument("--peak-tflops", type=float, default=None, help="device peak for MFU (default: PEAKS)")
  ap.add_argument("--set", nargs="*", default=[], help="PolicyConfig overrides key=value (e.g. compute_dtype=bfloat16)")
  ap.add_argument("--data", default=None, help="a store root: also time the host loader's batches/s")
  ap.add_argument("--workers", type=int, default=0,
                  help="with --data: also time ParallelLoader with this many worker processes")
  ap.add_argument("--cache-mb", default=None, metavar="MB,...",
                  help="with --data: time frame reads against whole-episode reads at these cache bounds")
  ap.add_argument("--json", default=None, help="also write the rows (and loader rates) to this JSON file")
  args = ap.parse_args()
  from ucag_jax import _jaxcache  # noqa: PLC0415
  _jaxcache.configure()  # $JAX_COMPILATION_CACHE_DIR (make bench, the reference recipe)
  rows = []
  over = pconfig.parse_overrides(args.set)
  dev = jax.devices()[0]
  kind = dev.device_kind
  print(f"# bench_train  device={kind} x{jax.device_count()} ({platform.machine()})  jax={jax.__version__}")
  print()
  print("| config | stage | params (M) | dtype | batch | compile s | step ms | samples/s | GFLOP/sample (train) "
        "| TFLOP/s | MFU |")
  print("|---|---|---|---|---|---|---|---|---|---|---|")
  for config in args.configs.split(","):
    for stage in [int(x) for x in args.stages.split(",") if x]:  # --stages "": the loader only
      r = bench(config, stage, args.batch, args.steps, over)
      rows.append(r)
      peak = args.peak_tflops or PEAKS.get((kind, "bfloat16" if "bfloat16" in r["dtype"] else "float32"))
      mfu = f"{100 * r['tflops'] / peak:.2f} %" if peak else "n/a (pass --peak-tflops)"
      print(f"| {config} | {stage} | {r['params_m']:.2f} | {r['dtype']} | {r['batch']} | {r['compile_s']:.1f} | "
            f"{r['step_ms']:.1f} | {r['samples_s']:.1f} | {r['gflop_sample']:.3f} | {r['tflops']:.4f} | {mfu} |",
            flush=True)
  loader_rates = {}
  if args.data:
    from ucag_jax.data import loader as loader_lib
    from ucag_jax.data import prefetch
    cfg = pconfig.get_config(args.configs.split(",")[0], **over)
    lcfg = loader_lib.LoaderConfig(batch_size=args.batch, n_views=cfg.n_views, image_size=cfg.image_size)
    print()
    makers = [("in-process", lambda: loader_lib.Loader(args.data, lcfg))]
    if args.workers:
      makers.append((f"{args.workers} workers", lambda: prefetch.ParallelLoader(args.data, lcfg, workers=args.workers)))
    for name, make in makers:
      ld = make()
      ld.batch(0)
      n = 5 if name == "in-process" else 4 * args.workers
      t0 = time.perf_counter()
      for i in range(1, n + 1):
        ld.batch(i)
      dt = (time.perf_counter() - t0) / n
      if hasattr(ld, "close"):
        ld.close()
      loader_rates[name] = args.batch / dt
      print(f"host loader, {name} ({args.data}): {args.batch / dt:.1f} samples/s ({1e3 * dt:.0f} ms per batch "
            f"of {args.batch})", flush=True)
  if args.data and args.cache_mb:
    loader_rates["reads"] = compare_reads(args, lcfg)
  if args.json:
    import json
    with open(args.json, "w") as f:
      json.dump({"device": kind, "rows": rows, "loader_samples_s": loader_rates}, f, indent=1)

def compare_reads(args, lcfg) -> list[dict]:
  """In-process samples/s: one frame a sample vs whole episodes, at each ``--cache-mb`` bound."""
  import dataclasses  # noqa: PLC0415
  from ucag_jax.data import loader as loader_lib  # noqa: PLC0415
  print("\n| cache MB | reads | samples/s | ms / sample | cache MB used | episodes cached |\n|---:|---|---:|---:|---:|---:|")
  out = []
  for mb in [float(x) for x in args.cache_mb.split(",")]:
    cfg = dataclasses.replace(lcfg, cache_mb=mb)
    for reads in ("frame", "whole episode"):
      index = loader_lib.index_store(args.data, cfg)
      if reads == "whole episode":
        index.entries = [dataclasses.replace(e, read_light=None, read_rgb=None) for e in index.entries]
      ld = loader_lib.Loader(index, cfg, seed=0)
      ld.batch(0)
      n = max(3, args.steps)
      t0 = time.perf_counter()
      for i in range(1, n + 1):
        ld.batch(i)
      dt = (time.perf_counter() - t0) / n
      r = dict(cache_mb=mb, reads=reads, samples_s=args.batch / dt, ms_sample=1e3 * dt / args.batch,
               cache_used_mb=ld._cache_bytes / 2**20, cached=len(ld._cache))
      out.append(r)
      print(f"| {mb:g} | {reads} | {r['samples_s']:.1f} | {r['ms_sample']:.2f} | {r['cache_used_mb']:.1f} | "
            f"{r['cached']} |", flush=True)
  return out


if __name__ == "__main__":
  main()
