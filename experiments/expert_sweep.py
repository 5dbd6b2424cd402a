"""Expert success under variants of a plan's tuned constants, variants run in parallel.

    python experiments/expert_sweep.py VARIANTS.jsonl --embodiment gr1 --task handover_object \\
        --seeds 200 --jobs 8 --out runs/sweep

``VARIANTS.jsonl``: one JSON object a line, ``{"name": "push25", "set":
{"push_m": [0.025, 0.0]}}``; each ``set`` entry replaces a field of the
plan's tuning dataclass (``HandoverTuning`` for the handover; a dotted key
such as ``"humanoid.tilt_rad"`` reaches a nested one) through
``ucag_jax.experts.tuning.override`` (``dataclasses.replace``, the field's
own type and shape; a mismatch is an error), and the expert is built with
that tuning (``Expert(env, tuning=...)``). A variant with an empty ``set``
is the plan as committed: put one in as the baseline.

A variant's ``"seeds"`` key, a list of seeds, replaces the range: an
episode's outcome does not depend on the batch it runs in (the C backend
steps each environment on its own), so a variant that can only change some
episodes (say, loaves set down turned > 56 deg) is screened on those seeds
alone, with the baseline on the same list; its rate on a full range still
decides.

Each variant runs in its own process pinned to ``--cores-per-job`` CPU
cores, rolls seeds ``seed_offset .. seed_offset + seeds - 1`` (a variant's
own ``"seed_offset"`` key overrides the flag) with the C backend
(:func:`ucag_jax.experts.success_rate`) and writes ``OUT/NAME.json``; a
variant whose file exists is skipped (the sweep resumes). At the end a table
of every variant in OUT, best first, is printed. Selecting the best of many
variants on one seed set overstates its rate: check the winner on other
seeds (``--seed-offset``).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np


def _spec_tuning(embodiment: str, task: str):
  """The tuned constants of the plan of ``task`` on ``embodiment`` (what the variants change)."""
  from ucag_jax import experts  # noqa: PLC0415  (imported here: the parent process only checks lines)
  tuning = experts.get(task, embodiment).tuning
  if tuning is None:
    raise ValueError(f"the plan of {task!r} on {embodiment!r} has no tuned constants to vary")
  return tuning


def _worker(args) -> None:
  """One variant in this process: build its tuning, roll, write the JSON (``args.one``: the variant's line)."""
  from ucag_jax import experts  # noqa: PLC0415
  from ucag_jax.experts import tuning as tuning_lib  # noqa: PLC0415
  variant = json.loads(args.one)
  tuning = tuning_lib.check_variant(_spec_tuning(args.embodiment, args.task), variant)
  offset = int(variant.get("seed_offset", args.seed_offset))
  seeds = np.asarray(variant["seeds"], np.int64) if "seeds" in variant else np.arange(offset, offset + args.seeds)
  r = experts.success_rate(args.embodiment, args.task, seeds, args.batch, args.image_size, tuning=tuning)
  r.update(name=variant["name"], set=variant.get("set", {}), seed_offset=None if "seeds" in variant else offset)
  out = pathlib.Path(args.out) / f"{variant['name']}.json"
  tmp = out.with_suffix(".tmp")
  tmp.write_text(json.dumps(r, default=float))
  tmp.replace(out)  # atomic: a half-written file never counts as done


def _table(out: pathlib.Path) -> str:
  rows = []
  for f in sorted(out.glob("*.json")):
    try:
      rows.append(json.loads(f.read_text()))
    except json.JSONDecodeError:
      print(f"unreadable result {f} (skipped)", file=sys.stderr)
  rows.sort(key=lambda r: (-r["successes"], r["name"]))
  lines = ["| variant | seeds from | successes | per object | wall s | set |", "|---|---:|---:|---|---:|---|"]
  for r in rows:
    per = ", ".join(f"{o} {k}/{n}" for o, (k, n) in r.get("by_object", {}).items())
    start = "list" if r.get("seed_offset", 0) is None else r.get("seed_offset", 0)
    lines.append(f"| {r['name']} | {start} | {r['successes']}/{r['episodes']} | {per} | {r['wall_s']:.0f} | "
                 f"`{json.dumps(r['set'])}` |")
  return "\n".join(lines)


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("variants", help="JSON lines: {name, set}")
  ap.add_argument("--embodiment", default="gr1")
  ap.add_argument("--task", default="handover_object")
  ap.add_argument("--seeds", type=int, default=200)
  ap.add_argument("--seed-offset", type=int, default=0)
  ap.add_argument("--batch", type=int, default=50)
  ap.add_argument("--image-size", type=int, default=8)
  ap.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 2) // 2))
  ap.add_argument("--cores-per-job", type=int, default=2)
  ap.add_argument("--out", default="runs/sweep")
  ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: run this variant here
  args = ap.parse_args(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  if args.one:
    _worker(args)
    return
  lines = [ln for ln in pathlib.Path(args.variants).read_text().splitlines() if ln.strip()]
  variants = [json.loads(ln) for ln in lines]
  from ucag_jax.experts import tuning as tuning_lib  # noqa: PLC0415
  base = _spec_tuning(args.embodiment, args.task)
  for v in variants:  # fail early, here, on a misspelt constant or a wrong shape
    tuning_lib.check_variant(base, v)
  names = [v["name"] for v in variants]
  if len(set(names)) != len(names):
    raise ValueError(f"{args.variants}: variant names repeat")
  todo = [(v, ln) for v, ln in zip(variants, lines) if not (out / f"{v['name']}.json").exists()]
  print(f"{len(variants)} variants, {len(variants) - len(todo)} done already, {len(todo)} to run "
        f"({args.jobs} at a time)", file=sys.stderr, flush=True)
  cores = sorted(os.sched_getaffinity(0))
  free = [cores[i * args.cores_per_job:(i + 1) * args.cores_per_job] for i in range(args.jobs)]
  free = [c for c in free if c] or [cores]
  t0 = time.time()

  def launch(item, slot):
    v, ln = item
    cmd = [sys.executable, __file__, args.variants, "--one", ln,
           "--embodiment", args.embodiment, "--task", args.task, "--seeds", str(args.seeds),
           "--seed-offset", str(args.seed_offset), "--batch", str(args.batch),
           "--image-size", str(args.image_size), "--out", str(out)]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()
    log = open(out / f"{v['name']}.log", "w")
    p = subprocess.run(["taskset", "-c", ",".join(map(str, slot))] + cmd, env=env, stdout=log,
                       stderr=subprocess.STDOUT, check=False)
    return v["name"], p.returncode

  slots = list(free)
  with concurrent.futures.ThreadPoolExecutor(len(slots)) as pool:
    pending = {}
    queue = list(todo)
    while queue or pending:
      while queue and slots:
        slot = slots.pop()
        fut = pool.submit(launch, queue.pop(0), slot)
        pending[fut] = slot
      done, _ = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
      for fut in done:
        slots.append(pending.pop(fut))
        name, rc = fut.result()
        res = out / f"{name}.json"
        got = json.loads(res.read_text()) if res.exists() else None
        msg = (f"{got['successes']}/{got['episodes']}" if got
               else f"failed (exit {rc}; see {out / (name + '.log')})")
        print(f"[{time.time() - t0:6.0f} s] {name}: {msg}", file=sys.stderr, flush=True)
  print(_table(out))


if __name__ == "__main__":
  main()
