"""The windowed loader: episodes of every source → fixed-shape, masked training batches.

The paper's four stages (§2.2), in order:

1. **Index** (:class:`EpisodeIndex`): every readable episode with its domain
   and length; unreadable, too-short, incomplete (no valid frame) and failed
   episodes are excluded and counted by reason, with their names; an episode
   whose content turns out invalid when it is first read during training is
   excluded then (``"invalid_content"``, logged), never crashing the run. Mixture
   weights are per domain (:attr:`LoaderConfig.domain_weights`); within a
   domain an episode is drawn with probability proportional to its length, so
   every frame of a domain is equally likely.
2. **Views**: the episode's views at frame t, resized (area filter) to the
   configured square size and packed into ``n_views`` slots with view masks
   (missing slots zero, masked); simulated episodes without stored images are
   re-rendered from their states (:mod:`ucag_jax.data.views`). Colour
   augmentation (brightness, contrast, saturation) and paraphrase sampling.
3. **Geometry**: ``g (H, 30)`` from the anchors in the camera frame of view 0
   at t (:func:`ucag_jax.anchors.motion_chunk`), commands ``(H, 80)``, state,
   ``T_base_cam``, ``J``, each with its mask. With probability
   ``view_aug_prob`` a simulated sample gets a re-sampled pose of view 0's
   camera: the view is re-rendered from the stored state and every
   camera-frame label (``g``, ``T_base_cam``, pixel anchors) is recomputed for
   that pose.
4. **Windows** of H = 30 steps from t: steps past the episode's end (or
   invalid frames) are masked.

Grounding targets: for an episode that names its object
(``EpisodeMeta.named_objects``) and keeps its states, the named object's
pixel and camera-frame position at t in every view (``Batch.target_*``), and
the same for its second named object, where the first goes (``Batch.goal_*``).

Decision frames: the first ``decision_frames`` frames of an episode are where
only vision and language can say where to go (later the arm's own motion
does); with probability ``decision_prob`` a sample's t is drawn among them,
and their loss weight is ``decision_weight``. Random shifts
(``shift_px``, DrQ-style: edge padding and a crop) move every view and its
pixel labels; the 3-D labels stay (a shift of a few pixels is a small change
of the principal point).

``Loader.batch(step)`` is a pure function of ``(seed, step)``: resuming
training at step i sees exactly the batches an uninterrupted run would.
``Loader.device_batch(step)`` puts it on the devices with the batch axis
sharded over all of them.

A growing store (``reindex_every`` > 0): shards that generators finish while
training runs join the mixture at the next re-index point (every
``reindex_every`` steps; :mod:`ucag_jax.data.growing` gives the rule). The
batch of a step is then a pure function of ``(seed, step)`` and the store
history up to that step, which ``Loader.stats["store"]`` records (saved with
each checkpoint) and ``Loader(..., history=)`` replays on resume.

Shapes: B batch, K view slots, S image side, H horizon, T episode frames.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import os
import sys
from typing import Callable, Iterable, Mapping, Optional, Sequence

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors as anchors_lib
from ucag_jax import geometry
from ucag_jax import layout
from ucag_jax.data import grounding as grounding_lib
from ucag_jax.data import growing as growing_lib
from ucag_jax.data import schema
from ucag_jax.data import views as views_lib
from ucag_jax.data.views import colour_jitter  # noqa: F401  (loader.colour_jitter, as before)

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class LoaderConfig:
  """What a batch looks like and how it is sampled.

  Attributes:
    batch_size: B.
    n_views: K view slots.
    image_size: S.
    horizon: H (the paper's 30).
    text_len: instruction bytes kept.
    min_length: episodes shorter than this many frames are excluded.
    domain_weights: ``((domain, weight), ...)``; domains absent from the data
      are ignored, the rest renormalised. Default: half the samples single-arm
      (the suites' first rung and most of the default mixture), the rest shared
      by the bimanual, humanoid and human domains; ``()``: equal per domain.
    colour_jitter: amplitude of brightness/contrast/saturation jitter (0 = off).
    paraphrase_prob: probability of replacing the instruction by a paraphrase.
    view_aug_prob: probability that a simulated sample's view 0 is re-rendered
      from a re-sampled camera pose (labels recomputed).
    view_aug_shift_m, view_aug_rot_rad: per-axis bounds of that re-sampling.
    background_aug_prob: probability that a simulated sample's views get new
      table and floor colours and a pattern (:func:`~ucag_jax.data.views.randomise_background`,
      the suite's background family in image space, severity ~ U[0, 1]); 0 = off,
      and then no random number is drawn for it (batches as before it existed).
    shift_px: random-shift bound in pixels (0 = off).
    decision_frames, decision_prob, decision_weight: see the module docstring.
    include_failed: keep episodes whose ``meta.success`` is False.
    cache_episodes: episodes kept in memory (least recently used evicted).
    cache_mb: and at most this many megabytes of them (decoded arrays; the
      episode read last always stays), per loader process: a :class:`~ucag_jax.data.prefetch.ParallelLoader` worker
      keeps its own cache, so ``workers * cache_mb`` bounds the total. A store
      episode is cached without its images (a sample reads its frame's): a 64 px
      two-view pick episode is about 0.6 MB so (6 MB with them).
    reindex_every: re-read the store every this many steps, so shards written
      while training runs join the mixture (:mod:`ucag_jax.data.growing`);
      0: never (the shards present when the loader starts are all it reads).
  """

  batch_size: int = 32
  n_views: int = 2
  image_size: int = 64
  horizon: int = layout.HORIZON
  text_len: int = schema.TEXT_BYTES
  min_length: int = 8
  domain_weights: tuple[tuple[str, float], ...] = (("single_arm", 0.5), ("bimanual", 0.15), ("humanoid", 0.15),
                                                   ("human", 0.2))
  colour_jitter: float = 0.1
  paraphrase_prob: float = 0.5
  view_aug_prob: float = 0.25
  view_aug_shift_m: float = 0.03
  view_aug_rot_rad: float = 0.05
  background_aug_prob: float = 0.0
  shift_px: int = 3
  decision_frames: int = 10
  decision_prob: float = 0.25
  decision_weight: float = 2.0
  include_failed: bool = False
  cache_episodes: int = 4096
  cache_mb: float = 4096.0
  reindex_every: int = 0

  def __post_init__(self):
    if self.batch_size < 1 or self.n_views < 1 or self.image_size < 8 or self.horizon < 1:
      raise ValueError(f"LoaderConfig: batch_size, n_views, horizon must be >= 1 and image_size >= 8; got {self}")
    if not self.cache_episodes >= 0 or not self.cache_mb >= 0:
      raise ValueError(f"LoaderConfig: cache_episodes and cache_mb must be >= 0, got {self.cache_episodes} and "
                       f"{self.cache_mb}")
    if not isinstance(self.reindex_every, int) or isinstance(self.reindex_every, bool) or self.reindex_every < 0:
      raise ValueError(f"LoaderConfig.reindex_every must be an int >= 0 steps (0: never re-index), got "
                       f"{self.reindex_every!r}")
    for d, w in self.domain_weights:
      schema.domain_index(d)
      if not w >= 0:
        raise ValueError(f"LoaderConfig.domain_weights: weight of {d!r} must be >= 0, got {w}")


def _nbytes(ep: schema.Episode) -> int:
  """Bytes of an episode's arrays (what the loader's cache holds)."""
  return sum(v.nbytes for v in vars(ep).values() if isinstance(v, np.ndarray))


# ---- stage 1: the index -----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IndexEntry:
  """One usable episode: where it comes from and what it is.

  ``root``, ``shard`` and ``sha256`` name the store shard it is read from
  (empty for in-memory episodes); ``seed`` is its ``EpisodeMeta.seed`` (-1:
  unknown). They go into :attr:`Loader.stats` (what a checkpoint has seen).

  ``read`` gives the whole episode. A store episode also has ``read_light``
  (the episode without ``rgb`` / ``depth_m``, ~10 % of its decoded bytes) and,
  when it has images, ``read_rgb(t)`` (frame ``t``'s ``(K, S, S, 3)`` views,
  that frame's chunks only): the loader caches light episodes and reads one
  frame a sample, so a store larger than the cache costs ~1 ms a sample, not a
  whole episode's decode (~35 ms).
  """

  name: str
  domain: str
  embodiment: str
  task: str
  length: int
  read: Callable[[], schema.Episode] = dataclasses.field(repr=False, compare=False)
  root: str = ""
  shard: str = ""
  sha256: str = ""
  seed: int = -1
  read_light: Optional[Callable[[], schema.Episode]] = dataclasses.field(default=None, repr=False, compare=False)
  read_rgb: Optional[Callable[[int], np.ndarray]] = dataclasses.field(default=None, repr=False, compare=False)


@dataclasses.dataclass
class EpisodeIndex:
  """Usable episodes plus what was excluded.

  Attributes:
    entries: the usable episodes.
    excluded: reason → count (``"unreadable"``, ``"too_short"``,
      ``"incomplete"``, ``"failed"``, plus the store's skipped shards, and
      ``"invalid_content"`` for episodes that failed to read during training).
    excluded_names: reason → up to 20 names, for the message.
  """

  entries: list[IndexEntry]
  excluded: collections.Counter
  excluded_names: dict[str, list[str]]

  def exclude(self, reason: str, name: str, n: int = 1) -> None:
    self.excluded[reason] += n
    names = self.excluded_names.setdefault(reason, [])
    if len(names) < 20:
      names.append(name)

  def summary(self) -> str:
    """One line per domain and per exclusion reason."""
    by_dom = collections.Counter(e.domain for e in self.entries)
    frames = collections.Counter()
    for e in self.entries:
      frames[e.domain] += e.length
    lines = [f"{len(self.entries)} episodes usable"]
    lines += [f"  {d}: {by_dom[d]} episodes, {frames[d]} frames" for d in schema.DOMAINS if by_dom[d]]
    for r, n in sorted(self.excluded.items()):
      lines.append(f"  excluded ({r}): {n}  e.g. {', '.join(self.excluded_names.get(r, [])[:5])}")
    return "\n".join(lines)


def _check_usable(ep: schema.Episode, cfg: LoaderConfig) -> str | None:
  if ep.length < cfg.min_length:
    return "too_short"
  if not np.asarray(ep.frame_valid).any():
    return "incomplete"
  if not (ep.meta.success or cfg.include_failed):
    return "failed"
  return None


def index_episodes(episodes: Iterable[schema.Episode], cfg: LoaderConfig, prefix: str = "mem") -> EpisodeIndex:
  """Index in-memory episodes (e.g. from an adapter); invalid ones are excluded and counted."""
  index = EpisodeIndex([], collections.Counter(), {})
  for i, ep in enumerate(episodes):
    name = f"{prefix}/{i}"
    try:
      schema.validate_episode(ep, name)
    except schema.EpisodeError as e:
      log.warning("excluding %s: %s", name, e)
      index.exclude("unreadable", name)
      continue
    reason = _check_usable(ep, cfg)
    if reason:
      index.exclude(reason, name)
      continue
    index.entries.append(IndexEntry(name, ep.meta.domain, ep.meta.embodiment, ep.meta.task, ep.length,
                                    read=functools.partial(lambda e: e, ep)))
  return index


def index_store(roots: str | Sequence[str], cfg: LoaderConfig) -> EpisodeIndex:
  """Index one or more episode stores (:mod:`ucag_jax.data.store`).

  Shards the store cannot read are counted under their reason; episodes are
  checked from the index's metadata (length, success), and read lazily.
  """
  from ucag_jax.data import store
  index = EpisodeIndex([], collections.Counter(), {})
  for root in _roots(roots):
    ds = store.open_dataset(root)
    _exclude_skipped(index, ds.skipped)
    for shard in sorted(ds.shards):
      _index_shard(index, ds, str(root), shard, cfg)
  return index


def _roots(roots) -> list[str]:
  if isinstance(roots, (str, os.PathLike)):
    return [os.fspath(roots)]
  out = [os.fspath(r) for r in roots]
  if not out:
    raise ValueError("no store roots given")
  return out


def _exclude_skipped(index: EpisodeIndex, skipped: Iterable[tuple[str, str]]) -> None:
  for name, reason in skipped:
    index.exclude(f"unreadable ({reason})" if reason else "unreadable", name)


def _index_shard(index: EpisodeIndex, ds, root: str, shard: str, cfg: LoaderConfig) -> None:
  """Append the usable episodes of ``ds``'s shard ``shard`` (in key order); count the rest."""
  info = ds.shards[shard]
  for entry in info.episodes:
    name = f"{root}:{entry.shard}/{entry.id}"
    if entry.length < cfg.min_length:
      index.exclude("too_short", name)
      continue
    if not (entry.success or cfg.include_failed):
      index.exclude("failed", name)
      continue
    index.entries.append(IndexEntry(name, entry.domain, entry.embodiment, entry.task, entry.length,
                                    read=functools.partial(ds.read, entry), root=root, shard=shard,
                                    sha256=info.sha256, seed=int(entry.seed),
                                    read_light=functools.partial(ds.read, entry, images=False),
                                    read_rgb=functools.partial(ds.read_frame, entry) if entry.has_rgb else None))


# ---- stages 2-4: one sample -------------------------------------------------------------------


def _resize(img: np.ndarray, S: int) -> np.ndarray:
  if img.shape[0] == S and img.shape[1] == S:
    return img
  interp = cv2.INTER_AREA if img.shape[0] > S else cv2.INTER_LINEAR
  return cv2.resize(img, (S, S), interpolation=interp)


@functools.lru_cache(maxsize=None)
def _hand_maps(embodiment: str) -> tuple[np.ndarray, np.ndarray]:
  """``(hand_open (80,), hand_closed (80,))`` float32 of a registered embodiment; zeros for a name the
  registry does not know (an adapter's human or foreign robot: no hand map, the prior holds its state)."""
  from ucag_jax import embodiments  # noqa: PLC0415
  if embodiment not in embodiments.names():
    z = np.zeros(layout.COMMAND_DIM, np.float32)
    return z, z
  _, h_open, h_closed = anchors_lib.hand_maps(embodiment)
  return h_open.astype(np.float32), h_closed.astype(np.float32)


def _project_px(T_world_cam: np.ndarray, K: np.ndarray, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """``uv (..., 2)`` pixels and ``in_front (...)`` of world points ``(..., 3)`` in one camera."""
  T_cam_world = np.linalg.inv(T_world_cam)
  p_cam = p_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
  z = p_cam[..., 2]
  zs = np.where(z > 1e-3, z, 1.0)  # behind the camera: masked, any finite value
  uv = np.stack([K[0, 0] * p_cam[..., 0] / zs + K[0, 2], K[1, 1] * p_cam[..., 1] / zs + K[1, 2]], -1)
  return uv, z > 1e-3


@functools.partial(jax.jit, static_argnames=("horizon",))
def _motion_windows(p0_BxWx2x3, p1_BxWx2x3, R_BxWx2x3x3, grip_BxWx2, T_BxWx4x4, step_valid_BxW, chan_BxWx2x3,
                    arm_valid_Bx2, camera_moves_B, horizon):
  """Batched :func:`motion_chunk` over windows of W = H + 1 frames starting at their frame 0."""

  def one(p0, p1, R, gr, T, sv, ch, av, cm):
    g, m = anchors_lib.motion_chunk(p0, p1, R, gr, T, 0, arm_valid=av, step_valid=sv, channel_valid=ch,
                                    camera_moves=True, horizon=horizon)
    cam = jnp.arange(layout.MOTION_DIM) >= 2 * layout.BLOCK
    m = m & ~(cam & ~cm)
    return jnp.where(m, g, 0.0), m

  return jax.vmap(one)(p0_BxWx2x3, p1_BxWx2x3, R_BxWx2x3x3, grip_BxWx2, T_BxWx4x4, step_valid_BxW, chan_BxWx2x3,
                       arm_valid_Bx2, camera_moves_B)


@dataclasses.dataclass(frozen=True)
class _Mixture:
  """How one prefix of the index is sampled: domains present, their weights, members and frame weights."""

  domains: list[str]
  domain_p: np.ndarray  # (D,) float64
  members: dict[str, np.ndarray]  # domain -> index entry positions
  member_p: dict[str, np.ndarray]  # domain -> (len(members),) float64, proportional to episode length


class Loader:
  """Fixed-shape batches from an :class:`EpisodeIndex`.

  Args:
    index: from :func:`index_store` / :func:`index_episodes`, or a store root
      (or list of roots) to index.
    cfg: :class:`LoaderConfig`.
    seed: the batch for ``step`` depends only on ``(seed, step)`` (and, with
      ``cfg.reindex_every``, the store history up to ``step``).
    history: with ``cfg.reindex_every`` > 0, a store history to replay
      (``stats["store"]`` of the checkpoint a run resumes from); None: the
      shards in the stores now join at step 0.
    live: with ``cfg.reindex_every`` > 0, read the stores at re-index points
      (False: shards join only through :meth:`sync`; for worker processes).
  """

  def __init__(self, index: EpisodeIndex | str | Sequence[str], cfg: LoaderConfig | None = None, seed: int = 0, *,
               history: Optional[Mapping] = None, live: bool = True):
    self.cfg = cfg or LoaderConfig()
    self.seed = int(seed)
    self.growing: Optional[growing_lib.GrowingStore] = None
    self._ends: list[int] = []  # entries in the mixture after each join of self.growing
    self._skipped_seen: list[int] = []  # skipped shards of each growing root already counted in the index
    if isinstance(index, EpisodeIndex):
      if self.cfg.reindex_every or history is not None:
        raise ValueError("re-indexing (LoaderConfig.reindex_every, history=) needs store roots, not an "
                         "EpisodeIndex of in-memory episodes; pass the roots, or reindex_every=0")
    elif self.cfg.reindex_every:
      self.growing = growing_lib.GrowingStore(_roots(index), self.cfg.reindex_every, history=history, live=live)
      index = EpisodeIndex([], collections.Counter(), {})
      self._skipped_seen = [0] * len(self.growing.datasets)
      self.index = index
      for join in self.growing.joins:
        self._take(join)
    else:
      if history is not None:
        raise ValueError("history= replays a growing store's joins; it needs LoaderConfig.reindex_every > 0")
      index = index_store(index, self.cfg)
    self.index = index
    if not index.entries or (self._ends and self._ends[0] == 0):
      raise ValueError("the loader has no usable episodes" + (" at step 0" if index.entries else "") + ":\n"
                       + index.summary() + "\nGenerate data first (`make data`) or point it at a store root.")
    self._mixtures: dict[int, _Mixture] = {}
    self._mixture(self._ends[0] if self._ends else len(index.entries))  # checks the weights
    self._cache: collections.OrderedDict[int, schema.Episode] = collections.OrderedDict()
    self._cache_bytes = 0
    self.read_failures = collections.Counter()  # exception type -> episodes excluded for it
    self.bad_episodes: set[int] = set()  # index entries that failed to read (see _readable)

  # ---- the mixture ------------------------------------------------------------------------------
  def _mixture(self, n: int) -> _Mixture:
    """The sampling of the first ``n`` index entries (cached: one per join)."""
    mix = self._mixtures.get(n)
    if mix is not None:
      return mix
    by_dom: dict[str, list[int]] = collections.defaultdict(list)
    for i, e in enumerate(self.index.entries[:n]):
      by_dom[e.domain].append(i)
    weights = dict(self.cfg.domain_weights) if self.cfg.domain_weights else {d: 1.0 for d in by_dom}
    domains = [d for d in schema.DOMAINS if d in by_dom and weights.get(d, 0.0) > 0]
    if not domains:
      raise ValueError(f"domain_weights {self.cfg.domain_weights} give zero weight to every domain present "
                       f"({sorted(by_dom)})")
    w = np.array([weights[d] for d in domains], np.float64)
    member_p = {}
    for d in domains:
      lengths = np.array([self.index.entries[i].length for i in by_dom[d]], np.float64)
      member_p[d] = lengths / lengths.sum()
    mix = _Mixture(domains, w / w.sum(), {d: np.array(by_dom[d]) for d in domains}, member_p)
    self._mixtures[n] = mix
    return mix

  def _mixture_at(self, step: int) -> _Mixture:
    """The mixture of ``step``; with a growing store, first decides the re-index points up to it."""
    if self.growing is None:
      return self._mixture(len(self.index.entries))
    join = self.growing.advance(step)
    if join is not None:
      self._take(join)
      self._say_join(join)
    self._count_skipped()  # shards a re-index point found but could not take
    return self._mixture(self._ends[self.growing.epoch(step)])

  def _take(self, join: growing_lib.Join) -> None:
    """Append the usable episodes of ``join``'s shards to the index (root by root, in name order)."""
    self._count_skipped()
    for i, names in enumerate(join.shards):
      ds, root = self.growing.datasets[i], self.growing.roots[i]
      for name in names:
        _index_shard(self.index, ds, root, name, self.cfg)
    self._ends.append(len(self.index.entries))

  def _count_skipped(self) -> None:
    """Count the growing stores' newly skipped shards in the index's exclusions."""
    for i, ds in enumerate(self.growing.datasets):
      _exclude_skipped(self.index, ds.skipped[self._skipped_seen[i]:])
      self._skipped_seen[i] = len(ds.skipped)

  def _say_join(self, join: growing_lib.Join) -> None:
    """The log line of a join: what joined at which step, and the mixture's size after it."""
    new = self.index.entries[self._ends[-2]:self._ends[-1]]
    by_dom = collections.Counter(e.domain for e in new)
    n_shards = sum(len(ds.shards) for ds in self.growing.datasets)
    msg = (f"[data] step {join.step}: {join.n_shards} new shard(s) joined the mixture, +{len(new)} episodes "
           f"(+{sum(e.length for e in new)} frames"
           + "".join(f"; {d} +{by_dom[d]}" for d in schema.DOMAINS if by_dom[d])
           + f"); now {n_shards} shards, {self._ends[-1]} episodes")
    log.info(msg)
    print(msg, file=sys.stderr, flush=True)

  def sync(self, history: Mapping) -> None:
    """Apply the joins of a later copy of this loader's store history (a worker following its parent)."""
    if self.growing is None:
      raise ValueError("sync() needs a growing store (LoaderConfig.reindex_every > 0)")
    for join in self.growing.sync(history):
      self._take(join)

  def advance(self, step: int) -> None:
    """Decide the re-index points up to ``step`` now (what :meth:`batch` does first; no batch is made)."""
    if self.growing is not None:
      self._mixture_at(step)

  # ---- info ------------------------------------------------------------------------------------
  @property
  def n_episodes(self) -> int:
    return len(self.index.entries)

  @property
  def domains(self) -> list[str]:
    """The domains the latest mixture samples."""
    return self._mixture(len(self.index.entries)).domains

  @property
  def domain_p(self) -> np.ndarray:
    """``(len(domains),)`` their probabilities."""
    return self._mixture(len(self.index.entries)).domain_p

  @property
  def history(self) -> Optional[dict]:
    """The store history (:attr:`ucag_jax.data.growing.GrowingStore.history`); None without re-indexing."""
    return None if self.growing is None else self.growing.history

  @property
  def stats(self) -> dict:
    """JSON-able data statistics (saved with checkpoints).

    ``shards``: ``[[root, file, sha256[:16], usable episodes], ...]`` of the
    store shards in the mixture; ``seeds``: ``{"embodiment:task": [[first,
    last], ...]}``, the seed range of each shard's episodes (seeds -1 left
    out); ``store``: the store history, with ``reindex_every`` > 0.
    """
    frames = collections.Counter()
    eps = collections.Counter()
    shards: dict[tuple[str, str], list] = {}
    seeds: dict[tuple[str, str, str], list[int]] = {}
    for e in self.index.entries:
      frames[e.domain] += e.length
      eps[e.domain] += 1
      if e.shard:
        rec = shards.setdefault((e.root, e.shard), [e.root, e.shard, e.sha256[:16], 0])
        rec[3] += 1
        if e.seed >= 0:
          lo_hi = seeds.setdefault((f"{e.embodiment}:{e.task}", e.root, e.shard), [e.seed, e.seed])
          lo_hi[0], lo_hi[1] = min(lo_hi[0], e.seed), max(lo_hi[1], e.seed)
    by_task: dict[str, list] = {}
    for (task, _, _), r in sorted(seeds.items()):
      by_task.setdefault(task, []).append(r)
    out = {"episodes": dict(eps), "frames": dict(frames), "excluded": dict(self.index.excluded),
           "domain_p": dict(zip(self.domains, map(float, self.domain_p))), "seed": self.seed,
           "config": dataclasses.asdict(self.cfg), "shards": list(shards.values()),
           "seeds": {k: sorted(v) for k, v in sorted(by_task.items())}}
    if self.growing is not None:
      out["store"] = self.growing.history
    return out

  def episode(self, i: int) -> schema.Episode:
    """Episode ``i`` of the index, as the cache holds it: a store episode without its images
    (:attr:`IndexEntry.read_light`; :meth:`frame_rgb` reads a frame's), an in-memory one whole."""
    if i in self._cache:
      self._cache.move_to_end(i)
      return self._cache[i]
    e = self.index.entries[i]
    ep = e.read_light() if e.read_light is not None else e.read()
    self._cache[i] = ep
    self._cache_bytes += _nbytes(ep)
    limit = self.cfg.cache_mb * 2**20
    while len(self._cache) > 1 and (len(self._cache) > self.cfg.cache_episodes or self._cache_bytes > limit):
      self._cache_bytes -= _nbytes(self._cache.popitem(last=False)[1])
    return ep

  def frame_rgb(self, i: int, ep: schema.Episode, t: int) -> Optional[np.ndarray]:
    """Frame ``t``'s stored views of episode ``i`` (``(K_ep, S_ep, S_ep, 3)`` uint8; ``ep`` is
    :meth:`episode`'s), or None when it has none (the loader renders them from the state)."""
    if ep.rgb is not None:
      return ep.rgb[t]
    e = self.index.entries[i]
    return None if e.read_rgb is None else e.read_rgb(t)

  # ---- sampling ---------------------------------------------------------------------------------
  def draw(self, rng: np.random.Generator, n: int) -> list[tuple[int, int]]:
    """``n`` (episode index, frame t) pairs drawn by the mixture (the latest one, for a growing store)."""
    return self._draw(self._mixture(len(self.index.entries)), rng, n)

  def _draw(self, mix: _Mixture, rng: np.random.Generator, n: int) -> list[tuple[int, int]]:
    out = []
    doms = rng.choice(len(mix.domains), size=n, p=mix.domain_p)
    for di in doms:
      d = mix.domains[di]
      i = int(rng.choice(mix.members[d], p=mix.member_p[d]))
      T = self.index.entries[i].length
      if self.cfg.decision_prob > 0 and rng.uniform() < self.cfg.decision_prob:
        t = int(rng.integers(0, max(1, min(T, self.cfg.decision_frames))))
      else:
        t = int(rng.integers(0, T))
      out.append((i, t))
    return out

  def batch(self, step: int) -> schema.Batch:
    """The batch for training step ``step`` (numpy, deterministic by ``(seed, step)``; with a growing
    store also by the store history up to ``step``)."""
    step = int(step)
    mix = self._mixture_at(step)
    rng = np.random.default_rng([self.seed, step])
    picks = self._draw(mix, rng, self.cfg.batch_size)
    return self._make_batch([self._readable(mix, i, t, step, b) for b, (i, t) in enumerate(picks)], rng)

  def _readable(self, mix: _Mixture, i: int, t: int, step: int, b: int
                ) -> tuple[schema.Episode, int, Optional[np.ndarray]]:
    """Episode ``i`` at ``t`` with frame ``t``'s views; if it cannot be read, it is excluded and
    sample ``b`` is redrawn.

    The redraws come from their own generator of ``(seed, step, b, attempt)``
    and skip excluded episodes without reading them, so the batch stays a pure
    function of ``(seed, step)`` whatever was excluded before (or in another
    worker process).
    """
    from ucag_jax.data import store  # noqa: PLC0415
    for attempt in range(1000):
      if attempt:
        (i, t), = self._draw(mix, np.random.default_rng([self.seed, int(step), b, attempt]), 1)
      if i in self.bad_episodes:
        continue
      try:
        ep = self.episode(i)
        t = int(np.clip(t, 0, ep.length - 1))
        return ep, t, self.frame_rgb(i, ep, t)
      except (store.StoreError, schema.EpisodeError, OSError) as err:
        self._exclude(i, err, mix)
    raise RuntimeError(f"no readable episode in 1000 draws for sample {b} of step {step}:\n"
                       + self.index.summary())

  def _exclude(self, i: int, err: Exception, mix: _Mixture) -> None:
    """Leave episode ``i`` out of training from now on: counted, named and logged."""
    name = self.index.entries[i].name
    self.bad_episodes.add(i)
    self.index.exclude("invalid_content", name)
    self.read_failures[type(err).__name__] += 1
    log.warning("excluding episode %s from training (%d excluded so far): %s", name, len(self.bad_episodes), err)
    if all(j in self.bad_episodes for d in mix.domains for j in mix.members[d]):
      raise ValueError("every episode the loader samples failed to read:\n" + self.index.summary())

  def device_batch(self, step: int, sharding: jax.sharding.Sharding | None = None) -> schema.Batch:
    """:meth:`batch` on the devices, batch axis sharded over all of them (or ``sharding``)."""
    b = self.batch(step)
    if sharding is None:
      n = jax.device_count()
      if self.cfg.batch_size % n:
        raise ValueError(f"batch_size {self.cfg.batch_size} is not divisible by the {n} devices; "
                         "choose a multiple")
      mesh = jax.sharding.Mesh(np.array(jax.devices()), ("data",))
      sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
    return jax.device_put(b, sharding)

  def make_batch(self, samples: Sequence[tuple[schema.Episode, int]], rng: np.random.Generator) -> schema.Batch:
    """Stages 2-4 for ``[(episode, t), ...]`` (whole episodes); the batch is padded to ``batch_size``
    with masked samples."""
    clipped = [(ep, int(np.clip(t, 0, ep.length - 1))) for ep, t in samples]
    return self._make_batch([(ep, t, None if ep.rgb is None else ep.rgb[t]) for ep, t in clipped], rng)

  def _make_batch(self, samples: Sequence[tuple[schema.Episode, int, Optional[np.ndarray]]],
                  rng: np.random.Generator) -> schema.Batch:
    """:meth:`make_batch` for ``[(episode, t, frame t's views or None), ...]``."""
    cfg = self.cfg
    B, K, S, H = cfg.batch_size, cfg.n_views, cfg.image_size, cfg.horizon
    if len(samples) > B:
      raise ValueError(f"{len(samples)} samples for a batch of {B}")
    out = {k: np.zeros(s, d) for k, (s, d) in schema.batch_shapes(B, K, S, H, cfg.text_len).items()}
    W = H + 1
    win = dict(p0=np.zeros((B, W, 2, 3), np.float32), p1=np.zeros((B, W, 2, 3), np.float32),
               R=np.tile(np.eye(3, dtype=np.float32), (B, W, 2, 1, 1)), grip=np.zeros((B, W, 2), np.float32),
               T=np.tile(np.eye(4, dtype=np.float32), (B, W, 1, 1)), sv=np.zeros((B, W), bool),
               ch=np.zeros((B, W, 2, 3), bool), av=np.zeros((B, 2), bool), cm=np.zeros(B, bool))
    for b, (ep, t, rgb_t) in enumerate(samples):
      self._sample(ep, t, rgb_t, rng, b, out, win)
    g, gm = _motion_windows(win["p0"], win["p1"], win["R"], win["grip"], win["T"], win["sv"], win["ch"],
                            win["av"], win["cm"], horizon=H)
    out["g"], out["g_mask"] = np.asarray(g, np.float32), np.asarray(gm, bool)
    return schema.Batch(**out)

  def _randomise_background(self, ep: schema.Episode, t: int, T_wc: np.ndarray, Ks: np.ndarray,
                            rng: np.random.Generator, b: int, out: dict) -> None:
    """Sample ``b``'s valid views with new table and floor colours and a pattern (one severity and one
    set of colours for all its views: one scene), from geom ids rendered at frame ``t``'s state."""
    S, meta = self.cfg.image_size, ep.meta
    rnd = views_lib.scene_renderer(meta.embodiment, S)
    severity = float(rng.uniform(0.0, 1.0))
    seed = int(rng.integers(0, 2**63 - 1))  # one generator state per view: the same colours and pattern in each
    mp = None if ep.mocap_pos is None else ep.mocap_pos[t:t + 1]
    mq = None if ep.mocap_quat is None else ep.mocap_quat[t:t + 1]
    for k in np.flatnonzero(out["view_mask"][b]):
      K_S = Ks[k] * (S / meta.image_size)
      K_S[2, 2] = 1.0
      ids = rnd.geom_ids(ep.qpos[t:t + 1], T_wc[0:1, k], K_S[None], mp, mq)[0]
      out["rgb"][b, k] = views_lib.randomise_background(np.random.default_rng(seed), out["rgb"][b, k], ids,
                                                        rnd.geom_rgb, rnd.background_geom_ids, severity)

  def _sample(self, ep: schema.Episode, t: int, rgb_t: Optional[np.ndarray], rng: np.random.Generator, b: int,
              out: dict, win: dict) -> None:
    cfg = self.cfg
    K, S, H, T = cfg.n_views, cfg.image_size, cfg.horizon, ep.length
    meta = ep.meta
    t = int(np.clip(t, 0, T - 1))
    idx = np.arange(t, t + H + 1)
    in_range = idx < T
    idc = np.minimum(idx, T - 1)
    T_wc = ep.T_world_cam[idc].astype(np.float64)  # (W, Kep, 4, 4)
    T_bc = ep.T_base_cam[t].astype(np.float64)  # (Kep, 4, 4)
    Ks = ep.K[t].astype(np.float64)  # (Kep, 3, 3)
    n_v = min(K, ep.n_views)

    # View augmentation: a re-sampled pose of view 0's camera (simulated episodes with states).
    aug = ep.qpos is not None and cfg.view_aug_prob > 0 and rng.uniform() < cfg.view_aug_prob
    if aug:
      delta = views_lib.perturb_T_world_cam(rng, T_wc[0, 0], cfg.view_aug_shift_m, cfg.view_aug_rot_rad)
      T_base_world = T_bc[0] @ np.linalg.inv(T_wc[0, 0])
      T_wc = T_wc.copy()
      T_wc[:, 0] = T_wc[:, 0] @ delta
      T_bc = T_bc.copy()
      T_bc[0] = T_base_world @ T_wc[0, 0]

    # Stage 2: views.
    vv = np.asarray(ep.view_valid[t], bool)
    for k in range(n_v):
      if not vv[k]:
        continue
      if (k == 0 and aug) or rgb_t is None:
        if ep.qpos is None:
          continue  # no image and no state to render it from: the slot stays masked
        rnd = views_lib.scene_renderer(meta.embodiment, S)
        K_S = Ks[k] * (S / meta.image_size)
        K_S[2, 2] = 1.0
        mp = None if ep.mocap_pos is None else ep.mocap_pos[t:t + 1]
        mq = None if ep.mocap_quat is None else ep.mocap_quat[t:t + 1]
        rgb, _ = rnd.render(ep.qpos[t:t + 1], T_wc[0:1, k], K_S[None], mp, mq)
        out["rgb"][b, k] = rgb[0]
      else:
        out["rgb"][b, k] = _resize(np.asarray(rgb_t[k]), S)
      out["view_mask"][b, k] = True
    if cfg.background_aug_prob > 0 and ep.qpos is not None and rng.uniform() < cfg.background_aug_prob:
      self._randomise_background(ep, t, T_wc, Ks, rng, b, out)
    out["rgb"][b] = colour_jitter(rng, out["rgb"][b], cfg.colour_jitter)

    # Language.
    text = meta.instruction
    if meta.paraphrases and rng.uniform() < cfg.paraphrase_prob:
      text = meta.paraphrases[int(rng.integers(len(meta.paraphrases)))]
    out["text"][b], out["text_mask"][b] = schema.text_bytes(text, cfg.text_len)

    # Stage 3: geometry at t.
    fv = np.asarray(ep.frame_valid, bool)
    out["proprio"][b] = ep.proprio[t]
    out["proprio_mask"][b] = np.asarray(ep.proprio_mask, bool) & fv[t]
    out["state"][b] = ep.proprio[t]
    out["T_base_cam"][b] = T_bc[0]
    out["J"][b] = ep.J[t]
    out["geo_valid"][b] = bool(ep.base_valid) and bool(ep.J_valid) and fv[t]
    out["slot_mask"][b] = ep.command_mask
    out["hand_open"][b], out["hand_closed"][b] = _hand_maps(meta.embodiment)
    out["domain"][b] = schema.domain_index(meta.domain)
    out["sample_valid"][b] = True
    out["weight"][b] = cfg.decision_weight if t < cfg.decision_frames else 1.0

    # Commands: row h holds the target sent at t + h (it produces frame t + h + 1).
    cidx = np.arange(t, t + H)
    cok = (cidx < T) & fv[np.minimum(cidx, T - 1)] & fv[t]
    out["cmd"][b] = np.where(cok[:, None], ep.command[np.minimum(cidx, T - 1)], 0.0)
    out["cmd_mask"][b] = cok[:, None] & np.asarray(ep.command_mask, bool)[None]

    # Pixel anchors of frame t in every view slot (normalised by the image side).
    arm_valid = np.asarray(ep.arm_valid, bool)
    xyz_ok = np.asarray(ep.channel_valid[t, :, 0], bool) & arm_valid & fv[t]
    pts = np.stack([ep.p0_world[t], ep.p1_world[t]], axis=1).astype(np.float64)  # (2 arms, 2 anchors, 3)
    for k in range(n_v):
      if not out["view_mask"][b, k]:
        continue
      uv, front = _project_px(T_wc[0, k], Ks[k], pts)
      uvn = uv / meta.image_size
      inside = ((uvn >= 0) & (uvn <= 1)).all(-1)
      out["anchor_px"][b, k] = np.where(inside[..., None], uvn, 0.0).astype(np.float32)
      out["anchor_px_mask"][b, k] = front & inside & xyz_ok[:, None]
    if ep.keypoints_px is not None and not xyz_ok[0] and out["view_mask"][b, 0] and not aug:
      # No depth: the tracker's pixels still locate the hand in view 0.
      kp = np.asarray(ep.keypoints_px[t], np.float64)
      uv = np.stack([kp[0], 0.5 * (kp[4] + kp[8])])
      out["anchor_px"][b, 0, 0] = (uv / meta.image_size).astype(np.float32)
      out["anchor_px_mask"][b, 0, 0] = np.isfinite(uv).all(-1) & arm_valid[0] & fv[t]

    # Grounding targets: the named objects' centres at t (need the state and the scene): the
    # first one (target_*) and the second, where the first goes (goal_*).
    named = tuple(getattr(meta, "named_objects", ()) or ())
    if named and ep.qpos is not None:
      scene = views_lib.scene_renderer(meta.embodiment, S).scene
      for name, prefix in zip(named[:2], ("target", "goal")):
        if name not in scene.objects:
          continue
        a = scene.static.object_qpos_adr[scene.objects.index(name)]
        p_w = np.asarray(ep.qpos[t, a:a + 3], np.float64)
        p_cam, uvn, vis = grounding_lib.project(T_wc[0, :n_v], Ks[:n_v], p_w[None], meta.image_size)
        ok = vis[:, 0] & out["view_mask"][b, :n_v] & bool(fv[t])
        out[f"{prefix}_px"][b, :n_v] = np.where(ok[:, None], uvn[:, 0], 0.0)
        out[f"{prefix}_cam"][b, :n_v] = np.where(out["view_mask"][b, :n_v, None], p_cam[:, 0], 0.0)
        out[f"{prefix}_mask"][b, :n_v] = ok

    # Random shift of every view; the pixel labels move with it.
    if cfg.shift_px > 0:
      m = cfg.shift_px
      dx, dy = rng.integers(-m, m + 1, 2)
      pad = np.pad(out["rgb"][b], ((0, 0), (m, m), (m, m), (0, 0)), mode="edge")
      out["rgb"][b] = pad[:, m - dy:m - dy + S, m - dx:m - dx + S]
      d_uv = np.array([dx, dy], np.float32) / S
      for key, mkey in (("anchor_px", "anchor_px_mask"), ("target_px", "target_mask"), ("goal_px", "goal_mask")):
        uv = out[key][b] + d_uv
        inside = ((uv >= 0) & (uv <= 1)).all(-1)
        out[mkey][b] &= inside
        out[key][b] = np.where(out[mkey][b][..., None], uv, 0.0)

    # Stage 4: the motion window (computed batched in make_batch).
    win["p0"][b], win["p1"][b] = ep.p0_world[idc], ep.p1_world[idc]
    win["R"][b], win["grip"][b] = ep.R_world[idc], ep.gripper[idc]
    win["T"][b] = T_wc[:, 0]
    win["sv"][b] = in_range & fv[idc]
    win["ch"][b] = ep.channel_valid[idc]
    win["av"][b] = arm_valid
    win["cm"][b] = bool(meta.camera_moves)
