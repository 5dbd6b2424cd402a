"""Loader: an episode whose shard hashes right but whose content is invalid is excluded, never a crash."""

import hashlib
import json
import logging

import h5py
import numpy as np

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
