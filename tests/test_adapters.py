"""Adapters on small files written here in each format's real layout (incl. corrupt ones)."""

import json
import shutil

import cv2
import h5py
import numpy as np
import pytest

from ucag_jax import anchors, geometry, layout, translation
from ucag_jax.data import schema
from ucag_jax.data.adapters import Calibration, CameraCalibration
from ucag_jax.data.adapters import _common as C
from ucag_jax.data.adapters import egodex, lerobot, robomimic

S = 16


def _look_at_np(eye, target):
  return np.asarray(geometry.look_at(np.asarray(eye, np.float32), np.asarray(target, np.float32)), np.float64)


def _write_mp4(path, frames_bgr, fps=10.0):
  h, w = frames_bgr.shape[1:3]
  wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
  assert wr.isOpened()
  for f in frames_bgr:
    wr.write(np.ascontiguousarray(f))
  wr.release()


def _write_av1(path, frames_bgr, fps=10.0):
  """AV1 (libsvtav1, LeRobot's default codec) in mp4, written with PyAV."""
  import av
  h, w = frames_bgr.shape[1:3]
  with av.open(str(path), "w") as c:
    s = c.add_stream("libsvtav1", rate=int(fps))
    s.width, s.height, s.pix_fmt = w, h, "yuv420p"
    s.options = {"preset": "12"}
    for f in frames_bgr:
      for pkt in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f[:, :, ::-1]), format="rgb24")):
        c.mux(pkt)
    for pkt in s.encode():
      c.mux(pkt)


def _garbage(path):
  path.write_bytes(b"\x89HDF-not-really" + np.random.default_rng(0).bytes(4000))


def _truncated_copy(src, dst):
  data = src.read_bytes()
  dst.write_bytes(data[: len(data) // 3])


# ---- robomimic / LIBERO ----------------------------------------------------------------------------
def _quat_xyzw(R):
  q = np.asarray(geometry.matrix_to_quat(np.asarray(R, np.float32)), np.float64)  # wxyz
  return q[[1, 2, 3, 0]]


def _robomimic_file(path, controller="OSC_POSE", T=6, drop_wrist_in=(1,), bad_demo=2):
  rng = np.random.default_rng(1)
  with h5py.File(path, "w") as f:
    data = f.create_group("data")
    env_args = {"env_name": "Lift", "type": 1,
                "env_kwargs": {"robots": ["Panda"], "control_freq": 20,
                               "controller_configs": {"type": controller, "input_max": 1, "input_min": -1,
                                                      "output_max": 0.05, "output_min": -0.05}}}
    data.attrs["env_args"] = json.dumps(env_args)
    demos = {}
    for d in range(3):
      g = data.create_group(f"demo_{d}")
      g.attrs["num_samples"] = T
      obs = g.create_group("obs")
      q = rng.normal(size=(T, 7))
      eef = np.array([0.5, 0.0, 0.3]) + 0.01 * rng.normal(size=(T, 3))
      Rs = np.stack([np.asarray(geometry.so3_exp(np.asarray(rng.normal(size=3) * 0.3, np.float32)))
                     for _ in range(T)])
      grip = np.stack([rng.uniform(0, 0.04, T), -rng.uniform(0, 0.04, T)], -1)
      img = np.zeros((T, 32, 48, 3), np.uint8)
      img[:, :, :8] = (255, 0, 0)
      img[:, :, 8:40] = (0, 200, 0)  # the centred 32x32 square is green
      img[:, :, 40:] = (0, 0, 255)
      obs["agentview_image"] = img
      if d not in drop_wrist_in:
        obs["robot0_eye_in_hand_image"] = np.full((T, 32, 32, 3), 77, np.uint8)
      obs["robot0_joint_pos"] = q
      obs["robot0_eef_pos"] = eef
      obs["robot0_eef_quat"] = np.stack([_quat_xyzw(R) for R in Rs])
      obs["robot0_gripper_qpos"] = grip
      g["actions"] = rng.uniform(-1, 1, (T if d != bad_demo else T + 3, 8 if controller == "JOINT_POSITION" else 7))
      demos[f"demo_{d}"] = dict(q=q, eef=eef, R=Rs, grip=grip, actions=g["actions"][()])
  return demos


def _robomimic_calib():
  K = np.array([[40.0, 0, 24.0], [0, 40.0, 16.0], [0, 0, 1]])
  T_eef_cam = np.eye(4)
  T_eef_cam[:3, 3] = [0.0, 0.0, 0.05]
  return Calibration(
      cameras={"agentview": CameraCalibration(K=K, width=48, height=32,
                                              T_world_cam=_look_at_np([1.2, 0, 0.8], [0.5, 0, 0.3])),
               "robot0_eye_in_hand": CameraCalibration(K=np.array([[30.0, 0, 16], [0, 30, 16], [0, 0, 1]]),
                                                       width=32, height=32, T_eef_cam=T_eef_cam)},
      T_world_base=np.array([[1, 0, 0, -0.56], [0, 1, 0, 0], [0, 0, 1, 0.912], [0, 0, 0, 1.0]]))


def test_robomimic_round_trip_and_skips(tmp_path):
  demos = _robomimic_file(tmp_path / "lift.hdf5")
  _garbage(tmp_path / "garbage.hdf5")
  _truncated_copy(tmp_path / "lift.hdf5", tmp_path / "truncated.hdf5")
  calib = _robomimic_calib()
  with pytest.warns(UserWarning, match="skipping"):
    stream = robomimic.iter_episodes(tmp_path, calib, image_size=S)
    eps = list(stream)
  rep = stream.skipped
  assert len(eps) == 2 and rep.n_episodes == 2 and rep.n_files == 3
  assert rep.count("file") == 2 and sorted(n.split("/")[-1] for k, n, _ in rep.skipped if k == "file") == [
      "garbage.hdf5", "truncated.hdf5"]
  assert rep.count("demo") == 1 and "lift.hdf5:demo_2" in rep.skipped_names
  assert any("not joint-space" in n for n in rep.notes)
  for ep, name in zip(eps, ["demo_0", "demo_1"]):
    d = demos[name]
    schema.validate_episode(ep)
    assert ep.meta.source == "robomimic" and ep.meta.embodiment == "panda" and ep.meta.fps == 20
    assert ep.meta.domain == "single_arm" and ep.meta.task == "Lift"
    np.testing.assert_allclose(ep.proprio[:, :7], d["q"], rtol=1e-6)  # joints -> slots 0..6
    np.testing.assert_allclose(ep.proprio[:, 20], d["grip"][:, 0], rtol=1e-6)  # finger -> slot 20
    assert (ep.proprio_mask == layout.command_mask("panda")).all()
    assert (ep.proprio_mask & ~layout.family_command_mask("single_arm")).sum() == 0
    assert not ep.command_mask.any() and not ep.command.any()  # OSC actions: no commands
    assert not ep.J_valid and ep.base_valid
    np.testing.assert_allclose(ep.p1_world[:, 0], d["eef"], rtol=1e-6)
    np.testing.assert_allclose(ep.R_world[:, 0], d["R"], atol=1e-5)
    np.testing.assert_allclose(ep.p0_world[:, 0], d["eef"] - 0.1034 * d["R"][:, :, 2], atol=1e-6)
    np.testing.assert_allclose(ep.gripper[:, 0], np.clip((d["grip"][:, 0] - d["grip"][:, 1]) / 0.08, 0, 1),
                               rtol=1e-5)
    assert ep.arm_valid.tolist() == [True, False] and ep.channel_valid[:, 0].all()
    # Views: centre crop of the 48x32 agentview is the green square.
    assert ep.rgb.shape == (6, 2, S, S, 3)
    assert (ep.rgb[:, 0] == np.array([0, 200, 0], np.uint8)).all()
    # K follows the crop: a world point lands where it did in the source image, shifted and scaled.
    p = np.array([[0.5, 0.05, 0.3]])
    uv_src, _ = C.project_px(calib.cameras["agentview"].K, calib.cameras["agentview"].T_world_cam, p)
    uv, _ = C.project_px(ep.K[0, 0], ep.T_world_cam[0, 0], p)
    np.testing.assert_allclose(uv[0], (uv_src[0] - [8, 0]) * S / 32, atol=1e-4)
    # Base frame, and the wrist camera riding on the end effector.
    np.testing.assert_allclose(ep.T_base_cam[0, 0], C.se3_inverse(calib.T_world_base) @ ep.T_world_cam[0, 0],
                               atol=1e-5)
    T_we = C.poses(d["R"], d["eef"])
    np.testing.assert_allclose(ep.T_world_cam[:, 1], T_we @ calib.cameras["robot0_eye_in_hand"].T_eef_cam,
                               atol=1e-5)
    assert ep.meta.camera_moves
  # demo_1 lacks the wrist camera: that view is invalid with zero images, and reported.
  assert eps[0].view_valid.all()
  assert eps[1].view_valid[:, 0].all() and not eps[1].view_valid[:, 1].any()
  assert not eps[1].rgb[:, 1].any() and (eps[0].rgb[:, 1] == 77).all()
  assert [(e, c) for e, c, _ in rep.masked] == [("lift.hdf5:demo_1", "robot0_eye_in_hand")]


def test_raw_robosuite_demo_says_to_run_dataset_states_to_obs(tmp_path):
  path = tmp_path / "demo.hdf5"
  with h5py.File(path, "w") as f:  # what robosuite's collect_human_demonstrations writes
    data = f.create_group("data")
    data.attrs["env"] = "Lift"
    data.attrs["env_info"] = json.dumps({"robots": ["Panda"]})
    for d in range(2):
      g = data.create_group(f"demo_{d + 1}")
      g["states"] = np.zeros((6, 32))
      g["actions"] = np.zeros((6, 7))
  with pytest.warns(UserWarning, match="dataset_states_to_obs"):
    stream = robomimic.iter_episodes(path, calibration=_robomimic_calib(), image_size=S)
    assert list(stream) == []
  assert stream.skipped.count("file") == 1
  assert "dataset_states_to_obs" in stream.skipped.skipped[0][2] and "obs/" in stream.skipped.skipped[0][2]


def test_rotation_helpers_are_scipys():
  from scipy.spatial.transform import Rotation
  rng = np.random.default_rng(0)
  q = rng.normal(size=(4, 5, 4))
  q[0, 0] = 0.0
  q[1, 1, 2] = np.nan
  R = C.quat_wxyz_to_matrix(q)
  assert R.shape == (4, 5, 3, 3)
  np.testing.assert_allclose(R[2], Rotation.from_quat(q[2][:, [1, 2, 3, 0]]).as_matrix(), atol=1e-12)
  np.testing.assert_array_equal(R[0, 0], np.eye(3))  # zero quaternion: identity
  assert np.isnan(R[1, 1]).all() and np.isfinite(np.delete(R.reshape(20, 9), 6, 0)).all()
  T = np.zeros((3, 4, 4))
  T[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(3, 3))).as_matrix()
  T[:, :3, 3] = rng.normal(size=(3, 3))
  T[:, 3, 3] = 1.0
  T[1] = 0.0  # an untracked frame (zeros)
  T[2, :3, 0] *= -1  # a left-handed camera frame (scipy's RigidTransform refuses these; se3_inverse does not)
  inv = C.se3_inverse(T)
  for i in (0, 2):
    np.testing.assert_allclose(inv[i] @ T[i], np.eye(4), atol=1e-12)
  np.testing.assert_array_equal(inv[1][:3], 0.0)
  # The quaternion formula is gone: a thin wrapper of scipy.spatial.transform.Rotation.
  import inspect
  assert "Rotation" in inspect.getsource(C.quat_wxyz_to_matrix)


def test_robomimic_joint_space_commands_and_jacobian(tmp_path):
  demos = _robomimic_file(tmp_path / "joint.hdf5", controller="JOINT_POSITION", drop_wrist_in=(), bad_demo=-1)
  stream = robomimic.iter_episodes(tmp_path / "joint.hdf5", _robomimic_calib(), image_size=S,
                                   cameras=["agentview"], kinematics="panda", max_demos=1)
  (ep,) = list(stream)
  d = demos["demo_0"]
  a = np.clip(d["actions"], -1, 1)
  np.testing.assert_allclose(ep.command[:, :7], d["q"] + 0.05 * a[:, :7], rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(ep.command[:, 20], 0.04 * (1 - a[:, 7]) / 2, rtol=1e-5, atol=1e-7)
  assert (ep.command_mask == layout.command_mask("panda")).all()
  assert ep.J_valid and ep.n_views == 1
  geom = anchors.robot_geometry("panda")
  J3 = translation.anchor_jacobian(geom.chain, anchors.chain_q(geom, ep.proprio[3]), geom)
  np.testing.assert_allclose(ep.J[3], np.asarray(J3), atol=1e-5)


def test_robomimic_no_calibration_placeholder(tmp_path):
  _robomimic_file(tmp_path / "lift.hdf5", bad_demo=-1)
  stream = robomimic.iter_episodes(tmp_path / "lift.hdf5", image_size=S, max_demos=1)
  (ep,) = list(stream)
  assert not ep.base_valid and ep.meta.camera_names == ("agentview", "robot0_eye_in_hand")
  assert any("no calibration" in n for n in stream.skipped.notes)
  with pytest.raises(ValueError, match="no calibration"):
    robomimic.iter_episodes(tmp_path, _robomimic_calib(), cameras=["frontview"])


def test_libero_keys_and_calibration_json(tmp_path):
  rng = np.random.default_rng(4)
  T = 4
  with h5py.File(tmp_path / "KITCHEN_SCENE1_put_the_bowl_on_the_plate_demo.hdf5", "w") as f:
    data = f.create_group("data")
    data.attrs["env_args"] = json.dumps({"env_name": "Libero_Kitchen", "env_kwargs": {"robots": ["Panda"]}})
    data.attrs["problem_info"] = json.dumps({"problem_name": "libero_kitchen",
                                             "language_instruction": "put the bowl on the plate"})
    g = data.create_group("demo_0")
    g["actions"] = rng.uniform(-1, 1, (T, 7))
    img = np.full((T, 8, 8, 3), 50, np.uint8)
    img[:, 4:] = 200  # bottom half bright; flip_vertical brings it to the top
    g["obs/agentview_rgb"] = img
    g["obs/joint_states"] = rng.normal(size=(T, 7))
    g["obs/ee_pos"] = rng.normal(size=(T, 3))
    g["obs/gripper_states"] = rng.uniform(0, 0.04, (T, 2))
    q = g["obs/joint_states"][()]
  cal = {"T_world_base": np.eye(4).tolist(),
         "cameras": {"agentview": {"K": [[8, 0, 4], [0, 8, 4], [0, 0, 1]], "width": 8, "height": 8,
                                   "T_world_cam": np.eye(4).tolist(), "flip_vertical": True}}}
  (tmp_path / "calib.json").write_text(json.dumps(cal))
  stream = robomimic.iter_episodes(tmp_path, Calibration.load(tmp_path / "calib.json"), image_size=8)
  (ep,) = list(stream)
  assert ep.meta.instruction == "put the bowl on the plate" and ep.meta.task == "libero_kitchen"
  np.testing.assert_allclose(ep.proprio[:, :7], q, rtol=1e-6)
  assert (ep.rgb[:, 0, :4] == 200).all() and (ep.rgb[:, 0, 4:] == 50).all() and ep.view_valid.all()
  np.testing.assert_array_equal(ep.p0_world, ep.p1_world)  # no orientation: p0 = p1, rotation masked
  assert ep.channel_valid[:, 0].tolist() == [[True, False, True]] * T
  assert any("no end-effector orientation" in n for n in stream.skipped.notes)
  with pytest.raises(ValueError, match="unknown camera calibration keys"):
    Calibration.from_dict({"cameras": {"a": {"K": np.eye(3), "width": 1, "height": 1, "T_world_cam": np.eye(4),
                                             "fov": 1}}})
  with pytest.raises(ValueError, match="exactly one of"):
    CameraCalibration(K=np.eye(3), width=4, height=4)


# ---- LeRobot v3 -------------------------------------------------------------------------------------
def _lerobot_dataset(root, lengths=(5, 7), fps=10, codec="mp4v"):
  import pyarrow as pa
  import pyarrow.parquet as pq
  rng = np.random.default_rng(2)
  key = "observation.images.top"
  (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
  (root / "data" / "chunk-000").mkdir(parents=True)
  (root / "videos" / key / "chunk-000").mkdir(parents=True)
  info = {"codebase_version": "v3.0", "robot_type": "panda", "fps": fps, "total_episodes": len(lengths),
          "chunks_size": 1000, "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
          "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
          "features": {key: {"dtype": "video", "shape": [3, 24, 32], "names": ["channels", "height", "width"],
                             "info": {"video.fps": fps, "video.height": 24, "video.width": 32}},
                       "observation.state": {"dtype": "float32", "shape": [8]},
                       "action": {"dtype": "float32", "shape": [8]},
                       "timestamp": {"dtype": "float32", "shape": [1]},
                       "frame_index": {"dtype": "int64", "shape": [1]},
                       "episode_index": {"dtype": "int64", "shape": [1]}}}
  (root / "meta" / "info.json").write_text(json.dumps(info))
  states, actions, rows, ep_rows = [], [], [], []
  start, t0 = 0, 0.0
  for e, T in enumerate(lengths):
    st = rng.uniform(-1, 1, (T, 8)).astype(np.float32)
    st[:, 7] = rng.uniform(0, 0.04, T)
    ac = (st + 0.01).astype(np.float32)
    states.append(st)
    actions.append(ac)
    for i in range(T):
      rows.append(dict(episode_index=e, frame_index=i, timestamp=np.float32(i / fps), index=start + i, task_index=e))
    ep_rows.append({"episode_index": e, "tasks": [f"task {e}", f"paraphrase {e}"], "length": T,
                    "data/chunk_index": 0, "data/file_index": 0, "dataset_from_index": start,
                    "dataset_to_index": start + T, f"videos/{key}/chunk_index": 0,
                    f"videos/{key}/file_index": 0, f"videos/{key}/from_timestamp": t0,
                    f"videos/{key}/to_timestamp": t0 + T / fps, "stats/action/mean": [0.0] * 8})
    start += T
    t0 += T / fps
  st_all, ac_all = np.concatenate(states), np.concatenate(actions)
  order = rng.permutation(len(rows))  # rows need not be sorted
  table = pa.table({
      "observation.state": pa.array([list(st_all[i]) for i in order], pa.list_(pa.float32())),
      "action": pa.array([list(ac_all[i]) for i in order], pa.list_(pa.float32())),
      **{k: pa.array([rows[i][k] for i in order]) for k in rows[0]}})
  pq.write_table(table, root / "data" / "chunk-000" / "file-000.parquet")
  pq.write_table(pa.Table.from_pylist(ep_rows), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
  pq.write_table(pa.table({"task_index": list(range(len(lengths))), "task": [f"task {e}" for e in range(len(lengths))]}),
                 root / "meta" / "tasks.parquet")
  n = sum(lengths)
  levels = (np.arange(n) * 20 + 10).astype(np.uint8)  # video frame i is grey level 20 i + 10
  write = _write_av1 if codec == "av1" else _write_mp4
  write(root / "videos" / key / "chunk-000" / "file-000.mp4",
        np.broadcast_to(levels[:, None, None, None], (n, 24, 32, 3)), fps)
  return states, actions, levels


def _lerobot_calib():
  K = np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]])
  return Calibration(cameras={
      "top": CameraCalibration(K=K, width=32, height=24, T_base_cam=_look_at_np([1.0, 0.3, 1.0], [0.4, 0, 0.4])),
      "observation.images.wrist": CameraCalibration(K=K, width=32, height=24, T_base_cam=np.eye(4))})


PANDA_MAP = lerobot.LeRobotMapping(embodiment="panda", state_slots={**{i: i for i in range(7)}, 7: 20},
                                   action_slots={**{i: i for i in range(7)}, 7: 20})


def test_lerobot_round_trip(tmp_path):
  root = tmp_path / "ds"
  states, actions, levels = _lerobot_dataset(root)
  stream = lerobot.iter_episodes(root, PANDA_MAP, _lerobot_calib(), image_size=S)
  eps = list(stream)
  rep = stream.skipped
  assert len(eps) == 2 and rep.count("file") == 0 and rep.count("episode") == 0
  geom = anchors.robot_geometry("panda")
  offset = 0
  for e, ep in enumerate(eps):
    T = len(states[e])
    schema.validate_episode(ep)
    assert ep.length == T and ep.meta.fps == 10 and ep.meta.source == "lerobot"
    assert ep.meta.instruction == f"task {e}" and ep.meta.paraphrases == (f"paraphrase {e}",)
    np.testing.assert_allclose(ep.proprio[:, :7], states[e][:, :7])
    np.testing.assert_allclose(ep.proprio[:, 20], states[e][:, 7])
    np.testing.assert_allclose(ep.command[:, 20], actions[e][:, 7])
    assert (ep.proprio_mask == layout.command_mask("panda")).all() and (ep.command_mask == ep.proprio_mask).all()
    # Anchors and J by FK of the registered panda at each frame (base frame = world here).
    t = T - 1
    a, T_wb = anchors.robot_anchors(geom, ep.proprio[t])
    T_bw = C.se3_inverse(np.asarray(T_wb, np.float64))
    np.testing.assert_allclose(ep.p1_world[t, 0], T_bw[:3, :3] @ np.asarray(a.p1[0]) + T_bw[:3, 3], atol=1e-5)
    np.testing.assert_allclose(ep.gripper[t, 0], np.asarray(a.gripper[0]), atol=1e-6)
    J = translation.anchor_jacobian(geom.chain, anchors.chain_q(geom, ep.proprio[t]), geom)
    np.testing.assert_allclose(ep.J[t], np.asarray(J), atol=1e-5)
    assert ep.J_valid and ep.base_valid and ep.arm_valid.tolist() == [True, False]
    # Video frames located by timestamp: frame i of episode e is video frame offset + i.
    assert ep.rgb.shape == (T, 2, S, S, 3)
    np.testing.assert_allclose(ep.rgb[:, 0].reshape(T, -1).mean(-1), levels[offset:offset + T], atol=6)
    assert ep.view_valid[:, 0].all()
    # The wrist camera is calibrated but not in the dataset: masked, zero images.
    assert not ep.view_valid[:, 1].any() and not ep.rgb[:, 1].any()
    offset += T
  assert [c for _, c, _ in rep.masked] == ["observation.images.wrist"] * 2


def test_lerobot_av1_video_decodes(tmp_path):
  """LeRobot's default codec (AV1, libsvtav1) decodes: no frame is masked (issue 17)."""
  import av
  if "libsvtav1" not in av.codecs_available:
    pytest.skip("this PyAV build has no AV1 encoder to write the test file")
  root = tmp_path / "ds"
  states, _, levels = _lerobot_dataset(root, codec="av1")
  with av.open(str(root / "videos" / "observation.images.top" / "chunk-000" / "file-000.mp4")) as c:
    assert c.streams.video[0].codec_context.name in ("libdav1d", "av1", "libaom-av1")
  stream = lerobot.iter_episodes(root, PANDA_MAP, _lerobot_calib(), cameras=["top"], image_size=S)
  eps = list(stream)
  assert len(eps) == 2 and stream.skipped.masked == [], stream.skipped.summary()
  offset = 0
  for e, ep in enumerate(eps):
    T = len(states[e])
    assert ep.view_valid[:, 0].all()
    np.testing.assert_allclose(ep.rgb[:, 0].reshape(T, -1).mean(-1), levels[offset:offset + T], atol=6)
    offset += T
  assert C.video_size(root / "videos" / "observation.images.top" / "chunk-000" / "file-000.mp4")[:2] == (32, 24)


def test_video_frames_any_order_repeats_and_past_the_end(tmp_path):
  frames = np.broadcast_to((np.arange(12) * 20 + 10).astype(np.uint8)[:, None, None, None], (12, 24, 32, 3))
  _write_mp4(tmp_path / "v.mp4", frames)
  rgb, ok = C.read_video_frames(tmp_path / "v.mp4", np.array([9, 3, 3, 40, -1, 11]), S)
  assert ok.tolist() == [True, True, True, False, False, True]
  np.testing.assert_allclose(rgb[ok].reshape(ok.sum(), -1).mean(-1), [190, 70, 70, 230], atol=6)
  with pytest.raises(C.VideoError):
    C.read_video_frames(tmp_path / "missing.mp4", np.array([0]), S)
  _garbage(tmp_path / "g.mp4")
  with pytest.raises(C.VideoError):
    C.video_size(tmp_path / "g.mp4")


def test_lerobot_corrupt_inputs_skipped(tmp_path):
  bad_info = tmp_path / "bad_info"
  (bad_info / "meta").mkdir(parents=True)
  (bad_info / "meta" / "info.json").write_text("{ not json")
  old = tmp_path / "v21"
  (old / "meta").mkdir(parents=True)
  (old / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 10}))
  trunc = tmp_path / "trunc"
  _lerobot_dataset(trunc)
  _truncated_copy(trunc / "data" / "chunk-000" / "file-000.parquet", tmp_path / "x.parquet")
  shutil.move(tmp_path / "x.parquet", trunc / "data" / "chunk-000" / "file-000.parquet")
  for root, kind, what in ((bad_info, "file", "not a readable LeRobot"), (old, "file", "v3"),
                           (trunc, "episode", "unreadable")):
    with pytest.warns(UserWarning, match="skipping"):
      stream = lerobot.iter_episodes(root, PANDA_MAP, _lerobot_calib(), image_size=S)
      assert list(stream) == []
    assert stream.skipped.count(kind) >= 1, stream.skipped.summary()
    assert what in stream.skipped.skipped[0][2]
  # A missing video file masks that camera only.
  root = tmp_path / "novideo"
  _lerobot_dataset(root)
  (root / "videos" / "observation.images.top" / "chunk-000" / "file-000.mp4").unlink()
  stream = lerobot.iter_episodes(root, PANDA_MAP, _lerobot_calib(), cameras=["top"], image_size=S)
  eps = list(stream)
  assert len(eps) == 2 and not eps[0].view_valid.any() and "missing" in stream.skipped.masked[0][2]


# ---- EgoDex -----------------------------------------------------------------------------------------
def _hand_kp(rng):
  """A plausible right hand (21, 3) in MediaPipe order, metres, palm facing -y."""
  kp = np.zeros((21, 3))
  bases = {1: (-0.03, 0.0, 0.02), 5: (-0.02, 0, 0.08), 9: (0.0, 0, 0.085), 13: (0.02, 0, 0.08), 17: (0.035, 0, 0.07)}
  for b, (x, y, z) in bases.items():
    for j in range(4):
      kp[b + j] = (x * (1 + 0.2 * j), y - 0.005 * j, z + 0.025 * j)
  return kp + 0.002 * rng.normal(size=(21, 3))


def _egodex_file(path, T=6, mp4=True, with_camera=True, typo=False):
  rng = np.random.default_rng(3)
  base = _hand_kp(rng)
  kp = np.stack([base + np.array([0.3 + 0.01 * t, 0.0, 1.0]) for t in range(T)])  # world, ARKit y-up
  kp[:, 4] += np.linspace(0, 0.05, T)[:, None] * np.array([1.0, 0, 0])  # the thumb opens
  # ARKit camera: looks along -z, y up; the OpenCV pose is T_cv = T_arkit diag(1,-1,-1,1).
  T_cv = np.stack([_look_at_np([0.3 + 0.005 * t, 0.4, 1.05], [0.3, 0.0, 1.05]) for t in range(T)])
  T_ar = T_cv @ np.diag([1.0, -1, -1, 1])
  Kmat = np.array([[50.0, 0, 32.0], [0, 50.0, 24.0], [0, 0, 1]])
  names = egodex.mediapipe_joints("right")
  conf = np.ones((T, 21))
  conf[2, 0] = 0.1  # frame 2: the wrist is not tracked
  with h5py.File(path, "w") as f:
    if with_camera:
      f["transforms/camera"] = T_ar
    f["camera/intrinsic"] = Kmat
    for i, n in enumerate(names):
      tf = np.broadcast_to(np.eye(4), (T, 4, 4)).copy()
      tf[:, :3, 3] = kp[:, i]
      n_out = n.replace("Thumb", "Thunmb") if typo and "Thumb" in n else n
      f[f"transforms/{n_out}"] = tf
      f[f"confidences/{n_out}"] = conf[:, i]
    f["transforms/rightIndexFingerMetacarpal"] = np.broadcast_to(np.eye(4), (T, 4, 4))
    f.attrs["llm_description"] = "put the cup on the plate"
    f.attrs["which_llm_description"] = 1
  if mp4:
    frames = np.zeros((T, 48, 64, 3), np.uint8)
    for t in range(T):
      frames[t, :, :] = (0, 30 * t, 0)
    _write_mp4(path.with_suffix(".mp4"), frames, 30.0)
  return kp, T_cv, Kmat


def test_egodex_round_trip_and_skips(tmp_path):
  task = tmp_path / "stack_cups"
  task.mkdir()
  kp, T_cv, Kmat = _egodex_file(task / "0.hdf5")
  _egodex_file(task / "1.hdf5", mp4=False, typo=True)
  _egodex_file(task / "2.hdf5", with_camera=False)
  _garbage(task / "3.hdf5")
  with pytest.warns(UserWarning, match="skipping"):
    stream = egodex.iter_episodes(tmp_path, image_size=S)
    eps = list(stream)
  rep = stream.skipped
  assert len(eps) == 2 and rep.count("file") == 2
  skipped = {n.split("/")[-1]: r for _, n, r in rep.skipped}
  assert set(skipped) == {"2.hdf5", "3.hdf5"} and "no transforms/camera" in skipped["2.hdf5"]
  assert any("arkit" in n for n in rep.notes)
  ep, ep_novid = eps
  T = 6
  assert ep.meta.domain == "human" and ep.meta.embodiment == "human_hand" and ep.meta.source == "egodex"
  assert ep.meta.task == "stack_cups" and ep.meta.instruction == "put the cup on the plate"
  assert ep.meta.camera_moves and ep.meta.fps == 30
  assert not ep.proprio_mask.any() and not ep.command_mask.any() and not ep.J_valid and not ep.base_valid
  # The ARKit camera was converted to OpenCV axes.
  np.testing.assert_allclose(ep.T_world_cam[:, 0], T_cv, atol=1e-5)
  # Anchors equal anchors.human_anchors of the 21 keypoints at every frame.
  for t in range(T):
    p0, p1, R, g = anchors.human_anchors(kp[t].astype(np.float32))
    np.testing.assert_allclose(ep.p0_world[t, 0], p0, atol=1e-6)
    np.testing.assert_allclose(ep.p1_world[t, 0], p1, atol=1e-6)
    np.testing.assert_allclose(ep.R_world[t, 0], R, atol=1e-5)
    np.testing.assert_allclose(ep.gripper[t, 0], g, atol=1e-6)
  assert ep.gripper[-1, 0] > ep.gripper[0, 0]  # the thumb opened
  # Keypoints in the camera frame and their pixels (centre crop 48x48 of the 64x48 video, to S).
  kp_cam = np.einsum("tji,tnj->tni", T_cv[:, :3, :3], kp - T_cv[:, None, :3, 3])
  np.testing.assert_allclose(ep.keypoints_cam, kp_cam, atol=1e-5)
  assert (kp_cam[..., 2] > 0).all()
  uv = Kmat[:2, :2] @ (kp_cam[..., :2] / kp_cam[..., 2:]).transpose(0, 2, 1)
  uv = uv.transpose(0, 2, 1) + Kmat[:2, 2]
  np.testing.assert_allclose(ep.keypoints_px, (uv - [8, 0]) * S / 48, atol=1e-3)
  # Untracked frame 2.
  assert ep.frame_valid.tolist() == [True, True, False, True, True, True]
  assert not ep.channel_valid[2].any() and ep.channel_valid[[0, 1, 3], 0].all()
  # Video frames read back with the right shape and content; no mp4 -> rgb None.
  assert ep.rgb.shape == (T, 1, S, S, 3) and ep.view_valid.all()
  np.testing.assert_allclose(ep.rgb[:, 0, :, :, 1].reshape(T, -1).mean(-1), 30 * np.arange(T), atol=6)
  assert ep_novid.rgb is None
  np.testing.assert_allclose(ep_novid.p1_world, ep.p1_world, atol=1e-6)  # 'Thunmb' spelling accepted


def test_egodex_left_hand_missing_is_skipped(tmp_path):
  _egodex_file(tmp_path / "0.hdf5", mp4=False)
  with pytest.warns(UserWarning, match="missing hand joints"):
    stream = egodex.iter_episodes(tmp_path, hand="left")
    assert list(stream) == []
  assert stream.skipped.count("file") == 1


def test_lerobot_unregistered_body(tmp_path):
  root = tmp_path / "ds"
  states, _, _ = _lerobot_dataset(root, lengths=(4,))
  m = lerobot.LeRobotMapping(embodiment="so100", family="single_arm", state_slots={i: i for i in range(6)},
                             eef_pos={0: (0, 1, 2)}, gripper={0: (7, 0.0, 0.04)})
  stream = lerobot.iter_episodes(root, m, _lerobot_calib(), cameras=["top"], image_size=S)
  (ep,) = list(stream)
  assert ep.meta.embodiment == "so100" and ep.meta.domain == "single_arm"
  assert not ep.J_valid and not ep.command_mask.any() and ep.proprio_mask.sum() == 6
  np.testing.assert_allclose(ep.p1_world[:, 0], states[0][:, :3], rtol=1e-6)
  np.testing.assert_allclose(ep.gripper[:, 0], np.clip(states[0][:, 7] / 0.04, 0, 1), rtol=1e-5)
  assert ep.channel_valid[:, 0].tolist() == [[True, False, True]] * 4
  assert any("no action_slots" in n for n in stream.skipped.notes)
  with pytest.raises(ValueError, match="give family="):
    lerobot.LeRobotMapping(embodiment="so100", state_slots={})
