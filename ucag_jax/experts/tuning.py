"""Tuned constants of the plans: frozen dataclasses, and variants of them for sweeps.

Each plan family keeps the constants it was tuned with in a frozen dataclass
(one line of reason per field; ``experiments/results/`` holds the sweeps
behind them). A sweep makes a variant with :func:`override` (typed
``dataclasses.replace``) and hands it to ``Expert(env, tuning=...)``: no
module global is ever patched.

Array-valued constants are stored as tuples of Python floats (hashable: the
dataclass stays frozen); a plan that uses one as float32 turns it into an
array with :func:`f32` (a value computed in float32, e.g. ``np.radians`` of
a float32 array, is stored with :func:`f32_tuple` so that it round-trips
exactly).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


def f32_tuple(values) -> tuple:
  """``values`` rounded to float32, as a (nested) tuple of Python floats (a dataclass default)."""
  return _as_tuple(np.asarray(values, np.float32).tolist())


def _as_tuple(x):
  return tuple(_as_tuple(v) for v in x) if isinstance(x, list) else x


def f32(values) -> np.ndarray:
  """A tuple field (:func:`f32_tuple`) as a float32 array."""
  return np.asarray(values, np.float32)


def override(tuning: Any, overrides: dict) -> Any:
  """``dataclasses.replace(tuning, **overrides)`` with each value coerced to the field's own type.

  Tuple fields take any nested sequence of numbers of the same shape (kept as
  Python floats: the plan applies its dtype where it uses them); numbers keep
  their type (an int stays an int).

  A dotted key (``"humanoid.tilt_rad"``) overrides a field of a nested tuning dataclass.

  Raises:
    KeyError: the dataclass has no such field.
    ValueError / TypeError: a value that does not fit the field.
  """
  if not (dataclasses.is_dataclass(tuning) and not isinstance(tuning, type)):
    raise TypeError(f"tuning must be a dataclass instance, got {type(tuning).__name__}")
  names = {f.name for f in dataclasses.fields(tuning)}
  nested: dict[str, dict] = {}
  for key, value in overrides.items():
    head, dot, rest = key.partition(".")
    if dot:
      nested.setdefault(head, {})[rest] = value
  out = {}
  for head, sub in nested.items():
    if head not in names:
      raise KeyError(f"{type(tuning).__name__} has no constant {head!r} (known: {sorted(names)})")
    out[head] = override(getattr(tuning, head), sub)
  for key, value in overrides.items():
    if "." in key:
      continue
    if key not in names:
      raise KeyError(f"{type(tuning).__name__} has no constant {key!r} (known: {sorted(names)})")
    old = getattr(tuning, key)
    if isinstance(old, tuple):
      new = np.asarray(value, np.float64)
      if new.shape != np.shape(old):
        raise ValueError(f"{key}: shape {new.shape} given, the constant has {np.shape(old)}")
      out[key] = _as_tuple(new.tolist())
    elif isinstance(old, bool):
      if not isinstance(value, bool):
        raise TypeError(f"{key}: give a bool, not {type(value).__name__}")
      out[key] = value
    elif isinstance(old, (int, float)):
      if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{key}: give a number, not {type(value).__name__}")
      if isinstance(old, int) and float(value) != int(value):
        raise ValueError(f"{key}: an integer constant, got {value}")
      out[key] = type(old)(value)
    else:
      raise TypeError(f"{key}: only tuples and numbers can be overridden, not {type(old).__name__}")
  return dataclasses.replace(tuning, **out)


#: The keys of a sweep variant line (``experiments/expert_sweep.py``).
VARIANT_KEYS = ("name", "set", "seed_offset", "seeds")


def check_variant(tuning: Any, variant: dict) -> Any:
  """The tuning of one sweep variant line, ``{"name", "set"[, "seeds" | "seed_offset"]}``.

  Returns:
    ``override(tuning, variant["set"])``.

  Raises:
    ValueError: no name, unknown keys, an empty or non-integer ``seeds`` list (or one given
      with a ``seed_offset``); :func:`override`'s errors for a constant that does not fit.
  """
  name = variant.get("name")
  if not isinstance(name, str) or not name:
    raise ValueError(f"variant {variant!r}: give it a non-empty string 'name'")
  unknown = set(variant) - set(VARIANT_KEYS)
  if unknown:
    raise ValueError(f"variant {name!r}: unknown keys {sorted(unknown)} (known: {sorted(VARIANT_KEYS)})")
  if "seeds" in variant and "seed_offset" in variant:
    raise ValueError(f"variant {name!r}: give 'seeds' or 'seed_offset', not both")
  if "seeds" in variant:
    seeds = variant["seeds"]
    if not isinstance(seeds, list) or not seeds or not all(isinstance(x, int) and x >= 0 for x in seeds):
      raise ValueError(f"variant {name!r}: 'seeds' must be a non-empty list of integers >= 0")
    if len(set(seeds)) != len(seeds):
      raise ValueError(f"variant {name!r}: 'seeds' repeat")
  return override(tuning, variant.get("set", {}))
