"""Splitting a fixed list of work items over N processes (``--part I/N`` of the generator and the evaluator).

:func:`block` gives process I its contiguous share. With :func:`steal_order`
and :func:`claim` a process that finishes its share early goes on with the
items nobody has started (each taken under an exclusive file lock), so the
slowest share no longer sets the wall time.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator, Sequence, TypeVar

T = TypeVar("T")


def parse(text: str) -> tuple[int, int]:
  """``"I/N"`` → ``(I, N)`` with ``0 <= I < N``; ``ValueError`` with the expected form otherwise."""
  try:
    i, n = (int(x) for x in text.split("/"))
  except ValueError:
    raise ValueError(f"part {text!r}: expected I/N, e.g. 0/4") from None
  if not 0 <= i < n:
    raise ValueError(f"part {text!r}: need 0 <= I < N")
  return i, n


def block(items: Sequence[T], i: int, n: int) -> list[T]:
  """The i-th of n contiguous blocks of ``items`` (sizes differ by at most one; together: each item once).

  Contiguous, so that neighbouring items (the same scene, the same task) stay in one process.
  """
  if not 0 <= i < n:
    raise ValueError(f"part {i}/{n}: need 0 <= i < n")
  return list(items[i * len(items) // n:(i + 1) * len(items) // n])


def steal_order(items: Sequence[T], i: int, n: int) -> list[T]:
  """Process i's block of ``items``, then every other item from the end backwards.

  The others' blocks are entered from their far ends, so a helper and a
  block's owner (which goes forwards) meet only at its last unstarted item.
  """
  own = block(items, i, n)
  lo = i * len(items) // n
  hi = lo + len(own)
  return own + [items[k] for k in reversed(range(len(items))) if not lo <= k < hi]


@contextlib.contextmanager
def claim(path: str | os.PathLike) -> Iterator[bool]:
  """Hold the claim on one work item: an exclusive, non-blocking ``fcntl.flock`` on ``path``.

  Yields True while this process holds it and False if another process does;
  the lock goes when the block ends or its process dies (a killed run's items
  are free again). The processes must share one machine (one filesystem
  without network locking). Without fcntl (not POSIX) it always yields True:
  run one process per store there.
  """
  try:
    import fcntl  # noqa: PLC0415
  except ImportError:
    yield True
    return
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  with open(path, "a") as f:
    try:
      fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      yield False
      return
    try:
      yield True
    finally:
      fcntl.flock(f.fileno(), fcntl.LOCK_UN)
