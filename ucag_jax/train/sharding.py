"""Data parallelism over every JAX device (paper §3.4: multi-GPU, multi-host).

One 1-D mesh with axis ``"data"`` over ``jax.devices()`` (all hosts' devices
in a multi-process run). Params and optimiser state are replicated; a batch
is split along its leading axis B, so each device sees ``B / n_devices``
samples and XLA inserts the gradient all-reduce.

Multi-host: every process builds the same global batch (``loader.batch(step)``
is a pure function of ``(seed, step)``) and :func:`shard_batch` places only
the rows of its own devices, so no host-to-host data transfer is needed.
Call :func:`maybe_init_distributed` before anything else touches JAX.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: The mesh axis the batch is split over.
DATA_AXIS = "data"
#: Environment variables that request ``jax.distributed.initialize``.
DIST_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID", "JAX_LOCAL_DEVICE_IDS")

_initialized = False


def maybe_init_distributed() -> bool:
  """Call ``jax.distributed.initialize`` if ``JAX_COORDINATOR_ADDRESS`` is set; True if it did.

  Reads ``JAX_COORDINATOR_ADDRESS`` (``host:port`` of process 0),
  ``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID`` and optionally
  ``JAX_LOCAL_DEVICE_IDS`` (comma-separated); unset ones are left to JAX's
  cluster auto-detection (SLURM, ...). Safe to call more than once; must run
  before the first JAX computation.
  """
  global _initialized
  addr = os.environ.get("JAX_COORDINATOR_ADDRESS")
  if not addr:
    return False
  if _initialized:
    return True
  kw: dict[str, Any] = {"coordinator_address": addr}
  for env, name in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
    v = os.environ.get(env)
    if v:
      try:
        kw[name] = int(v)
      except ValueError:
        raise ValueError(f"{env}={v!r} is not an integer") from None
  ids = os.environ.get("JAX_LOCAL_DEVICE_IDS")
  if ids:
    kw["local_device_ids"] = [int(i) for i in ids.split(",") if i.strip()]
  try:
    jax.distributed.initialize(**kw)
  except RuntimeError as e:
    raise RuntimeError(f"jax.distributed.initialize({kw}) failed: {e}. Check that process 0 listens "
                       f"on {addr} and that every process has the same JAX_NUM_PROCESSES and a "
                       "distinct JAX_PROCESS_ID; call this before any other JAX use") from e
  _initialized = True
  return True


def make_mesh(devices: Optional[Sequence[jax.Device]] = None) -> Mesh:
  """A 1-D mesh ``("data",)`` over ``devices`` (default: every device of every process)."""
  devices = list(jax.devices() if devices is None else devices)
  if not devices:
    raise ValueError("make_mesh needs at least one device")
  return Mesh(np.asarray(devices), (DATA_AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
  """Sharding that puts a full copy on every device (params, optimiser state, metrics)."""
  return NamedSharding(mesh, PartitionSpec())


def batch_sharding(mesh: Mesh) -> NamedSharding:
  """Sharding that splits the leading (batch) axis over ``"data"``."""
  return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicate(tree: Any, mesh: Mesh) -> Any:
  """Place a copy of every leaf of ``tree`` on every device of ``mesh``.

  Never aliases the input buffers, so donating the result (``train_step``)
  leaves the caller's arrays intact.
  """
  sharding = replicated(mesh)

  def put(x):
    if jax.process_count() == 1 or (isinstance(x, jax.Array) and not x.is_fully_addressable):
      return jax.device_put(x, sharding, may_alias=False)
    x = np.asarray(x)  # a host value, the same on every process
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])

  return jax.tree_util.tree_map(put, tree)


def to_host(tree: Any) -> Any:
  """numpy copies of every leaf; a replicated global array (multi-host) is read from a local shard."""
  def get(x):
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
      if not x.is_fully_replicated:
        raise ValueError(f"cannot copy an array sharded across hosts to one host ({x.sharding}); "
                         "replicate it first")
      x = x.addressable_data(0)
    return np.asarray(x)
  return jax.tree_util.tree_map(get, tree)


def shard_batch(batch: Any, mesh: Mesh) -> Any:
  """Split every leaf of ``batch`` along axis 0 over the mesh's ``"data"`` axis.

  Args:
    batch: a pytree (e.g. :class:`ucag_jax.data.schema.Batch`) of host arrays
      with a common leading size B: the *global* batch (identical on every
      process in a multi-host run).
    mesh: from :func:`make_mesh`.

  Returns:
    The same pytree of global ``jax.Array`` s, each device holding
    ``B / n_devices`` rows.
  """
  n = int(mesh.shape[DATA_AXIS])
  leaves = jax.tree_util.tree_leaves(batch)
  if not leaves:
    raise ValueError("shard_batch got an empty batch")
  sizes = {int(np.shape(x)[0]) if np.ndim(x) else -1 for x in leaves}
  if len(sizes) != 1 or -1 in sizes:
    raise ValueError(f"every batch leaf needs the same leading batch axis; got leading sizes "
                     f"{sorted(sizes)} (-1: a scalar)")
  B = sizes.pop()
  if B % n:
    raise ValueError(f"batch size {B} is not divisible by the {n} devices of the mesh; use a batch "
                     f"size that is a multiple of {n} (e.g. {max(n, B - B % n)} or {B + n - B % n})")
  sharding = batch_sharding(mesh)

  def put(x):
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])

  return jax.tree_util.tree_map(put, batch)
