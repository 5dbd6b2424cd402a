"""The generator's device path: a mixture's shards made by :class:`~ucag_jax.experts.device.DeviceExpert` (MJX).

``python -m ucag_jax.data.generate --backend mjx --device-batch B`` hands
the shards of every task the device path runs
(:func:`ucag_jax.experts.device.device_tasks`) to :func:`generate_device`,
and the rest (plans re-planned mid-episode: gr1 ``handover_object``) to C
generator processes on the host's spare cores (:mod:`ucag_jax.data.generate`).

Per embodiment, the shards still to make are filled in **rounds**. A round
gives each unfinished shard the batches of attempts the host path would run
next (:func:`batches_due`: a shard of E episodes made in batches of n has
kept k so far; the host path runs batch after batch while k < E and fewer
than 3 E attempts were made, so the next ``ceil((E - k) / n)`` batches are
certain, capped by the attempts left), with the host path's seeds
(``Job.seed(attempt)``), task, action noise and start noise. Every row of
the round, over all tasks of the embodiment, is laid end to end and cut
into chunks of one fixed size (the last padded), each one
:meth:`~ucag_jax.experts.device.DeviceExpert.run_chunk` (one compile per
embodiment, chunk size and loop length bucket). The successful rows are
kept per shard in attempt order; a shard that has its episodes (or ran out
of attempts) is rendered, turned into episodes by
:func:`~ucag_jax.experts.episodes.to_episodes` and written, with its
statistics, exactly as :func:`ucag_jax.data.generate.run_job` does: a store
made this way reads, resumes and reports like any other (a shard complete
on disk is skipped). One device process per store: device shards are not
claimed (the host processes take only the host tasks' shards).

Shapes: R rows of a round, B chunk size.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import os
import pathlib
import sys
import time
from typing import Sequence

import numpy as np

from ucag_jax.data import shards as shards_lib


def split_jobs(jobs: Sequence[shards_lib.Job]) -> tuple[list[shards_lib.Job], list[shards_lib.Job]]:
  """``(device, host)``: the jobs whose task the device path runs on its embodiment, and the others."""
  from ucag_jax.experts import device  # noqa: PLC0415
  ok = {}
  dev, host = [], []
  for j in jobs:
    if j.embodiment not in ok:
      ok[j.embodiment] = set(device.device_tasks(j.embodiment))
    (dev if j.task in ok[j.embodiment] else host).append(j)
  return dev, host


def batches_due(job: shards_lib.Job, kept: int, attempted: int) -> int:
  """The batches of attempts the host path (:func:`ucag_jax.data.generate.run_job`) would surely run next
  for ``job`` with ``kept`` episodes after ``attempted`` attempts (0: the shard is finished)."""
  n = job.batch or job.episodes
  limit = shards_lib.MAX_ATTEMPT_FACTOR * job.episodes
  if kept >= job.episodes or attempted >= limit:
    return 0
  return min(math.ceil((job.episodes - kept) / n), math.ceil((limit - attempted) / n))


@dataclasses.dataclass
class _Shard:
  """One shard being made: its job, its task index, the kept rows' records, its counts."""

  job: shards_lib.Job
  task_id: int
  kept: list = dataclasses.field(default_factory=list)  # ChunkRecord s of kept rows, attempt order
  n_kept: int = 0
  attempted: int = 0
  failed: int = 0


def generate_device(root, jobs: Sequence[shards_lib.Job], device_batch: int, image_size: int = 64,
                    render_chunk: int | None = None, progress: bool = True, timings: dict | None = None,
                    max_steps: int | None = None, write_workers: int = 0) -> list[dict]:
  """Make the device jobs' shards under ``root`` (module docstring); returns their statistics.

  Args:
    root: the store root.
    jobs: :class:`~ucag_jax.data.generate.Job` s whose tasks the device path runs (:func:`split_jobs`).
    device_batch: episodes per device chunk (at most the first round's rows of an embodiment).
    image_size: square image side.
    render_chunk: frames per rendering call (default the device expert's).
    timings: a dict to add wall seconds to: ``rollout`` (reset, plan, loop, to the host), ``render``
      (frames and episodes), ``write`` (shards and statistics).
    max_steps: cut every episode at this many steps (tests; an episode cut short is a failure).
    write_workers: processes that compress and write the shards while the device goes on (0: this one);
      HDF5's gzip runs under h5py's global lock, so threads would not help.

  Raises:
    ValueError: ``device_batch`` < 1, or a job whose task the device path does not run.
  """
  from ucag_jax.experts import episodes as episodes_lib  # noqa: PLC0415
  from ucag_jax.data import store  # noqa: PLC0415
  if int(device_batch) < 1:
    raise ValueError(f"device_batch must be >= 1, got {device_batch}")
  dev, host = split_jobs(jobs)
  if host:
    raise ValueError(f"the device path does not run {sorted({(j.embodiment, j.task) for j in host})} "
                     "(re-planned mid-episode): give those shards to the host path (split_jobs)")
  root = pathlib.Path(root)
  root.mkdir(parents=True, exist_ok=True)
  timings = {} if timings is None else timings
  stats = []
  by_emb: dict[str, list[shards_lib.Job]] = collections.OrderedDict()
  tasks_of: dict[str, tuple[str, ...]] = {}
  for j in dev:
    tasks_of[j.embodiment] = tuple(dict.fromkeys(tasks_of.get(j.embodiment, ()) + (j.task,)))
    if shards_lib.shard_done(root, j):
      stats.append(json.loads(shards_lib.stats_path(root, j.shard).read_text()))
    else:
      by_emb.setdefault(j.embodiment, []).append(j)
  pool, env_before = None, {}
  if int(write_workers) > 0 and by_emb:
    import concurrent.futures  # noqa: PLC0415
    import multiprocessing  # noqa: PLC0415
    ctx = multiprocessing.get_context("spawn")  # a fork of a process holding an accelerator is unsafe
    # Writers start as shards need them and inherit the environment then: with JAX on the CPU and no
    # preallocation, importing a module that makes a jnp constant does not reach for the accelerator
    # this process holds (which failed with CUDA_ERROR_OUT_OF_MEMORY on an H100).
    env_before = {k: os.environ.get(k) for k in _WRITER_ENV}
    os.environ.update(_WRITER_ENV)
    pool = (concurrent.futures.ProcessPoolExecutor(int(write_workers), mp_context=ctx, initializer=_cpu_only), [],
            int(write_workers))
  try:
    for emb, emb_jobs in by_emb.items():
      dx = device_expert(emb, tasks_of[emb], image_size, render_chunk)
      for sigma, group in _by_start_noise(emb_jobs).items():
        stats += _fill(dx, root, group, sigma, int(device_batch), progress, timings, max_steps, store,
                       episodes_lib, pool)
    if pool is not None:
      t0 = time.perf_counter()
      for f in pool[1]:
        f.result()  # a failed write raises here
      timings["write"] = timings.get("write", 0.0) + time.perf_counter() - t0
  finally:
    if pool is not None:
      pool[0].shutdown(wait=True)
    for k, v in env_before.items():
      if v is None:
        os.environ.pop(k, None)
      else:
        os.environ[k] = v
  return stats


#: The environment the writer processes start in (JAX on the CPU, no device memory taken).
_WRITER_ENV = {"JAX_PLATFORMS": "cpu", "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}


_EXPERTS: dict = {}


def device_expert(embodiment: str, tasks: tuple[str, ...], image_size: int = 64,
                  render_chunk: int | None = None):
  """The :class:`~ucag_jax.experts.device.DeviceExpert` of these tasks, one per process and settings: its
  compiled programs serve every later call (a resumed or second round, a benchmark's timed run)."""
  from ucag_jax.experts import device  # noqa: PLC0415
  key = (embodiment, tuple(tasks), int(image_size), render_chunk)
  if key not in _EXPERTS:
    kw = {} if render_chunk is None else {"render_chunk": int(render_chunk)}
    _EXPERTS[key] = device.DeviceExpert(embodiment, tuple(tasks), image_size=int(image_size), **kw)
  return _EXPERTS[key]


def _by_start_noise(jobs: Sequence[shards_lib.Job]) -> dict[float, list[shards_lib.Job]]:
  out: dict[float, list[shards_lib.Job]] = {}
  for j in jobs:
    out.setdefault(float(j.start_noise_rad), []).append(j)
  return out


def _fill(dx, root, jobs, start_sigma, device_batch, progress, timings, max_steps, store, episodes_lib,
          pool) -> list[dict]:
  """Rounds of chunks until every shard of ``jobs`` (one embodiment, one start σ) is written."""
  shards = [_Shard(j, dx.tasks.index(j.task)) for j in jobs]
  chunk = None
  stats, round_no = [], 0
  while True:
    rows = []  # (shard index, seed)
    for i, sh in enumerate(shards):
      n = sh.job.batch or sh.job.episodes
      due = batches_due(sh.job, sh.n_kept, sh.attempted)
      rows += [(i, sh.job.seed(sh.attempted + a)) for a in range(due * n)]
    if not rows:
      break
    round_no += 1
    owner = np.array([r[0] for r in rows])
    seeds = np.array([r[1] for r in rows], np.int64)
    task = np.array([shards[i].task_id for i in owner], np.int32)
    sigma = np.array([shards[i].job.action_noise_rad for i in owner])
    chunk = chunk or min(device_batch, len(rows))  # one size for every chunk of this embodiment: one compile
    t0 = time.perf_counter()
    n_chunks = math.ceil(len(rows) / chunk)
    for c in range(n_chunks):
      idx = np.arange(c * chunk, min((c + 1) * chunk, len(rows)))
      pad = np.concatenate([idx, np.full(chunk - len(idx), idx[-1])])
      rec = dx.run_chunk(seeds[pad], task[pad], sigma[pad], start_sigma, max_steps=max_steps)
      for j, r in enumerate(idx):
        sh = shards[owner[r]]
        sh.attempted += 1
        if rec.success[j]:
          sh.kept.append(rec.take([j]))
          sh.n_kept += 1
        else:
          sh.failed += 1
      if progress:
        print(f"[data/device] {dx.embodiment} round {round_no}: chunk {c + 1}/{n_chunks} of {chunk} "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stdout, flush=True)
    timings["rollout"] = timings.get("rollout", 0.0) + time.perf_counter() - t0
    for sh in shards:
      if sh.job is not None and batches_due(sh.job, sh.n_kept, sh.attempted) == 0:
        stats.append(_write(dx, root, sh, store, episodes_lib, timings, pool))
        sh.job = None  # written (or being written by the pool)
    shards = [sh for sh in shards if sh.job is not None]
  return stats


def _write(dx, root, sh: _Shard, store, episodes_lib, timings, pool) -> dict:
  """Render a finished shard's kept episodes, then write it and its statistics as ``generate.run_job`` does
  (``pool``: ``(executor, futures, workers)`` to submit the write to and list its future in, or None)."""
  job = sh.job
  t0 = time.perf_counter()
  eps = []
  if sh.kept:
    from ucag_jax.experts.device import ChunkRecord  # noqa: PLC0415
    rec = ChunkRecord.concat(sh.kept)
    run = dx.episode_run(rec, np.arange(len(rec.seeds)), sh.task_id)
    eps, _ = episodes_lib.to_episodes(dx.task_envs[sh.task_id], run, depth=(job.variant != "nodepth"),
                                      expert=dx.experts[sh.task_id])
  t1 = time.perf_counter()
  timings["render"] = timings.get("render", 0.0) + t1 - t0
  noisy = job.action_noise_rad > 0 and not dx.is_hand
  st = dict(embodiment=job.embodiment, task=job.task, variant=job.variant, attempted=sh.attempted,
            succeeded=sh.attempted - sh.failed, stored=len(eps), frames=int(sum(e.length for e in eps)),
            fps=float(eps[0].meta.fps) if eps else 20.0, backend="mjx", path="device",
            action_noise_rad=float(job.action_noise_rad) if noisy else 0.0,
            start_noise_rad=0.0 if dx.is_hand else float(job.start_noise_rad))
  if pool is None:
    write_shard_and_stats(str(root), job.shard, eps, st)
  else:
    futures = pool[1]
    while sum(not f.done() for f in futures) >= 2 * pool[2]:  # bounded host memory
      next(f for f in futures if not f.done()).result()
    futures.append(pool[0].submit(write_shard_and_stats, str(root), job.shard, eps, st))
  timings["write"] = timings.get("write", 0.0) + time.perf_counter() - t1
  return st


def _cpu_only() -> None:
  """A writer process keeps JAX (if anything imports it) off the accelerator."""
  import jax  # noqa: PLC0415
  jax.config.update("jax_platforms", "cpu")


def write_shard_and_stats(root: str, shard: str, episodes: list, stats: dict) -> None:
  """The shard (if it kept any episode), then its statistics: the order ``generate._shard_done`` trusts."""
  from ucag_jax.data import store  # noqa: PLC0415
  root_p = pathlib.Path(root)
  if episodes:
    store.write_shard(root_p, shard, episodes, overwrite=True)
  shards_lib.write_json_atomic(shards_lib.stats_path(root_p, shard), stats)
