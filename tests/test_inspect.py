"""python -m ucag_jax.data.inspect: counts, labels, skipped shards, frames with anchors drawn."""

import json

import cv2
import numpy as np
import pytest

from ucag_jax.data import inspect as insp
from ucag_jax.data import store

from _episodes import make_episode


@pytest.fixture
def root(tmp_path):
  r = tmp_path / "store"
  store.write_shard(r, "shard_00000.h5", [make_episode(seed=0, S=32), make_episode(seed=1, S=32, task="stack")])
  store.write_shard(r, "shard_00001.h5", [
      make_episode(seed=2, S=32, embodiment="human_hand", domain="human", task="pour").replace(
          depth_m=None, qpos=None, mocap_pos=None, mocap_quat=None, J_valid=np.array(False),
          command_mask=np.zeros(80, bool))])
  store.write_shard(r, "shard_00002.h5", [make_episode(seed=3, S=32)])
  p = r / "shard_00002.h5"
  p.write_bytes(p.read_bytes()[:1000])  # corrupt
  return r


def test_store_summary_and_json(root, capsys):
  with pytest.warns(UserWarning, match="shard_00002.h5"):
    assert insp.main([str(root), "--json"]) == 0
  res = json.loads(capsys.readouterr().out)
  assert res["format"] == "store" and res["episodes"] == 3 and res["frames"] == 36
  assert res["hours"] == pytest.approx(36 / 20 / 3600)
  assert res["by_domain"] == {"single_arm": 2, "human": 1}
  assert res["by_embodiment"] == {"panda": 2, "human_hand": 1}
  assert res["by_task"] == {"pick_cube": 1, "stack": 1, "pour": 1}
  labels = res["labels"]
  assert labels["rgb"]["episodes"] == 3 and labels["depth"]["episodes"] == 2
  assert labels["commands"]["episodes"] == 2 and labels["J"]["proportion"] == pytest.approx(2 / 3)
  assert labels["keypoints"]["episodes"] == 3 and labels["qpos"]["episodes"] == 2
  assert [s[0] for s in res["skipped"]] == ["shard shard_00002.h5"]


def test_text_report_and_frames(root, tmp_path, capsys):
  out = tmp_path / "png"
  with pytest.warns(UserWarning):
    assert insp.main([str(root), "--frames", "3", "--out", str(out)]) == 0
  text = capsys.readouterr().out
  assert "episodes: 3" in text and "skipped: 1" in text and "shard_00002.h5" in text
  assert "per embodiment: panda 2 (67%), human_hand 1 (33%)" in text
  pngs = sorted(out.glob("*.png"))
  assert len(pngs) == 3
  img = cv2.imread(str(pngs[0]))
  assert img.shape == (256, 512, 3)  # two 32 px views upscaled x8
  # p1 is drawn in magenta where it projects.
  ep = make_episode(seed=0, S=32)
  t = int(pngs[0].stem.split("_t")[-1])
  uv, ok = insp.project_anchors_px(ep, t)
  assert ok[0, 1, 0]
  u, v = (uv[0, 1, 0] * 8).round().astype(int)
  ring = img[max(v - 12, 0):v + 12, max(u - 12, 0):u + 12].reshape(-1, 3)
  assert ((ring[:, 0] > 200) & (ring[:, 1] < 60) & (ring[:, 2] > 200)).any()


def test_frame_plan_spreads_over_episodes():
  assert insp.frame_plan([10, 20, 30], 3) == [(0, 5), (1, 10), (2, 15)]
  plan = insp.frame_plan([10], 4)
  assert [e for e, _ in plan] == [0] * 4 and len({t for _, t in plan}) == 4
  assert insp.frame_plan([], 3) == []


def test_adapter_path(tmp_path, capsys):
  from test_adapters import _egodex_file
  (tmp_path / "wipe").mkdir()
  _egodex_file(tmp_path / "wipe" / "0.hdf5")
  (tmp_path / "wipe" / "1.hdf5").write_bytes(b"garbage")
  out = tmp_path / "png"
  with pytest.warns(UserWarning, match="skipping"):
    res = insp.inspect_path(tmp_path, fmt="egodex", frames=2, out=str(out))
  assert res["episodes"] == 1 and res["by_domain"] == {"human": 1} and res["labels"]["keypoints"]["episodes"] == 1
  assert len(res["skipped"]) == 1 and "1.hdf5" in res["skipped"][0][0]
  assert len(res["pngs"]) == 2
  assert insp.detect_format(tmp_path) == "egodex"
