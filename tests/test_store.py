"""The HDF5 shard store: round trip, atomic writes, corrupt shards skipped, index checks, resume."""

import dataclasses
import json
import os
import warnings

import numpy as np
import pytest

from ucag_jax.data import schema
from ucag_jax.data import store

from _episodes import make_episode


def _assert_same(a: schema.Episode, b: schema.Episode):
  assert a.meta == b.meta
  for f in dataclasses.fields(schema.Episode):
    if f.name == "meta":
      continue
    x, y = getattr(a, f.name), getattr(b, f.name)
    assert (x is None) == (y is None), f.name
    if x is not None:
      assert np.asarray(x).dtype == np.asarray(y).dtype, f.name
      np.testing.assert_array_equal(x, y, err_msg=f.name)


def test_round_trip_every_field(tmp_path):
  eps = [make_episode(seed=0), make_episode(seed=1, T=7, task="stack")]
  info = store.write_shard(tmp_path, store.shard_name(0), eps)
  assert info.n_episodes == 2 and (tmp_path / "shard_00000.h5").is_file()
  ds = store.open_dataset(tmp_path)
  assert ds.report.n_skipped == 0 and len(ds) == 2
  for entry, ep in zip(ds.episodes, eps):
    assert entry.length == ep.length and entry.task == ep.meta.task
    assert entry.has_rgb and entry.has_depth and entry.has_qpos and entry.has_J and entry.has_keypoints
    _assert_same(ds.read(entry), ep)
  # The index is plain JSON with the documented fields.
  idx = json.loads((tmp_path / "index.json").read_text())
  assert idx["format"] == store.FORMAT_NAME and idx["version"] == store.FORMAT_VERSION
  sh = idx["shards"][0]
  assert sh["file"] == "shard_00000.h5" and sh["n_episodes"] == 2 and len(sh["sha256"]) == 64
  assert sh["size"] == (tmp_path / "shard_00000.h5").stat().st_size
  assert {"id", "embodiment", "domain", "task", "length", "has_rgb", "has_depth", "has_qpos",
          "success"} <= set(sh["episodes"][0])


def test_optional_fields_absent_and_frame_slice(tmp_path):
  ep = make_episode(T=10).replace(rgb=None, depth_m=None, qpos=None, mocap_pos=None, mocap_quat=None,
                                  keypoints_cam=None, keypoints_px=None)
  store.write_shard(tmp_path, "shard_00000.h5", [make_episode(T=10), ep])
  ds = store.open_dataset(tmp_path)
  back = ds.read(ds.episodes[1])
  _assert_same(back, ep)
  assert not ds.episodes[1].has_rgb
  full = make_episode(T=10)
  part = ds.read(ds.episodes[0].id, frames=slice(3, 8))
  assert part.length == 5
  np.testing.assert_array_equal(part.rgb, full.rgb[3:8])
  np.testing.assert_array_equal(part.proprio, full.proprio[3:8])
  np.testing.assert_array_equal(part.proprio_mask, full.proprio_mask)  # not time-indexed: whole
  assert ds.read(0, images=False).rgb is None
  for t in (0, 4, 9):  # one frame's images, from that frame's chunks alone
    np.testing.assert_array_equal(ds.read_frame(0, t), full.rgb[t])
    np.testing.assert_array_equal(ds.read_frame(0, t, "depth_m"), full.depth_m[t])
  with pytest.raises(store.StoreError, match="has no 'rgb'"):
    ds.read_frame(1, 0)
  with pytest.raises(ValueError, match="outside"):
    ds.read_frame(0, 10)
  with pytest.raises(ValueError, match="image field"):
    ds.read_frame(0, 0, "proprio")


def test_failed_write_leaves_nothing(tmp_path):
  good = make_episode(seed=0)
  bad = make_episode(seed=1).replace(gripper=np.zeros((3, 2), np.float32))  # wrong T
  store.write_shard(tmp_path, "shard_00000.h5", [good])
  before = sorted(os.listdir(tmp_path))
  index_before = (tmp_path / "index.json").read_text()
  with pytest.raises(schema.EpisodeError, match="shard_00001.h5 episode 1: gripper"):
    store.write_shard(tmp_path, "shard_00001.h5", [good, bad])  # fails after writing episode 0
  assert sorted(os.listdir(tmp_path)) == before  # no partial shard, no temp file
  assert (tmp_path / "index.json").read_text() == index_before
  assert not store.shard_complete(tmp_path, "shard_00001.h5")


def test_bad_names_and_empty_shards_rejected(tmp_path):
  with pytest.raises(ValueError, match="plain file name"):
    store.write_shard(tmp_path, "../x.h5", [make_episode()])
  with pytest.raises(ValueError, match="no episodes"):
    store.write_shard(tmp_path, "shard_00000.h5", [])
  assert not any(tmp_path.iterdir()) or sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("damage", ["truncate", "overwrite"])
def test_corrupt_shard_skipped_counted_named(tmp_path, damage):
  for i in range(3):
    store.write_shard(tmp_path, store.shard_name(i), [make_episode(seed=i)])
  path = tmp_path / "shard_00001.h5"
  data = bytearray(path.read_bytes())
  if damage == "truncate":
    path.write_bytes(bytes(data[: len(data) // 2]))
  else:
    mid = len(data) // 2
    data[mid:mid + 64] = os.urandom(64)
    path.write_bytes(bytes(data))
  with pytest.warns(UserWarning, match="shard_00001.h5"):
    ds = store.open_dataset(tmp_path)
  assert ds.report.n_skipped == 1 and ds.report.skipped_names == ["shard_00001.h5"]
  assert len(ds) == 2 and {e.shard for e in ds.episodes} == {"shard_00000.h5", "shard_00002.h5"}
  assert "shard_00001.h5" in ds.report.summary()
  for ep in ds:  # the rest still reads
    schema.validate_episode(ep)


def test_garbage_bytes_with_matching_size_caught_by_size_check_open(tmp_path):
  store.write_shard(tmp_path, "shard_00000.h5", [make_episode()])
  path = tmp_path / "shard_00000.h5"
  path.write_bytes(os.urandom(path.stat().st_size))  # same size, not HDF5
  with pytest.warns(UserWarning, match="shard_00000.h5"):
    ds = store.open_dataset(tmp_path, check="size")
  assert len(ds) == 0 and "unreadable" in ds.report.skipped[0][1]


def test_index_mismatch_detected(tmp_path):
  store.write_shard(tmp_path, "shard_00000.h5", [make_episode(seed=0), make_episode(seed=1)])
  store.write_shard(tmp_path, "shard_00001.h5", [make_episode(seed=2)])
  idx = json.loads((tmp_path / "index.json").read_text())
  idx["shards"][0]["episodes"][1]["length"] = 999  # the index lies about one episode
  idx["shards"][1]["n_episodes"] = 4
  (tmp_path / "index.json").write_text(json.dumps(idx))
  with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    ds = store.open_dataset(tmp_path, check="size")
  assert sorted(ds.report.skipped_names) == ["shard_00000.h5", "shard_00001.h5"]
  assert all("index mismatch" in r for _, r in ds.report.skipped)
  assert len(w) == 2 and len(ds) == 0


def test_orphans_reported_and_index_rebuilt(tmp_path):
  store.write_shard(tmp_path, "shard_00000.h5", [make_episode(seed=0)])
  store.write_shard(tmp_path, "shard_00001.h5", [make_episode(seed=1)])
  (tmp_path / "index.json").unlink()
  with pytest.raises(store.StoreError, match="rebuild_index"):
    store.open_dataset(tmp_path)
  (tmp_path / "index.json").write_text("{not json")
  with pytest.raises(store.StoreError, match="rebuild_index"):
    store.open_dataset(tmp_path)
  (tmp_path / "shard_00002.h5").write_bytes(b"garbage")
  with pytest.warns(UserWarning, match="shard_00002.h5"):
    rep = store.rebuild_index(tmp_path)
  assert rep.n_episodes == 2 and rep.skipped_names == ["shard_00002.h5"]
  with pytest.warns(UserWarning, match="not in the index"):
    ds = store.open_dataset(tmp_path)
  assert len(ds) == 2 and ds.report.orphans == ["shard_00002.h5"]


def test_resumable_generation(tmp_path):
  calls = []

  def generate(n_shards):
    for i in range(n_shards):
      name = store.shard_name(i)
      if store.shard_complete(tmp_path, name):
        continue
      calls.append(i)
      store.write_shard(tmp_path, name, [make_episode(seed=i, T=5)])

  generate(2)
  # A crash after the rename but before the index update leaves an orphan: not complete.
  (tmp_path / "shard_00002.h5").write_bytes((tmp_path / "shard_00000.h5").read_bytes())
  assert not store.shard_complete(tmp_path, "shard_00002.h5")
  generate(4)
  assert calls == [0, 1, 2, 3]
  assert store.shard_complete(tmp_path, "shard_00003.h5", verify_hash=True)
  with pytest.raises(FileExistsError, match="overwrite=True"):
    store.write_shard(tmp_path, "shard_00000.h5", [make_episode()])
  store.write_shard(tmp_path, "shard_00000.h5", [make_episode(seed=9, T=6)], overwrite=True)
  ds = store.open_dataset(tmp_path, check="full")
  assert len(ds) == 4 and ds.episodes[0].length == 6 and ds.report.n_skipped == 0
  assert ds.hours == pytest.approx((6 + 5 * 3) / 20.0 / 3600.0)


def test_empty_root_is_an_empty_dataset(tmp_path):
  with pytest.warns(UserWarning, match="no shards yet"):
    ds = store.open_dataset(tmp_path)
  assert len(ds) == 0 and ds.skipped == [] and ds.hours == 0.0
  with pytest.raises(store.StoreError, match="not a directory"):
    store.open_dataset(tmp_path / "missing")
