"""Generate the default demonstration mixture: every embodiment and task, N episodes each.

    python -m ucag_jax.data.generate [--out runs/data/default] [--episodes 12]
        [--embodiments panda,aloha,gr1,human_hand] [--scale 1.0] [--backend c|mjx]

For each embodiment and each of its demonstration tasks
(:func:`ucag_jax.sim.tasks.demo_tasks_for`), scripted experts
(:mod:`ucag_jax.data.experts`) run batches of seeded episodes; successful ones
are written as HDF5 shards (:mod:`ucag_jax.data.store`), failed ones are
counted and dropped. The human hand additionally records a *no-depth*
variant (keypoints in pixels only, 3-D channels masked). The job is
resumable: a shard that is complete on disk is skipped, and its expert
statistics are read back from ``stats/<shard>.json``. At the end it prints the
per-task expert success and the hours of demonstration per embodiment (the
paper's Table 1).

``--part I/N`` lets N processes (each pinned to a few cores) fill one store
together (the index is written under a lock). Process I makes the I-th of N
contiguous blocks of the shards first, then takes over shards of the other
blocks that nobody has started, from the end of the list backwards, so that
a process whose tasks are quick helps the slow ones. A shard is claimed
through an exclusive lock on ``claims/<shard>.lock`` (fcntl; released when
the shard is written or its process dies), so no shard is made twice and a
killed process's shards are free for the next run. The processes must share
one machine. ``--report`` prints the tables of what is on disk without
generating anything.

``--scale`` multiplies the episode counts (the default makes what this 2-core
CPU generates in about 10 minutes; use e.g. ``--scale 20`` on a GPU machine
with ``--backend mjx``).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import json
import os
import pathlib
import sys
import time

from ucag_jax import _parts

import numpy as np

DEFAULT_ROOT = "runs/data/default"
DEFAULT_EMBODIMENTS = ("panda", "aloha", "gr1", "human_hand")
DEFAULT_EPISODES = 8  # per task and variant, at --scale 1 (about 10 min on a 2-core CPU)
DEFAULT_PER_SHARD = 8
MAX_ATTEMPT_FACTOR = 3  # give up on a shard after this many times its size in attempts


@dataclasses.dataclass(frozen=True)
class Job:
  """One shard to make: ``episodes`` successful demos of one task on one embodiment."""

  embodiment: str
  task: str
  variant: str  # "" or "nodepth"
  part: int
  episodes: int

  @property
  def shard(self) -> str:
    v = f"-{self.variant}" if self.variant else ""
    return f"{self.embodiment}__{self.task}{v}__{self.part:03d}.h5"

  def seed(self, attempt: int) -> int:
    """A distinct, stable seed per (shard, attempt)."""
    h = 0
    for ch in self.shard:
      h = (h * 131 + ord(ch)) % 2_000_003
    return h * 10_000 + attempt


def plan_jobs(embodiments, episodes: int, per_shard: int, tasks=None) -> list[Job]:
  """The shards of a mixture, in a fixed order (``tasks``: only these task names)."""
  from ucag_jax.data import experts
  from ucag_jax.sim import tasks as tasks_lib
  jobs = []
  for emb in embodiments:
    variants = ("", "nodepth") if emb == "human_hand" else ("",)
    for task in tasks_lib.demo_tasks_for(emb):
      if tasks is not None and task.name not in tasks:
        continue
      try:
        experts.get_plan(task.name, emb)
      except KeyError:
        _warn_once(f"[data] no expert plan for {task.name!r} on {emb!r}: it has no demonstrations in the mixture")
        continue
      for variant in variants:
        n = episodes if not variant else max(1, episodes // 2)
        parts = [per_shard] * (n // per_shard) + ([n % per_shard] if n % per_shard else [])
        jobs += [Job(emb, task.name, variant, i, k) for i, k in enumerate(parts)]
  return jobs


_WARNED: set = set()


def _warn_once(msg: str) -> None:
  if msg not in _WARNED:
    _WARNED.add(msg)
    print(msg, file=sys.stderr, flush=True)


def _stats_path(root: pathlib.Path, shard: str) -> pathlib.Path:
  return root / "stats" / f"{shard}.json"


def _shard_done(root: pathlib.Path, shard: str) -> bool:
  """The shard is complete on disk, or was given up on (no episode stored) with its statistics saved."""
  from ucag_jax.data import store
  sp = _stats_path(root, shard)
  return sp.exists() and (store.shard_complete(root, shard) or json.loads(sp.read_text())["stored"] == 0)


def _write_json_atomic(path: pathlib.Path, obj) -> None:
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
  tmp.write_text(json.dumps(obj, indent=1))
  os.replace(tmp, path)


def run_job(job: Job, root: pathlib.Path, backend: str | None, image_size: int, envs_cache: dict,
            action_noise_rad: float = 0.0) -> dict:
  """Make one shard; returns its statistics (attempted, succeeded, frames, fps, steps)."""
  from ucag_jax.data import experts, store
  from ucag_jax.sim import envs, tasks as tasks_lib
  key = (job.embodiment, job.task)
  if key not in envs_cache:
    env = envs.Env(job.embodiment, tasks_lib.get_task(job.task), backend=backend, image_size=image_size)
    envs_cache[key] = (env, experts.Expert(env))
  env, expert = envs_cache[key]
  kept, attempted, failed, steps = [], 0, 0, []
  while len(kept) < job.episodes and attempted < MAX_ATTEMPT_FACTOR * job.episodes:
    n = job.episodes - len(kept)
    seeds = [job.seed(attempted + i) for i in range(n)]
    run = experts.run(env, experts.seed_keys(seeds), seeds=seeds, expert=expert, action_noise_rad=action_noise_rad)
    eps, n_failed = experts.to_episodes(env, run, depth=(job.variant != "nodepth"), expert=expert)
    attempted += n
    failed += n_failed
    kept += eps
    steps += [e.length for e in eps]
  kept = kept[:job.episodes]
  if kept:
    store.write_shard(root, job.shard, kept)
  stats = dict(embodiment=job.embodiment, task=job.task, variant=job.variant, attempted=attempted,
               succeeded=attempted - failed, stored=len(kept), frames=int(sum(e.length for e in kept)),
               fps=float(kept[0].meta.fps) if kept else 20.0, backend=env.backend,
               action_noise_rad=float(action_noise_rad) if not expert.controller.is_hand else 0.0)
  _write_json_atomic(_stats_path(root, job.shard), stats)
  return stats


def generate(root: str | os.PathLike = DEFAULT_ROOT, embodiments=DEFAULT_EMBODIMENTS, episodes: int = DEFAULT_EPISODES,
             per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0, backend: str | None = None, image_size: int = 64,
             progress: bool = True, tasks=None, part: tuple[int, int] | None = None,
             action_noise_rad: float = 0.0) -> list[dict]:
  """Make (or complete) the mixture under ``root``; returns the per-shard statistics.

  ``part=(i, n)``: the i-th of n parallel generators (module docstring): its own
  contiguous block of the shards, then unclaimed shards of the others. The
  statistics returned are those of its own block and of the shards it made.
  ``action_noise_rad``: noise-injected demonstrations (:func:`experts.run`);
  give such a store its own ``root`` (shards on disk are resumed as they are).
  """
  from tqdm import tqdm
  root = pathlib.Path(root)
  root.mkdir(parents=True, exist_ok=True)
  n = max(1, int(round(episodes * scale)))
  jobs = plan_jobs(embodiments, n, per_shard, tasks)
  own = jobs
  if part is not None:
    own = _parts.block(jobs, *part)
    jobs = _parts.steal_order(jobs, *part)  # then help the others, from the end
  own_shards = {j.shard for j in own}
  all_stats, envs_cache = [], {}
  bar = tqdm(jobs, desc="generate", unit="shard", disable=not progress, file=sys.stdout)
  for job in bar:
    bar.set_postfix_str(job.shard)
    if _shard_done(root, job.shard):
      if job.shard in own_shards:  # resumed: complete on disk
        all_stats.append(json.loads(_stats_path(root, job.shard).read_text()))
      continue
    claim = _parts.claim(root / "claims" / f"{job.shard}.lock") if part is not None else contextlib.nullcontext(True)
    with claim as held:
      if not held:  # another generator is making it
        continue
      if _shard_done(root, job.shard):  # finished while we waited for the lock
        if job.shard in own_shards:
          all_stats.append(json.loads(_stats_path(root, job.shard).read_text()))
        continue
      all_stats.append(run_job(job, root, backend, image_size, envs_cache, action_noise_rad))
  return all_stats


def report(stats: list[dict]) -> str:
  """Markdown tables: expert success per task; episodes and hours per embodiment (Table 1)."""
  per_task = collections.defaultdict(lambda: collections.Counter())
  per_emb = collections.defaultdict(lambda: collections.Counter())
  for s in stats:
    k = (s["embodiment"], s["task"] + (f" ({s['variant']})" if s["variant"] else ""))
    per_task[k].update(attempted=s["attempted"], succeeded=s["succeeded"], stored=s["stored"])
    per_emb[s["embodiment"]].update(episodes=s["stored"], frames=s["frames"])
    per_emb[s["embodiment"]]["fps"] = s["fps"]
  lines = ["| embodiment | task | attempted | succeeded | expert success | stored |", "|---|---|---|---|---|---|"]
  for (emb, task), c in per_task.items():
    rate = c["succeeded"] / max(1, c["attempted"])
    lines.append(f"| {emb} | {task} | {c['attempted']} | {c['succeeded']} | {100 * rate:.1f} % | {c['stored']} |")
  from ucag_jax import embodiments as emb_lib
  from ucag_jax.data import schema
  lines += ["", "| domain | embodiment | episodes | frames | hours |", "|---|---|---|---|---|"]
  for emb, c in per_emb.items():
    dom = schema.FAMILY_DOMAIN[emb_lib.get(emb).family]
    lines.append(f"| {dom} | {emb} | {c['episodes']} | {c['frames']} | {c['frames'] / c['fps'] / 3600:.3f} |")
  return "\n".join(lines)


def on_disk(root: str | os.PathLike = DEFAULT_ROOT, embodiments=DEFAULT_EMBODIMENTS,
            episodes: int = DEFAULT_EPISODES, per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0,
            tasks=None) -> tuple[list[dict], list[str]]:
  """The statistics of the mixture's shards that are complete on disk, and the names of those that are not."""
  root = pathlib.Path(root)
  n = max(1, int(round(episodes * scale)))
  stats, missing = [], []
  for job in plan_jobs(embodiments, n, per_shard, tasks):
    if _shard_done(root, job.shard):
      stats.append(json.loads(_stats_path(root, job.shard).read_text()))
    else:
      missing.append(job.shard)
  return stats, missing


def is_complete(root: str | os.PathLike = DEFAULT_ROOT, embodiments=DEFAULT_EMBODIMENTS,
                episodes: int = DEFAULT_EPISODES, per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0,
                tasks=None) -> bool:
  """Every shard of the mixture is on disk (or was given up on, with its statistics saved)."""
  return not on_disk(root, embodiments, episodes, per_shard, scale, tasks)[1]


def ensure_default(root: str | os.PathLike = DEFAULT_ROOT, **kw) -> pathlib.Path:
  """Generate the default mixture under ``root`` if it is missing or incomplete (says so)."""
  if not is_complete(root, **kw):
    print(f"[data] the default mixture under {root} is missing or incomplete: generating it "
          "(resumable; `make data` does the same)", flush=True)
    stats = generate(root, **kw)
    print(report(stats), flush=True)
  return pathlib.Path(root)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.data.generate", description=__doc__.split("\n")[0])
  ap.add_argument("--out", default=DEFAULT_ROOT, help="store root (default %(default)s)")
  ap.add_argument("--embodiments", default=",".join(DEFAULT_EMBODIMENTS))
  ap.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="per task and variant at scale 1")
  ap.add_argument("--per-shard", type=int, default=DEFAULT_PER_SHARD)
  ap.add_argument("--scale", type=float, default=1.0, help="multiplies --episodes (GPU machine: e.g. 20)")
  ap.add_argument("--backend", default=None, help="mjx | c (default: from the JAX device)")
  ap.add_argument("--image-size", type=int, default=64)
  ap.add_argument("--tasks", default="", help="comma-separated task names (default: every demo task)")
  ap.add_argument("--no-progress", action="store_true")
  ap.add_argument("--part", default=None, help="I/N: the I-th of N generators filling one store (0-based): its block of shards, "
                  "then shards the others have not started")
  ap.add_argument("--report", action="store_true", help="print the tables of what is on disk; generate nothing")
  ap.add_argument("--action-noise", type=float, default=0.0, metavar="RAD",
                  help="sigma of noise on the executed arm targets, labels stay the expert's (recovery "
                       "demonstrations; use a fresh --out)")
  args = ap.parse_args(argv)
  embs = tuple(e for e in args.embodiments.split(",") if e)
  from ucag_jax import embodiments as emb_lib
  for e in embs:
    emb_lib.get(e)  # unknown names: a clear error listing the known ones
  tasks = tuple(t for t in args.tasks.split(",") if t) or None
  if args.report:
    stats, missing = on_disk(args.out, embs, args.episodes, args.per_shard, args.scale, tasks)
    print(report(stats))
    if missing:
      print(f"\n{len(missing)} shard(s) not complete on disk: {', '.join(missing)}")
    return 0
  part = None
  if args.part:
    try:
      part = _parts.parse(args.part)
    except ValueError as e:
      ap.error(str(e))
  t0 = time.perf_counter()
  stats = generate(args.out, embs, args.episodes, args.per_shard, args.scale, args.backend, args.image_size,
                   progress=not args.no_progress, tasks=tasks, part=part, action_noise_rad=args.action_noise)
  print(report(stats))
  print(f"\nstore: {args.out}  ({time.perf_counter() - t0:.0f} s; backend {stats[0]['backend'] if stats else '-'})")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
