"""Episode store under hostile index entries and silent damage (issue 17)."""

import dataclasses
import hashlib
import json
import warnings

import h5py
import numpy as np
import pytest

from ucag_jax.data import loader, store

from _episodes import make_episode


def _index(root):
  return json.loads((root / store.INDEX_FILE).read_text())


def _write_index(root, idx):
  (root / store.INDEX_FILE).write_text(json.dumps(idx))


def _two_shards(root):
  store.write_shard(root, store.shard_name(0), [make_episode(T=10, seed=0)])
  store.write_shard(root, store.shard_name(1), [make_episode(T=10, seed=1)])


def _open(root, **kw):
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    return store.open_dataset(root, **kw)


def test_shard_outside_the_root_is_not_followed(tmp_path):
  root = tmp_path / "ds"
  store.write_shard(root, store.shard_name(0), [make_episode(T=10, seed=0)])
  outside = store.write_shard(tmp_path, "outside.h5", [make_episode(T=10, seed=5)])  # beside the root
  idx = _index(root)
  evil = outside.to_json()
  evil["file"] = "../outside.h5"
  for e in evil["episodes"]:
    e["shard"] = "../outside.h5"
  idx["shards"].append(evil)
  _write_index(root, idx)
  with pytest.warns(UserWarning, match="outside.h5"):
    ds = store.open_dataset(root)
  assert [e.shard for e in ds.episodes] == ["shard_00000.h5"]
  assert any(n == "../outside.h5" and "plain" in r for n, r in ds.report.skipped)
  assert "../outside.h5" in ds.report.summary()
  # An entry made up by the caller does not get there either.
  foreign = dataclasses.replace(ds.episodes[0], shard="../outside.h5")
  with pytest.raises(KeyError, match="not a usable episode"):
    ds.read(foreign)


def test_episode_listed_under_another_shard_is_refused(tmp_path):
  _two_shards(tmp_path)
  idx = _index(tmp_path)
  idx["shards"] = [s for s in idx["shards"] if s["file"] == "shard_00000.h5"]
  idx["shards"][0]["episodes"][0]["shard"] = "shard_00001.h5"  # reads would skip shard_00001's checks
  _write_index(tmp_path, idx)
  ds = _open(tmp_path)
  assert len(ds) == 0
  assert ds.report.skipped and "lists episode" in ds.report.skipped[0][1]


def test_episode_key_must_be_a_plain_group_name(tmp_path):
  _two_shards(tmp_path)
  idx = _index(tmp_path)
  idx["shards"][0]["episodes"][0]["key"] = "/episodes/../other"
  _write_index(tmp_path, idx)
  ds = _open(tmp_path)
  assert [e.shard for e in ds.episodes] == ["shard_00001.h5"]
  assert ds.report.skipped_names == ["shard_00000.h5"]


def test_entry_missing_sha256_is_skipped_named_and_counted(tmp_path):
  _two_shards(tmp_path)
  idx = _index(tmp_path)
  del idx["shards"][0]["sha256"]
  _write_index(tmp_path, idx)
  with pytest.warns(UserWarning, match="shard_00000.h5"):
    ds = store.open_dataset(tmp_path)
  assert len(ds) == 1 and ds.episodes[0].shard == "shard_00001.h5"
  assert ds.report.n_shards == 2 and ds.report.n_skipped == 1
  assert ds.report.skipped_names == ["shard_00000.h5"] and "sha256" in ds.report.skipped[0][1]
  assert ds.report.orphans == []  # listed (badly), not an orphan
  ds.read(ds.episodes[0])
  # The loader counts it too, and still trains on the rest.
  cfg = loader.LoaderConfig(batch_size=2, image_size=16)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    index = loader.index_store(str(tmp_path), cfg)
  assert len(index.entries) == 1
  assert sum(n for r, n in index.excluded.items() if r.startswith("unreadable")) == 1
  # Writing another shard keeps the entry this reader could not parse (nothing is lost from the index).
  store.write_shard(tmp_path, store.shard_name(2), [make_episode(T=10, seed=2)])
  files = [s.get("file") for s in _index(tmp_path)["shards"]]
  assert sorted(files) == ["shard_00000.h5", "shard_00001.h5", "shard_00002.h5"]


def _flip_low_bit(path, dataset):
  """Change one float's lowest mantissa bit on disk (finite, schema-valid: only a checksum can tell)."""
  with h5py.File(path, "r") as f:
    d = f[dataset]
    off = d.id.get_offset()
    if off is None:  # chunked
      off = d.id.get_chunk_info(0).byte_offset
  with open(path, "r+b") as fh:
    fh.seek(off)
    b = fh.read(1)
    fh.seek(off)
    fh.write(bytes([b[0] ^ 0x01]))


def test_rebuild_index_does_not_adopt_a_silently_damaged_shard(tmp_path):
  _two_shards(tmp_path)
  _flip_low_bit(tmp_path / "shard_00000.h5", "episodes/00000/gripper")
  (tmp_path / store.INDEX_FILE).unlink()  # no reference hash left
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    report = store.rebuild_index(tmp_path)
  assert report.skipped_names == ["shard_00000.h5"], report.summary()
  ds = _open(tmp_path)
  assert [e.shard for e in ds.episodes] == ["shard_00001.h5"]


def test_every_array_carries_a_checksum(tmp_path):
  store.write_shard(tmp_path, store.shard_name(0), [make_episode(T=10)])
  with h5py.File(tmp_path / "shard_00000.h5", "r") as f:
    g = f["episodes/00000"]
    for name in g:
      if g[name].shape:  # scalars cannot carry filters
        assert g[name].fletcher32, name
  h = hashlib.sha256((tmp_path / "shard_00000.h5").read_bytes()).hexdigest()
  assert _index(tmp_path)["shards"][0]["sha256"] == h
