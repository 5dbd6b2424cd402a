"""Batches computed ahead in worker processes: the same ``Loader.batch(step)``, faster.

:class:`~ucag_jax.data.loader.Loader` builds a batch on the host (HDF5 reads,
resizing, colour jitter, window assembly) in one Python thread; on a GPU that
is the bottleneck long before the model is. :class:`ParallelLoader` keeps
``ahead`` future steps in flight over ``workers`` processes, each holding its
own ``Loader`` over the same store with the same config and seed. Since
``Loader.batch(step)`` is a pure function of ``(seed, step)``, the batches and
their order are exactly those of the single-process loader: training with or
without workers gives the same run, and resume stays exact.

A growing store (``reindex_every`` > 0): only the parent's loader reads the
stores at re-index points (before it schedules a step); each step goes to a
worker with the parent's store history, which the worker replays first, so
every worker samples the same mixture the parent decided for that step.

Workers are started with ``spawn`` (never ``fork``: the parent holds JAX's
runtime threads) and pinned to JAX's CPU platform, so they take no GPU memory.
A worker exits by itself within a second once its parent is gone (a killed
training run would otherwise leave workers holding their episode caches).

::

  ld = ParallelLoader("runs/data/default", LoaderConfig(batch_size=128), seed=0, workers=12)
  b = ld.batch(0)      # == Loader(...).batch(0)
  ld.close()
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import threading
import time
from typing import Sequence

from ucag_jax.data import loader as loader_lib
from ucag_jax.data import schema

_WORKER_LOADER: loader_lib.Loader | None = None


def _exit_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
  """Daemon thread: end this process as soon as ``parent_pid`` is no longer its parent."""
  def watch():
    while os.getppid() == parent_pid:
      time.sleep(poll_s)
    os._exit(0)

  threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _init_worker(root, cfg: loader_lib.LoaderConfig, seed: int, history, parent_pid: int | None = None) -> None:
  """Process initialiser: JAX on the CPU only, then this worker's own loader (following the parent's
  store history, never reading the stores at re-index points itself)."""
  global _WORKER_LOADER
  if parent_pid is not None:
    _exit_with_parent(parent_pid)
  os.environ["JAX_PLATFORMS"] = "cpu"
  os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
  import jax  # noqa: PLC0415

  jax.config.update("jax_platforms", "cpu")
  _WORKER_LOADER = loader_lib.Loader(root, cfg, seed=seed, history=history, live=False)


def _batch_in_worker(step: int, history) -> schema.Batch:
  assert _WORKER_LOADER is not None, "worker not initialised"
  if history is not None:
    _WORKER_LOADER.sync(history)
  return _WORKER_LOADER.batch(step)


class ParallelLoader:
  """``Loader`` with ``batch(step)`` computed ahead in ``workers`` processes.

  Args:
    root: a store root (or roots), as for :class:`~ucag_jax.data.loader.Loader`.
    cfg: the :class:`~ucag_jax.data.loader.LoaderConfig`.
    seed: as for ``Loader``.
    workers: processes (>= 1).
    ahead: steps kept in flight (default ``2 * workers``).
    history: a store history to replay (``Loader(..., history=)``).

  Attributes:
    local: an in-process ``Loader`` over the same data (index, statistics,
      ``n_episodes``); a step asked for out of order drops what was scheduled
      and is built by the workers like any other.
  """

  def __init__(self, root: str | Sequence[str], cfg: loader_lib.LoaderConfig | None = None, seed: int = 0,
               workers: int = 4, ahead: int | None = None, *, history=None):
    if workers < 1:
      raise ValueError(f"ParallelLoader needs workers >= 1, got {workers} (use Loader for none)")
    self.local = loader_lib.Loader(root, cfg, seed=seed, history=history)  # validates the data first
    self.cfg, self.seed, self.workers = self.local.cfg, self.local.seed, int(workers)
    self.ahead = int(ahead) if ahead is not None else 2 * self.workers
    self._pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker, initargs=(root, self.cfg, self.seed, self.local.history, os.getpid()))
    self._futures: dict[int, concurrent.futures.Future] = {}
    self._next = None  # the step expected next (sequential access is prefetched)

  # the Loader's read-only surface, from the in-process copy
  @property
  def index(self):
    return self.local.index

  @property
  def n_episodes(self) -> int:
    return self.local.n_episodes

  @property
  def stats(self) -> dict:
    return {**self.local.stats, "workers": self.workers}

  @property
  def history(self):
    return self.local.history

  def batch(self, step: int) -> schema.Batch:
    """The batch of ``step`` (identical to ``Loader.batch(step)``); schedules the next ``ahead`` steps."""
    step = int(step)
    if self._next is not None and step != self._next:  # random access: drop what was scheduled
      for f in self._futures.values():
        f.cancel()
      self._futures.clear()
    for s in range(step, step + self.ahead):
      if s not in self._futures:
        self.local.advance(s)  # a growing store: the parent decides the step's mixture, the worker follows
        self._futures[s] = self._pool.submit(_batch_in_worker, s, self.local.history)
    self._next = step + 1
    try:
      return self._futures.pop(step).result()
    except concurrent.futures.process.BrokenProcessPool as e:
      raise RuntimeError(f"a loader worker died while building the batch of step {step} (out of memory? "
                         "see the worker's traceback above); each worker caches up to "
                         f"{self.cfg.cache_mb:g} MB of episodes: lower data.cache_mb= or use fewer workers "
                         "(data_workers=)") from e

  def close(self) -> None:
    """Stop the workers (pending batches are dropped)."""
    for f in self._futures.values():
      f.cancel()
    self._futures.clear()
    self._pool.shutdown(wait=True, cancel_futures=True)

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
