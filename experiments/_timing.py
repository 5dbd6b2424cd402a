"""Timing helpers shared by the benchmarks: compile apart (lower + compile), warm calls with
``block_until_ready``, and a count of XLA compiles while a span runs."""

from __future__ import annotations

import time

import jax

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def compile_seconds(jitted, *args):
  """``(compiled, seconds)``: ``jitted.lower(*args).compile()`` timed. The jit's own dispatch reuses the
  compiled program afterwards (JAX's in-memory compilation cache), so a later call does not compile."""
  t0 = time.perf_counter()
  compiled = jitted.lower(*args).compile()
  return compiled, time.perf_counter() - t0


def seconds_per_call(fn, *args, min_time: float = 0.5, max_reps: int = 50, warm: int = 1) -> float:
  """Mean wall seconds of a call of ``fn(*args)`` to a finished result: ``warm`` untimed calls, then calls
  until ``min_time`` seconds or ``max_reps`` calls have passed."""
  for _ in range(warm):
    jax.block_until_ready(fn(*args))
  reps, t0 = 0, time.perf_counter()
  while True:
    jax.block_until_ready(fn(*args))
    reps += 1
    dt = time.perf_counter() - t0
    if dt >= min_time or reps >= max_reps:
      return dt / reps


class Compiles:
  """Counts XLA compiles and their seconds while active (a ``jax.monitoring`` listener)."""

  def __init__(self):
    self.n, self.s, self.on = 0, 0.0, False
    jax.monitoring.register_event_duration_secs_listener(self._event)

  def _event(self, event, secs, **_):
    if self.on and event == COMPILE_EVENT:
      self.n, self.s = self.n + 1, self.s + secs

  def start(self):
    self.n, self.s, self.on = 0, 0.0, True
    return self

  def stop(self):
    self.on = False
    return self
