"""A generator shard's job and its bookkeeping on disk: what :mod:`~ucag_jax.data.generate` and its
device path (:mod:`~ucag_jax.data.device_generate`) share.

A :class:`Job` is one shard to make (its name sets its seeds); its statistics
live in ``<root>/stats/<shard>.json`` and :func:`shard_done` says whether the
shard on disk is the one the job asks for (the resume rule).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib

import numpy as np

MAX_ATTEMPT_FACTOR = 3  # give up on a shard after this many times its size in attempts


@dataclasses.dataclass(frozen=True)
class Job:
  """One shard to make: ``episodes`` successful demos of one task on one embodiment."""

  embodiment: str
  task: str
  variant: str  # "", "nodepth" or "noise"
  part: int
  episodes: int
  action_noise_rad: float = 0.0
  start_noise_rad: float = 0.0
  batch: int = 0  # episodes per rollout batch (0: ``episodes``); one size per task: one compile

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


def stats_path(root: pathlib.Path, shard: str) -> pathlib.Path:
  return root / "stats" / f"{shard}.json"


def shard_done(root: pathlib.Path, job: Job) -> bool:
  """The shard is complete on disk, or was given up on (no episode stored), with its statistics
  saved, and it was made the way ``job`` asks (same action and start noise: a shard of an
  older recipe under the same name is made again)."""
  from ucag_jax.data import store
  sp = stats_path(root, job.shard)
  if not sp.exists():
    return False
  st = json.loads(sp.read_text())
  if (not np.isclose(st.get("action_noise_rad", 0.0), job.action_noise_rad)
      or not np.isclose(st.get("start_noise_rad", 0.0), job.start_noise_rad)):
    return False
  return store.shard_complete(root, job.shard) or st["stored"] == 0


def write_json_atomic(path: pathlib.Path, obj) -> None:
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
  tmp.write_text(json.dumps(obj, indent=1))
  os.replace(tmp, path)
