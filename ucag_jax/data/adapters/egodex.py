"""EgoDex-style egocentric hand recordings as human :class:`~ucag_jax.data.schema.Episode`.

One HDF5 file per recording, next to its video (``<task>/<i>.hdf5`` and
``<task>/<i>.mp4``)::

  transforms/camera            (T, 4, 4) camera pose in the (ARKit) world frame
  camera/intrinsic             (3, 3)    pinhole intrinsics of the video frames
  transforms/<joint>           (T, 4, 4) joint poses, world frame (position = [:3, 3])
  confidences/<joint>          (T,)      tracking confidence in [0, 1] (optional)
  attrs: llm_description, llm_description2, which_llm_description (1 or 2),
         or description        the task text

Joints per hand (``right``/``left`` prefix): ``Hand`` (the wrist),
``ThumbKnuckle``, ``ThumbIntermediateBase``, ``ThumbIntermediateTip``,
``ThumbTip``, and for ``Index``/``Middle``/``Ring``/``Little``:
``<F>FingerKnuckle``, ``<F>FingerIntermediateBase``,
``<F>FingerIntermediateTip``, ``<F>FingerTip`` (plus ``<F>FingerMetacarpal``,
unused). They map to the 21 MediaPipe keypoints in order (:data:`MEDIAPIPE_JOINTS`:
0 wrist; 1–4 thumb CMC, MCP, IP, tip; 5–8 index MCP, PIP, DIP, tip; ...), the
order of the ``human_hand`` embodiment's sites ``kp00``–``kp20``. Some
recordings spell ``Thumb`` as ``Thunmb``; both are accepted.

Per frame the adapter computes the human anchors with
:func:`ucag_jax.anchors.human_anchors` (p0 = wrist, p1 = thumb–index tip
midpoint, R the hand frame, γ from the tip distance) in the world frame, the
OpenCV camera pose ``T_world_cam`` (ARKit cameras look along -z with y up:
``T_world_cv = T_world_arkit · diag(1, -1, -1, 1)``; ``camera_convention=
"auto"`` picks whichever puts the wrist in front of the camera), the
keypoints in the camera frame and their pixels at the stored image size.
Domain ``"human"``: no commands, no proprioception, no robot base, no ``J``.
Frames whose wrist confidence is below the threshold are untracked
(``frame_valid`` and every channel False). Video frames come from the
sibling mp4 (opencv), else ``rgb`` is None.
"""

from __future__ import annotations

import functools
import pathlib
from typing import Iterator, Optional

import h5py
import numpy as np

from ucag_jax.data import schema
from ucag_jax.data.adapters import _common as C

FINGERS = ("Index", "Middle", "Ring", "Little")
CONVENTIONS = ("auto", "arkit", "opencv")
_ARKIT_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
_CHUNK = 128  # frames per jitted anchor call (padded)


def mediapipe_joints(side: str) -> tuple[str, ...]:
  """EgoDex joint names of one hand (``"right"`` / ``"left"``) in MediaPipe keypoint order (21)."""
  if side not in ("right", "left"):
    raise ValueError(f"hand must be 'right' or 'left', got {side!r}")
  names = [f"{side}Hand"] + [f"{side}Thumb{p}" for p in ("Knuckle", "IntermediateBase",
                                                          "IntermediateTip", "Tip")]
  for fg in FINGERS:
    names += [f"{side}{fg}Finger{p}" for p in ("Knuckle", "IntermediateBase", "IntermediateTip", "Tip")]
  return tuple(names)


MEDIAPIPE_JOINTS = {s: mediapipe_joints(s) for s in ("right", "left")}


def _lookup(group, name: str) -> Optional[str]:
  if name in group:
    return name
  alt = name.replace("Thumb", "Thunmb")
  return alt if alt in group else None


@functools.lru_cache(maxsize=None)
def _anchor_fn(grip_closed_m: float, grip_open_m: float):
  import jax
  from ucag_jax import anchors
  return jax.jit(jax.vmap(lambda kp: anchors.human_anchors(kp, grip_closed_m, grip_open_m)))


def hand_anchors(kp_world: np.ndarray, grip_closed_m: float = 0.015, grip_open_m: float = 0.09):
  """:func:`~ucag_jax.anchors.human_anchors` over frames: ``(T, 21, 3)`` -> p0, p1 ``(T, 3)``, R ``(T, 3, 3)``, γ ``(T,)``."""
  fn = _anchor_fn(float(grip_closed_m), float(grip_open_m))
  T = kp_world.shape[0]
  n = -(-T // _CHUNK) * _CHUNK
  x = np.zeros((n, 21, 3), np.float32)
  x[:T] = np.nan_to_num(kp_world)
  x[T:] = x[T - 1] if T else 0.0
  outs = [fn(x[i:i + _CHUNK]) for i in range(0, n, _CHUNK)]
  return tuple(np.concatenate([np.asarray(o[j]) for o in outs])[:T] for j in range(4))


def _text(attrs, key) -> str:
  if key not in attrs:
    return ""
  v = attrs[key]
  if isinstance(v, bytes):
    v = v.decode("utf-8", "replace")
  elif isinstance(v, np.ndarray):
    v = v.item() if v.size == 1 else ""
    v = v.decode("utf-8", "replace") if isinstance(v, bytes) else v
  return str(v).strip()


def instruction_of(attrs, task: str) -> str:
  """The task text of a recording: the LLM description it selects, else ``description``, else the task."""
  which = _text(attrs, "which_llm_description")
  first, second = _text(attrs, "llm_description"), _text(attrs, "llm_description2")
  if which.strip() in ("2", "2.0") and second:
    return second
  return first or _text(attrs, "description") or task.replace("_", " ")


def iter_episodes(path, *, hand: str = "right", image_size: int = 64, fit: str = "crop",
                  camera_convention: str = "auto", confidence_threshold: float = 0.5, stride: int = 1,
                  fps: float = 30.0, grip_closed_m: float = 0.015, grip_open_m: float = 0.09,
                  max_files: Optional[int] = None) -> C.EpisodeStream:
  """Episodes of one EgoDex HDF5 file or of every ``*.hdf5`` below a folder.

  Args:
    path: a file or a folder (searched recursively).
    hand: ``"right"`` or ``"left"``: the hand whose anchors and keypoints are
      recorded (manipulator 0 of the ``human_hand`` embodiment).
    image_size: stored side S; fit: ``"crop"`` or ``"squash"``.
    camera_convention: ``"arkit"``, ``"opencv"``, or ``"auto"`` (per file).
    confidence_threshold: minimum joint confidence of a tracked joint.
    stride: keep every ``stride``-th frame (fps divides accordingly).
    fps: the recording rate (EgoDex: 30 Hz).
    grip_closed_m, grip_open_m: thumb–index distances of γ = 0 and 1.
    max_files: stop after this many files.

  Returns:
    an :class:`~ucag_jax.data.adapters.EpisodeStream` (``.skipped`` after iterating).
  """
  joints = mediapipe_joints(hand)
  C._check_mode(fit)
  if camera_convention not in CONVENTIONS:
    raise ValueError(f"camera_convention must be one of {CONVENTIONS}, got {camera_convention!r}")
  if int(stride) < 1:
    raise ValueError(f"stride must be >= 1, got {stride}")
  files = C.find_files(path, (".hdf5", ".h5"))

  def run(report: C.AdapterReport) -> Iterator[schema.Episode]:
    counts = {"arkit": 0, "opencv": 0}
    for fpath in files[:max_files]:
      report.n_files += 1
      try:
        ep, conv = _file_episode(fpath, joints, image_size, fit, camera_convention,
                                 confidence_threshold, int(stride), fps, grip_closed_m, grip_open_m,
                                 report)
      except Exception as e:
        report.skip("file", str(fpath), f"{type(e).__name__}: {e}")
        continue
      counts[conv] += 1
      yield ep
    for conv, n in counts.items():
      if n:
        report.note(f"{n} file(s) with {conv}-convention camera poses"
                    + (" (converted: T_world_cv = T_world_arkit diag(1, -1, -1, 1))" if conv == "arkit" else ""))

  return C.EpisodeStream("egodex", run)


def _file_episode(fpath: pathlib.Path, joints, S, fit, convention, thr, stride, fps, g0, g1, report):
  try:
    f = h5py.File(fpath, "r")
  except Exception as e:
    raise IOError(f"not a readable HDF5 file ({type(e).__name__}: {e})") from None
  with f:
    if "transforms" not in f or "camera" not in f["transforms"]:
      raise KeyError("no transforms/camera (camera poses): the recording has no camera")
    if "camera/intrinsic" not in f:
      raise KeyError("no camera/intrinsic")
    T_raw = np.asarray(f["transforms/camera"][()], np.float64)
    if T_raw.ndim != 3 or T_raw.shape[1:] != (4, 4):
      raise ValueError(f"transforms/camera has shape {T_raw.shape}, expected (T, 4, 4)")
    K_src = np.asarray(f["camera/intrinsic"][()], np.float64)
    if K_src.shape != (3, 3) or not np.isfinite(K_src).all() or K_src[0, 0] <= 0:
      raise ValueError(f"camera/intrinsic is not a valid (3, 3) pinhole matrix: {K_src.tolist()}")
    n_all = T_raw.shape[0]
    frames = np.arange(0, n_all, stride)
    T = len(frames)
    if T < 1:
      raise ValueError("no frames")
    tg = f["transforms"]
    missing = [j for j in joints if _lookup(tg, j) is None]
    if missing:
      raise KeyError(f"missing hand joints {missing}")
    kp = np.zeros((T, 21, 3))
    for i, j in enumerate(joints):
      d = tg[_lookup(tg, j)]
      if d.shape != (n_all, 4, 4):
        raise ValueError(f"transforms/{j} has shape {d.shape}, expected ({n_all}, 4, 4)")
      kp[:, i] = np.asarray(d[()], np.float64)[frames, :3, 3]
    conf = np.ones((T, 21))
    if "confidences" in f:
      cg = f["confidences"]
      for i, j in enumerate(joints):
        k = _lookup(cg, j)
        if k is not None and cg[k].shape == (n_all,):
          conf[:, i] = np.asarray(cg[k][()], np.float64)[frames]
    attrs = dict(f.attrs)
  T_raw = T_raw[frames]
  task = fpath.parent.name
  instruction = instruction_of(attrs, task)

  kp_ok = np.isfinite(kp).all(-1)  # (T, 21)
  tracked = (conf[:, 0] >= thr) & kp_ok[:, 0] & np.isfinite(T_raw).reshape(T, -1).all(-1)
  # Convention: the wrist must be in front of the camera (z > 0 in OpenCV axes).
  conv = convention
  if conv == "auto":
    T_cr = C.se3_inverse(np.nan_to_num(T_raw))
    z = np.einsum("tj,tj->t", T_cr[:, 2, :3], np.nan_to_num(kp[:, 0])) + T_cr[:, 2, 3]
    zs = z[tracked] if tracked.any() else z
    conv = "arkit" if np.median(zs) < 0 else "opencv"
  T_wc = np.nan_to_num(T_raw) @ (_ARKIT_TO_CV if conv == "arkit" else np.eye(4))

  # Video.
  mp4 = fpath.with_suffix(".mp4")
  rgb = None
  view_ok = np.ones(T, bool)
  name = str(fpath)
  W, H = int(round(2 * K_src[0, 2])), int(round(2 * K_src[1, 2]))
  if mp4.exists():
    try:
      W, H, _, _ = C.video_size(mp4)
      frames_rgb, ok = C.read_video_frames(mp4, frames, S, fit)
      rgb = frames_rgb[:, None]
      view_ok = ok
      if not ok.all():
        report.mask(name, "ego", f"{int((~ok).sum())} of {T} video frames missing or undecodable")
    except C.VideoError as e:
      report.mask(name, "ego", str(e))
      view_ok = np.zeros(T, bool)
      rgb = np.zeros((T, 1, S, S, 3), np.uint8)
  K_S = C.square_intrinsics(K_src, W, H, S, fit)

  p0, p1, R, gamma = hand_anchors(kp, g0, g1)
  tips = (conf[:, 4] >= thr) & (conf[:, 8] >= thr) & kp_ok[:, 4] & kp_ok[:, 8]
  palm = (conf[:, [5, 9, 17]] >= thr).all(-1) & kp_ok[:, [0, 5, 9, 17]].all(-1)
  ch = np.zeros((T, 2, 3), bool)
  ch[:, 0, 0] = tracked & tips
  ch[:, 0, 1] = tracked & palm
  ch[:, 0, 2] = tracked & tips
  frame_valid = tracked.copy()

  kp_f = np.nan_to_num(kp)
  T_cw = C.se3_inverse(T_wc)
  kp_cam = np.einsum("tij,tnj->tni", T_cw[:, :3, :3], kp_f) + T_cw[:, None, :3, 3]
  px, _ = C.project_px(np.broadcast_to(K_S, (T, 3, 3)), T_wc, kp_f)

  f32 = np.float32
  two = lambda x: np.stack([x, x], axis=1)
  meta = schema.EpisodeMeta(
      embodiment="human_hand", domain="human", task=task, instruction=instruction, source="egodex",
      fps=float(fps) / stride, camera_names=("ego",), camera_moves=True, success=True, seed=-1,
      image_size=S)
  ep = schema.Episode(
      meta=meta, proprio=np.zeros((T, 80), f32), proprio_mask=np.zeros(80, bool),
      command=np.zeros((T, 80), f32), command_mask=np.zeros(80, bool),
      p0_world=two(np.nan_to_num(p0)).astype(f32), p1_world=two(np.nan_to_num(p1)).astype(f32),
      R_world=two(np.nan_to_num(R)).astype(f32), gripper=two(np.nan_to_num(gamma)).astype(f32),
      arm_valid=np.array([True, False]), channel_valid=ch, T_world_cam=T_wc[:, None].astype(f32),
      T_base_cam=np.broadcast_to(np.eye(4, dtype=f32), (T, 1, 4, 4)).copy(), base_valid=np.array(False),
      K=np.broadcast_to(K_S.astype(f32), (T, 1, 3, 3)).copy(), view_valid=view_ok[:, None].copy(),
      J=np.zeros((T, 2, 9, 80), f32), J_valid=np.array(False), frame_valid=frame_valid, rgb=rgb,
      keypoints_cam=kp_cam.astype(f32), keypoints_px=np.nan_to_num(px).astype(f32))
  return schema.validate_episode(ep, where=name), conv

