"""Frozen dataclasses that are JAX pytrees (arrays are leaves, the rest static).

Like MJX's ``PyTreeNode`` and brax's ``State``: change with ``.replace``. A
field declared with ``static_field()`` is part of the tree structure (hashed,
compared at trace time), not a leaf.
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar

import jax

T = TypeVar("T")


def static_field(**kwargs):
  """A dataclass field that is tree metadata, not a leaf."""
  return dataclasses.field(metadata={"static": True}, **kwargs)


def dataclass(cls: type[T]) -> type[T]:
  """Frozen dataclass registered as a pytree; adds ``.replace(**changes)``."""
  cls = dataclasses.dataclass(frozen=True)(cls)
  fields = dataclasses.fields(cls)
  meta = [f.name for f in fields if f.metadata.get("static", False)]
  data = [f.name for f in fields if not f.metadata.get("static", False)]
  jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
  cls.replace = lambda self, **changes: dataclasses.replace(self, **changes)
  return cls
