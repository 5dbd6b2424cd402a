"""Splitting a fixed list of work items over N processes (``--part I/N`` of the generator and the evaluator)."""

from __future__ import annotations

from typing import Sequence, TypeVar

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
