"""Demonstrations per minute: the device path (MJX, jitted expert loop) against the C generators, one run, one host.

    python experiments/bench_demos.py [--embodiment panda] [--tasks pick_cube,...] [--device-batches 1024,4096]
        [--chunks 2] [--cpu-workers 4,15] [--cpu-seconds 120] [--image-size 64] [--budget-s 480] [--out FILE.md]

Both paths make real shards of the default mixture's kind (random start
poses, a third of the episodes noise-injected, 8 per shard) into a fresh
store under a temporary folder, for the same embodiment and tasks:

* **device** (:mod:`ucag_jax.data.device_generate`), per batch size B: a
  warm-up run of one chunk (compiles the reset, the loop and the renderer),
  then a timed run of ``--chunks`` chunks of B episodes (new seeds: shards
  numbered from 1000 on), retries included. Demonstrations/minute = episodes
  stored / wall seconds of the timed run; the stage split (rollout, render,
  write) and the warm-up's seconds are printed beside it.
* **cpu**, per process count N: ``python -m ucag_jax.data.generate
  --backend c --part I/N`` processes (JAX on the CPU, as beside the device
  path), a mixture larger than they can finish, stopped after
  ``--cpu-seconds``; demonstrations/minute = episodes in the shards written
  by then / seconds since the start (startup and compiles included), and
  "steady" from the first shard written to the stop.

``--budget-s``: the whole run's wall limit. The C configurations run first,
then the device batch sizes, smallest first, each estimated from the last
one's time scaled by the batch ratio; one whose estimate would pass the
limit is skipped and named. ``--out`` is rewritten after every row, so a
run cut off keeps what it measured. The defaults are a
CPU smoke run (tiny batch, one process, 16-pixel images); on a GPU give
e.g. ``--device-batches 1024,4096 --cpu-workers 4,15 --image-size 64``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from ucag_jax.data import device_generate, generate  # noqa: E402

PER_SHARD = 8


def _mixture(episodes: int, embodiment: str) -> generate.Mixture:
  """The default mixture's noise settings, ``episodes`` per task."""
  mix = generate.DEFAULT_MIXTURE
  return generate.Mixture(episodes=episodes, noisy_share=mix.noisy_share, action_noise_rad=mix.action_noise_rad,
                          start_noise_rad=mix.start_noise_for(embodiment))


def bench_device(root: pathlib.Path, embodiment: str, tasks: tuple[str, ...], B: int, chunks: int,
                 image_size: int, write_workers: int = 0) -> dict:
  """Warm-up (one chunk), then ``chunks`` chunks of ``B``: the timed run's episodes and seconds."""
  def run(sub, episodes, first_part):
    jobs = generate.plan_jobs((embodiment,), _mixture(episodes, embodiment), PER_SHARD, tasks=tasks,
                              first_part=first_part)
    timings: dict = {}
    t0 = time.perf_counter()
    stats = device_generate.generate_device(root / sub, jobs, B, image_size=image_size, progress=False,
                                            timings=timings, write_workers=write_workers)
    return stats, time.perf_counter() - t0, timings

  per_task = max(1, -(-B // len(tasks)))
  _, warm_s, _ = run("warm", per_task, 0)
  stats, wall_s, timings = run("timed", max(1, -(-B * chunks // len(tasks))), 1000)
  stored = sum(s["stored"] for s in stats)
  attempted = sum(s["attempted"] for s in stats)
  config = f"batch {B}" + (f", {write_workers} writers" if write_workers else "")
  split = ", ".join(f"{k} {timings.get(k, 0.0):.0f} s" for k in ("rollout", "render", "write"))
  return dict(path="device (mjx)", config=config, stored=stored, attempted=attempted, wall_s=wall_s,
              per_min=60.0 * stored / wall_s, notes=f"warm-up {warm_s:.0f} s; {split}")


def bench_cpu(root: pathlib.Path, embodiment: str, tasks: tuple[str, ...], workers: int, seconds: float,
              image_size: int) -> dict:
  """``workers`` C generator processes for ``seconds``: the episodes of the shards written by then."""
  mix = _mixture(10_000, embodiment)
  cli = ["--out", str(root), "--embodiments", embodiment, "--tasks", ",".join(tasks), "--backend", "c",
         "--episodes", str(mix.episodes), "--noisy-share", str(mix.noisy_share), "--action-noise",
         str(mix.action_noise_rad), "--start-noise", str(mix.start_noise_rad), "--per-shard", str(PER_SHARD),
         "--image-size", str(image_size)]
  t0 = time.perf_counter()
  procs = [generate.start_part(root, i, workers, cli, env=generate.host_only_env()) for i in range(workers)]
  seen: dict[str, tuple[float, int]] = {}  # shard -> (seconds since start, stored)
  try:
    while time.perf_counter() - t0 < seconds:
      time.sleep(1.0)
      for p in (root / "stats").glob("*.json") if (root / "stats").exists() else ():
        if p.name not in seen:
          try:
            seen[p.name] = (time.perf_counter() - t0, json.loads(p.read_text())["stored"])
          except (OSError, ValueError, KeyError):  # being written: next poll
            pass
      if all(pr.poll() is not None for pr, _ in procs):
        break
  finally:
    for pr, _ in procs:
      if pr.poll() is None:
        pr.terminate()
    for pr, _ in procs:
      pr.wait()
  wall = time.perf_counter() - t0
  failed = [str(path) for pr, path in procs if pr.returncode not in (0, -15)]
  stored = sum(n for _, n in seen.values())
  t_first = min((t for t, _ in seen.values()), default=wall)
  first_n = min(seen.values(), default=(0, 0))[1]
  steady = 60.0 * (stored - first_n) / max(wall - t_first, 1e-9) if len(seen) > 1 else float("nan")
  notes = f"steady {steady:.1f}/min after the first shard at {t_first:.0f} s"
  if failed:
    notes += f"; FAILED: {', '.join(failed)}"
  return dict(path="cpu (c)", config=f"{workers} process{'es' if workers > 1 else ''}", stored=stored,
              attempted=None, wall_s=wall, per_min=60.0 * stored / wall, notes=notes)


def _write_record(args, argv, tasks, rows, skipped, t_start, echo: bool = False) -> None:
  """The table with the command, machine, commit and date; printed (``echo``) and written to ``--out``."""
  import jax  # noqa: PLC0415
  commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          cwd=pathlib.Path(__file__).parent).stdout.strip()
  dev = jax.devices()[0]
  lines = [f"embodiment {args.embodiment}, tasks {', '.join(tasks)}; image {args.image_size} px; "
           f"{PER_SHARD} per shard; default mixture noise (start sigma "
           f"{_mixture(1, args.embodiment).start_noise_rad}, 1/3 noisy)", "",
           "| path | config | stored | attempted | wall s | demos/min | notes |", "|---|---|---|---|---|---|---|"]
  for r in rows:
    att = "-" if r["attempted"] is None else r["attempted"]
    lines.append(f"| {r['path']} | {r['config']} | {r['stored']} | {att} | {r['wall_s']:.1f} | {r['per_min']:.1f} "
                 f"| {r['notes']} |")
  if skipped:
    lines += ["", "skipped (budget): " + "; ".join(skipped)]
  meta = [f"Command: `python experiments/bench_demos.py {' '.join(argv if argv is not None else sys.argv[1:])}`",
          f"Machine: {platform.machine()}, {os.cpu_count()} cores, JAX device {dev.platform} ({dev.device_kind}); "
          f"jax {jax.__version__}", f"Commit: {commit}",
          f"Date: {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
          f"Total wall: {time.perf_counter() - t_start:.0f} s"]
  text = "\n".join(["  ".join(meta[:1]), *meta[1:], ""] + lines)
  if echo:
    print(text)
  if args.out:
    pathlib.Path(args.out).write_text("# bench_demos: demonstrations/minute, device path vs C generators\n\n"
                                      + "\n".join(f"{m}  " for m in meta) + "\n\n" + "\n".join(lines) + "\n")


def _ints(text: str) -> list[int]:
  return [int(x) for x in text.split(",") if x]


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("--embodiment", default="panda")
  ap.add_argument("--tasks", default="", help="comma-separated (default: the embodiment's device tasks)")
  ap.add_argument("--device-batches", default="2", help="comma-separated device chunk sizes")
  ap.add_argument("--chunks", type=int, default=1, help="chunks of the timed device run")
  ap.add_argument("--write-workers", type=int, default=0, help="device path: shard-writing processes")
  ap.add_argument("--cpu-workers", default="1", help="comma-separated C generator process counts")
  ap.add_argument("--cpu-seconds", type=float, default=60.0, help="how long each C configuration runs")
  ap.add_argument("--image-size", type=int, default=16)
  ap.add_argument("--budget-s", type=float, default=1e9, help="wall limit of the whole run (skip what would pass it)")
  ap.add_argument("--out", default=None, help="also write the table (and the command, machine, date) here")
  args = ap.parse_args(argv)
  from ucag_jax import _jaxcache  # noqa: PLC0415
  from ucag_jax.experts import device  # noqa: PLC0415
  import jax  # noqa: PLC0415
  _jaxcache.configure()
  t_start = time.perf_counter()
  tasks = tuple(t for t in args.tasks.split(",") if t) or device.device_tasks(args.embodiment)
  rows, skipped, last = [], [], None  # last: (batch, seconds) of the previous device configuration
  # The C generators first (their time is known), then the device batch sizes, smallest first: each
  # one's estimate is the last one's time scaled by the batch ratio.
  plan = [("cpu", w) for w in _ints(args.cpu_workers)] + [("device", b) for b in sorted(_ints(args.device_batches))]
  with tempfile.TemporaryDirectory(prefix="bench_demos_") as tmp:
    for kind, n in plan:
      left = args.budget_s - (time.perf_counter() - t_start)
      need = args.cpu_seconds + 15 if kind == "cpu" else (0.0 if last is None else last[1] * n / last[0])
      if need > left:
        skipped.append(f"{kind} {n} (needs ~{need:.0f} s, {left:.0f} s left)")
        continue
      t0 = time.perf_counter()
      root = pathlib.Path(tmp) / f"{kind}{n}"
      if kind == "device":
        row = bench_device(root, args.embodiment, tasks, n, args.chunks, args.image_size, args.write_workers)
        last = (n, time.perf_counter() - t0)
      else:
        row = bench_cpu(root, args.embodiment, tasks, n, min(args.cpu_seconds, left - 15), args.image_size)
      rows.append(row)
      print(f"[bench_demos] {row['path']} {row['config']}: {row['stored']} stored in {row['wall_s']:.1f} s "
            f"= {row['per_min']:.1f}/min ({row['notes']})", flush=True)
      _write_record(args, argv, tasks, rows, skipped, t_start)  # so far: a run cut off keeps its rows
  _write_record(args, argv, tasks, rows, skipped, t_start, echo=True)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
