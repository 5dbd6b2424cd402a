"""A store that grows while training reads it: which shards are in the mixture at each step.

Generators keep writing shards into a store (:mod:`ucag_jax.data.store`)
while a run trains on it. :class:`GrowingStore` decides, deterministically,
which of them the loader samples at step t:

* **Re-index points** are the steps ``r = k * every`` (k >= 1; ``every`` is
  :attr:`~ucag_jax.data.loader.LoaderConfig.reindex_every`). The shards the
  store holds when the loader starts join at step 0.
* At a re-index point every root's ``index.json`` is read again
  (:meth:`~ucag_jax.data.store.Dataset.refresh`): each shard it lists that
  is not in the mixture yet and passes the store's checks (file present with
  the indexed size and SHA-256, its episodes as indexed) joins, root by root,
  in name order. A shard is listed only after its file was written completely
  and renamed into place, so a half-written file (a ``.tmp``, or an ``*.h5``
  the index does not list yet) is never read; it joins at a later point.
* Joined episodes go after those already in the mixture, so the mixture of
  step t is a prefix of the loader's entries: the shards of the joins at
  steps <= t. A join never removes anything.
* The **history** (every join's step and shard names, and the last re-index
  point already decided, ``reindexed_to``) is JSON, saved with each
  checkpoint (``Loader.stats["store"]``). A loader built with a history
  replays it exactly: the shards of each recorded join join at that join's
  step, whatever the store holds by then, and the store is consulted again
  only at points after ``reindexed_to``.

So ``Loader.batch(t)`` is a pure function of ``(seed, t, history up to t)``:
a run resumed at step s from a checkpoint sees exactly the batches the
uninterrupted run saw, because every re-index point that run had decided by
its checkpoint (all points <= s - 1 in-process; with
:class:`~ucag_jax.data.prefetch.ParallelLoader` also those of the batches it
had scheduled ahead) is replayed from the record. Points after that are
decided afresh, as the uninterrupted run would have (it saw whatever the
generators had finished by then). Replaying needs the recorded shards
unchanged: one that is missing or fails its checks now is named in a warning
(batches from its join on then differ from the recorded run's).

A store of K shards checks each new shard once (its SHA-256); a re-index
that finds nothing new reads only the index files.
"""

from __future__ import annotations

import bisect
import dataclasses
import os
import warnings
from typing import Mapping, Optional, Sequence

from ucag_jax.data import store


@dataclasses.dataclass(frozen=True)
class Join:
  """The shards that joined the mixture at one re-index point.

  Attributes:
    step: the first step whose batch samples them (0 for the initial shards).
    shards: per root (in the loader's order), the joined shard files, sorted.
    episodes: episodes those shards hold (before the loader's own exclusions).
  """

  step: int
  shards: tuple[tuple[str, ...], ...]
  episodes: int

  @property
  def n_shards(self) -> int:
    return sum(len(s) for s in self.shards)

  def to_json(self) -> dict:
    return {"step": self.step, "shards": [list(s) for s in self.shards], "episodes": self.episodes}

  @classmethod
  def from_json(cls, d: Mapping, n_roots: int) -> "Join":
    try:
      shards = tuple(tuple(str(n) for n in s) for s in d["shards"])
      step, episodes = int(d["step"]), int(d.get("episodes", 0))
    except (KeyError, TypeError, ValueError) as e:
      raise ValueError(f"store history: malformed join record {d!r} ({type(e).__name__}: {e})") from None
    if len(shards) != n_roots:
      raise ValueError(f"store history: a join at step {step} lists shards of {len(shards)} roots, the loader "
                       f"reads {n_roots}; resume with the same data roots")
    return cls(step=step, shards=shards, episodes=episodes)


class GrowingStore:
  """The store roots a loader reads, with the history of which shards joined at which step.

  Args:
    roots: store roots (at least one).
    every: re-index period in steps (>= 1).
    history: a :attr:`history` to replay (from a checkpoint's
      ``data_stats["store"]``); None starts one from the shards the stores
      hold now.
    live: consult the stores at re-index points after the history (False:
      only :meth:`sync` adds shards; the loader workers of
      :class:`~ucag_jax.data.prefetch.ParallelLoader`, whose parent decides).
    check: the store check for joining shards (``"hash"``: size and SHA-256).

  Attributes:
    datasets: one :class:`~ucag_jax.data.store.Dataset` per root, holding the
      shards joined so far.
    joins: the :class:`Join` s so far, by step; ``joins[0]`` is step 0.
    reindexed_to: the last re-index point decided (0 before the first).
  """

  def __init__(self, roots: Sequence[str], every: int, history: Optional[Mapping] = None, live: bool = True,
               check: str = "hash"):
    self.roots = [os.fspath(r) for r in roots]
    if not self.roots:
      raise ValueError("GrowingStore needs at least one store root")
    if int(every) < 1:
      raise ValueError(f"GrowingStore: every must be >= 1 step, got {every}")
    self.every, self.live, self.check = int(every), bool(live), check
    self.joins: list[Join] = []
    self.reindexed_to = 0
    if history is None:
      self.datasets = [store.open_dataset(r, check=check) for r in self.roots]
      first = tuple(tuple(sorted(ds.shards)) for ds in self.datasets)
      self.joins.append(Join(0, first, sum(ds.shards[n].n_episodes for ds in self.datasets for n in ds.shards)))
      return
    joins, reindexed_to = self._parse(history)
    if joins[0].step != 0:
      raise ValueError(f"store history: the first join must be at step 0, got step {joins[0].step}")
    self.datasets = [store.open_dataset(r, check=check, only=names) for r, names in zip(self.roots, joins[0].shards)]
    self._record(joins[0], [list(ds.shards) for ds in self.datasets])
    self._replay(joins[1:])
    self.reindexed_to = max(self.reindexed_to, reindexed_to)

  # ---- the history -------------------------------------------------------------------------------
  @property
  def history(self) -> dict:
    """JSON: ``{"reindex_every", "reindexed_to", "roots", "joins": [Join.to_json(), ...]}``."""
    return {"reindex_every": self.every, "reindexed_to": self.reindexed_to, "roots": list(self.roots),
            "joins": [j.to_json() for j in self.joins]}

  def _parse(self, history: Mapping) -> tuple[list[Join], int]:
    if not isinstance(history, Mapping) or "joins" not in history:
      raise ValueError(f"store history must be a GrowingStore.history dict (with 'joins'), got {history!r:.200}")
    every = int(history.get("reindex_every", self.every))
    if every != self.every:
      raise ValueError(f"store history was recorded with reindex_every={every}, this loader re-indexes every "
                       f"{self.every} steps; resume with the same data.reindex_every")
    joins = [Join.from_json(j, len(self.roots)) for j in history["joins"]]
    if not joins:
      raise ValueError("store history has no joins (it always records the initial shards at step 0)")
    steps = [j.step for j in joins]
    if steps != sorted(set(steps)) or any(s % self.every for s in steps[1:]):
      raise ValueError(f"store history: join steps {steps} are not increasing re-index points of every "
                       f"{self.every} steps")
    return joins, int(history.get("reindexed_to", steps[-1]))

  def _record(self, want: Join, got: list[list[str]]) -> Join:
    """Append the join of what was actually added (``got``), warning where it differs from ``want``."""
    join = Join(want.step, tuple(tuple(sorted(g)) for g in got),
                sum(self.datasets[i].shards[n].n_episodes for i, g in enumerate(got) for n in g))
    missing = [f"{self.roots[i]}/{n}" for i, names in enumerate(want.shards) for n in names if n not in got[i]]
    if missing:
      warnings.warn(f"store history: {len(missing)} shard(s) that joined at step {want.step} in the recorded run "
                    f"cannot be read now ({', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}; "
                    "reasons in the warnings above): batches from that step on differ from the recorded run's",
                    stacklevel=3)
    self.joins.append(join)
    self.reindexed_to = max(self.reindexed_to, join.step)
    return join

  def _replay(self, joins: Sequence[Join]) -> list[Join]:
    out = []
    for j in joins:
      got = [ds.refresh(self.check, only=names) for ds, names in zip(self.datasets, j.shards)]
      out.append(self._record(j, got))
    return out

  # ---- steps ---------------------------------------------------------------------------------------
  def epoch(self, step: int) -> int:
    """The index in :attr:`joins` of the last join at or before ``step`` (the mixture of that step)."""
    if step < 0:
      raise ValueError(f"step must be >= 0, got {step}")
    return bisect.bisect_right([j.step for j in self.joins], int(step)) - 1

  def advance(self, step: int) -> Optional[Join]:
    """Decide the re-index points up to ``step``; the new :class:`Join` if shards joined, else None.

    Only the last point <= ``step`` not decided yet reads the stores (points
    skipped over saw no batch); what it finds joins at that point. Points
    already decided (``reindexed_to``), and every point when not ``live``,
    change nothing.
    """
    point = (int(step) // self.every) * self.every
    if not self.live or point <= self.reindexed_to:
      return None
    self.reindexed_to = point
    got = [ds.refresh(self.check) for ds in self.datasets]
    if not any(got):
      return None
    return self._record(Join(point, tuple(tuple(g) for g in got), 0), got)

  def sync(self, history: Mapping) -> list[Join]:
    """Apply the joins of ``history`` (a later copy of this one's) that this store has not applied yet."""
    joins, reindexed_to = self._parse(history)
    have = len(self.joins)
    if [j.step for j in joins[:have]] != [j.step for j in self.joins]:
      raise ValueError("store history to sync does not extend this store's history (another run's?)")
    out = self._replay(joins[have:])
    self.reindexed_to = max(self.reindexed_to, reindexed_to)
    return out
