"""Evaluation reset time: the device reset (``rollout.start``) against the host loop it replaced.

  PYTHONPATH=. JAX_PLATFORMS=cpu XLA_FLAGS=--xla_cpu_use_fusion_emitters=false \\
      python experiments/bench_reset.py [--batches 64,512] [--families none,layout,language] [--backend c]

Each (path, batch, family) runs in a fresh Python process, so "first call" is what a new
process pays for its first batch on a new env (compiles included; the env's construction is
not timed) and "cached" the median of the next REPEATS batches of the same size (other
seeds; nothing left to compile). "old" is ``ucag_jax.eval._host_reset.start``, the
pre-issue-19 ``rollout.start`` kept verbatim; "new" is ``rollout.start``. Times are wall
seconds to a finished result (``block_until_ready`` on the state and setup), and the
process's CPU seconds over the same span (every thread: XLA compiles on several; less
sensitive than wall time to a machine shared with other jobs). Prints a Markdown table;
the ratio columns are old / new of the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

FAMILY_SEVERITY = 0.5  # the perturbation suite's level 2
REPEATS = 3  # cached calls after the first; the table gives their median


def _one(path: str, B: int, family: str, backend: str, embodiment: str, task: str) -> dict:
  import jax  # noqa: PLC0415  (the child process only)

  from ucag_jax.eval import _host_reset, rollout  # noqa: PLC0415
  from ucag_jax.sim import envs, perturb, tasks  # noqa: PLC0415

  env = envs.Env(embodiment, tasks.get_task(task), backend=backend, image_size=32)
  p = None if family == "none" else perturb.Perturbation(family, FAMILY_SEVERITY, seed=1000)
  start = _host_reset.start if path == "old" else rollout.start
  wall, cpu = [], []
  for i in range(1 + REPEATS):  # the first call, then REPEATS more batches of the same size (other seeds)
    t0, c0 = time.perf_counter(), time.process_time()
    state, setup, texts = start(env, list(range(i * B, (i + 1) * B)), p)
    jax.block_until_ready((state, setup))
    wall.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
    assert len(texts) == B
  return {"first": wall[0], "first_cpu": cpu[0], "cached": float(np.median(wall[1:])),
          "cached_cpu": float(np.median(cpu[1:]))}


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--batches", default="64,512")
  ap.add_argument("--families", default="none,layout,language")
  ap.add_argument("--backend", default="c", choices=("c", "mjx"))
  ap.add_argument("--embodiment", default="panda")
  ap.add_argument("--task", default="place_cube_on_plate")
  ap.add_argument("--paths", default="old,new", help="old,new | new (e.g. a GPU run at B = 16384, where the "
                  "old host loop takes minutes)")
  ap.add_argument("--child", nargs=3, metavar=("PATH", "B", "FAMILY"), help=argparse.SUPPRESS)
  a = ap.parse_args(argv)
  if a.child:
    path, B, fam = a.child
    print(json.dumps(_one(path, int(B), fam, a.backend, a.embodiment, a.task)))
    return
  print(f"# {a.embodiment}/{a.task}, backend {a.backend}, {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}),"
        f" severity {FAMILY_SEVERITY}; seconds per batch, one fresh process per row and path; "
        f"load average {os.getloadavg()[0]:.1f} at the start")
  paths = tuple(a.paths.split(","))
  if set(paths) - {"old", "new"} or "new" not in paths:
    raise SystemExit(f"--paths: 'old,new' or 'new', not {a.paths!r}")
  keys = (("first", ".2f"), ("first_cpu", ".2f"), ("cached", ".3f"), ("cached_cpu", ".3f"))
  if paths == ("new",):
    print("| B | family | first s | first CPU s | cached s | cached CPU s |\n|---:|---|---:|---:|---:|---:|")
  else:
    print("| B | family | first s old | new | old/new | first CPU s old | new | old/new "
          "| cached s old | new | old/new | cached CPU s old | new | old/new |")
    print("|---:|---|" + "---:|" * 12)
  for B in [int(b) for b in a.batches.split(",")]:
    for fam in a.families.split(","):
      r = {}
      for path in paths:
        cmd = [sys.executable, __file__, "--backend", a.backend, "--embodiment", a.embodiment, "--task", a.task,
               "--child", path, str(B), fam]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        r[path] = json.loads(res.stdout.strip().splitlines()[-1])
      n = r["new"]
      if "old" in r:
        o = r["old"]
        cells = [f"{o[k]:{f}} | {n[k]:{f}} | {o[k] / n[k]:.1f}x" for k, f in keys]
      else:
        cells = [f"{n[k]:{f}}" for k, f in keys]
      print(f"| {B} | {fam} | " + " | ".join(cells) + " |", flush=True)
  print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
  main()
