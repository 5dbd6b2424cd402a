"""The episode record and the training batch: the two data contracts of the library.

An :class:`Episode` is one demonstration as every source produces it (the
simulator's scripted experts, synthetic human-hand demonstrations, and the
adapters for public datasets) and as :mod:`ucag_jax.data.store` writes it. A
:class:`Batch` is what :mod:`ucag_jax.data.loader` makes of windows of
episodes and what the policy and the losses consume: fixed shapes, every
unavailable label zero and masked.

Frames and units: positions in metres, angles in radians, quaternions wxyz,
camera poses in the OpenCV convention (x right, y down, z forward),
``T_a_b`` maps points of frame b into frame a. Intrinsics are for the stored
image side ``image_size``.

Shapes: T frames, K camera views, S image side, nq joint positions,
M mocap bodies, L instruction bytes.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Optional

import numpy as np

from ucag_jax import _pytree
from ucag_jax import families
from ucag_jax import layout

#: Domains of the data mixture (the paper's Table 1 rows): a family of bodies.
DOMAINS = ("single_arm", "bimanual", "humanoid", "human")
#: Registry family → data domain (a view of ``families.Family.domain``; prefer
#: ``embodiments.get(name).family_record.domain``).
FAMILY_DOMAIN = types.MappingProxyType({name: f.domain for name, f in families.FAMILIES.items()})
#: Sources an episode can come from.
SOURCES = ("sim", "robomimic", "lerobot", "egodex")
#: Anchor channels of ``channel_valid``: xyz (needs depth / 3-D), rotation, gripper openness.
CHANNELS = ("xyz", "rot", "gripper")
#: Instruction bytes kept by the batch (UTF-8, truncated, zero-padded).
TEXT_BYTES = 96


def domain_index(domain: str) -> int:
  """Index of ``domain`` in :data:`DOMAINS`; unknown names raise listing the known ones."""
  try:
    return DOMAINS.index(domain)
  except ValueError:
    raise ValueError(f"unknown domain {domain!r}; expected one of {DOMAINS}") from None


@dataclasses.dataclass(frozen=True)
class EpisodeMeta:
  """What an episode is (host-side, stored as attributes).

  Attributes:
    embodiment: registry name (``"panda"``, ``"human_hand"``, ...) or a name the
      adapter chose for an external body.
    domain: one of :data:`DOMAINS`.
    task: task name (``"pick_cube"``); free text for external data.
    instruction: the instruction used for the episode.
    paraphrases: other phrasings of the same instruction (training-time sampling).
    source: one of :data:`SOURCES`.
    fps: frames per second of the arrays (the simulator's control rate).
    camera_names: ``(K,)`` names of the views.
    camera_moves: True if any camera moves relative to the robot base / world.
    success: the demonstration reached its goal (failed expert episodes are
      counted by the generator and never stored).
    seed: the seed that produced it (simulated), -1 otherwise.
    image_size: side S of the stored images and of the intrinsics ``K``.
    named_objects: scene objects the instruction names, the one acted on first
      (``Task.named_objects``; the grounding target); empty when unknown.
  """

  embodiment: str
  domain: str
  task: str
  instruction: str
  paraphrases: tuple[str, ...] = ()
  source: str = "sim"
  fps: float = 20.0
  camera_names: tuple[str, ...] = ()
  camera_moves: bool = False
  success: bool = True
  seed: int = -1
  image_size: int = 64
  named_objects: tuple[str, ...] = ()

  def __post_init__(self):
    domain_index(self.domain)
    if self.source not in SOURCES:
      raise ValueError(f"unknown source {self.source!r}; expected one of {SOURCES}")


@dataclasses.dataclass(frozen=True)
class Episode:
  """One demonstration: numpy arrays over T frames (host-side).

  Required arrays:
    proprio: ``(T, 80)`` float32 joint positions in the command layout;
      proprio_mask ``(80,)`` bool (all False for a human hand).
    command: ``(T, 80)`` float32 joint targets sent at each frame;
      command_mask ``(80,)`` bool (all False when there are no commands).
    p0_world, p1_world: ``(T, 2, 3)`` float32 anchors per manipulator (left,
      right; a single arm or one hand uses index 0), world frame (m).
    R_world: ``(T, 2, 3, 3)`` float32 manipulator frames.
    gripper: ``(T, 2)`` float32 openness γ in [0, 1].
    arm_valid: ``(2,)`` bool, manipulators present.
    channel_valid: ``(T, 2, 3)`` bool per frame and arm for :data:`CHANNELS`
      (no depth ⇒ xyz False; an untracked frame ⇒ all False).
    T_world_cam: ``(T, K, 4, 4)`` float32 camera poses.
    T_base_cam: ``(T, K, 4, 4)`` float32 camera poses in the robot base frame;
      base_valid ``()`` bool (False when there is no robot base, e.g. a hand).
    K: ``(T, K, 3, 3)`` float32 intrinsics at ``meta.image_size``.
    view_valid: ``(T, K)`` bool, views that exist at each frame.
    J: ``(T, 2, 9, 80)`` float32 anchor Jacobian in the base frame (see
      :func:`ucag_jax.translation.anchor_jacobian`); J_valid ``()`` bool.
    frame_valid: ``(T,)`` bool, frames whose labels can be used.

  Optional arrays (None when the source lacks them):
    rgb: ``(T, K, S, S, 3)`` uint8; depth_m ``(T, K, S, S)`` float32.
    qpos: ``(T, nq)`` float64 simulator state, with mocap_pos ``(T, M, 3)`` and
      mocap_quat ``(T, M, 4)`` (so any view can be re-rendered).
    keypoints_cam: ``(T, 21, 3)`` float32 hand keypoints in the frame of view
      0, as a 3-D hand tracker returns them; keypoints_px ``(T, 21, 2)`` float32
      their pixel coordinates in view 0.
  """

  meta: EpisodeMeta
  proprio: np.ndarray
  proprio_mask: np.ndarray
  command: np.ndarray
  command_mask: np.ndarray
  p0_world: np.ndarray
  p1_world: np.ndarray
  R_world: np.ndarray
  gripper: np.ndarray
  arm_valid: np.ndarray
  channel_valid: np.ndarray
  T_world_cam: np.ndarray
  T_base_cam: np.ndarray
  base_valid: np.ndarray
  K: np.ndarray
  view_valid: np.ndarray
  J: np.ndarray
  J_valid: np.ndarray
  frame_valid: np.ndarray
  rgb: Optional[np.ndarray] = None
  depth_m: Optional[np.ndarray] = None
  qpos: Optional[np.ndarray] = None
  mocap_pos: Optional[np.ndarray] = None
  mocap_quat: Optional[np.ndarray] = None
  keypoints_cam: Optional[np.ndarray] = None
  keypoints_px: Optional[np.ndarray] = None

  @property
  def length(self) -> int:
    """Number of frames T."""
    return int(self.proprio.shape[0])

  @property
  def n_views(self) -> int:
    """Number of camera views K."""
    return int(self.T_world_cam.shape[1])

  def arrays(self) -> dict[str, np.ndarray]:
    """Every array field that is present, by name."""
    return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
            if f.name != "meta" and getattr(self, f.name) is not None}

  def replace(self, **kw) -> "Episode":
    return dataclasses.replace(self, **kw)


#: Per-field shape, with symbols: "T" frames, "K" views, "S" image side, "nq", "M", or ints.
EPISODE_SHAPES: dict[str, tuple] = {
    "proprio": ("T", 80), "proprio_mask": (80,), "command": ("T", 80), "command_mask": (80,),
    "p0_world": ("T", 2, 3), "p1_world": ("T", 2, 3), "R_world": ("T", 2, 3, 3), "gripper": ("T", 2),
    "arm_valid": (2,), "channel_valid": ("T", 2, 3), "T_world_cam": ("T", "K", 4, 4),
    "T_base_cam": ("T", "K", 4, 4), "base_valid": (), "K": ("T", "K", 3, 3), "view_valid": ("T", "K"),
    "J": ("T", 2, 9, 80), "J_valid": (), "frame_valid": ("T",), "rgb": ("T", "K", "S", "S", 3),
    "depth_m": ("T", "K", "S", "S"), "qpos": ("T", "nq"), "mocap_pos": ("T", "M", 3),
    "mocap_quat": ("T", "M", 4), "keypoints_cam": ("T", 21, 3), "keypoints_px": ("T", 21, 2),
}
#: Fields stored as bool.
BOOL_FIELDS = ("proprio_mask", "command_mask", "arm_valid", "channel_valid", "base_valid", "view_valid",
               "J_valid", "frame_valid")
#: Float fields that must be finite wherever their frame is valid.
FINITE_FIELDS = ("proprio", "command", "p0_world", "p1_world", "R_world", "gripper", "T_world_cam",
                 "T_base_cam", "K", "J")


class EpisodeError(ValueError):
  """An episode violates the schema (the message says which field and how)."""


def validate_episode(ep: Episode, where: str = "episode") -> Episode:
  """Check shapes, dtypes and finiteness; raise :class:`EpisodeError` naming the field.

  Args:
    ep: the episode.
    where: a label for messages (a path, a shard and key).

  Returns:
    ``ep`` unchanged (so it can be used inline).
  """
  if not isinstance(ep.meta, EpisodeMeta):
    raise EpisodeError(f"{where}: meta must be an EpisodeMeta, got {type(ep.meta).__name__}")
  T = ep.length
  if T < 1:
    raise EpisodeError(f"{where}: episode has no frames")
  sym: dict[str, int] = {"T": T, "K": ep.n_views, "S": int(ep.meta.image_size)}
  if ep.qpos is not None:
    sym["nq"] = int(ep.qpos.shape[-1])
  if ep.mocap_pos is not None:
    sym["M"] = int(ep.mocap_pos.shape[-2])
  for name, arr in ep.arrays().items():
    want = tuple(sym.get(s, s) if isinstance(s, str) else s for s in EPISODE_SHAPES[name])
    if tuple(np.shape(arr)) != want:
      raise EpisodeError(f"{where}: {name} has shape {tuple(np.shape(arr))}, expected {want} "
                         f"(T={T}, K={ep.n_views}, S={ep.meta.image_size})")
    if name in BOOL_FIELDS and np.asarray(arr).dtype != np.bool_:
      raise EpisodeError(f"{where}: {name} must be bool, got {np.asarray(arr).dtype}")
  if ep.rgb is not None and ep.rgb.dtype != np.uint8:
    raise EpisodeError(f"{where}: rgb must be uint8, got {ep.rgb.dtype}")
  valid = np.asarray(ep.frame_valid, bool)
  for name in FINITE_FIELDS:
    arr = np.asarray(getattr(ep, name))
    if arr.ndim and arr.shape[0] == T:
      bad = ~np.isfinite(arr[valid]).reshape(int(valid.sum()), -1).all(-1) if valid.any() else np.zeros(0, bool)
      if bad.any():
        frame = int(np.flatnonzero(valid)[np.argmax(bad)])
        raise EpisodeError(f"{where}: {name} is not finite at valid frame {frame}; mark the frame "
                           "invalid (frame_valid) or fix the source")
  return ep


def text_bytes(text: str, n: int = TEXT_BYTES) -> tuple[np.ndarray, np.ndarray]:
  """UTF-8 bytes of ``text``, truncated/zero-padded to ``n``: ``(n,) uint8`` and ``(n,) bool`` mask."""
  b = np.frombuffer(text.encode("utf-8")[:n], np.uint8)
  out = np.zeros(n, np.uint8)
  out[:b.size] = b
  return out, np.arange(n) < b.size


@_pytree.dataclass
class Batch:
  """A fixed-shape training batch (leading axis B), ready for ``jit``.

  Attributes:
    rgb: ``(B, K, S, S, 3)`` uint8 view slots; view_mask ``(B, K)`` bool.
    text: ``(B, L)`` uint8 instruction bytes; text_mask ``(B, L)`` bool.
    proprio: ``(B, 80)`` float32 joint positions; proprio_mask ``(B, 80)`` bool.
    g: ``(B, H, 30)`` float32 camera-centric motion targets (camera of view 0);
      g_mask ``(B, H, 30)`` bool.
    cmd: ``(B, H, 80)`` float32 command targets; cmd_mask ``(B, H, 80)`` bool.
    state: ``(B, 80)`` float32 translator reference state (joint positions at t).
    T_base_cam: ``(B, 4, 4)`` float32 pose of view 0's camera in the base frame.
    J: ``(B, 2, 9, 80)`` float32 anchor Jacobian at t.
    geo_valid: ``(B,)`` bool, ``T_base_cam`` and ``J`` exist (robots).
    slot_mask: ``(B, 80)`` bool command slots of the sample's embodiment.
    hand_open, hand_closed: ``(B, 80)`` float32 hand-joint values of the
      sample's embodiment at γ = 1 / γ = 0 (``anchors.hand_maps``); zero
      outside its hand slots and for embodiments the registry does not know.
    anchor_px: ``(B, K, 2, 2, 2)`` float32 pixel coordinates (u, v) of p0, p1
      of each arm in each view at t, divided by S (in [0, 1]); anchor_px_mask
      ``(B, K, 2, 2)`` bool (False behind the camera, outside the image, or
      without 3-D labels).
    target_px: ``(B, K, 2)`` float32 pixel position (u, v) / S of the
      instruction's named object (``EpisodeMeta.named_objects[0]``: its
      centre) in each view at t; target_cam ``(B, K, 3)`` float32 its position
      in that view's camera frame (m); target_mask ``(B, K)`` bool (False
      without a named object or state, behind the camera or outside the image).
    goal_px, goal_cam, goal_mask: the same for the instruction's second named
      object (``EpisodeMeta.named_objects[1]``: where the first one goes, e.g.
      the plate or the lower cube); goal_mask False for tasks that name one.
    domain: ``(B,)`` int32 index into :data:`DOMAINS`.
    sample_valid: ``(B,)`` bool (False for padding samples).
    weight: ``(B,)`` float32 per-sample loss weight (decision frames weigh
      more; 0 for padding).
  """

  rgb: np.ndarray
  view_mask: np.ndarray
  text: np.ndarray
  text_mask: np.ndarray
  proprio: np.ndarray
  proprio_mask: np.ndarray
  g: np.ndarray
  g_mask: np.ndarray
  cmd: np.ndarray
  cmd_mask: np.ndarray
  state: np.ndarray
  T_base_cam: np.ndarray
  J: np.ndarray
  geo_valid: np.ndarray
  slot_mask: np.ndarray
  hand_open: np.ndarray
  hand_closed: np.ndarray
  anchor_px: np.ndarray
  anchor_px_mask: np.ndarray
  target_px: np.ndarray
  target_cam: np.ndarray
  target_mask: np.ndarray
  goal_px: np.ndarray
  goal_cam: np.ndarray
  goal_mask: np.ndarray
  domain: np.ndarray
  sample_valid: np.ndarray
  weight: np.ndarray


def batch_shapes(batch_size: int, n_views: int, image_size: int, horizon: int = layout.HORIZON,
                 text_len: int = TEXT_BYTES) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
  """Shape and dtype of every :class:`Batch` field."""
  B, K, S, H = batch_size, n_views, image_size, horizon
  f32, b1 = np.dtype(np.float32), np.dtype(bool)
  return {
      "rgb": ((B, K, S, S, 3), np.dtype(np.uint8)), "view_mask": ((B, K), b1),
      "text": ((B, text_len), np.dtype(np.uint8)), "text_mask": ((B, text_len), b1),
      "proprio": ((B, layout.COMMAND_DIM), f32), "proprio_mask": ((B, layout.COMMAND_DIM), b1),
      "g": ((B, H, layout.MOTION_DIM), f32), "g_mask": ((B, H, layout.MOTION_DIM), b1),
      "cmd": ((B, H, layout.COMMAND_DIM), f32), "cmd_mask": ((B, H, layout.COMMAND_DIM), b1),
      "state": ((B, layout.COMMAND_DIM), f32), "T_base_cam": ((B, 4, 4), f32),
      "J": ((B, 2, 9, layout.COMMAND_DIM), f32), "geo_valid": ((B,), b1),
      "slot_mask": ((B, layout.COMMAND_DIM), b1), "hand_open": ((B, layout.COMMAND_DIM), f32),
      "hand_closed": ((B, layout.COMMAND_DIM), f32), "anchor_px": ((B, K, 2, 2, 2), f32),
      "anchor_px_mask": ((B, K, 2, 2), b1), "target_px": ((B, K, 2), f32), "target_cam": ((B, K, 3), f32),
      "target_mask": ((B, K), b1), "goal_px": ((B, K, 2), f32), "goal_cam": ((B, K, 3), f32),
      "goal_mask": ((B, K), b1), "domain": ((B,), np.dtype(np.int32)), "sample_valid": ((B,), b1),
      "weight": ((B,), f32),
  }


def empty_batch(batch_size: int, n_views: int, image_size: int, horizon: int = layout.HORIZON) -> Batch:
  """A batch of the given sizes with every entry zero / masked (padding; shape templates)."""
  return Batch(**{k: np.zeros(s, d) for k, (s, d) in batch_shapes(batch_size, n_views, image_size,
                                                                 horizon).items()})


def check_batch(batch: Batch) -> Batch:
  """Raise ``ValueError`` naming the field if ``batch`` is not self-consistent with its rgb shape."""
  B, K, S = np.shape(batch.rgb)[:3]
  H = np.shape(batch.g)[1]
  for k, (shape, dtype) in batch_shapes(B, K, S, H, np.shape(batch.text)[1]).items():
    x = getattr(batch, k)
    if tuple(np.shape(x)) != shape:
      raise ValueError(f"Batch.{k} has shape {tuple(np.shape(x))}, expected {shape}")
    if np.dtype(x.dtype) != dtype:
      raise ValueError(f"Batch.{k} has dtype {x.dtype}, expected {dtype}")
  return batch
