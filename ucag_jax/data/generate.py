"""Generate the default demonstration mixture: every embodiment and task, its episodes made as the mixture says.

    python -m ucag_jax.data.generate [--out runs/data/default] [--episodes N]
        [--embodiments panda,aloha,gr1,human_hand] [--scale 1.0] [--backend c|mjx]
        [--start-noise RAD] [--action-noise RAD] [--noisy-share F]

For each embodiment and each of its demonstration tasks
(:func:`ucag_jax.sim.tasks.demo_tasks_for`), scripted experts
(:mod:`ucag_jax.experts`) run batches of seeded episodes; successful ones
are written as HDF5 shards (:mod:`ucag_jax.data.store`), failed ones are
counted and dropped. The human hand additionally records a *no-depth*
variant (keypoints in pixels only, 3-D channels masked). The job is
resumable: a shard that is complete on disk (made with the same noise
settings) is skipped, and its expert statistics are read back from
``stats/<shard>.json``. At the end it prints the per-task expert success and
the hours of demonstration per embodiment (the paper's Table 1).

The mixture (:class:`Mixture`, default :data:`DEFAULT_MIXTURE`) says how many
episodes each embodiment and task gets and how they are made: every robot
episode starts from a random arm pose near home (``start_noise_rad``: each
arm joint uniform within ±σ, so the state at ``t = 0`` does not predict the
target), and a share of each robot task's episodes (``noisy_share``, own
shards ``<embodiment>__<task>-noise__NNN.h5``, own seeds) is noise-injected
(DART-style: ``action_noise_rad`` on the executed arm targets, the labels
the expert's own commands). ``--episodes N`` gives every task N episodes
with the default's noise settings; ``--start-noise``, ``--action-noise`` and
``--noisy-share`` change those.

``--part I/N`` lets N processes (each pinned to a few cores) fill one store
together (the index is written under a lock). Process I makes the I-th of N
contiguous blocks of the shards first, then takes over shards of the other
blocks that nobody has started, from the end of the list backwards, so that
a process whose tasks are quick helps the slow ones. A shard is claimed
through an exclusive lock on ``claims/<shard>.lock`` (fcntl; released when
the shard is written or its process dies), so no shard is made twice and a
killed process's shards are free for the next run. The processes must share
one machine. ``--workers N`` starts those N processes itself (this one is part
0; the others' output goes to ``logs/part<I>of<N>.log`` under the store); the
default is one per core, up to :data:`MAX_WORKERS`, on the C backend (a C
rollout and its rendering keep about one core busy) and one on MJX (one
device). ``make data`` and the training recipe's automatic generation use
it. ``--report`` prints the tables of what is on disk without
generating anything.

``--device-batch B`` (MJX, a GPU machine) makes the shards of every task
whose expert is planned once on the device path
(:mod:`ucag_jax.data.device_generate`): whole chunks of B episodes of one
embodiment (its tasks as per-episode data) reset, planned and stepped to
their ends in jitted calls, frames rendered for the kept episodes only,
written as the same shards (same seeds, same layouts, same schema; resumed
the same way). The tasks whose experts re-plan on the host mid-episode stay
on the C generator: gr1 ``handover_object`` (each stage planned again on
where the last one left the object; :func:`ucag_jax.experts.device.host_tasks`).
Their shards go to ``--workers N`` C-backend processes started beside the
device path (default: one per spare core, up to :data:`MAX_WORKERS`).
``--only host|device`` restricts a process to one side (what those workers get).

``--scale`` multiplies every episode count of the mixture (the default is
sized for about 8 minutes on a 2-core CPU, panda pick_cube first: see
experiments/results/data_default_mixture_cpu.md; use e.g. ``--scale 20`` on a
GPU machine with ``--backend mjx``).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import time
from typing import Sequence

from ucag_jax import _parts
from ucag_jax.data.shards import MAX_ATTEMPT_FACTOR, Job
from ucag_jax.data.shards import shard_done as _shard_done
from ucag_jax.data.shards import stats_path as _stats_path
from ucag_jax.data.shards import write_json_atomic as _write_json_atomic

import numpy as np

DEFAULT_ROOT = "runs/data/default"
DEFAULT_EMBODIMENTS = ("panda", "aloha", "gr1", "human_hand")
DEFAULT_EPISODES = 8  # per task and variant of a uniform mixture (``--episodes N``)
DEFAULT_PER_SHARD = 8
MAX_WORKERS = 4  # default generator processes at most (each holds ~2 GB: its own compiled programs)
NOISE_VARIANT = "noise"  # the shards of noise-injected demonstrations


@dataclasses.dataclass(frozen=True)
class Mixture:
  """What a store holds: demonstrations per embodiment and task, and how they are made.

  Attributes:
    episodes: per task (and per variant: the human hand's RGB-only ``nodepth``
      variant gets half) for an embodiment not in ``per_embodiment``.
    per_embodiment: ``((embodiment, episodes), ...)`` overriding ``episodes``.
    per_task: ``(((embodiment, task), episodes), ...)`` overriding both.
    noisy_share: of each robot task's episodes, this share is made with
      action noise (own shards, variant ``"noise"``, own seeds); the rest are
      clean. The human hand takes no noise.
    action_noise_rad: σ of that noise (``experts.run``'s ``action_noise_rad``).
    start_noise_rad: σ of the random arm start poses of every robot episode
      (``experts.run``'s ``start_noise_rad``); 0: all start at home.
    start_noise_per_embodiment: ``((embodiment, σ), ...)`` overriding
      ``start_noise_rad`` (a body whose experts tolerate less).
  """

  episodes: int = DEFAULT_EPISODES
  per_embodiment: tuple[tuple[str, int], ...] = ()
  per_task: tuple[tuple[tuple[str, str], int], ...] = ()
  noisy_share: float = 0.0
  action_noise_rad: float = 0.0
  start_noise_rad: float = 0.0
  start_noise_per_embodiment: tuple[tuple[str, float], ...] = ()

  def __post_init__(self):
    if not 0.0 <= self.noisy_share <= 1.0:
      raise ValueError(f"noisy_share must be in [0, 1], got {self.noisy_share}")
    for name, v in [("action_noise_rad", self.action_noise_rad), ("start_noise_rad", self.start_noise_rad)] + [
        (f"start_noise_per_embodiment[{e!r}]", x) for e, x in self.start_noise_per_embodiment]:
      if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {v}")
    if self.noisy_share > 0 and self.action_noise_rad == 0:
      raise ValueError("noisy_share > 0 needs action_noise_rad > 0")

  def episodes_for(self, embodiment: str, task: str, scale: float = 1.0) -> int:
    """Episodes of ``task`` on ``embodiment`` (its main variant) at ``scale``, at least 1."""
    n = dict(self.per_task).get((embodiment, task), dict(self.per_embodiment).get(embodiment, self.episodes))
    return max(1, int(round(n * scale)))

  def start_noise_for(self, embodiment: str) -> float:
    """σ of the random start poses of ``embodiment``'s episodes (rad)."""
    return float(dict(self.start_noise_per_embodiment).get(embodiment, self.start_noise_rad))

  def scaled(self, scale: float) -> "Mixture":
    """The same mixture with every count multiplied by ``scale`` (rounded, at least 1)."""
    if scale == 1.0:
      return self
    r = lambda n: max(1, int(round(n * scale)))
    return dataclasses.replace(self, episodes=r(self.episodes),
                               per_embodiment=tuple((e, r(n)) for e, n in self.per_embodiment),
                               per_task=tuple((k, r(n)) for k, n in self.per_task))


#: What ``make data`` makes (and ``ensure_default``): sized to finish within ~8 minutes on a 2-core CPU
#: from scratch (measured: experiments/results/data_default_mixture_cpu.md), panda pick_cube first
#: (the task trained and measured closed loop on). ``--scale`` multiplies it for bigger machines.
DEFAULT_MIXTURE = Mixture(
    episodes=8,
    # pick_cube: 42 clean + 21 noisy in shards of 7 (one batch size); a retry batch's extra successes are
    # kept, so the store holds a few more (measured: the record above).
    per_embodiment=(("panda", 9), ("aloha", 3), ("gr1", 3), ("human_hand", 2)),
    per_task=((("panda", "pick_cube"), 63), (("gr1", "handover_object"), 2)),  # handover: 450 steps
    noisy_share=1 / 3,
    # On top of the random starts: 0.005 rad keeps panda pick_cube at 40/40 (0.01 rad, the README's level from
    # home, drops it to 31/40; 0.03 rad from home to 2/26).
    action_noise_rad=0.005,
    # The largest σ at which panda's experts keep >= 95 % (0.25 rad: push 88 %; higher starts need more
    # than the 20-step approach phase); gr1's grasps from beside tolerate less (0.1 rad: 75-90 %).
    start_noise_rad=0.2,
    start_noise_per_embodiment=(("gr1", 0.05),),
)


def _as_mixture(episodes: "int | Mixture") -> Mixture:
  """An int is a uniform mixture of that many episodes per task, clean, from home."""
  return episodes if isinstance(episodes, Mixture) else Mixture(episodes=int(episodes))


def plan_jobs(embodiments, episodes: "int | Mixture", per_shard: int, tasks=None, scale: float = 1.0,
              first_part: int = 0) -> list[Job]:
  """The shards of a mixture, in a fixed order (``tasks``: only these task names).

  ``episodes``: a :class:`Mixture`, or an int (a uniform mixture: that many
  clean episodes per task and variant, starting at home). ``first_part``:
  each task's shards are numbered from it (``..._{first_part:03d}.h5`` on):
  a shard's name sets its seeds (:meth:`Job.seed`), so another number gives
  demonstrations from seeds no other round used (e.g. 100 for a second round).
  """
  if first_part < 0:
    raise ValueError(f"first_part must be >= 0, got {first_part}")
  from ucag_jax import embodiments as emb_lib
  from ucag_jax import experts
  from ucag_jax.sim import tasks as tasks_lib
  mix = _as_mixture(episodes)
  jobs = []
  for emb in embodiments:
    is_hand = emb_lib.get(emb).family == "human_hand"
    for task in tasks_lib.demo_tasks_for(emb):
      if tasks is not None and task.name not in tasks:
        continue
      if not experts.has_plan(task.name, emb):
        _warn_once(f"[data] no expert plan for {task.name!r} on {emb!r}: it has no demonstrations in the mixture")
        continue
      n = mix.episodes_for(emb, task.name, scale)
      start = 0.0 if is_hand else mix.start_noise_for(emb)
      if is_hand:
        variants = (("", n, 0.0), ("nodepth", max(1, n // 2), 0.0))
      else:
        n_noisy = int(round(n * mix.noisy_share))
        variants = (("", n - n_noisy, 0.0), (NOISE_VARIANT, n_noisy, mix.action_noise_rad))
      task_jobs = []
      for variant, k_eps, sigma in variants:
        if k_eps <= 0:
          continue
        m = -(-k_eps // per_shard)  # shards of at most per_shard episodes, sizes within one of each other
        parts = [k_eps // m + (1 if i < k_eps % m else 0) for i in range(m)]
        task_jobs += [Job(emb, task.name, variant, first_part + i, k, sigma, start) for i, k in enumerate(parts)]
      # Every rollout batch of a task has one size, its smallest shard's (a new batch size compiles
      # the env and the expert again); a bigger shard takes several batches.
      batch = min(j.episodes for j in task_jobs)
      jobs += [dataclasses.replace(j, batch=batch) for j in task_jobs]
  return jobs


_WARNED: set = set()


def _warn_once(msg: str) -> None:
  if msg not in _WARNED:
    _WARNED.add(msg)
    print(msg, file=sys.stderr, flush=True)


def run_job(job: Job, root: pathlib.Path, backend: str | None, image_size: int, envs_cache: dict) -> dict:
  """Make one shard (``job``'s action and start noise); returns its statistics (attempted,
  succeeded, frames, fps, the noise levels). A shard of the same name made another way is replaced."""
  from ucag_jax import experts
  from ucag_jax.data import store
  from ucag_jax.sim import envs, tasks as tasks_lib
  key = (job.embodiment, job.task)
  if key not in envs_cache:
    env = envs.Env(job.embodiment, tasks_lib.get_task(job.task), backend=backend, image_size=image_size)
    envs_cache[key] = (env, experts.Expert(env))
  env, expert = envs_cache[key]
  kept, attempted, failed, steps = [], 0, 0, []
  n = job.batch or job.episodes  # every batch of the task one size, retries too (plan_jobs)
  while len(kept) < job.episodes and attempted < MAX_ATTEMPT_FACTOR * job.episodes:
    seeds = [job.seed(attempted + i) for i in range(n)]
    run = experts.run(env, experts.seed_keys(seeds), seeds=seeds, expert=expert,
                      action_noise_rad=job.action_noise_rad, start_noise_rad=job.start_noise_rad)
    eps, n_failed = experts.to_episodes(env, run, depth=(job.variant != "nodepth"), expert=expert)
    attempted += n
    failed += n_failed
    kept += eps
    steps += [e.length for e in eps]
  # A retry batch's extra successes are kept (rolled and rendered already): a shard may hold up to
  # batch - 1 more episodes than asked.
  if kept:
    store.write_shard(root, job.shard, kept, overwrite=True)  # _shard_done said it is not the one wanted
  stats = dict(embodiment=job.embodiment, task=job.task, variant=job.variant, attempted=attempted,
               succeeded=attempted - failed, stored=len(kept), frames=int(sum(e.length for e in kept)),
               fps=float(kept[0].meta.fps) if kept else 20.0, backend=env.backend,
               action_noise_rad=float(run.action_noise_rad), start_noise_rad=float(run.start_noise_rad))
  _write_json_atomic(_stats_path(root, job.shard), stats)
  return stats


def generate(root: str | os.PathLike = DEFAULT_ROOT, embodiments=DEFAULT_EMBODIMENTS,
             episodes: "int | Mixture" = DEFAULT_MIXTURE, per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0,
             backend: str | None = None, image_size: int = 64, progress: bool = True, tasks=None,
             part: tuple[int, int] | None = None, first_part: int = 0, only: str | None = None) -> list[dict]:
  """Make (or complete) the mixture under ``root``; returns the per-shard statistics.

  ``only``: ``"host"`` / ``"device"`` keeps the shards of the tasks the device path does not / does run
  (:func:`ucag_jax.data.device_generate.split_jobs`); None: every shard.

  ``episodes``: a :class:`Mixture` (default :data:`DEFAULT_MIXTURE`) or an int
  (a uniform, clean mixture; :func:`plan_jobs`); ``scale`` multiplies its counts.
  ``part=(i, n)``: the i-th of n parallel generators (module docstring): its own
  contiguous block of the shards, then unclaimed shards of the others. The
  statistics returned are those of its own block and of the shards it made.
  """
  from tqdm import tqdm
  root = pathlib.Path(root)
  root.mkdir(parents=True, exist_ok=True)
  jobs = _only(plan_jobs(embodiments, episodes, per_shard, tasks, scale, first_part), only)
  own = jobs
  if part is not None:
    own = _parts.block(jobs, *part)
    jobs = _parts.steal_order(jobs, *part)  # then help the others, from the end
  own_shards = {j.shard for j in own}
  all_stats, envs_cache = [], {}
  bar = tqdm(jobs, desc="generate", unit="shard", disable=not progress, file=sys.stdout)
  for job in bar:
    bar.set_postfix_str(job.shard)
    if _shard_done(root, job):
      if job.shard in own_shards:  # resumed: complete on disk
        all_stats.append(json.loads(_stats_path(root, job.shard).read_text()))
      continue
    claim = _parts.claim(root / "claims" / f"{job.shard}.lock") if part is not None else contextlib.nullcontext(True)
    with claim as held:
      if not held:  # another generator is making it
        continue
      if _shard_done(root, job):  # finished while we waited for the lock
        if job.shard in own_shards:
          all_stats.append(json.loads(_stats_path(root, job.shard).read_text()))
        continue
      all_stats.append(run_job(job, root, backend, image_size, envs_cache))
  return all_stats


ONLY = ("host", "device")


def _only(jobs: list[Job], only: str | None) -> list[Job]:
  if only is None:
    return jobs
  if only not in ONLY:
    raise ValueError(f"only must be one of {ONLY} or None, got {only!r}")
  from ucag_jax.data import device_generate  # noqa: PLC0415
  dev, host = device_generate.split_jobs(jobs)
  return dev if only == "device" else host


def spare_workers() -> int:
  """C generator processes beside the device path: one per core but one (the device's), from 1 to
  :data:`MAX_WORKERS`."""
  return max(1, min(MAX_WORKERS, (os.cpu_count() or 1) - 1))


def generate_with_device(root: str | os.PathLike, device_batch: int, workers: int, cli_args: list[str],
                         progress: bool = True, render_chunk: int | None = None, write_workers: int = 0,
                         **kw) -> list[dict]:
  """The device path for the tasks it runs, ``workers`` C processes for the rest, in one run.

  ``cli_args``: the command line of the host processes (the store and the mixture; ``--backend c
  --only host`` is added; they run JAX on the CPU, :func:`host_only_env`).
  ``kw``: :func:`generate`'s mixture arguments and ``image_size``. Returns the statistics of every shard
  of the mixture on disk; a failed host process raises ``RuntimeError`` naming its log (after the device
  path finished).
  """
  from ucag_jax.data import device_generate  # noqa: PLC0415
  root = pathlib.Path(root)
  keep = {k: kw[k] for k in ("embodiments", "episodes", "per_shard", "scale", "tasks", "first_part") if k in kw}
  dev, host = device_generate.split_jobs(plan_jobs(**keep))
  host_todo = [j for j in host if not _shard_done(root, j)]
  procs = []
  if host_todo:
    n = max(1, min(int(workers), len(host_todo)))
    print(f"[data] {len(host_todo)} shard(s) of host-planned tasks "
          f"({', '.join(sorted({f'{j.embodiment}/{j.task}' for j in host_todo}))}) go to {n} C generator "
          f"process(es) (logs under {root}/logs/)", flush=True)
    procs = [start_part(root, i, n, cli_args + ["--backend", "c", "--only", "host"], env=host_only_env())
             for i in range(n)]
  try:
    device_generate.generate_device(root, dev, device_batch, image_size=kw.get("image_size", 64),
                                    render_chunk=render_chunk, progress=progress, write_workers=write_workers)
  finally:
    results = [(p.wait(), path) for p, path in procs]
  _raise_failed(results)
  return on_disk(root, **keep)[0]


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
            episodes: "int | Mixture" = DEFAULT_MIXTURE, per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0,
            tasks=None, first_part: int = 0) -> tuple[list[dict], list[str]]:
  """The statistics of the mixture's shards that are complete on disk, and the names of those that are not."""
  root = pathlib.Path(root)
  stats, missing = [], []
  for job in plan_jobs(embodiments, episodes, per_shard, tasks, scale, first_part):
    if _shard_done(root, job):
      stats.append(json.loads(_stats_path(root, job.shard).read_text()))
    else:
      missing.append(job.shard)
  return stats, missing


def is_complete(root: str | os.PathLike = DEFAULT_ROOT, embodiments=DEFAULT_EMBODIMENTS,
                episodes: "int | Mixture" = DEFAULT_MIXTURE, per_shard: int = DEFAULT_PER_SHARD, scale: float = 1.0,
                tasks=None, first_part: int = 0) -> bool:
  """Every shard of the mixture is on disk (or was given up on, with its statistics saved)."""
  return not on_disk(root, embodiments, episodes, per_shard, scale, tasks, first_part)[1]


def default_workers(backend: str | None = None) -> int:
  """Generator processes for ``backend`` (None: the JAX device's): one per core up to
  :data:`MAX_WORKERS` on the C backend, 1 on MJX."""
  if backend is None:
    from ucag_jax.sim import envs  # noqa: PLC0415
    backend = envs.default_backend()
  return 1 if backend == "mjx" else max(1, min(MAX_WORKERS, os.cpu_count() or 1))


def start_part(root: str | os.PathLike, i: int, n: int, cli_args: list[str],
               env: dict | None = None) -> tuple[subprocess.Popen, pathlib.Path]:
  """Start ``python -m ucag_jax.data.generate <cli_args> --part i/n`` in the background.

  Its output goes to ``<root>/logs/part<i>of<n>.log``; returns the process and that path. ``env``:
  variables set for it on top of this process's (e.g. :func:`host_only_env`).
  """
  log_path = pathlib.Path(root) / "logs" / f"part{i}of{n}.log"
  log_path.parent.mkdir(parents=True, exist_ok=True)
  cmd = [sys.executable, "-m", "ucag_jax.data.generate", *cli_args, "--part", f"{i}/{n}", "--workers", "1",
         "--no-progress"]
  with open(log_path, "w") as log:
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                            env=None if env is None else {**os.environ, **env}), log_path


def host_only_env() -> dict:
  """The variables of a C generator process beside a device process: JAX on the CPU (it would otherwise take
  the accelerator, and most of its memory, for its rendering), with XLA's CPU fusion emitters off (see
  :mod:`ucag_jax.sim.envs`; only where this jaxlib's XLA still has the flag, :func:`cpu_fusion_flag_known`)."""
  flags = os.environ.get("XLA_FLAGS", "")
  if "--xla_cpu_use_fusion_emitters" not in flags and cpu_fusion_flag_known():
    flags = (flags + " --xla_cpu_use_fusion_emitters=false").strip()
  return {"JAX_PLATFORMS": "cpu", "XLA_FLAGS": flags, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}


def cpu_fusion_flag_known() -> bool:
  """Whether the installed jaxlib's XLA parses ``--xla_cpu_use_fusion_emitters`` (jaxlib < 0.11; a
  newer XLA dropped the flag and aborts on it: "Unknown flag in XLA_FLAGS")."""
  from importlib import metadata  # noqa: PLC0415
  try:
    major, minor = (int(x) for x in metadata.version("jaxlib").split(".")[:2])
  except (metadata.PackageNotFoundError, ValueError):
    return True
  return (major, minor) < (0, 11)


def wait_parts(procs: Sequence[tuple[subprocess.Popen, "str | os.PathLike"]]) -> None:
  """Wait for :func:`start_part` processes; ``RuntimeError`` naming the log of each that failed."""
  _raise_failed([(p.wait(), path) for p, path in procs])


def _raise_failed(results: Sequence[tuple[int, pathlib.Path]]) -> None:
  failed = [(rc, path) for rc, path in results if rc != 0]
  if failed:
    tails = "; ".join(f"{path} (exit {rc}): {_tail(path)}" for rc, path in failed)
    raise RuntimeError(f"{len(failed)} of {len(results)} generator process(es) failed: {tails}. The finished "
                       "shards are kept: run the same command again to complete the store")


def generate_parallel(root: str | os.PathLike, workers: int, cli_args: list[str], progress: bool = True,
                      own_part: int = 0, **kw) -> list[dict]:
  """:func:`generate` as ``workers`` processes filling ``root`` together (``--part I/N``).

  This process is part ``own_part`` (``kw``: :func:`generate`'s arguments);
  parts ``own_part + 1 .. N-1`` run ``python -m ucag_jax.data.generate``
  with ``cli_args`` (the same store and mixture on the command line), their
  output in ``<root>/logs/``; parts below ``own_part`` are someone else's
  (e.g. :func:`start_part` in the background). Returns the statistics of
  every shard of the mixture on disk. A part that fails raises
  ``RuntimeError`` naming its log (the shards it finished are kept).
  """
  root = pathlib.Path(root)
  if workers <= 1:
    return generate(root, progress=progress, **kw)
  procs = [start_part(root, i, workers, cli_args) for i in range(own_part + 1, workers)]
  try:
    generate(root, progress=progress, part=(own_part, workers), **kw)
  finally:
    results = [(p.wait(), path) for p, path in procs]
  _raise_failed(results)
  keep = {k: kw[k] for k in ("embodiments", "episodes", "per_shard", "scale", "tasks", "first_part") if k in kw}
  return on_disk(root, **keep)[0]


def _tail(path: "str | os.PathLike", n: int = 3) -> str:
  lines = [x for x in pathlib.Path(path).read_text(errors="replace").splitlines() if x.strip()]
  return " | ".join(lines[-n:]) or "(empty log)"


def ensure_default(root: str | os.PathLike = DEFAULT_ROOT, workers: int | None = None, **kw) -> pathlib.Path:
  """Generate the default mixture under ``root`` if it is missing or incomplete (says so).

  ``workers``: generator processes (default :func:`default_workers`); with
  ``kw`` (other :func:`generate` arguments) it runs in this process alone.
  """
  if not is_complete(root, **kw):
    n = 1 if kw else (default_workers() if workers is None else int(workers))
    print(f"[data] the default mixture under {root} is missing or incomplete: generating it with {n} "
          "process(es) (resumable; `make data` does the same)", flush=True)
    stats = generate_parallel(root, n, ["--out", str(root)], **kw) if n > 1 else generate(root, **kw)
    print(report(stats), flush=True)
  return pathlib.Path(root)


def mixture_from_args(episodes: int | None = None, action_noise_rad: float | None = None,
                      noisy_share: float | None = None, start_noise_rad: float | None = None) -> Mixture:
  """:data:`DEFAULT_MIXTURE` with the command line's changes (None: keep the default's).

  ``episodes``: the same count for every task; ``action_noise_rad`` 0 makes
  no noisy share; a noisy share without a σ takes the default σ.
  """
  mix = DEFAULT_MIXTURE
  if episodes is not None:
    mix = dataclasses.replace(mix, episodes=int(episodes), per_embodiment=(), per_task=())
  if action_noise_rad is not None:
    mix = dataclasses.replace(mix, action_noise_rad=float(action_noise_rad),
                              noisy_share=mix.noisy_share if action_noise_rad > 0 else 0.0)
  if noisy_share is not None:
    mix = dataclasses.replace(mix, noisy_share=float(noisy_share))
  if start_noise_rad is not None:
    mix = dataclasses.replace(mix, start_noise_rad=float(start_noise_rad))
  return mix


def _without_flag(argv: list[str], flag: str) -> list[str]:
  """``argv`` without ``flag VALUE`` / ``flag=VALUE``."""
  out, skip = [], False
  for a in argv:
    if skip:
      skip = False
    elif a == flag:
      skip = True
    elif not a.startswith(flag + "="):
      out.append(a)
  return out


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.data.generate", description=__doc__.split("\n")[0])
  ap.add_argument("--out", default=DEFAULT_ROOT, help="store root (default %(default)s)")
  ap.add_argument("--embodiments", default=",".join(DEFAULT_EMBODIMENTS))
  ap.add_argument("--episodes", type=int, default=None,
                  help="episodes per task at scale 1, the same for every task (default: the default mixture's "
                       "counts, DEFAULT_MIXTURE); the noise settings stay the mixture's unless given below")
  ap.add_argument("--per-shard", type=int, default=DEFAULT_PER_SHARD)
  ap.add_argument("--scale", type=float, default=1.0, help="multiplies --episodes (GPU machine: e.g. 20)")
  ap.add_argument("--backend", default=None, help="mjx | c (default: from the JAX device)")
  ap.add_argument("--image-size", type=int, default=64)
  ap.add_argument("--tasks", default="", help="comma-separated task names (default: every demo task)")
  ap.add_argument("--no-progress", action="store_true")
  ap.add_argument("--part", default=None, help="I/N: the I-th of N generators filling one store (0-based): its block of shards, "
                  "then shards the others have not started")
  ap.add_argument("--first-part", type=int, default=0, metavar="P",
                  help="number each task's shards from P (a shard's name sets its seeds: e.g. 100 makes a second "
                       "round of demonstrations from seeds no first round used)")
  ap.add_argument("--report", action="store_true", help="print the tables of what is on disk; generate nothing")
  ap.add_argument("--workers", type=int, default=None, metavar="N",
                  help="generator processes filling the store together (default: one per core up to "
                       f"{MAX_WORKERS} on the C backend, 1 on MJX); not with --part")
  ap.add_argument("--device-batch", type=int, default=None, metavar="B",
                  help="MJX: make the shards of the tasks planned once on the device, B episodes per jitted "
                       "chunk (e.g. 4096 on a GPU); the re-planned tasks (gr1 handover_object) go to --workers "
                       "C processes beside it (default: the spare cores)")
  ap.add_argument("--render-chunk", type=int, default=None, metavar="N",
                  help="with --device-batch: frames per rendering call (default 512)")
  ap.add_argument("--write-workers", type=int, default=0, metavar="N",
                  help="with --device-batch: processes that compress and write the shards while the device "
                       "goes on (default 0: the device process itself)")
  ap.add_argument("--only", choices=ONLY, default=None,
                  help="make only the shards of the tasks the device path does not (host) / does (device) run")
  ap.add_argument("--action-noise", type=float, default=None, metavar="RAD",
                  help="sigma of the noise on the executed arm targets of the noisy share, labels stay the "
                       f"expert's (recovery demonstrations; default {DEFAULT_MIXTURE.action_noise_rad}; 0: none)")
  ap.add_argument("--noisy-share", type=float, default=None, metavar="F",
                  help=f"share of each robot task's episodes made with action noise (default "
                       f"{DEFAULT_MIXTURE.noisy_share:.3g}; 1: all)")
  ap.add_argument("--start-noise", type=float, default=None, metavar="RAD",
                  help="random arm start poses: each arm joint uniform within +-RAD of home (default "
                       f"{DEFAULT_MIXTURE.start_noise_rad}; 0: every episode starts at home)")
  args = ap.parse_args(argv)
  from ucag_jax import _jaxcache  # noqa: PLC0415
  _jaxcache.configure()  # $JAX_COMPILATION_CACHE_DIR, small programs too
  embs = tuple(e for e in args.embodiments.split(",") if e)
  from ucag_jax import embodiments as emb_lib
  for e in embs:
    emb_lib.get(e)  # unknown names: a clear error listing the known ones
  tasks = tuple(t for t in args.tasks.split(",") if t) or None
  try:
    mix = mixture_from_args(args.episodes, args.action_noise, args.noisy_share, args.start_noise)
  except ValueError as e:
    ap.error(str(e))
  if args.report:
    stats, missing = on_disk(args.out, embs, mix, args.per_shard, args.scale, tasks, args.first_part)
    print(report(stats))
    if missing:
      by_job = collections.Counter(m.rsplit("__", 1)[0] for m in missing)
      shown = ", ".join(missing[:8]) + (f", ... ({len(missing) - 8} more)" if len(missing) > 8 else "")
      print(f"\n{len(missing)} shard(s) not complete on disk: {shown}\n  per task: "
            + ", ".join(f"{k} {n}" for k, n in sorted(by_job.items()))
            + "\n  (rerun the same command without --report to make them)")
    return 0
  part = None
  if args.part:
    try:
      part = _parts.parse(args.part)
    except ValueError as e:
      ap.error(str(e))
  if args.workers is not None and args.workers < 1:
    ap.error(f"--workers must be >= 1, got {args.workers}")
  if part is not None and (args.workers or 1) > 1:
    ap.error("--workers starts the --part processes itself: give one or the other")
  t0 = time.perf_counter()
  kw = dict(embodiments=embs, episodes=mix, per_shard=args.per_shard, scale=args.scale, backend=args.backend,
            image_size=args.image_size, tasks=tasks, first_part=args.first_part)
  if args.device_batch is not None:
    if args.device_batch < 1:
      ap.error(f"--device-batch must be >= 1, got {args.device_batch}")
    if args.backend not in (None, "mjx"):
      ap.error(f"--device-batch runs the experts on MJX; got --backend {args.backend}")
    if part is not None or args.only is not None:
      ap.error("--device-batch runs one device process per store: not with --part or --only")
    if args.render_chunk is not None and args.render_chunk < 1:
      ap.error(f"--render-chunk must be >= 1, got {args.render_chunk}")
    if args.write_workers < 0:
      ap.error(f"--write-workers must be >= 0, got {args.write_workers}")
    cli = list(argv if argv is not None else sys.argv[1:])
    for flag in ("--workers", "--device-batch", "--render-chunk", "--backend", "--write-workers"):
      cli = _without_flag(cli, flag)
    kw.pop("backend")
    try:
      stats = generate_with_device(args.out, args.device_batch, args.workers or spare_workers(), cli,
                                   progress=not args.no_progress, render_chunk=args.render_chunk,
                                   write_workers=args.write_workers, **kw)
    except RuntimeError as e:
      print(f"[data] error: {e}", file=sys.stderr)
      return 1
    print(report(stats))
    print(f"\nstore: {args.out}  ({time.perf_counter() - t0:.0f} s; device path on mjx, host-planned tasks on c)")
    return 0
  kw["only"] = args.only
  workers = 1 if part is not None else (args.workers or default_workers(args.backend))
  if workers > 1:
    cli = [a for a in (argv if argv is not None else sys.argv[1:])]
    cli = _without_flag(cli, "--workers")
    print(f"[data] {workers} generator processes (this one is part 0; the others log to {args.out}/logs/)",
          flush=True)
    try:
      stats = generate_parallel(args.out, workers, cli, progress=not args.no_progress, **kw)
    except RuntimeError as e:
      print(f"[data] error: {e}", file=sys.stderr)
      return 1
  else:
    stats = generate(args.out, progress=not args.no_progress, part=part, **kw)
  print(report(stats))
  print(f"\nstore: {args.out}  ({time.perf_counter() - t0:.0f} s; backend {stats[0]['backend'] if stats else '-'})")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
