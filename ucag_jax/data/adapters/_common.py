"""What every adapter shares: camera calibration, the skip report, image fitting, video, FK.

Video is decoded with PyAV (FFmpeg; AV1 through dav1d), images are resized
and still-image bytes decoded with opencv; quaternions go through
``scipy.spatial.transform.Rotation``.

Calibration (given by the user; the public formats do not carry it)::

  {"T_world_base": [[...4x4...]],                # optional, default identity
   "cameras": {"agentview": {"K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]],
                             "width": 128, "height": 128,   # the size K is for
                             "T_world_cam": [[...]]          # or "T_base_cam", or
                             # "T_eef_cam" + "arm": a camera on that arm's end effector
                             "flip_vertical": false, "flip_horizontal": false}}}

Poses are OpenCV-convention (x right, y down, z forward) and ``T_a_b`` maps
b-frame points to frame a; a pose may be one ``(4, 4)`` or a ``(T, 4, 4)``
track. The end-effector frame of ``T_eef_cam`` is (``R_world``, ``p1_world``)
of that arm, as the adapter records them.

Images are fitted to the square side ``S`` (``image_size``): ``"crop"`` (the
default) takes the centred square of side ``min(W, H)`` and resizes it;
``"squash"`` resizes the whole frame. The intrinsics are transformed the same
way (:func:`square_intrinsics`), so ``K`` always describes the stored image.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import pathlib
from typing import Callable, Iterator, Mapping, Optional, Sequence, Union

import numpy as np

from ucag_jax.data import schema

PathLike = Union[str, os.PathLike]
FIT_MODES = ("crop", "squash")


# ---- calibration --------------------------------------------------------------------------------
def _pose(x, what: str) -> Optional[np.ndarray]:
  if x is None:
    return None
  a = np.asarray(x, np.float64)
  if a.shape[-2:] != (4, 4) or a.ndim not in (2, 3):
    raise ValueError(f"{what} must be a (4, 4) pose or a (T, 4, 4) track, got shape {a.shape}")
  if not np.isfinite(a).all():
    raise ValueError(f"{what} has non-finite entries")
  return a


@dataclasses.dataclass(frozen=True)
class CameraCalibration:
  """One camera's intrinsics and pose (exactly one of the three poses).

  Attributes:
    K: ``(3, 3)`` intrinsics for images of ``width`` x ``height`` pixels.
    width, height: the image size ``K`` is for (images of another size are
      rescaled to it first).
    T_world_cam: ``(4, 4)`` or ``(T, 4, 4)`` pose in the world frame.
    T_base_cam: pose in the robot base frame (world = ``T_world_base`` ·).
    T_eef_cam: pose on the end effector of manipulator ``arm`` (a wrist camera).
    arm: 0 (left / single) or 1 (right), for ``T_eef_cam``.
    flip_vertical, flip_horizontal: flip source images first (robosuite
      renders OpenGL images bottom-up: LIBERO / robomimic frames often need
      ``flip_vertical``; LIBERO's both).
  """

  K: np.ndarray
  width: int
  height: int
  T_world_cam: Optional[np.ndarray] = None
  T_base_cam: Optional[np.ndarray] = None
  T_eef_cam: Optional[np.ndarray] = None
  arm: int = 0
  flip_vertical: bool = False
  flip_horizontal: bool = False

  def __post_init__(self):
    K = np.asarray(self.K, np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
      raise ValueError(f"camera K must be a finite (3, 3) matrix with fx, fy > 0, got {K.tolist()}")
    object.__setattr__(self, "K", K)
    poses = [n for n in ("T_world_cam", "T_base_cam", "T_eef_cam") if getattr(self, n) is not None]
    if len(poses) != 1:
      raise ValueError(f"give exactly one of T_world_cam, T_base_cam, T_eef_cam (got {poses or 'none'})")
    for n in poses:
      object.__setattr__(self, n, _pose(getattr(self, n), n))
    if self.T_eef_cam is not None and self.T_eef_cam.ndim != 2:
      raise ValueError("T_eef_cam is a fixed (4, 4) mount pose")
    if int(self.width) <= 0 or int(self.height) <= 0:
      raise ValueError(f"camera width/height must be positive, got {self.width}x{self.height}")
    if self.arm not in (0, 1):
      raise ValueError(f"arm must be 0 or 1, got {self.arm}")

  @property
  def moves(self) -> bool:
    """True if the camera moves (a track with motion, or mounted on an end effector)."""
    if self.T_eef_cam is not None:
      return True
    T = self.T_world_cam if self.T_world_cam is not None else self.T_base_cam
    return T.ndim == 3 and not np.allclose(T, T[:1], atol=1e-9)

  @classmethod
  def from_dict(cls, d: Mapping) -> "CameraCalibration":
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - known
    if unknown:
      raise ValueError(f"unknown camera calibration keys {sorted(unknown)}; known: {sorted(known)}")
    return cls(**dict(d))


@dataclasses.dataclass(frozen=True)
class Calibration:
  """The cameras of a dataset, by name, and the robot base pose.

  Attributes:
    cameras: ``{name: CameraCalibration}``; names as the adapter's format
      calls the camera (robomimic ``agentview``, LeRobot
      ``observation.images.top`` or ``top``).
    T_world_base: ``(4, 4)`` robot base pose in the world frame.
    placeholder: True for :func:`placeholder_calibration` (geometry unknown:
      episodes get ``base_valid`` False).
  """

  cameras: Mapping[str, CameraCalibration]
  T_world_base: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
  placeholder: bool = False

  def __post_init__(self):
    object.__setattr__(self, "T_world_base", _pose(self.T_world_base, "T_world_base"))
    if self.T_world_base.ndim != 2:
      raise ValueError("T_world_base is one (4, 4) pose")
    cams = {}
    for k, v in dict(self.cameras).items():
      cams[k] = v if isinstance(v, CameraCalibration) else CameraCalibration.from_dict(v)
    object.__setattr__(self, "cameras", cams)

  @classmethod
  def from_dict(cls, d: Mapping) -> "Calibration":
    unknown = set(d) - {"cameras", "T_world_base"}
    if unknown:
      raise ValueError(f"unknown calibration keys {sorted(unknown)}; expected 'cameras' and "
                       "optionally 'T_world_base'")
    return cls(cameras=d.get("cameras", {}), T_world_base=d.get("T_world_base", np.eye(4)))

  @classmethod
  def load(cls, path: PathLike) -> "Calibration":
    """Read a calibration JSON file (format in the module docstring)."""
    try:
      return cls.from_dict(json.loads(pathlib.Path(path).read_text()))
    except (OSError, json.JSONDecodeError) as e:
      raise ValueError(f"cannot read calibration {path}: {e}") from None

  def get(self, name: str) -> Optional[CameraCalibration]:
    """The calibration of camera ``name``, also matching a LeRobot key by its last part."""
    if name in self.cameras:
      return self.cameras[name]
    short = name.split(".")[-1]
    return self.cameras.get(short)


def placeholder_calibration(names: Sequence[str], width: int, height: int,
                            fovy_deg: float = 45.0) -> Calibration:
  """Identity poses and a 45° pinhole for ``names``: images only, geometry unknown (base_valid False)."""
  f = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
  K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
  cams = {n: CameraCalibration(K=K, width=width, height=height, T_world_cam=np.eye(4)) for n in names}
  return Calibration(cameras=cams, placeholder=True)


# ---- report -------------------------------------------------------------------------------------
@dataclasses.dataclass
class AdapterReport:
  """What an adapter skipped, masked and noticed (never raised).

  Attributes:
    source: the adapter (``"robomimic"``, ...).
    n_files: input files looked at.
    n_episodes: episodes yielded.
    skipped: ``(kind, name, reason)``; kind is ``"file"``, ``"demo"`` or ``"episode"``.
    masked: ``(episode name, camera, reason)`` of views set invalid (zero images).
    notes: facts about the conversion (e.g. actions that are not joint targets).
  """

  source: str
  n_files: int = 0
  n_episodes: int = 0
  skipped: list = dataclasses.field(default_factory=list)
  masked: list = dataclasses.field(default_factory=list)
  notes: list = dataclasses.field(default_factory=list)

  def skip(self, kind: str, name: str, reason: str) -> None:
    import warnings
    self.skipped.append((kind, str(name), reason))
    warnings.warn(f"{self.source}: skipping {kind} {name}: {reason}", stacklevel=3)

  def mask(self, episode: str, camera: str, reason: str) -> None:
    self.masked.append((str(episode), camera, reason))

  def note(self, text: str) -> None:
    if text not in self.notes:
      self.notes.append(text)

  def count(self, kind: str) -> int:
    return sum(1 for k, _, _ in self.skipped if k == kind)

  @property
  def skipped_names(self) -> list[str]:
    return [n for _, n, _ in self.skipped]

  def summary(self) -> str:
    lines = [f"{self.source}: {self.n_episodes} episodes from {self.n_files} files; "
             f"skipped {len(self.skipped)}, masked views {len(self.masked)}"]
    lines += [f"  skipped {k} {n}: {r}" for k, n, r in self.skipped]
    lines += [f"  masked {c} in {e}: {r}" for e, c, r in self.masked]
    lines += [f"  note: {t}" for t in self.notes]
    return "\n".join(lines)


class EpisodeStream:
  """An iterable of :class:`~ucag_jax.data.schema.Episode` with its report (``.skipped``).

  ``for ep in stream`` runs the adapter; ``stream.skipped`` (also
  ``stream.report``) is the :class:`AdapterReport`, complete once iteration ends.
  """

  def __init__(self, source: str, run: Callable[[AdapterReport], Iterator[schema.Episode]]):
    self.report = AdapterReport(source)
    self._run = run

  @property
  def skipped(self) -> AdapterReport:
    return self.report

  def __iter__(self) -> Iterator[schema.Episode]:
    for ep in self._run(self.report):
      self.report.n_episodes += 1
      yield ep


def find_files(path: PathLike, suffixes: Sequence[str]) -> list[pathlib.Path]:
  """``path`` itself if it is a file, else every file below it with one of ``suffixes`` (sorted)."""
  p = pathlib.Path(path)
  if p.is_file():
    return [p]
  if not p.exists():
    raise FileNotFoundError(f"{p} does not exist")
  return sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in suffixes)


# ---- images -------------------------------------------------------------------------------------
def _check_mode(mode: str) -> None:
  if mode not in FIT_MODES:
    raise ValueError(f"image fit mode must be one of {FIT_MODES}, got {mode!r}")


def fit_square(img: np.ndarray, S: int, mode: str = "crop") -> np.ndarray:
  """``(H, W, C)`` or ``(H, W)`` image -> ``(S, S, ...)``, centre-cropped or squashed (area resampling)."""
  import cv2
  _check_mode(mode)
  H, W = img.shape[:2]
  if mode == "crop" and H != W:
    side = min(H, W)
    y0, x0 = (H - side) // 2, (W - side) // 2
    img = img[y0:y0 + side, x0:x0 + side]
  if img.shape[0] == S and img.shape[1] == S:
    return np.ascontiguousarray(img)
  interp = cv2.INTER_AREA if img.shape[0] > S else cv2.INTER_LINEAR
  return cv2.resize(np.ascontiguousarray(img), (S, S), interpolation=interp)


def square_intrinsics(K: np.ndarray, width: int, height: int, S: int, mode: str = "crop") -> np.ndarray:
  """Intrinsics ``(3, 3)`` of the image :func:`fit_square` makes from a ``width`` x ``height`` one.

  Pixel centres at half-integers, so scaling maps the image edges exactly:
  ``u' = s_x (u - x0)``.
  """
  _check_mode(mode)
  K = np.asarray(K, np.float64)
  if mode == "crop":
    side = min(width, height)
    x0, y0 = (width - side) // 2, (height - side) // 2
    sx = sy = S / side
  else:
    x0 = y0 = 0
    sx, sy = S / width, S / height
  A = np.array([[sx, 0, -sx * x0], [0, sy, -sy * y0], [0, 0, 1.0]])
  return A @ K


def orient(img: np.ndarray, cal: Optional[CameraCalibration]) -> np.ndarray:
  """Apply a calibration's flips to ``(..., H, W, C)`` images."""
  if cal is None:
    return img
  if cal.flip_vertical:
    img = img[..., ::-1, :, :]
  if cal.flip_horizontal:
    img = img[..., :, ::-1, :]
  return img


class VideoError(RuntimeError):
  """A video cannot be opened or decoded."""


def _open_video(path: PathLike):
  """``(container, stream)`` of a video's first video stream (PyAV); raises :class:`VideoError`."""
  import av  # noqa: PLC0415
  try:
    container = av.open(str(path))
  except (av.FFmpegError, OSError, ValueError) as e:
    raise VideoError(f"cannot open video {path} ({type(e).__name__}: {e})") from None
  if not container.streams.video:
    container.close()
    raise VideoError(f"video {path} has no video stream")
  stream = container.streams.video[0]
  stream.thread_type = "AUTO"
  return container, stream


def _stream_fps(stream) -> float:
  rate = stream.average_rate or stream.guessed_rate or stream.base_rate
  return float(rate) if rate else 0.0


def video_size(path: PathLike) -> tuple[int, int, float, int]:
  """``(width, height, fps, frame count)`` of a video (PyAV; count 0 when the file does not say).

  Raises:
    VideoError: the file cannot be opened or reports no size.
  """
  container, stream = _open_video(path)
  try:
    w, h = int(stream.codec_context.width), int(stream.codec_context.height)
    if w <= 0 or h <= 0:
      raise VideoError(f"video {path} reports size {w}x{h}")
    return w, h, _stream_fps(stream), int(stream.frames or 0)
  finally:
    container.close()


def read_video_frames(path: PathLike, indices: np.ndarray, S: int, mode: str = "crop",
                      cal: Optional[CameraCalibration] = None) -> tuple[np.ndarray, np.ndarray]:
  """Decode the frames ``indices`` of a video, fitted to ``S``.

  Decoding is PyAV's (FFmpeg's decoders, dav1d for AV1: LeRobot's default
  codec, which opencv's build cannot decode). A frame's number is its
  presentation time × the stream's frame rate, counted from the stream's
  start; the decoder seeks to the keyframe before the first wanted frame.

  Args:
    path: the video file (any container/codec FFmpeg decodes: mp4 with AV1,
      H.264, MPEG-4, ...).
    indices: ``(N,)`` int frame numbers (0-based; any order, repeats allowed).
    S: output side; mode: see :func:`fit_square`; cal: flips to apply.

  Returns:
    ``rgb (N, S, S, 3)`` uint8 and ``ok (N,)`` bool (False for frames past the
    end or undecodable; their images are zero).

  Raises:
    VideoError: the file cannot be opened.
  """
  import av  # noqa: PLC0415
  idx = np.asarray(indices, np.int64)
  out = np.zeros((len(idx), S, S, 3), np.uint8)
  ok = np.zeros(len(idx), bool)
  want = sorted(set(int(i) for i in idx if i >= 0))
  if not want:
    return out, ok
  container, stream = _open_video(path)
  got: dict[int, np.ndarray] = {}
  try:
    fps = _stream_fps(stream)
    tb = float(stream.time_base) if stream.time_base else 0.0
    if fps <= 0 or tb <= 0:
      raise VideoError(f"video {path} reports no frame rate / time base")
    start = stream.start_time or 0
    targets = set(want)
    if want[0] > 0:
      try:  # to the keyframe at or before the first wanted frame
        container.seek(start + int((want[0] / fps) / tb), stream=stream, backward=True)
      except av.FFmpegError:
        container.seek(0)
    try:
      for frame in container.decode(stream):
        if frame.pts is None:
          continue
        i = int(round((frame.pts - start) * tb * fps))
        if i in targets and i not in got:
          got[i] = fit_square(orient(frame.to_ndarray(format="rgb24"), cal), S, mode)
        if i >= want[-1]:
          break
    except (av.FFmpegError, ValueError):
      pass  # a damaged tail: the frames decoded so far count, the rest stay masked
  finally:
    container.close()
  for n, i in enumerate(idx):
    if int(i) in got:
      out[n] = got[int(i)]
      ok[n] = True
  return out, ok


# ---- camera geometry ----------------------------------------------------------------------------
def se3_inverse(T: np.ndarray) -> np.ndarray:
  """Inverse of ``(..., 4, 4)`` rigid transforms: ``(Rᵀ, -Rᵀ t)``.

  Not ``scipy.spatial.transform.RigidTransform``: that accepts proper rotations
  only, while camera frames met here may be left-handed (a flipped axis) and
  untracked frames are zeros; the closed form inverts any orthonormal block and
  maps zeros to zeros.
  """
  R = np.swapaxes(T[..., :3, :3], -1, -2)
  out = np.zeros_like(T)
  out[..., :3, :3] = R
  out[..., :3, 3] = -np.einsum("...ij,...j->...i", R, T[..., :3, 3])
  out[..., 3, 3] = 1.0
  return out


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
  """``(..., 4)`` quaternions wxyz (normalised here) -> ``(..., 3, 3)`` (``scipy`` ``Rotation``).

  A zero quaternion gives the identity; a non-finite one gives NaN.
  """
  from scipy.spatial.transform import Rotation  # noqa: PLC0415
  q = np.asarray(q, np.float64)
  flat = q.reshape(-1, 4)
  fin = np.isfinite(flat).all(-1)
  good = fin & (np.linalg.norm(np.where(fin[:, None], flat, 0.0), axis=-1) > 1e-12)
  out = np.broadcast_to(np.eye(3), (len(flat), 3, 3)).copy()
  if good.any():
    out[good] = Rotation.from_quat(flat[good][:, [1, 2, 3, 0]]).as_matrix()  # scipy: scalar last
  out[~fin] = np.nan
  return out.reshape(q.shape[:-1] + (3, 3))


def poses(R: np.ndarray, p: np.ndarray) -> np.ndarray:
  """``(..., 3, 3)``, ``(..., 3)`` -> ``(..., 4, 4)``."""
  T = np.zeros(R.shape[:-2] + (4, 4))
  T[..., :3, :3] = R
  T[..., :3, 3] = p
  T[..., 3, 3] = 1.0
  return T


def _track(T: np.ndarray, n: int, what: str) -> np.ndarray:
  if T.ndim == 2:
    return np.broadcast_to(T, (n, 4, 4))
  if T.shape[0] != n:
    raise ValueError(f"{what} track has {T.shape[0]} poses for an episode of {n} frames")
  return T


def camera_geometry(calib: Calibration, names: Sequence[str], n_frames: int, S: int,
                    image_wh: Mapping[str, tuple[int, int]], mode: str = "crop",
                    T_world_eef: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Per-frame camera arrays of an episode.

  Args:
    calib: the calibration; every name in ``names`` must be in it.
    names: ``(K,)`` camera names, in view order.
    n_frames: T.
    S: stored image side.
    image_wh: ``{name: (width, height)}`` of the source images (K is rescaled
      from the calibration's size to this first); missing names use the
      calibration's size.
    mode: image fit mode.
    T_world_eef: ``(T, 2, 4, 4)`` end-effector poses, for ``T_eef_cam`` cameras.

  Returns:
    ``T_world_cam (T, K, 4, 4)``, ``T_base_cam (T, K, 4, 4)``, ``K (T, K, 3, 3)``, float32.
  """
  T, n = n_frames, len(names)
  T_wc = np.zeros((T, n, 4, 4))
  Ks = np.zeros((T, n, 3, 3))
  for k, name in enumerate(names):
    cal = calib.get(name)
    if cal is None:
      raise KeyError(f"camera {name!r} has no calibration (calibrated: {sorted(calib.cameras)})")
    if cal.T_world_cam is not None:
      T_wc[:, k] = _track(cal.T_world_cam, T, f"{name} T_world_cam")
    elif cal.T_base_cam is not None:
      T_wc[:, k] = calib.T_world_base @ _track(cal.T_base_cam, T, f"{name} T_base_cam")
    else:
      if T_world_eef is None:
        raise ValueError(f"camera {name!r} is mounted on an end effector (T_eef_cam) but this "
                         "source has no end-effector poses; give T_world_cam or T_base_cam")
      T_wc[:, k] = T_world_eef[:, cal.arm] @ cal.T_eef_cam
    w, h = image_wh.get(name, (cal.width, cal.height))
    K_src = np.diag([w / cal.width, h / cal.height, 1.0]) @ cal.K
    Ks[:, k] = square_intrinsics(K_src, w, h, S, mode)
  T_bc = se3_inverse(calib.T_world_base)[None, None] @ T_wc
  return T_wc.astype(np.float32), T_bc.astype(np.float32), Ks.astype(np.float32)


def project_px(K: np.ndarray, T_world_cam: np.ndarray, p_world: np.ndarray,
               min_depth_m: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
  """Pixel coordinates of world points (numpy; pixel centres at +0.5).

  Args:
    K: ``(..., 3, 3)``; T_world_cam: ``(..., 4, 4)``; p_world: ``(..., N, 3)``.

  Returns:
    ``uv (..., N, 2)`` and ``in_front (..., N)``.
  """
  T_cw = se3_inverse(np.asarray(T_world_cam, np.float64))
  p = np.einsum("...ij,...nj->...ni", T_cw[..., :3, :3], p_world) + T_cw[..., None, :3, 3]
  z = p[..., 2]
  zs = np.where(np.abs(z) < min_depth_m, np.where(z < 0, -min_depth_m, min_depth_m), z)
  x, y = p[..., 0] / zs, p[..., 1] / zs
  K = np.asarray(K, np.float64)[..., None, :, :]
  uv = np.stack([K[..., 0, 0] * x + K[..., 0, 1] * y + K[..., 0, 2], K[..., 1, 1] * y + K[..., 1, 2]], -1)
  return uv, z > min_depth_m


# ---- kinematics of registered embodiments --------------------------------------------------------
_FK_CHUNK = 64  # frames per jitted call (padded): one compile per embodiment


@functools.lru_cache(maxsize=None)
def _fk_fn(embodiment: str):
  import jax
  from ucag_jax import anchors, translation
  geom = anchors.robot_geometry(embodiment)

  def one(state_80):
    a, T_world_base = anchors.robot_anchors(geom, state_80)
    J = translation.anchor_jacobian(geom.chain, anchors.chain_q(geom, state_80), geom)
    return a.p0, a.p1, a.R, a.gripper, T_world_base, J

  return geom, jax.jit(jax.vmap(one))


def robot_fk(embodiment: str, proprio: np.ndarray) -> dict[str, np.ndarray]:
  """Anchors and Jacobian of a registered embodiment over an episode, in its base frame.

  Args:
    embodiment: registry name.
    proprio: ``(T, 80)`` joint positions in the command layout.

  Returns:
    ``p0, p1 (T, 2, 3)``, ``R (T, 2, 3, 3)``, ``gripper (T, 2)`` (base frame),
    ``J (T, 2, 9, 80)``, ``arm_valid (2,)``, ``command_mask (80,)``; float32.
  """
  geom, fn = _fk_fn(embodiment)
  T = proprio.shape[0]
  n = -(-T // _FK_CHUNK) * _FK_CHUNK
  x = np.zeros((n, 80), np.float32)
  x[:T] = np.nan_to_num(proprio)
  parts = [fn(x[i:i + _FK_CHUNK]) for i in range(0, n, _FK_CHUNK)]
  p0, p1, R, g, T_wb, J = (np.concatenate([np.asarray(p[j]) for p in parts])[:T] for j in range(6))
  T_bw = se3_inverse(T_wb.astype(np.float64))
  to_base = lambda p: np.einsum("tij,taj->tai", T_bw[:, :3, :3], p) + T_bw[:, None, :3, 3]
  R_b = np.einsum("tij,tajk->taik", T_bw[:, :3, :3], R)
  f32 = np.float32
  return dict(p0=to_base(p0).astype(f32), p1=to_base(p1).astype(f32), R=R_b.astype(f32),
              gripper=g.astype(f32), J=J.astype(f32), arm_valid=np.asarray(geom.arm_valid, bool),
              command_mask=np.asarray(geom.command_mask, bool))


def registered(embodiment: str) -> bool:
  from ucag_jax import embodiments
  return embodiment in embodiments.names()


def finite_frames(*arrays: np.ndarray) -> np.ndarray:
  """``(T,)`` bool: frames where every array (leading axis T) is finite."""
  T = arrays[0].shape[0]
  ok = np.ones(T, bool)
  for a in arrays:
    ok &= np.isfinite(np.asarray(a, np.float64).reshape(T, -1)).all(-1)
  return ok
