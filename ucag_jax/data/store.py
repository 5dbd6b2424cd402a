"""The on-disk episode store: HDF5 shards plus one JSON index.

Layout of a dataset root::

  <root>/
    index.json            the index (below); the only file readers trust first
    shard_00000.h5        several episodes each
    shard_00001.h5
    ...

A shard is an HDF5 file (h5py) with root attributes ``format`` (=
:data:`FORMAT_NAME`) and ``version`` (= :data:`FORMAT_VERSION`) and one group
per episode, ``episodes/<key>/`` (``key`` is ``00000``, ``00001``, ... in
write order). An episode group holds one dataset per array of the
:class:`~ucag_jax.data.schema.Episode` that is present (absent optional arrays
are simply missing), named exactly like the field, with the field's dtype and
shape (:data:`~ucag_jax.data.schema.EPISODE_SHAPES`; bools as HDF5 bool enums,
``base_valid`` / ``J_valid`` as scalar datasets). Images (``rgb``,
``depth_m``) are chunked one frame per chunk, so a frame range reads only its
own chunks; they and every other array of at least 1 kB are gzip-compressed
(level 4, byte shuffle); every non-scalar array carries HDF5's Fletcher-32
checksum per chunk, so a damaged byte fails its read (shards written before
this carry none and still read). The episode's :class:`~ucag_jax.data.schema.EpisodeMeta`
is the group attribute ``meta``, a JSON object with the dataclass's fields.

``index.json`` is::

  {"format": "ucag-episode-store", "version": 1,
   "shards": [{"file": "shard_00000.h5", "size": <bytes>, "sha256": "<hex>",
               "n_episodes": 3,
               "episodes": [{"id": "shard_00000/00000", "shard": "shard_00000.h5",
                             "key": "00000", "embodiment": "panda", "domain": "single_arm",
                             "task": "pick_cube", "instruction": "...", "source": "sim",
                             "length": 120, "fps": 20.0, "n_views": 2, "image_size": 64,
                             "has_rgb": true, "has_depth": true, "has_qpos": true,
                             "has_commands": true, "has_J": true, "has_keypoints": false,
                             "success": true, "seed": 41}, ...]}, ...]}

(``seed`` is the episode's ``EpisodeMeta.seed``; an index written before it was
recorded lacks it, and it reads as -1.)

Writing is atomic: :func:`write_shard` validates each episode while it
writes a temporary file in the same folder, renames it over the final name
(``os.replace``) only when every episode was written, and then rewrites the
index the same way (under a lock file, so parallel writers cannot lose each
other's entries). A crash leaves either the old state or the new one, never a
half shard under a real name; a shard on disk but not in the index is an
orphan that :func:`shard_complete` reports as incomplete, so resumable
generation simply writes it again.

Reading: :func:`open_dataset` checks every shard the index lists (the file
exists, its size and SHA-256 match, it opens, its episodes match the index,
and with ``check="full"`` every episode validates). A shard that fails is
skipped, named in a ``warnings.warn`` and in :attr:`Dataset.report` with the
reason; readers never crash on a corrupt shard. So is an index entry that is
malformed (a field missing, e.g. ``sha256``) or unsafe: a shard ``file`` must
be a plain ``*.h5`` name inside the root (never ``../outside.h5``), and an
entry lists only episodes whose ``shard`` is that file. :meth:`Dataset.read` returns
a validated :class:`Episode`, optionally for a frame range only.

A store may grow while it is read (generators writing, training reading):
:meth:`Dataset.refresh` adds the shards completed since the dataset was
opened. "Complete" is exactly what the writer guarantees: the index lists the
shard (it is added there only after its file was renamed into place) and the
file passes the same checks as at open time. A half-written shard is a
``.<name>.<pid>.<rand>.tmp`` file, never listed, never opened; an ``*.h5`` the
index does not list yet (renamed, index not yet rewritten) is an orphan and
waits for the next refresh.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import pathlib
import re
import uuid
import warnings
from typing import Iterator, Optional, Sequence, Union

import h5py
import numpy as np

from ucag_jax.data import schema

FORMAT_NAME = "ucag-episode-store"
FORMAT_VERSION = 1
INDEX_FILE = "index.json"
_LOCK_FILE = ".index.lock"
_SHARD_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*\.h5$")
_EPISODE_KEY = re.compile(r"^[0-9]+$")
_IMAGE_FIELDS = ("rgb", "depth_m")
_FRAME_LAYOUT = {"rgb": (np.uint8, (3,)), "depth_m": (np.float32, ())}  # dtype, dims after (K, S, S)
_COMPRESS_MIN_BYTES = 1024
_CHECKS = ("size", "hash", "full")

PathLike = Union[str, os.PathLike]


class StoreError(RuntimeError):
  """A store file cannot be used (the message names the file and what is wrong)."""


def shard_name(i: int) -> str:
  """The conventional name of shard ``i``: ``shard_00000.h5``."""
  return f"shard_{int(i):05d}.h5"


# ---- index entries ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EpisodeEntry:
  """One episode as the index describes it (enough to select and count without opening shards)."""

  id: str
  shard: str
  key: str
  embodiment: str
  domain: str
  task: str
  instruction: str
  source: str
  length: int
  fps: float
  n_views: int
  image_size: int
  has_rgb: bool
  has_depth: bool
  has_qpos: bool
  has_commands: bool
  has_J: bool
  has_keypoints: bool
  success: bool
  seed: int = -1  # EpisodeMeta.seed; indexes written before it was recorded read as -1 (unknown)

  def to_json(self) -> dict:
    return dataclasses.asdict(self)

  @classmethod
  def from_json(cls, d: dict) -> "EpisodeEntry":
    fields = dataclasses.fields(cls)
    missing = [f.name for f in fields if f.name not in d and f.default is dataclasses.MISSING]
    if missing:
      raise StoreError(f"index entry {d.get('id', '?')!r} lacks {missing}")
    return cls(**{f.name: d[f.name] for f in fields if f.name in d})


def episode_entry(ep: schema.Episode, shard: str, key: str) -> EpisodeEntry:
  """The index entry of ``ep`` stored as ``episodes/<key>`` of ``shard``."""
  m = ep.meta
  return EpisodeEntry(
      id=f"{pathlib.Path(shard).stem}/{key}", shard=shard, key=key, embodiment=m.embodiment,
      domain=m.domain, task=m.task, instruction=m.instruction, source=m.source, length=ep.length,
      fps=float(m.fps), n_views=ep.n_views, image_size=int(m.image_size), has_rgb=ep.rgb is not None,
      has_depth=ep.depth_m is not None, has_qpos=ep.qpos is not None,
      has_commands=bool(np.any(ep.command_mask)), has_J=bool(ep.J_valid),
      has_keypoints=ep.keypoints_cam is not None, success=bool(m.success), seed=int(m.seed))


@dataclasses.dataclass(frozen=True)
class ShardInfo:
  """What the index records about one shard."""

  file: str
  size: int
  sha256: str
  n_episodes: int
  episodes: tuple[EpisodeEntry, ...]

  def to_json(self) -> dict:
    return {"file": self.file, "size": self.size, "sha256": self.sha256,
            "n_episodes": self.n_episodes, "episodes": [e.to_json() for e in self.episodes]}

  @classmethod
  def from_json(cls, d: dict) -> "ShardInfo":
    """Parse and check one ``shards`` entry of the index.

    Raises :class:`StoreError` naming the entry when a field is missing or of
    the wrong type, when ``file`` is not a plain ``*.h5`` name inside the root
    (``../outside.h5``, ``/abs/x.h5``, ``sub/x.h5``), or when an episode is
    listed under a shard other than its own ``shard`` or has a key that is
    not a plain group name.
    """
    name = d.get("file", "?") if isinstance(d, dict) else repr(d)
    try:
      file = d["file"]
      if not isinstance(file, str) or not _SHARD_NAME.match(file):
        raise StoreError(f"index entry of shard {file!r}: the file must be a plain *.h5 name inside the "
                         "dataset root (no folders, no '..')")
      if not isinstance(d["sha256"], str) or not re.fullmatch(r"[0-9a-f]{64}", d["sha256"]):
        raise ValueError(f"sha256 {d['sha256']!r} is not a SHA-256 hex digest")
      eps = tuple(EpisodeEntry.from_json(e) for e in d["episodes"])
      for e in eps:
        if e.shard != file:
          raise StoreError(f"index entry of shard {file!r} lists episode {e.id!r} of shard {e.shard!r}; "
                           "an entry may list only its own shard's episodes")
        if not isinstance(e.key, str) or not _EPISODE_KEY.match(e.key):
          raise StoreError(f"index entry of shard {file!r}: episode {e.id!r} has key {e.key!r}, not a plain "
                           "group name (digits)")
      return cls(file=file, size=int(d["size"]), sha256=d["sha256"], n_episodes=int(d["n_episodes"]),
                 episodes=eps)
    except StoreError:
      raise
    except (KeyError, TypeError, ValueError, AttributeError) as e:
      raise StoreError(f"index entry of shard {name!r} is malformed: {type(e).__name__}: {e}") from None


# ---- index file ---------------------------------------------------------------------------------
def _index_path(root: pathlib.Path) -> pathlib.Path:
  return root / INDEX_FILE


def read_index(root: PathLike) -> dict[str, ShardInfo]:
  """The shards the index lists, by file name (empty when there is no index yet).

  Entries that are malformed or unsafe (see :meth:`ShardInfo.from_json`) are
  left out here; :func:`open_dataset` names them in its report.

  Raises :class:`StoreError` if ``index.json`` exists but is not a valid index
  (rebuild it from the shards with :func:`rebuild_index`).
  """
  return _read_index(pathlib.Path(root))[0]


def _read_index(root: pathlib.Path) -> tuple[dict[str, ShardInfo], list[tuple[str, str, object]]]:
  """``(shards by file, [(entry name, reason, raw entry), ...] of the entries left out)``."""
  path = _index_path(root)
  if not path.exists():
    return {}, []
  try:
    d = json.loads(path.read_text())
  except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
    raise StoreError(f"{path} is not readable JSON ({e}); rebuild it from the shards with "
                     "ucag_jax.data.store.rebuild_index(root)") from None
  if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
    raise StoreError(f"{path} is not a {FORMAT_NAME} index (format={d.get('format') if isinstance(d, dict) else None!r})")
  if d.get("version") != FORMAT_VERSION:
    raise StoreError(f"{path} has format version {d.get('version')!r}; this reader knows version "
                     f"{FORMAT_VERSION}")
  raw = d.get("shards", [])
  if not isinstance(raw, list):
    raise StoreError(f"{path}: 'shards' must be a list, got {type(raw).__name__}; rebuild the index with "
                     "ucag_jax.data.store.rebuild_index(root)")
  shards: dict[str, ShardInfo] = {}
  bad: list[tuple[str, str, object]] = []
  for i, entry in enumerate(raw):
    name = str(entry.get("file", f"shards[{i}]")) if isinstance(entry, dict) else f"shards[{i}]"
    try:
      info = ShardInfo.from_json(entry)
    except StoreError as e:
      bad.append((name, str(e), entry))
      continue
    if info.file in shards:
      bad.append((name, f"listed twice in {INDEX_FILE}; the first entry is used", entry))
      continue
    shards[info.file] = info
  return shards, bad


def _write_json_atomic(path: pathlib.Path, obj) -> None:
  tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
  try:
    with open(tmp, "w") as f:
      json.dump(obj, f, indent=1)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException:
    with contextlib.suppress(OSError):
      tmp.unlink()
    raise
  _fsync_dir(path.parent)


def _write_index(root: pathlib.Path, shards: dict[str, ShardInfo], keep_raw: Sequence[object] = ()) -> None:
  """Rewrite the index: ``shards``, plus ``keep_raw`` entries (ones this reader left out) as they were."""
  _write_json_atomic(_index_path(root), {
      "format": FORMAT_NAME, "version": FORMAT_VERSION,
      "shards": [shards[k].to_json() for k in sorted(shards)] + list(keep_raw)})


@contextlib.contextmanager
def _index_lock(root: pathlib.Path):
  """An exclusive lock on the index (fcntl where available, no-op elsewhere)."""
  try:
    import fcntl
  except ImportError:  # pragma: no cover - non-POSIX
    yield
    return
  with open(root / _LOCK_FILE, "a+") as f:
    fcntl.flock(f.fileno(), fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def _fsync_dir(path: pathlib.Path) -> None:
  with contextlib.suppress(OSError, AttributeError):
    fd = os.open(path, os.O_RDONLY)
    try:
      os.fsync(fd)
    finally:
      os.close(fd)


def _sha256(path: pathlib.Path) -> str:
  h = hashlib.sha256()
  with open(path, "rb") as f:
    for block in iter(lambda: f.read(1 << 20), b""):
      h.update(block)
  return h.hexdigest()


# ---- writing ------------------------------------------------------------------------------------
def _meta_json(meta: schema.EpisodeMeta) -> str:
  return json.dumps(dataclasses.asdict(meta))


def _meta_from_json(text) -> schema.EpisodeMeta:
  d = json.loads(text)
  fields = {f.name: f for f in dataclasses.fields(schema.EpisodeMeta)}
  unknown = set(d) - set(fields)
  if unknown:
    raise StoreError(f"episode meta has unknown fields {sorted(unknown)}")
  for k in ("paraphrases", "camera_names", "named_objects"):
    if k in d:
      d[k] = tuple(d[k])
  return schema.EpisodeMeta(**d)


def _write_array(g: h5py.Group, name: str, arr: np.ndarray) -> None:
  arr = np.asarray(arr)
  kw = {}
  if arr.ndim and arr.size:
    # Fletcher-32 on every chunk: a damaged byte fails the read (HDF5 checks it), so rebuild_index
    # never adopts a damaged shard even when no reference hash is left.
    kw = dict(fletcher32=True, chunks=True)
    if arr.nbytes >= _COMPRESS_MIN_BYTES:
      kw.update(compression="gzip", compression_opts=4, shuffle=True)
    if name in _IMAGE_FIELDS:
      kw["chunks"] = (1,) + arr.shape[1:]  # one frame per chunk: frame ranges read only their chunks
  g.create_dataset(name, data=arr, **kw)


def _write_episode(g: h5py.Group, ep: schema.Episode) -> None:
  g.attrs["meta"] = _meta_json(ep.meta)
  for name, arr in ep.arrays().items():
    _write_array(g, name, arr)


def write_shard(root: PathLike, shard_name: str, episodes: Sequence[schema.Episode], *,
                overwrite: bool = False) -> ShardInfo:
  """Write ``episodes`` as one shard and add it to the index, atomically.

  Each episode is validated (:func:`~ucag_jax.data.schema.validate_episode`)
  as it is written into ``<root>/.<shard_name>.<pid>.<rand>.tmp``; only when
  all were written is the file fsync'ed and renamed to ``<root>/<shard_name>``,
  and then ``index.json`` is rewritten (temp file + rename, under a lock).
  If anything fails, the temp file is removed and the exception propagates:
  no partial shard and no index change.

  Args:
    root: dataset root (created if missing).
    shard_name: a plain file name ending in ``.h5`` (see :func:`shard_name`).
    episodes: one or more episodes (any iterable; consumed once).
    overwrite: replace a shard the index already lists as complete.

  Returns:
    the shard's :class:`ShardInfo` as recorded in the index.
  """
  if not isinstance(shard_name, str) or not _SHARD_NAME.match(shard_name):
    raise ValueError(f"shard name {shard_name!r} must be a plain file name ending in .h5 "
                     "(letters, digits, '_', '-', '.'), e.g. shard_name(0) = 'shard_00000.h5'")
  root = pathlib.Path(root)
  root.mkdir(parents=True, exist_ok=True)
  if not overwrite and shard_complete(root, shard_name):
    raise FileExistsError(f"{root / shard_name} is already a complete shard of the index; pass "
                          "overwrite=True to replace it (or check shard_complete first to resume)")
  tmp = root / f".{shard_name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
  entries = []
  try:
    with h5py.File(tmp, "w") as f:
      f.attrs["format"] = FORMAT_NAME
      f.attrs["version"] = FORMAT_VERSION
      grp = f.create_group("episodes")
      for i, ep in enumerate(episodes):
        if not isinstance(ep, schema.Episode):
          raise TypeError(f"{shard_name} item {i}: expected a schema.Episode, got {type(ep).__name__}")
        key = f"{i:05d}"
        schema.validate_episode(ep, where=f"{shard_name} episode {i}")
        _write_episode(grp.create_group(key), ep)
        entries.append(episode_entry(ep, shard_name, key))
      if not entries:
        raise ValueError(f"{shard_name}: no episodes to write (a shard holds at least one)")
      f.attrs["n_episodes"] = len(entries)
    with open(tmp, "rb+") as f:
      os.fsync(f.fileno())
    info = ShardInfo(file=shard_name, size=tmp.stat().st_size, sha256=_sha256(tmp),
                     n_episodes=len(entries), episodes=tuple(entries))
    os.replace(tmp, root / shard_name)
  except BaseException:
    with contextlib.suppress(OSError):
      tmp.unlink()
    raise
  _fsync_dir(root)
  with _index_lock(root):
    shards, bad = _read_index(root)
    shards[shard_name] = info
    # Entries this reader cannot parse stay as they were (never lose an entry), unless now replaced.
    _write_index(root, shards, [raw for name, _, raw in bad if name != shard_name])
  return info


def shard_complete(root: PathLike, shard_name: str, verify_hash: bool = False) -> bool:
  """Whether ``shard_name`` is written and indexed (for resumable generation).

  True iff the index lists the shard and the file exists with the recorded
  size (and, with ``verify_hash``, the recorded SHA-256). An unreadable index
  counts as "nothing complete".
  """
  root = pathlib.Path(root)
  try:
    info = read_index(root).get(shard_name)
  except StoreError:
    return False
  path = root / shard_name
  if info is None or not path.is_file() or path.stat().st_size != info.size:
    return False
  return not verify_hash or _sha256(path) == info.sha256


# ---- reading ------------------------------------------------------------------------------------
@dataclasses.dataclass
class StoreReport:
  """What opening a dataset found.

  Attributes:
    root: the dataset root.
    n_shards: shards the index lists.
    n_episodes: episodes of the shards that passed the checks.
    skipped: ``(shard file, reason)`` of each shard that was skipped.
    orphans: ``*.h5`` files in the root that the index does not list.
    bad_episodes: ``(episode id, reason)`` of episodes that failed to read later.
  """

  root: str
  n_shards: int = 0
  n_episodes: int = 0
  skipped: list = dataclasses.field(default_factory=list)
  orphans: list = dataclasses.field(default_factory=list)
  bad_episodes: list = dataclasses.field(default_factory=list)

  @property
  def n_skipped(self) -> int:
    return len(self.skipped)

  @property
  def skipped_names(self) -> list[str]:
    return [n for n, _ in self.skipped]

  def summary(self) -> str:
    lines = [f"{self.root}: {self.n_shards - self.n_skipped}/{self.n_shards} shards ok, "
             f"{self.n_episodes} episodes"]
    lines += [f"  skipped shard {n}: {r}" for n, r in self.skipped]
    lines += [f"  orphan (not in index): {n}" for n in self.orphans]
    lines += [f"  unreadable episode {n}: {r}" for n, r in self.bad_episodes]
    return "\n".join(lines)


def _check_shard(path: pathlib.Path, info: ShardInfo, check: str) -> Optional[str]:
  """None if the shard passes ``check``, else the reason it does not."""
  if not path.is_file():
    return "file is missing"
  size = path.stat().st_size
  if size != info.size:
    return f"size {size} bytes does not match the index ({info.size}); truncated or rewritten"
  if check in ("hash", "full") and _sha256(path) != info.sha256:
    return "SHA-256 does not match the index (bytes changed since it was written)"
  try:
    with h5py.File(path, "r") as f:
      if f.attrs.get("format") != FORMAT_NAME:
        return f"not a {FORMAT_NAME} shard (format attribute {f.attrs.get('format')!r})"
      keys = sorted(f["episodes"].keys())
      want = sorted(e.key for e in info.episodes)
      if keys != want or len(keys) != info.n_episodes:
        return f"index mismatch: shard holds episodes {keys}, index lists {want}"
      for e in info.episodes:
        g = f["episodes"][e.key]
        meta = _meta_from_json(g.attrs["meta"])
        T = g["proprio"].shape[0]
        if T != e.length or meta.embodiment != e.embodiment or meta.task != e.task:
          return (f"index mismatch in episode {e.key}: shard has embodiment={meta.embodiment!r} "
                  f"task={meta.task!r} length={T}, index says {e.embodiment!r} {e.task!r} {e.length}")
    if check == "full":
      for e in info.episodes:
        _read_episode(path, e, None, True)
  except StoreError as err:
    return str(err)
  except Exception as err:  # corrupt HDF5 raises OSError, KeyError, ValueError, ...
    return f"unreadable: {type(err).__name__}: {err}"
  return None


def _read_episode(path: pathlib.Path, entry: EpisodeEntry, frames: Optional[slice],
                  images: bool) -> schema.Episode:
  where = f"{path.name} episode {entry.key}"
  try:
    with h5py.File(path, "r") as f:
      g = f["episodes"][entry.key]
      meta = _meta_from_json(g.attrs["meta"])
      kw = {}
      for fld in dataclasses.fields(schema.Episode):
        name = fld.name
        if name == "meta":
          continue
        if name not in g or (not images and name in _IMAGE_FIELDS):
          if fld.default is dataclasses.MISSING:
            raise StoreError(f"{where}: required array {name!r} is missing")
          continue
        d = g[name]
        if frames is not None and schema.EPISODE_SHAPES[name][:1] == ("T",):
          kw[name] = d[frames]
        else:
          kw[name] = d[()]
        if name in schema.BOOL_FIELDS:
          kw[name] = np.asarray(kw[name], bool)
        else:
          kw[name] = np.asarray(kw[name])
  except StoreError:
    raise
  except Exception as err:
    raise StoreError(f"{where}: unreadable ({type(err).__name__}: {err})") from None
  try:
    return schema.validate_episode(schema.Episode(meta=meta, **kw), where=where)
  except (schema.EpisodeError, TypeError) as err:
    raise StoreError(str(err)) from None


def _read_frame(path: pathlib.Path, entry: EpisodeEntry, field: str, t: int) -> np.ndarray:
  where = f"{path.name} episode {entry.key} {field}[{t}]"
  try:
    with h5py.File(path, "r") as f:
      g = f["episodes"][entry.key]
      if field not in g:
        raise StoreError(f"{where}: the episode has no {field!r}")
      arr = np.asarray(g[field][t])
  except StoreError:
    raise
  except Exception as err:
    raise StoreError(f"{where}: unreadable ({type(err).__name__}: {err})") from None
  dtype, tail = _FRAME_LAYOUT[field]
  ok = (arr.ndim == 3 + len(tail) and arr.shape[0] == entry.n_views and arr.shape[1] == arr.shape[2]
        and arr.shape[3:] == tail and arr.dtype == dtype)
  if not ok:
    raise StoreError(f"{where}: {arr.shape} {arr.dtype}; expected ({entry.n_views}, S, S{', 3' if tail else ''}) "
                     f"{np.dtype(dtype)}")
  return arr


class Dataset:
  """An opened store: the usable episodes' index entries and a reader.

  Attributes:
    root: the dataset root.
    shards: ``{file: ShardInfo}`` of the shards that passed the checks.
    episodes: the :class:`EpisodeEntry` of every usable episode, in shard order.
    report: the :class:`StoreReport` (skipped shards with reasons, orphans, ...).
  """

  def __init__(self, root: pathlib.Path, shards: dict[str, ShardInfo], report: StoreReport):
    self.root = root
    self.shards = dict(shards)
    self.episodes: list[EpisodeEntry] = [e for k in sorted(self.shards) for e in self.shards[k].episodes]
    self.report = report
    self._failed: dict[str, str] = {}  # shard file -> sha256 of the index entry that failed the checks
    self._warned: set = set()  # (kind, name, detail) already warned about by refresh

  def __len__(self) -> int:
    return len(self.episodes)

  @property
  def skipped(self) -> list[tuple[str, str]]:
    """``(shard file, reason)`` of each skipped shard (same as ``report.skipped``)."""
    return self.report.skipped

  @property
  def n_frames(self) -> int:
    return sum(e.length for e in self.episodes)

  @property
  def hours(self) -> float:
    """Total duration (frames / fps summed over episodes) in hours."""
    return sum(e.length / e.fps for e in self.episodes if e.fps > 0) / 3600.0

  def read(self, entry: Union[EpisodeEntry, str, int], frames: Optional[slice] = None,
           images: bool = True) -> schema.Episode:
    """One validated episode.

    Args:
      entry: an :class:`EpisodeEntry` of :attr:`episodes`, its ``id``, or its
        position in :attr:`episodes`.
      frames: a ``slice`` of frames to read (every ``(T, ...)`` array is
        sliced, images read only their chunks); None for all.
      images: False skips ``rgb`` and ``depth_m`` (returned as None).

    Raises:
      StoreError: the episode cannot be read or does not validate (the shard
        passed the open-time checks but is damaged; ``check="full"`` at
        open time finds this up front).
    """
    entry = self._entry(entry)
    if frames is not None and not isinstance(frames, slice):
      raise TypeError(f"frames must be a slice (e.g. slice(10, 40)), got {type(frames).__name__}")
    if frames is not None and len(range(*frames.indices(entry.length))) == 0:
      raise ValueError(f"frames {frames} selects no frame of {entry.id} (length {entry.length})")
    return _read_episode(self.root / entry.shard, entry, frames, images)

  def read_frame(self, entry: Union[EpisodeEntry, str, int], t: int, field: str = "rgb") -> np.ndarray:
    """One frame of an episode's image array, reading only that frame's chunk.

    A training sample needs the images of one frame and the light arrays of the
    whole window; ``read(entry, images=False)`` plus this reads about a tenth of
    what a whole episode decodes (``rgb`` and ``depth_m`` are ~90 % of it).

    Args:
      entry: as in :meth:`read`.
      t: the frame, ``0 <= t < length``.
      field: ``"rgb"`` (``(n_views, S, S, 3)`` uint8) or ``"depth_m"`` (``(n_views, S, S)`` float32).

    Returns:
      the frame's array, with the shape and dtype :data:`~ucag_jax.data.schema.EPISODE_SHAPES` give it.

    Raises:
      StoreError: the episode has no such array, or the frame cannot be read or has the wrong shape.
      ValueError: ``field`` is not an image field or ``t`` is out of range.
    """
    entry = self._entry(entry)
    if field not in _IMAGE_FIELDS:
      raise ValueError(f"read_frame reads an image field {_IMAGE_FIELDS}, got {field!r}; read() gives the others")
    t = int(t)
    if not 0 <= t < entry.length:
      raise ValueError(f"frame {t} is outside {entry.id} (length {entry.length})")
    return _read_frame(self.root / entry.shard, entry, field, t)

  def __iter__(self) -> Iterator[schema.Episode]:
    """Every readable episode; an unreadable one is skipped, warned about and recorded in the report."""
    for e in self.episodes:
      try:
        yield self.read(e)
      except StoreError as err:
        self.report.bad_episodes.append((e.id, str(err)))
        warnings.warn(f"skipping episode {e.id}: {err}", stacklevel=2)

  def refresh(self, check: str = "hash", only: Optional[Sequence[str]] = None) -> list[str]:
    """Add the shards completed since this dataset was opened; return their names, sorted.

    A shard joins when the index lists it now, this dataset does not hold it
    yet, and it passes ``check`` (as in :func:`open_dataset`). Shards the
    writer has not finished are never opened: a temporary file is not listed,
    and an ``*.h5`` the index does not list yet waits (``report.orphans``). A
    listed shard that fails the checks is named once in a warning and in
    ``report.skipped``, and checked again only when its index entry changes
    (e.g. rewritten with ``write_shard(..., overwrite=True)``). Shards already
    held are never re-read; if the index now records another SHA-256 for one,
    a warning says so once (its episodes are read as the file is now).

    Args:
      check: ``"size"``, ``"hash"`` (default) or ``"full"``.
      only: add just these shard files, in the given set's name order (to
        replay a recorded history); one the index does not list or that
        fails the checks is named in ``report.skipped`` and a warning.

    Returns:
      the files added, sorted by name (so the same store state gives the same order).
    """
    if check not in _CHECKS:
      raise ValueError(f"check must be one of {_CHECKS}, got {check!r}")
    try:
      index, bad = _read_index(self.root)
    except StoreError as err:  # the index is rewritten atomically, so this is damage, not a race
      self._warn_once("index", str(self.root), str(err), f"{self.root}: cannot refresh: {err}")
      return []
    return self._add(index, bad, check, only, quiet=True)

  def _add(self, index: dict[str, ShardInfo], bad: list, check: str, only: Optional[Sequence[str]],
           quiet: bool) -> list[str]:
    """Check and add the shards of ``index`` not held yet (or just ``only``); see :meth:`refresh`."""
    rep = self.report
    rep.n_shards = len(index) + len(bad)
    for name, reason, _ in bad:  # one bad entry never sinks the dataset: skip it, name it, read the rest
      if only is not None and name not in only:
        continue
      if not quiet or (name, reason) not in set(rep.skipped):
        rep.skipped.append((name, reason))
        warnings.warn(f"skipping index entry {name!r} of {self.root / INDEX_FILE}: {reason}", stacklevel=3)
    want = sorted(set(index) - set(self.shards)) if only is None else sorted(set(only) - set(self.shards))
    added = []
    for name in want:
      info = index.get(name)
      if info is None:
        if name not in {n for n, _, _ in bad}:
          rep.skipped.append((name, f"not listed in {INDEX_FILE}"))
          warnings.warn(f"skipping shard {self.root / name}: not listed in {INDEX_FILE}", stacklevel=3)
        continue
      if quiet and self._failed.get(name) == info.sha256:
        continue  # failed before with this very entry: not checked again until the entry changes
      reason = _check_shard(self.root / name, info, check)
      if reason is None:
        self.shards[name] = info
        self._failed.pop(name, None)
        added.append(name)
      else:
        self._failed[name] = info.sha256
        rep.skipped.append((name, reason))
        warnings.warn(f"skipping shard {self.root / name}: {reason}", stacklevel=3)
    for name in sorted(set(index) & set(self.shards)):
      if index[name].sha256 != self.shards[name].sha256:
        self._warn_once("changed", name, index[name].sha256,
                        f"{self.root / name} was rewritten after it joined this dataset (the index records "
                        "another SHA-256 now); its episodes are read as the file is now, so reads no longer "
                        "reproduce earlier ones exactly")
    listed = set(index) | {name for name, _, _ in bad}
    orphans = sorted(p.name for p in self.root.glob("*.h5") if p.name not in listed)
    if orphans and not quiet:
      warnings.warn(f"{self.root}: shard files not in the index (unfinished writes?): {orphans}", stacklevel=3)
    rep.orphans = orphans
    if added:
      self.episodes = [e for k in sorted(self.shards) for e in self.shards[k].episodes]
    rep.n_episodes = sum(s.n_episodes for s in self.shards.values())
    return added

  def _warn_once(self, kind: str, name: str, detail: str, msg: str) -> None:
    if (kind, name, detail) not in self._warned:
      self._warned.add((kind, name, detail))
      warnings.warn(msg, stacklevel=4)

  def _entry(self, entry) -> EpisodeEntry:
    if isinstance(entry, EpisodeEntry):
      info = self.shards.get(entry.shard)
      if info is None or entry not in info.episodes:
        raise KeyError(f"episode {entry.id!r} (shard {entry.shard!r}) is not a usable episode of {self.root}; "
                       "pass an entry of dataset.episodes, its id or its position")
      return entry
    if isinstance(entry, (int, np.integer)):
      return self.episodes[int(entry)]
    for e in self.episodes:
      if e.id == entry:
        return e
    raise KeyError(f"no usable episode with id {entry!r} in {self.root} "
                   f"({len(self.episodes)} episodes; skipped shards: {self.report.skipped_names})")


def open_dataset(root: PathLike, check: str = "hash", only: Optional[Sequence[str]] = None) -> Dataset:
  """Open a store, checking each indexed shard and skipping the ones that fail.

  Args:
    root: the dataset root (with ``index.json``).
    check: ``"size"`` (file exists with the indexed size, opens, episodes match
      the index), ``"hash"`` (also the SHA-256; default), or ``"full"`` (also
      read and validate every episode).
    only: open just these shard files (the rest of the index is neither
      checked nor read); one that is not listed or fails is skipped and named.

  Returns:
    a :class:`Dataset`; skipped shards are named in a warning and in
    ``dataset.report.skipped`` with the reason. :meth:`Dataset.refresh` adds
    shards completed later.
  """
  if check not in _CHECKS:
    raise ValueError(f"check must be one of {_CHECKS}, got {check!r}")
  root = pathlib.Path(root)
  if not root.is_dir():
    raise StoreError(f"dataset root {root} is not a directory")
  if not _index_path(root).exists():
    h5 = sorted(p.name for p in root.glob("*.h5"))
    if h5:
      raise StoreError(f"{root} has no {INDEX_FILE} but {len(h5)} shard files: rebuild the index "
                       "with ucag_jax.data.store.rebuild_index(root)")
    warnings.warn(f"{root} holds no shards yet (no {INDEX_FILE}): an empty dataset", stacklevel=2)
  if only is not None and (isinstance(only, str) or not all(isinstance(n, str) for n in only)):
    raise TypeError(f"only must be a sequence of shard file names, got {only!r}")
  index, bad = _read_index(root)
  ds = Dataset(root, {}, StoreReport(root=str(root)))
  ds._add(index, bad, check, only, quiet=False)
  return ds


def rebuild_index(root: PathLike) -> StoreReport:
  """Rewrite ``index.json`` from the ``*.h5`` shards in ``root`` (corrupt ones are left out).

  Use when the index is lost or damaged, or to adopt orphan shards. Every
  episode is read and validated; a shard with any failure is skipped and
  named in the returned report and in a warning.
  """
  root = pathlib.Path(root)
  report = StoreReport(root=str(root))
  shards: dict[str, ShardInfo] = {}
  for path in sorted(root.glob("*.h5")):
    report.n_shards += 1
    try:
      with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT_NAME:
          raise StoreError(f"not a {FORMAT_NAME} shard")
        keys = sorted(f["episodes"].keys())
      entries = []
      for key in keys:
        stub = EpisodeEntry(id="", shard=path.name, key=key, embodiment="", domain="", task="",
                            instruction="", source="", length=0, fps=0.0, n_views=0, image_size=0,
                            has_rgb=False, has_depth=False, has_qpos=False, has_commands=False,
                            has_J=False, has_keypoints=False, success=False)
        entries.append(episode_entry(_read_episode(path, stub, None, True), path.name, key))
      if not entries:
        raise StoreError("no episodes")
      shards[path.name] = ShardInfo(file=path.name, size=path.stat().st_size, sha256=_sha256(path),
                                    n_episodes=len(entries), episodes=tuple(entries))
    except Exception as err:
      report.skipped.append((path.name, f"{type(err).__name__}: {err}"))
      warnings.warn(f"rebuild_index: leaving out {path}: {err}", stacklevel=2)
  with _index_lock(root):
    _write_index(root, shards)
  report.n_episodes = sum(s.n_episodes for s in shards.values())
  return report
