"""Loader: an episode whose shard hashes right but whose content is invalid is excluded, never a crash."""

import hashlib
import json
import logging

import h5py
import numpy as np
import pytest

from ucag_jax.data import loader, store

from _episodes import make_episode

#: The loader without the augmentations that move labels or change which frames are drawn.
PLAIN = dict(view_aug_prob=0.0, shift_px=0, decision_prob=0.0, decision_weight=1.0)


def _damage_proprio(root, shard):
  """Plant NaN in proprio at a valid frame and re-record the shard's size and hash (as if written so)."""
  path = root / shard
  with h5py.File(path, "r+") as f:
    d = f["episodes/00000/proprio"]
    a = d[()]
    a[2, 0] = np.nan
    d[...] = a
  idx = json.loads((root / store.INDEX_FILE).read_text())
  for s in idx["shards"]:
    if s["file"] == shard:
      s["size"] = path.stat().st_size
      s["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
  (root / store.INDEX_FILE).write_text(json.dumps(idx))


def test_invalid_content_is_excluded_named_counted_and_logged(tmp_path, caplog):
  root = tmp_path / "ds"
  store.write_shard(root, store.shard_name(0), [make_episode(T=12, seed=0)])
  store.write_shard(root, store.shard_name(1), [make_episode(T=12, seed=1)])
  _damage_proprio(root, store.shard_name(1))
  cfg = loader.LoaderConfig(**PLAIN, batch_size=8, n_views=2, image_size=16, colour_jitter=0.0)
  ld = loader.Loader(str(root), cfg, seed=0)
  assert ld.n_episodes == 2  # the hash is right, so the shard passes the open-time checks
  with caplog.at_level(logging.WARNING, logger="ucag_jax.data.loader"):
    batches = [ld.batch(s) for s in range(4)]  # 32 draws: the damaged episode is drawn
  assert all(b.sample_valid.all() for b in batches)
  assert ld.index.excluded["invalid_content"] == 1
  bad = ld.index.excluded_names["invalid_content"][0]
  assert "shard_00001" in bad
  assert ld.stats["excluded"]["invalid_content"] == 1
  assert "excluded (invalid_content): 1" in ld.index.summary()
  assert any("excluding episode" in r.message and "shard_00001" in r.message for r in caplog.records)
  # Every sample now comes from the good episode (proprio is finite everywhere).
  assert all(np.isfinite(b.proprio).all() for b in batches)
  # Pure in (seed, step): a fresh loader that has not met the bad episode yet gives the same batches.
  fresh = loader.Loader(str(root), cfg, seed=0)
  for s in (3, 1):
    a, b = fresh.batch(s), batches[s]
    for k in ("proprio", "cmd", "g", "rgb"):
      np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_a_damaged_image_frame_excludes_its_episode(tmp_path, caplog):
  """Only the frames a sample needs are read, so a damaged image chunk surfaces when its frame is drawn:
  the episode is excluded, named and counted as any unreadable one, and the batches stay full."""
  root = tmp_path / "ds"
  store.write_shard(root, store.shard_name(0), [make_episode(T=12, seed=0)])
  store.write_shard(root, store.shard_name(1), [make_episode(T=12, seed=1)])
  path = root / store.shard_name(1)
  with h5py.File(path, "r") as f:  # where frame 0's compressed rgb chunk sits in the file
    info = f["episodes/00000/rgb"].id.get_chunk_info(0)
    off, size = info.byte_offset, info.size
  raw = bytearray(path.read_bytes())
  raw[off + size // 2] ^= 0xFF  # one flipped byte: the chunk's Fletcher-32 fails its read
  path.write_bytes(bytes(raw))
  idx = json.loads((root / store.INDEX_FILE).read_text())
  for s in idx["shards"]:
    if s["file"] == path.name:
      s["size"], s["sha256"] = path.stat().st_size, hashlib.sha256(raw).hexdigest()
  (root / store.INDEX_FILE).write_text(json.dumps(idx))
  ds = store.open_dataset(root)
  ep1 = [e for e in ds.episodes if e.shard == path.name][0]
  ds.read(ep1, images=False)  # the light arrays still read
  with pytest.raises(store.StoreError, match=r"rgb\[0\]"):
    ds.read_frame(ep1, 0)
  cfg = loader.LoaderConfig(**{**PLAIN, "decision_prob": 1.0, "decision_frames": 1}, batch_size=8, n_views=2,
                            image_size=16, colour_jitter=0.0)  # every draw is frame 0
  ld = loader.Loader(str(root), cfg, seed=0)
  with caplog.at_level(logging.WARNING, logger="ucag_jax.data.loader"):
    batches = [ld.batch(s) for s in range(4)]
  assert all(b.sample_valid.all() and b.view_mask.all() for b in batches)
  assert ld.index.excluded["invalid_content"] == 1
  assert "shard_00001" in ld.index.excluded_names["invalid_content"][0]
