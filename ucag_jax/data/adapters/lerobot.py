"""LeRobot datasets (v3.0 layout) as :class:`~ucag_jax.data.schema.Episode`.

The layout::

  meta/info.json              codebase_version "v3.0", fps, features{key: {dtype, shape, info}},
                              data_path  "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
                              video_path "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
  meta/episodes/chunk-000/file-000.parquet
                              one row per episode: episode_index, tasks (list of str), length,
                              data/chunk_index, data/file_index, dataset_from_index, dataset_to_index,
                              videos/<key>/chunk_index, videos/<key>/file_index,
                              videos/<key>/from_timestamp, videos/<key>/to_timestamp
  meta/tasks.parquet          task strings -> task_index (used when episodes lack ``tasks``)
  data/chunk-000/file-000.parquet
                              one row per frame: observation.state, action (float lists),
                              episode_index, frame_index, timestamp, index, task_index
  videos/<key>/chunk-000/file-000.mp4
                              several episodes per file, one after the other

Frames of a video feature are located per episode by time: frame ``i`` of
episode ``e`` is video frame ``round((from_timestamp_e + timestamp_i) *
video_fps)`` of its file, decoded with PyAV (FFmpeg: AV1, LeRobot's default
codec since v3, through dav1d; H.264, ...). Features of dtype ``image``
(PNG/JPEG bytes in the parquet) are decoded too (opencv).

What the dataset lacks comes from the user: a :class:`LeRobotMapping` (which
state / action entries are which 80-d layout slots, and the embodiment) and a
:class:`~ucag_jax.data.adapters.Calibration` for the cameras. For a
registered embodiment, the anchors p0 / p1 / R, γ and the Jacobian ``J`` come
from its forward kinematics at the mapped joint positions (in its base frame,
placed in the world by ``calibration.T_world_base``); for another body the
anchors come from optional end-effector state entries (``eef_pos``; p0 = p1,
rotation masked) and ``J_valid`` is False. Actions are joint targets in the
mapped slots (set ``action_slots`` empty when they are not: commands are then
masked). Parquet reading needs ``pyarrow``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Callable, Iterator, Mapping, Optional, Sequence

import numpy as np

from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.data.adapters import _common as C


@dataclasses.dataclass(frozen=True)
class LeRobotMapping:
  """How a LeRobot dataset's vectors map onto the 80-d layout.

  Attributes:
    embodiment: registered name (FK anchors and ``J``) or a free name.
    state_slots: ``{state index: layout slot}`` for joint positions.
    action_slots: ``{action index: layout slot}`` when actions are joint
      targets; empty when they are not (commands masked).
    family: family of an unregistered embodiment (``"single_arm"``,
      ``"bimanual"``, ``"humanoid"``).
    state_key, action_key: parquet columns of the vectors.
    eef_pos: ``{arm: (ix, iy, iz)}`` state entries of p1 in the base frame
      (for unregistered bodies).
    gripper: ``{arm: (state index, closed value, open value)}``: γ from a
      state entry (overrides FK's γ).
    convert: ``(T, 80) -> (T, 80)`` applied to the slotted state and actions
      (units, zero offsets between the dataset's and the model's joints).
  """

  embodiment: str
  state_slots: Mapping[int, int]
  action_slots: Mapping[int, int] = dataclasses.field(default_factory=dict)
  family: Optional[str] = None
  state_key: str = "observation.state"
  action_key: str = "action"
  eef_pos: Mapping[int, Sequence[int]] = dataclasses.field(default_factory=dict)
  gripper: Mapping[int, tuple] = dataclasses.field(default_factory=dict)
  convert: Optional[Callable[[np.ndarray], np.ndarray]] = None

  def __post_init__(self):
    for what, m in (("state_slots", self.state_slots), ("action_slots", self.action_slots)):
      bad = [s for s in m.values() if not 0 <= int(s) < layout.COMMAND_DIM]
      if bad:
        raise ValueError(f"{what} maps to slots {bad} outside 0..79")
      if len(set(m.values())) != len(m):
        raise ValueError(f"{what} maps two entries to one slot: {dict(m)}")
    if not C.registered(self.embodiment):
      if self.family not in ("single_arm", "bimanual", "humanoid"):
        raise ValueError(f"embodiment {self.embodiment!r} is not registered: give family= "
                         "'single_arm', 'bimanual' or 'humanoid'")

  @property
  def domain(self) -> str:
    if C.registered(self.embodiment):
      from ucag_jax import embodiments
      return schema.FAMILY_DOMAIN[embodiments.get(self.embodiment).family]
    return schema.FAMILY_DOMAIN[self.family]


def _matrix(column, T: int) -> np.ndarray:
  """A parquet list / fixed-size-list column of T rows -> ``(T, D)`` float64."""
  import pyarrow as pa
  col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
  if pa.types.is_list(col.type) or pa.types.is_large_list(col.type) or pa.types.is_fixed_size_list(col.type):
    flat = np.asarray(col.flatten().to_numpy(zero_copy_only=False), np.float64)
    if T == 0 or flat.size % T:
      raise ValueError(f"list column has {flat.size} values for {T} rows (ragged)")
    return flat.reshape(T, -1)
  return np.asarray(col.to_numpy(zero_copy_only=False), np.float64).reshape(T, -1)


def _read_info(root: pathlib.Path) -> dict:
  path = root / "meta" / "info.json"
  info = json.loads(path.read_text())
  if not isinstance(info, dict):
    raise ValueError("meta/info.json is not a JSON object")
  ver = str(info.get("codebase_version", ""))
  if not ver.startswith("v3"):
    raise ValueError(f"codebase_version {ver!r}: only the LeRobot v3.x layout is supported "
                     "(convert older datasets with LeRobot's v3 conversion script)")
  for k in ("fps", "features", "data_path"):
    if k not in info:
      raise ValueError(f"meta/info.json lacks {k!r}")
  return info


def _episode_rows(root: pathlib.Path, report: C.AdapterReport) -> list[dict]:
  import pyarrow.parquet as pq
  rows = []
  files = sorted((root / "meta" / "episodes").rglob("*.parquet"))
  if not files:
    raise FileNotFoundError("no meta/episodes/**/*.parquet")
  for p in files:
    try:
      t = pq.read_table(p)
    except Exception as e:
      report.skip("file", str(p), f"unreadable episodes metadata ({type(e).__name__}: {e}); its "
                  "episodes are left out")
      continue
    cols = [c for c in t.column_names if not c.startswith("stats/")]
    rows += t.select(cols).to_pylist()
  return sorted(rows, key=lambda r: int(r["episode_index"]))


def _tasks_table(root: pathlib.Path) -> dict[int, str]:
  import pyarrow.parquet as pq
  p = root / "meta" / "tasks.parquet"
  if not p.exists():
    return {}
  t = pq.read_table(p).to_pydict()
  idx = t.get("task_index", [])
  names = t.get("task") or t.get("__index_level_0__") or []
  return {int(i): str(n) for i, n in zip(idx, names)}


def iter_episodes(path, mapping: LeRobotMapping, calibration: Optional[C.Calibration] = None, *,
                  cameras: Optional[Sequence[str]] = None, image_size: int = 64, fit: str = "crop",
                  max_episodes: Optional[int] = None) -> C.EpisodeStream:
  """Episodes of a LeRobot v3 dataset root.

  Args:
    path: the dataset root (holding ``meta/info.json``).
    mapping: the :class:`LeRobotMapping`.
    calibration: camera intrinsics and poses, by feature key
      (``observation.images.top``) or its last part (``top``); None uses a
      placeholder for every video/image feature (``base_valid`` False; noted).
    cameras: feature keys (or short names) to keep, in view order (default: the
      calibration's cameras).
    image_size: stored side S; fit: ``"crop"`` or ``"squash"``.
    max_episodes: stop after this many.

  Returns:
    an :class:`~ucag_jax.data.adapters.EpisodeStream` (``.skipped`` after iterating).
  """
  C._check_mode(fit)
  root = pathlib.Path(path)
  if calibration is not None:
    missing = [n for n in (cameras or []) if calibration.get(n) is None]
    if missing:
      raise ValueError(f"cameras {missing} have no calibration (calibrated: {sorted(calibration.cameras)})")

  def run(report: C.AdapterReport) -> Iterator[schema.Episode]:
    report.n_files += 1
    try:
      import pyarrow  # noqa: F401
    except ImportError:
      raise ImportError("the LeRobot adapter reads parquet with pyarrow: pip install pyarrow") from None
    try:
      info = _read_info(root)
      rows = _episode_rows(root, report)
      tasks = _tasks_table(root)
    except Exception as e:
      report.skip("file", str(root), f"not a readable LeRobot v3 dataset ({type(e).__name__}: {e})")
      return
    feats = info["features"]
    visual = [k for k, v in feats.items() if isinstance(v, dict) and v.get("dtype") in ("video", "image")]
    if calibration is None:
      names = list(cameras) if cameras is not None else visual
      calib = C.placeholder_calibration(names, 128, 128)
      report.note(f"{root.name}: no calibration given: identity camera poses and a 45° placeholder "
                  "K; base_valid False")
    else:
      calib = calibration
      names = list(cameras) if cameras is not None else list(calib.cameras)
    if not mapping.action_slots:
      report.note(f"{root.name}: no action_slots: actions are not joint targets, commands masked")
    data_cache: dict[str, object] = {}
    n_done = 0
    for row in rows:
      if max_episodes is not None and n_done >= max_episodes:
        break
      name = f"{root.name}:episode_{int(row['episode_index']):06d}"
      try:
        ep = _episode(root, info, row, tasks, names, visual, calib, mapping, image_size, fit,
                      data_cache, name, report)
      except Exception as e:
        report.skip("episode", name, f"{type(e).__name__}: {e}")
        continue
      n_done += 1
      yield ep

  return C.EpisodeStream("lerobot", run)


def _feature_key(name: str, visual: Sequence[str]) -> Optional[str]:
  if name in visual:
    return name
  for k in visual:
    if k.split(".")[-1] == name:
      return k
  return None


def _data_table(root, info, row, cache):
  import pyarrow.parquet as pq
  rel = info["data_path"].format(chunk_index=int(row.get("data/chunk_index", 0)),
                                 file_index=int(row.get("data/file_index", 0)),
                                 episode_chunk=int(row.get("data/chunk_index", 0)),
                                 episode_index=int(row["episode_index"]))
  if rel not in cache:
    try:
      cache[rel] = pq.read_table(root / rel)
    except Exception as e:
      cache[rel] = e
  t = cache[rel]
  if isinstance(t, Exception):
    raise IOError(f"data file {rel} unreadable ({type(t).__name__}: {t})")
  return t, rel


def _episode(root, info, row, tasks, names, visual, calib, mapping: LeRobotMapping, S, fit, cache,
             name, report) -> schema.Episode:
  import pyarrow.compute as pc
  table, rel = _data_table(root, info, row, cache)
  e = int(row["episode_index"])
  t = table.filter(pc.equal(table["episode_index"], e))
  if t.num_rows == 0:
    raise ValueError(f"no rows of episode {e} in {rel}")
  order = np.argsort(np.asarray(t["frame_index"].to_numpy(), np.int64), kind="stable")
  t = t.take(order)
  T = t.num_rows
  if "length" in row and row["length"] is not None and int(row["length"]) != T:
    report.note(f"{name}: episodes metadata says length {int(row['length'])}, data has {T} rows")
  ts = np.asarray(t["timestamp"].to_numpy(), np.float64) if "timestamp" in t.column_names else \
      np.arange(T) / float(info["fps"])
  if mapping.state_key not in t.column_names:
    raise KeyError(f"no column {mapping.state_key!r} (columns: {t.column_names})")
  state = _matrix(t[mapping.state_key], T)
  f32 = np.float32
  proprio = np.zeros((T, 80))
  pmask = np.zeros(80, bool)
  for i, s in mapping.state_slots.items():
    if not 0 <= int(i) < state.shape[1]:
      raise IndexError(f"state index {i} out of range (state has {state.shape[1]} entries)")
    proprio[:, int(s)] = state[:, int(i)]
    pmask[int(s)] = True
  command = np.zeros((T, 80))
  cmask = np.zeros(80, bool)
  if mapping.action_slots:
    if mapping.action_key not in t.column_names:
      raise KeyError(f"no column {mapping.action_key!r} (columns: {t.column_names})")
    action = _matrix(t[mapping.action_key], T)
    for i, s in mapping.action_slots.items():
      if not 0 <= int(i) < action.shape[1]:
        raise IndexError(f"action index {i} out of range (action has {action.shape[1]} entries)")
      command[:, int(s)] = action[:, int(i)]
      cmask[int(s)] = True
  if mapping.convert is not None:
    proprio = np.asarray(mapping.convert(proprio), np.float64)
    command = np.asarray(mapping.convert(command), np.float64)
    if proprio.shape != (T, 80) or command.shape != (T, 80):
      raise ValueError("mapping.convert must map (T, 80) to (T, 80)")

  # Anchors.
  Twb = calib.T_world_base
  w = lambda p: np.einsum("ij,taj->tai", Twb[:3, :3], p) + Twb[:3, 3]
  ch = np.zeros((T, 2, 3), bool)
  J = np.zeros((T, 2, 9, 80), f32)
  J_valid = False
  R = np.broadcast_to(np.eye(3), (T, 2, 3, 3)).copy()
  p0 = np.zeros((T, 2, 3))
  p1 = np.zeros((T, 2, 3))
  gamma = np.zeros((T, 2))
  if C.registered(mapping.embodiment):
    fk = C.robot_fk(mapping.embodiment, proprio)
    need = fk["command_mask"]
    if (need & ~pmask).any():
      report.note(f"{name}: slots {np.flatnonzero(need & ~pmask).tolist()} of {mapping.embodiment} "
                  "are not mapped: FK uses 0 there")
    arm_valid = fk["arm_valid"]
    p0, p1 = w(fk["p0"]), w(fk["p1"])
    R = np.einsum("ij,tajk->taik", Twb[:3, :3], fk["R"])
    gamma = fk["gripper"].astype(np.float64)
    J, J_valid = fk["J"], True
    ch[:, arm_valid, :] = True
  else:
    arms = set(mapping.eef_pos) | set(mapping.gripper)
    arm_valid = np.array([0 in arms or not arms, 1 in arms or (not arms and mapping.family != "single_arm")])
    for a, idx in mapping.eef_pos.items():
      p1[:, a] = w(state[:, list(idx)][:, None])[:, 0]
      p0[:, a] = p1[:, a]
      ch[:, a, 0] = True
  for a, (i, closed, opened) in mapping.gripper.items():
    span = float(opened) - float(closed)
    if abs(span) < 1e-12:
      raise ValueError(f"gripper of arm {a}: open and closed values coincide ({opened})")
    gamma[:, a] = np.clip((state[:, int(i)] - float(closed)) / span, 0.0, 1.0)
    ch[:, a, 2] = True
  if not arm_valid[1]:
    p0[:, 1], p1[:, 1], R[:, 1], gamma[:, 1] = p0[:, 0], p1[:, 0], R[:, 0], gamma[:, 0]

  # Views.
  K = len(names)
  rgb = np.zeros((T, K, S, S, 3), np.uint8)
  view_valid = np.zeros((T, K), bool)
  wh = {}
  for k, cam in enumerate(names):
    key = _feature_key(cam, visual)
    cal = calib.get(cam)
    if key is None:
      report.mask(name, cam, "the dataset has no such video/image feature")
      continue
    feat = info["features"][key]
    try:
      if feat.get("dtype") == "video":
        frames, ok, size = _video_frames(root, info, row, key, ts, S, fit, cal)
      else:
        frames, ok, size = _image_frames(t, key, S, fit, cal)
    except Exception as err:
      report.mask(name, cam, f"{type(err).__name__}: {err}")
      continue
    if not ok.all():
      report.mask(name, cam, f"{int((~ok).sum())} of {T} frames could not be decoded")
    rgb[:, k], view_valid[:, k] = frames, ok
    if size is not None:
      wh[cam] = size
  T_world_eef = C.poses(R, p1)
  T_wc, T_bc, Ks = C.camera_geometry(calib, names, T, S, wh, fit, T_world_eef=T_world_eef)

  frame_valid = C.finite_frames(proprio, p0, p1, R, gamma, T_wc)
  ch &= frame_valid[:, None, None]
  task_list = row.get("tasks")
  if isinstance(task_list, str):
    task_list = [task_list]
  if not task_list and "task_index" in t.column_names:
    task_list = [tasks.get(int(t["task_index"][0].as_py()), "")]
  task_list = [str(x) for x in (task_list or []) if str(x)] or [root.name]
  meta = schema.EpisodeMeta(
      embodiment=mapping.embodiment, domain=mapping.domain, task=task_list[0],
      instruction=task_list[0], paraphrases=tuple(task_list[1:]), source="lerobot",
      fps=float(info["fps"]), camera_names=tuple(names),
      camera_moves=bool(any(calib.get(c).moves for c in names)), success=True, seed=-1, image_size=S)
  ep = schema.Episode(
      meta=meta, proprio=np.nan_to_num(proprio).astype(f32), proprio_mask=pmask,
      command=np.nan_to_num(command).astype(f32), command_mask=cmask,
      p0_world=np.nan_to_num(p0).astype(f32), p1_world=np.nan_to_num(p1).astype(f32),
      R_world=np.nan_to_num(R).astype(f32), gripper=np.nan_to_num(gamma).astype(f32),
      arm_valid=np.asarray(arm_valid, bool), channel_valid=ch, T_world_cam=T_wc, T_base_cam=T_bc,
      base_valid=np.array(not calib.placeholder), K=Ks, view_valid=view_valid,
      J=np.asarray(J, f32), J_valid=np.array(bool(J_valid)), frame_valid=frame_valid,
      rgb=rgb if K else None)
  return schema.validate_episode(ep, where=name)


def _video_frames(root, info, row, key, ts, S, fit, cal):
  vp = info.get("video_path")
  if not vp:
    raise KeyError("meta/info.json has no video_path template")
  chunk = int(row.get(f"videos/{key}/chunk_index", 0))
  fidx = int(row.get(f"videos/{key}/file_index", 0))
  rel = vp.format(video_key=key, chunk_index=chunk, file_index=fidx, episode_chunk=chunk,
                  episode_index=int(row["episode_index"]))
  path = root / rel
  if not path.exists():
    raise FileNotFoundError(f"video {rel} is missing")
  vinfo = info["features"][key].get("info") or {}
  vfps = float(vinfo.get("video.fps", info["fps"]))
  start = float(row.get(f"videos/{key}/from_timestamp", 0.0) or 0.0)
  idx = np.round((start + ts) * vfps).astype(np.int64)
  w, h, _, _ = C.video_size(path)
  frames, ok = C.read_video_frames(path, idx, S, fit, cal)
  return frames, ok, (w, h)


def _image_frames(t, key, S, fit, cal):
  import cv2
  if key not in t.column_names:
    raise KeyError(f"no column {key!r}")
  vals = t[key].to_pylist()
  out = np.zeros((len(vals), S, S, 3), np.uint8)
  ok = np.zeros(len(vals), bool)
  size = None
  for i, v in enumerate(vals):
    b = v.get("bytes") if isinstance(v, dict) else v
    if not b:
      continue
    img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
      continue
    img = C.orient(img[:, :, ::-1], cal)
    size = (img.shape[1], img.shape[0])
    out[i] = C.fit_square(img, S, fit)
    ok[i] = True
  return out, ok, size
