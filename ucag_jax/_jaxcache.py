"""XLA's persistent compilation cache for the command-line entry points.

JAX reads ``JAX_COMPILATION_CACHE_DIR`` by itself (the Makefile and the
reference recipe export it), but by default it only writes programs that took
at least 1 s to compile. The training, evaluation and data processes each
compile dozens of small programs (initialisation, the loader's and the
evaluation's helpers) besides the train step; :func:`configure` caches them all
(minimum compile time 0 s, minimum entry size 0 bytes) unless the user set
those thresholds through their own ``JAX_PERSISTENT_CACHE_*`` variables, and
exports the settings so that worker processes inherit them.
``experiments/bench_compile.py --cache`` measures a second process's compile.
"""

from __future__ import annotations

import os
from typing import Optional


def configure(path: Optional[str] = None) -> Optional[str]:
  """Point JAX at the persistent cache ``path`` (default ``$JAX_COMPILATION_CACHE_DIR``).

  Returns the cache directory in use, or None (no path given and the variable
  unset or empty: the cache stays off). Call before the first compile.
  """
  import jax  # noqa: PLC0415

  path = path or os.environ.get("JAX_COMPILATION_CACHE_DIR") or None
  if not path:
    return None
  path = os.path.abspath(path)
  # Through the environment too, so worker processes (loaders, generators, evaluation parts) inherit it.
  os.environ["JAX_COMPILATION_CACHE_DIR"] = path
  os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
  os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs",
                    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
  jax.config.update("jax_persistent_cache_min_entry_size_bytes",
                    int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]))
  return path
