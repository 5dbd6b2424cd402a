"""Checkpoints: one self-describing ``.npz`` file per saved step.

Format (version 1). A checkpoint is a single zip file ``step_<8 digits>.npz``
(``numpy.savez``) holding

* one array per pytree leaf, keyed by its path: ``params/backbone/w``,
  ``opt_state/[2]/inner_states/action/.../mu/action_head/w`` (sequence
  indices as ``[i]``), ``key``;
* ``__meta__``: UTF-8 JSON (a uint8 array) with the format version, step,
  the run's config, the data statistics, whether it is params-only, and for
  every leaf its path, shape, dtype and stored dtype.

Why this format: it needs nothing but numpy (orbax-checkpoint does come in
through brax, but its async, multi-file, tensorstore-backed layout is more
machinery than a single-host research run needs, and its on-disk format
follows orbax's version); one file is atomic with one ``os.replace`` (write
``.step_*.npz.tmp.<pid>``, fsync, rename), so a crash never leaves a half
checkpoint under a real name (and the next :func:`save` deletes a killed
writer's temporary); zip members carry CRC-32s, so truncation and bit
rot are detected on load; the leaves are readable from any language with a zip
and ``.npy`` reader (on load each member's ``.npy`` header is checked against
its zip entry's size before anything is allocated, so a damaged directory or
header is a :class:`CheckpointError`, never a ``MemoryError``); and the JSON makes a checkpoint self-describing (no
pickle, nothing executed on load). bfloat16 has no ``.npy`` dtype, so such
leaves are stored as their uint16 bit pattern and marked ``stored:
"bfloat16"`` in the metadata.

Restoring: :func:`restore` returns nested dicts / lists rebuilt from the
paths when no template is given (enough for params), or fills the structure of
``target_like`` (a :class:`~ucag_jax.train.loop.TrainState` or a dict with
``params`` / ``opt_state`` / ``key``), checking every shape, and casting each
leaf to the template's dtype (so a bfloat16 shipping checkpoint loads back as
float32). Without a template, bfloat16-stored leaves come back in their
original dtype (float32).

Shipping: :func:`export_params` writes params only, in bfloat16 (half the
bytes; the reference checkpoint of the evaluation issue must stay < 16 MB).

Training that accumulates across runs: every checkpoint the loop writes
records, in ``extra["cumulative"]``, what its parameters have seen over
every run they came through (a stage started from the previous stage's
checkpoint, or any run started ``init_from=`` a checkpoint): the record of
the checkpoint it started from (``extra["parent_cumulative"]``) plus this
run's (:func:`accumulate`). Fields:

* ``updates``: training steps, summed over the runs; ``samples``: steps ×
  batch size; ``renders``: reset-only grounding renders of stage-0 runs.
* ``episodes``: distinct demonstrations: the usable episodes of every store
  shard seen, each shard counted once (by its SHA-256), plus episodes of
  in-memory data. A run on new shards adds them; a run on the same shards
  again adds updates but no demonstrations.
* ``shards``: ``[[root, file, sha256[:16], episodes], ...]``, every shard seen.
* ``seeds``: ``{"embodiment:task": [[first, last], ...]}``, the seed ranges
  of those shards' episodes, merged where they overlap (every seed seen lies
  in one; failed attempts are not stored, so not every seed in a range was).
* ``runs``: one record per run, oldest first (name, run_dir, the checkpoint
  it started from, updates, batch size, episodes and new episodes, data roots).
* ``complete``: False when an ancestor predates these records (its own run
  is then counted from its step and data statistics, its ancestors not).

:func:`cumulative` reads it from any checkpoint (deriving it for older
files); :func:`export_params` keeps it in the shipped file.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import re
import time
import zipfile
from typing import Any, Mapping, Optional

import jax
import jax.numpy as jnp
import ml_dtypes
import numpy as np

from ucag_jax.train import sharding as shard_lib

FORMAT = "ucag-jax-checkpoint"
VERSION = 1
META_KEY = "__meta__"
_NAME = re.compile(r"^step_(\d{8,})\.npz$")
_SECTIONS = ("params", "opt_state", "key")


class CheckpointError(RuntimeError):
  """A checkpoint is missing, corrupt, or does not fit the state it is restored into."""


@dataclasses.dataclass(frozen=True)
class Checkpoint:
  """What :func:`restore` returns (host-side numpy leaves).

  Attributes:
    path: the file it was read from.
    step: training step at which it was saved (the next step to run).
    params: the parameter pytree.
    opt_state: the optimiser state (None for params-only checkpoints).
    key: the run's base PRNG key (None if not saved).
    config: the run's config as saved (JSON dict).
    data_stats: the loader's data statistics as saved.
    extra: anything else the trainer stored (e.g. skipped-update counts).
    params_only: True when only params were saved.
  """

  path: str
  step: int
  params: Any
  opt_state: Any
  key: Any
  config: dict
  data_stats: dict
  extra: dict
  params_only: bool


# ----------------------------------------------------------------------------- paths


def _key_str(k) -> str:
  """One path component: dict keys and attribute names as is, sequence indices as ``[i]``."""
  if isinstance(k, jax.tree_util.SequenceKey):
    return f"[{k.idx}]"
  for attr in ("key", "name"):
    if hasattr(k, attr):
      s = str(getattr(k, attr))
      if "/" in s:
        raise CheckpointError(f"pytree key {s!r} contains '/', which checkpoint paths use as separator")
      return s
  return str(k)


def _flatten(tree: Any, prefix: str) -> list[tuple[str, Any]]:
  leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
  return [("/".join([prefix] + [_key_str(k) for k in path]), x) for path, x in leaves]


def _unflatten_paths(items: Mapping[str, np.ndarray]) -> Any:
  """Nested dicts from ``a/b/c`` paths; a level of ``[i]`` components becomes a list."""
  root: dict = {}
  for path, x in items.items():
    parts = path.split("/")
    node = root
    for p in parts[:-1]:
      node = node.setdefault(p, {})
    node[parts[-1]] = x

  def listify(node):
    if not isinstance(node, dict):
      return node
    node = {k: listify(v) for k, v in node.items()}
    if node and all(re.fullmatch(r"\[\d+\]", k) for k in node):
      return [node[f"[{i}]"] for i in range(len(node))]
    return node

  return listify(root)


def step_path(ckpt_dir: str, step: int) -> str:
  """``<ckpt_dir>/step_<step:08d>.npz``."""
  return os.path.join(ckpt_dir, f"step_{int(step):08d}.npz")


def all_checkpoints(ckpt_dir: str) -> list[tuple[int, str]]:
  """``[(step, path), ...]`` of the finished checkpoints under ``ckpt_dir``, oldest first."""
  if not os.path.isdir(ckpt_dir):
    return []
  out = []
  for name in os.listdir(ckpt_dir):
    m = _NAME.match(name)
    if m:
      out.append((int(m.group(1)), os.path.join(ckpt_dir, name)))
  return sorted(out)


def latest(ckpt_dir: str) -> Optional[str]:
  """Path of the newest checkpoint under ``ckpt_dir``, or None (temp files never count)."""
  ckpts = all_checkpoints(ckpt_dir)
  return ckpts[-1][1] if ckpts else None


def require_latest(ckpt_dir: str, hint: str = "") -> str:
  """Like :func:`latest`, but raise :class:`CheckpointError` (with ``hint``) when there is none."""
  path = latest(ckpt_dir)
  if path is None:
    raise CheckpointError(f"no checkpoint under {ckpt_dir}" + (f": {hint}" if hint else ""))
  return path


# ----------------------------------------------------------------------------- save


def _host_array(x: Any) -> np.ndarray:
  """A numpy copy of a leaf (typed PRNG keys as their raw data)."""
  if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
    x = jax.random.key_data(x)
  try:
    return shard_lib.to_host(x)
  except ValueError as e:
    raise CheckpointError(str(e)) from None


def _json_default(o):
  if dataclasses.is_dataclass(o) and not isinstance(o, type):
    return dataclasses.asdict(o)
  if isinstance(o, (np.integer, np.floating, np.bool_)):
    return o.item()
  if isinstance(o, np.ndarray):
    return o.tolist()
  if isinstance(o, (set, frozenset)):
    return sorted(o)
  return repr(o)


def _to_json(obj: Any) -> Any:
  if obj is None:
    return {}
  if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
    obj = dataclasses.asdict(obj)
  return json.loads(json.dumps(obj, default=_json_default))


def _encode(params: Any, opt_state: Any, key: Any, *, step: int, config: Any,
            data_stats: Optional[Mapping], extra: Optional[Mapping],
            params_dtype: Any) -> dict[str, np.ndarray]:
  """The arrays of one checkpoint file, ``__meta__`` included."""
  sections = {"params": params, "opt_state": opt_state, "key": key}
  arrays: dict[str, np.ndarray] = {}
  leaves_meta: dict[str, dict] = {}
  for sec, tree in sections.items():
    if tree is None:
      continue
    for name, x in _flatten(tree, sec):
      a = _host_array(x)
      dtype = str(a.dtype)
      if sec == "params" and params_dtype is not None and np.issubdtype(a.dtype, np.floating):
        a = a.astype(params_dtype)
      stored = str(a.dtype)
      if a.dtype == ml_dtypes.bfloat16:
        a = a.view(np.uint16)
      elif a.dtype.kind == "V" or a.dtype == object:
        raise CheckpointError(f"leaf {name} has dtype {a.dtype}, which cannot be stored")
      arrays[name] = a
      leaves_meta[name] = {"shape": list(a.shape), "dtype": dtype, "stored": stored}
  meta = {
      "format": FORMAT, "version": VERSION, "step": int(step), "time": time.time(),
      "params_only": opt_state is None, "sections": [s for s, t in sections.items() if t is not None],
      "config": _to_json(config), "data_stats": _to_json(data_stats), "extra": _to_json(extra),
      "jax_version": jax.__version__, "leaves": leaves_meta,
  }
  arrays[META_KEY] = np.frombuffer(json.dumps(meta).encode("utf-8"), np.uint8)
  return arrays


_TMP = re.compile(r"^\.step_\d{8,}\.npz\.tmp\.(\d+)$")


def _pid_alive(pid: int) -> bool:
  try:
    os.kill(pid, 0)
  except ProcessLookupError:
    return False
  except (PermissionError, OverflowError):  # someone else's process (or not a pid at all: not ours)
    return True
  return True


def clean_temporaries(ckpt_dir: str) -> list[str]:
  """Delete ``.step_*.npz.tmp.<pid>`` files of saves that were killed; return the deleted paths.

  A temporary is stale when its writer is gone (no process ``<pid>``) or is
  this process (whose saves are synchronous, so none of its own is in
  progress when this runs). Another live process's temporary is left alone.
  """
  if not os.path.isdir(ckpt_dir):
    return []
  out = []
  for name in os.listdir(ckpt_dir):
    m = _TMP.match(name)
    if m and (int(m.group(1)) == os.getpid() or not _pid_alive(int(m.group(1)))):
      p = os.path.join(ckpt_dir, name)
      try:
        os.remove(p)
        out.append(p)
      except FileNotFoundError:
        pass
  return out


def _write_atomic(path: str, arrays: Mapping[str, np.ndarray]) -> None:
  """``np.savez`` to a temp file in the same directory, fsync, ``os.replace``."""
  d = os.path.dirname(path) or "."
  os.makedirs(d, exist_ok=True)
  tmp = os.path.join(d, f".{os.path.basename(path)}.tmp.{os.getpid()}")
  try:
    with open(tmp, "wb") as f:
      np.savez(f, **arrays)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  finally:
    if os.path.exists(tmp):
      os.remove(tmp)
  try:  # make the rename itself durable
    fd = os.open(d, os.O_RDONLY)
    try:
      os.fsync(fd)
    finally:
      os.close(fd)
  except OSError:
    pass


def save(ckpt_dir: str, params: Any, *, step: int, opt_state: Any = None, key: Any = None,
         config: Any = None, data_stats: Optional[Mapping] = None, extra: Optional[Mapping] = None,
         keep: Optional[int] = 3, params_dtype: Any = None) -> str:
  """Write ``step_<step>.npz`` under ``ckpt_dir`` atomically; drop all but the newest ``keep``.

  Args:
    ckpt_dir: directory (created if needed).
    params: the parameter pytree.
    step: the step the state is at (the next step to run).
    opt_state: optimiser state; None writes a params-only checkpoint.
    key: the run's base PRNG key (raw ``(2,)`` uint32 or a typed key).
    config: the run's config (a dataclass or JSON-able mapping).
    data_stats: the loader's statistics (JSON-able).
    extra: other JSON-able facts (skipped-update count, stage, ...).
    keep: how many checkpoints to keep (None keeps all).
    params_dtype: cast floating params to this dtype (``jnp.bfloat16`` for
      shipping); opt_state is never cast.

  Returns:
    The path written. In a multi-process run only process 0 writes (the
    others return the same path without touching the disk).
  """
  path = step_path(ckpt_dir, step)
  arrays = _encode(params, opt_state, key, step=step, config=config, data_stats=data_stats,
                   extra=extra, params_dtype=params_dtype)
  if jax.process_index() != 0:
    return path
  clean_temporaries(ckpt_dir)  # a killed save's leftovers
  _write_atomic(path, arrays)
  if keep is not None:
    prune(ckpt_dir, keep)
  return path


def prune(ckpt_dir: str, keep: int) -> list[str]:
  """Delete all but the newest ``keep`` checkpoints; return the deleted paths."""
  if keep < 1:
    raise ValueError(f"keep must be >= 1 (or None to keep all), got {keep}")
  old = [p for _, p in all_checkpoints(ckpt_dir)[:-keep]]
  for p in old:
    os.remove(p)
  return old


def export_params(path: str, params: Any, *, step: int = 0, config: Any = None,
                  data_stats: Optional[Mapping] = None, dtype: Any = jnp.bfloat16,
                  extra: Optional[Mapping] = None) -> str:
  """Write a params-only checkpoint for shipping (bfloat16 by default) to ``path`` (``*.npz``).

  :func:`restore` reads it back (as float32 by default). The file does not
  count as a training checkpoint (:func:`latest` ignores names other than
  ``step_*.npz``). ``extra`` (e.g. ``{"cumulative": ...}``) is stored with
  ``"exported": True``.
  """
  if not path.endswith(".npz"):
    raise ValueError(f"export path must end in .npz, got {path!r}")
  arrays = _encode(params, None, None, step=step, config=config, data_stats=data_stats,
                   extra={**dict(extra or {}), "exported": True}, params_dtype=dtype)
  if jax.process_index() == 0:
    _write_atomic(path, arrays)
  return path


# ----------------------------------------------------------------------------- restore


def _others(path: str) -> str:
  d = os.path.dirname(path)
  rest = [p for _, p in all_checkpoints(d) if os.path.abspath(p) != os.path.abspath(path)]
  return (f"; other checkpoints there: {', '.join(os.path.basename(p) for p in rest)}" if rest
          else "")


_DEFLATE_MAX_RATIO = 1100  # deflate cannot expand a byte stream more than ~1032-fold


def _member_array(z: zipfile.ZipFile, member: str, path: str) -> np.ndarray:
  """One ``.npy`` member, its header checked against the zip entry's size before anything is allocated.

  Raises :class:`CheckpointError` (naming the file and the member) for an
  unsupported compression method or zip version, sizes that disagree (a
  header claiming more elements than the entry holds), object dtypes (no
  pickle), or a CRC mismatch.
  """
  where = f"checkpoint {path}, member {member}"
  info = z.getinfo(member)  # KeyError: the caller names the missing leaf
  if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
    raise CheckpointError(f"{where}: compression method {info.compress_type} (numpy writes 0 = stored or "
                          "8 = deflated); the zip directory is damaged")
  archive = os.path.getsize(path)
  if info.compress_size > archive or info.header_offset > archive:
    raise CheckpointError(f"{where}: the zip directory claims {info.compress_size} bytes at offset "
                          f"{info.header_offset} in a {archive}-byte file; it is damaged")
  limit = info.compress_size if info.compress_type == zipfile.ZIP_STORED else (
      _DEFLATE_MAX_RATIO * info.compress_size + 1024)
  if info.file_size > limit:
    raise CheckpointError(f"{where}: the zip directory claims {info.file_size} bytes uncompressed from "
                          f"{info.compress_size} stored; it is damaged")
  with z.open(info) as f:
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
      shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=1 << 16)
    elif version == (2, 0):
      shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=1 << 16)
    else:
      raise CheckpointError(f"{where}: .npy format version {version} is not one numpy.savez writes")
    if dtype.hasobject:
      raise CheckpointError(f"{where}: dtype {dtype} holds Python objects (pickle); refusing to load it")
    header = f.tell()
    need = math.prod(shape) * dtype.itemsize if all(d >= 0 for d in shape) else -1  # exact, no overflow
    if need != info.file_size - header:
      raise CheckpointError(f"{where}: the .npy header claims shape {tuple(shape)} {dtype} ({need} bytes) "
                            f"but the zip entry holds {info.file_size - header} bytes of data; it is damaged")
    data = f.read(need)
    f.read()  # to the end: the CRC-32 is checked there
  if len(data) != need:
    raise CheckpointError(f"{where}: {len(data)} of {need} data bytes; it is truncated")
  return np.frombuffer(data, dtype).reshape(shape, order="F" if fortran else "C")


def _open_zip(path: str) -> zipfile.ZipFile:
  try:
    return zipfile.ZipFile(path)
  except FileNotFoundError:
    raise CheckpointError(f"checkpoint {path} does not exist{_others(path)}") from None


_CORRUPT = (zipfile.BadZipFile, ValueError, EOFError, OSError, UnicodeDecodeError, NotImplementedError,
            zipfile.LargeZipFile, OverflowError)


def _corrupt(path: str, e: BaseException) -> CheckpointError:
  return CheckpointError(f"checkpoint {path} is corrupt or truncated ({type(e).__name__}: {e}); "
                         f"delete it and resume from an older one{_others(path)}")


def read_meta(path: str) -> dict:
  """The JSON metadata of a checkpoint file (reads only that member)."""
  try:
    with _open_zip(path) as z:
      raw = _member_array(z, META_KEY + ".npy", path)
    meta = json.loads(raw.tobytes().decode("utf-8"))
  except CheckpointError:
    raise
  except KeyError:
    raise CheckpointError(f"{path} has no {META_KEY} entry: not a ucag-jax checkpoint") from None
  except _CORRUPT as e:
    raise _corrupt(path, e) from None
  if not isinstance(meta, dict) or meta.get("format") != FORMAT:
    raise CheckpointError(f"{path} is not a ucag-jax checkpoint (format "
                          f"{meta.get('format') if isinstance(meta, dict) else None!r})")
  if int(meta.get("version", -1)) > VERSION:
    raise CheckpointError(f"{path} has checkpoint format version {meta['version']}; this code reads "
                          f"up to {VERSION}: update ucag-jax")
  if not isinstance(meta.get("leaves"), dict) or not isinstance(meta.get("sections"), list):
    raise CheckpointError(f"{path}: its {META_KEY} lacks the leaf table; it is corrupt{_others(path)}")
  return meta


def _read_arrays(path: str, meta: dict) -> dict[str, np.ndarray]:
  out = {}
  try:
    with _open_zip(path) as z:
      for name, info in meta["leaves"].items():
        a = _member_array(z, name + ".npy", path)
        if info["stored"] == "bfloat16":
          a = a.view(ml_dtypes.bfloat16)
        if list(a.shape) != list(info["shape"]):
          raise ValueError(f"{name} has shape {a.shape}, metadata says {tuple(info['shape'])}")
        out[name] = a
  except CheckpointError:
    raise
  except KeyError as e:
    raise CheckpointError(f"checkpoint {path} is missing leaf {e}; it is corrupt{_others(path)}") from None
  except (_CORRUPT + (TypeError,)) as e:
    raise _corrupt(path, e) from None
  return out


def _template_sections(target_like: Any) -> dict[str, Any]:
  if isinstance(target_like, Mapping):
    if not set(target_like) & set(_SECTIONS):
      raise TypeError(f"target_like as a dict needs keys among {_SECTIONS}, got {sorted(target_like)}")
    return {s: target_like.get(s) for s in _SECTIONS}
  if not hasattr(target_like, "params"):
    raise TypeError(f"target_like must be a TrainState-like object with .params or a dict with keys "
                    f"{_SECTIONS}, got {type(target_like).__name__}")
  return {s: getattr(target_like, s, None) for s in _SECTIONS}


def _fill(sec: str, template: Any, arrays: dict[str, np.ndarray], path: str) -> Any:
  named = _flatten(template, sec)
  missing = [n for n, _ in named if n not in arrays]
  if missing:
    raise CheckpointError(f"{path} lacks {len(missing)} leaves the target has, e.g. {missing[:3]}; "
                          "it was saved from a different model/optimiser config")
  extra = sorted(set(n for n in arrays if n.split("/")[0] == sec) - set(n for n, _ in named))
  if extra:
    raise CheckpointError(f"{path} has {len(extra)} leaves the target lacks, e.g. {extra[:3]}; "
                          "it was saved from a different model/optimiser config")
  leaves = []
  for name, t in named:
    a = arrays[name]
    is_key = isinstance(t, jax.Array) and jax.dtypes.issubdtype(t.dtype, jax.dtypes.prng_key)
    want_shape = tuple(jax.random.key_data(t).shape) if is_key else tuple(np.shape(t))
    if tuple(a.shape) != want_shape:
      raise CheckpointError(f"{path}: {name} has shape {tuple(a.shape)}, the target expects "
                            f"{want_shape} (a different model config?)")
    if is_key:
      leaves.append(jax.random.wrap_key_data(a, impl=jax.random.key_impl(t)))
    else:
      leaves.append(a.astype(np.dtype(t.dtype) if hasattr(t, "dtype") else a.dtype, copy=False))
  return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)


def restore(path: str, target_like: Any = None, *, hint: str = "") -> Checkpoint:
  """Read a checkpoint file, or the newest one of a directory.

  Args:
    path: a ``step_*.npz`` file or a directory holding some.
    target_like: optional template: a TrainState-like object (``.params``,
      ``.opt_state``, ``.key``) or a dict with those keys. Sections it gives are
      rebuilt in its structure, shapes checked, dtypes cast to its dtypes.
      Sections it lacks (or all, when None) come back as nested dicts/lists
      from the paths, in their original dtype; ``opt_state`` needs a template
      (it is returned as None otherwise).
    hint: appended to the "no checkpoint" error (e.g. which command makes one).

  Returns:
    A :class:`Checkpoint` with numpy leaves.
  """
  if os.path.isdir(path):
    path = require_latest(path, hint)
  elif not os.path.exists(path):
    d = os.path.dirname(path) or "."
    if not path.endswith(".npz"):
      raise CheckpointError(f"no checkpoint under {path}" + (f": {hint}" if hint else ""))
    raise CheckpointError(f"checkpoint {path} does not exist{_others(path)}"
                          + (f": {hint}" if hint and not all_checkpoints(d) else ""))
  meta = read_meta(path)
  arrays = _read_arrays(path, meta)
  templates = _template_sections(target_like) if target_like is not None else {}
  out: dict[str, Any] = {}
  for sec in _SECTIONS:
    have = sec in meta["sections"]
    tmpl = templates.get(sec)
    if tmpl is not None:
      if not have:
        if sec == "opt_state" and meta["params_only"]:
          out[sec] = None  # a params-only checkpoint: the caller initialises the optimiser
          continue
        raise CheckpointError(f"{path} has no {sec} (saved sections: {meta['sections']})")
      out[sec] = _fill(sec, tmpl, arrays, path)
    elif have and sec != "opt_state":
      items = {n[len(sec) + 1:]: a.astype(meta["leaves"][n]["dtype"], copy=False)
               for n, a in arrays.items() if n == sec or n.startswith(sec + "/")}
      out[sec] = items[""] if "" in items else _unflatten_paths(items)
    else:
      out[sec] = None
  return Checkpoint(path=path, step=int(meta["step"]), params=out["params"],
                    opt_state=out["opt_state"], key=out["key"], config=meta.get("config", {}),
                    data_stats=meta.get("data_stats", {}), extra=meta.get("extra", {}),
                    params_only=bool(meta["params_only"]))


# ----------------------------------------------------------------------------- cumulative records

_TOTALS = ("updates", "samples", "renders", "episodes")


def _merge_ranges(ranges) -> list[list[int]]:
  """``[[first, last], ...]`` sorted, overlapping or adjacent ranges merged."""
  out: list[list[int]] = []
  for lo, hi in sorted((int(a), int(b)) for a, b in ranges):
    if out and lo <= out[-1][1] + 1:
      out[-1][1] = max(out[-1][1], hi)
    else:
      out.append([lo, hi])
  return out


def _sum_episodes(data_stats: Mapping) -> int:
  eps = (data_stats or {}).get("episodes", {})
  return int(sum(eps.values())) if isinstance(eps, Mapping) else int(eps or 0)


def run_record(*, name: str, run_dir: str, updates: int, batch_size: int, data_stats: Optional[Mapping],
               parent: Optional[Mapping] = None) -> dict:
  """This run's part of a cumulative record, from the loader's statistics (``Loader.stats``).

  ``data_stats["shards"]`` (``[[root, file, sha16, episodes], ...]``) and
  ``["seeds"]`` give the demonstrations and seeds; a stage-0 loader's
  ``["grounding"]`` gives renders; an in-memory loader's ``["episodes"]``
  counts episodes without shards.
  """
  ds = dict(data_stats or {})
  shards = [list(r) for r in ds.get("shards", [])]
  in_shards = sum(int(r[3]) for r in shards)
  grounding = ds.get("grounding", {})
  renders = sum(int(v.get("samples", 0)) for v in grounding.values()) if isinstance(grounding, Mapping) else 0
  roots = sorted({r[0] for r in shards})
  if "store" in ds:
    roots = sorted(set(roots) | set(ds["store"].get("roots", [])))
  return {"name": name, "run_dir": run_dir, "from": (parent or {}).get("checkpoint"),
          "updates": int(updates), "batch_size": int(batch_size), "samples": int(updates) * int(batch_size),
          "renders": renders, "episodes": in_shards + max(0, _sum_episodes(ds) - in_shards),
          "unsharded_episodes": max(0, _sum_episodes(ds) - in_shards), "shards": shards,
          "seeds": ds.get("seeds", {}), "data": roots,
          "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def accumulate(parent: Optional[Mapping], run: Mapping) -> dict:
  """The cumulative record after ``run`` (:func:`run_record`) on top of ``parent`` (None: a fresh init).

  Updates, samples and renders add; episodes add this run's demonstrations
  from shards the parent has not seen (by SHA-256) plus its in-memory ones;
  shards and seed ranges are unions; ``runs`` gets this run's record
  (without its shard list: the union is at the top).
  """
  p = dict(parent or {})
  seen = {str(r[2]) for r in p.get("shards", [])}
  new_shards = [r for r in run.get("shards", []) if str(r[2]) not in seen]
  new_eps = sum(int(r[3]) for r in new_shards) + int(run.get("unsharded_episodes", 0))
  seeds = {k: list(v) for k, v in p.get("seeds", {}).items()}
  for k, v in run.get("seeds", {}).items():
    seeds[k] = seeds.get(k, []) + list(v)
  rec = {k: v for k, v in run.items() if k not in ("shards", "seeds", "unsharded_episodes")}
  rec["new_episodes"] = new_eps
  return {"updates": int(p.get("updates", 0)) + int(run["updates"]),
          "samples": int(p.get("samples", 0)) + int(run["samples"]),
          "renders": int(p.get("renders", 0)) + int(run.get("renders", 0)),
          "episodes": int(p.get("episodes", 0)) + new_eps,
          "shards": [list(r) for r in p.get("shards", [])] + [list(r) for r in new_shards],
          "seeds": {k: _merge_ranges(v) for k, v in sorted(seeds.items())},
          "runs": [dict(r) for r in p.get("runs", [])] + [rec],
          "complete": bool(p.get("complete", True))}


def cumulative(src: Any) -> dict:
  """The cumulative record of a checkpoint: a path (file, or a run directory's newest), a
  :class:`Checkpoint`, or :func:`read_meta`'s dict; ``"checkpoint"`` says which file.

  A checkpoint written before these records existed gets one derived from
  its own run (updates = its step, episodes from its data statistics, no
  shards or seeds) with ``complete`` False.
  """
  if isinstance(src, Checkpoint):
    path, step, extra, data_stats = src.path, src.step, src.extra, src.data_stats
  elif isinstance(src, Mapping):
    path, step = src.get("path"), int(src.get("step", 0))
    extra, data_stats = src.get("extra", {}) or {}, src.get("data_stats", {}) or {}
  elif isinstance(src, (str, os.PathLike)):
    path = require_latest(os.fspath(src)) if os.path.isdir(src) else os.fspath(src)
    meta = read_meta(path)
    step, extra, data_stats = int(meta["step"]), meta.get("extra", {}) or {}, meta.get("data_stats", {}) or {}
  else:
    raise TypeError(f"cumulative() takes a checkpoint path, a Checkpoint or read_meta()'s dict, got "
                    f"{type(src).__name__}")
  rec = extra.get("cumulative")
  if isinstance(rec, Mapping) and all(k in rec for k in _TOTALS + ("runs",)):
    return {**json.loads(json.dumps(rec)), "checkpoint": path}
  batch = int(((data_stats or {}).get("config") or {}).get("batch_size", 0) or 0)
  run = run_record(name=str(extra.get("name", "?")), run_dir=os.path.dirname(path or ""), updates=step,
                   batch_size=batch, data_stats=data_stats)
  run["derived"] = "from a checkpoint that predates cumulative records: its own run only"
  run["time"] = None
  out = accumulate(None, run)
  out["complete"] = False
  out["checkpoint"] = path
  return out
