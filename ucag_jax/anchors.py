"""Semantic anchors p0 / p1 and the camera-centric motion chunk.

Robot anchors come from forward kinematics of a registered embodiment; human
anchors from the 21 MediaPipe hand keypoints. :func:`motion_chunk` turns
anchor tracks and camera poses into the ``(H, 30)`` target ``g`` and its
``(H, 30)`` mask (layout in :mod:`ucag_jax.layout`).

Frames. ``*_world`` is the simulator's (or dataset's) world frame,
``T_world_cam`` an OpenCV-convention camera pose. Motion in a chunk starting
at frame t is expressed in the camera frame *at t* (``c_t``): displacements
``Δp = p_{c_t}(t+h) - p_{c_t}(t)``, the in-plane rotation Δψ is the twist
about ``c_t``'s optical axis of the manipulator frame's rotation since t, and
the camera block is the pose of the camera at t+h relative to ``c_t``. This is
what ``translate`` inverts with the current ``T_base_cam``.

Human keypoints (MediaPipe order): 0 wrist; 1–4 thumb CMC, MCP, IP, tip;
5–8 index MCP, PIP, DIP, tip; 9–12 middle; 13–16 ring; 17–20 pinky.
"""

from __future__ import annotations

from typing import Union

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax import layout
from ucag_jax.embodiments import registry

# Canonical site order of an anchor chain: base, then (p0, p1, frame) per arm.
SITE_BASE = 0


def site_p0(m: int) -> int:
  return 1 + 3 * m


def site_p1(m: int) -> int:
  return 2 + 3 * m


def site_frame(m: int) -> int:
  return 3 + 3 * m


# Default thumb–index distances (m) for human openness γ (adult hand).
HUMAN_GRIP_CLOSED_M = 0.015
HUMAN_GRIP_OPEN_M = 0.09


@_pytree.dataclass
class RobotGeometry:
  """Per-embodiment arrays that anchors and translation need (stackable).

  Attributes:
    chain: anchor chain with sites ``[base, p0_L, p1_L, frame_L, p0_R, p1_R,
      frame_R]`` (a one-arm body repeats its arm in the R sites).
    arm_valid: ``(2,)`` bool, which manipulators exist.
    q_slot: ``(J,)`` int32 command slot of each chain joint (-1: none).
    q_to_slot: ``(J, 80)`` float one-hot of ``q_slot``.
    q_default: ``(J,)`` value used for chain joints without a slot.
    command_mask: ``(80,)`` bool slots that exist (``layout.command_mask``).
    slot_qpos_adr: ``(80,)`` int32 model qpos address of each valid slot.
    hand_slot: ``(2, 80)`` bool, the hand/gripper slots of each manipulator.
    hand_open, hand_closed: ``(80,)`` joint values at γ = 1 and γ = 0.
    q_lo, q_hi: ``(80,)`` joint limits (-inf/inf where unlimited or unused).
    name: static embodiment name ("" after stacking).
  """

  chain: kinematics.Chain
  arm_valid: jax.Array
  q_slot: jax.Array
  q_to_slot: jax.Array
  q_default: jax.Array
  command_mask: jax.Array
  slot_qpos_adr: jax.Array
  hand_slot: jax.Array
  hand_open: jax.Array
  hand_closed: jax.Array
  q_lo: jax.Array
  q_hi: jax.Array
  name: str = _pytree.static_field(default="")


EmbodimentLike = Union[str, registry.Embodiment, RobotGeometry]


def _get_embodiment(e) -> registry.Embodiment:
  from ucag_jax import embodiments
  return embodiments.get(e) if isinstance(e, str) else e


def anchor_site_names(emb: registry.Embodiment, prefix: str = "") -> tuple[str, ...]:
  """Site names in the canonical anchor order (see :class:`RobotGeometry`)."""
  arms = list(emb.manipulators) + [emb.manipulators[0]] * (2 - len(emb.manipulators))
  names = [emb.base_site]
  for m in arms:
    names += [m.p0_site, m.p1_site, m.rot_site]
  return tuple(prefix + n for n in names)


def hand_maps(embodiment: Union[str, registry.Embodiment]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """The γ → hand-joint map of an embodiment, in the command layout (no model is loaded).

  Returns:
    ``hand_slot (2, 80)`` bool (the hand slots of each manipulator),
    ``hand_open (80,)`` and ``hand_closed (80,)`` float64 joint values at γ = 1
    and γ = 0 (zero outside the hand slots).
  """
  emb = _get_embodiment(embodiment)
  hand_slot = np.zeros((2, layout.COMMAND_DIM), bool)
  h_open = np.zeros(layout.COMMAND_DIM)
  h_closed = np.zeros(layout.COMMAND_DIM)
  for m, (side, man) in enumerate(zip(("left", "right"), emb.manipulators)):
    start = layout.CMD_BLOCKS[f"{side}_hand"].start
    for i in range(len(man.hand_joints)):
      hand_slot[m, start + i] = True
      h_open[start + i] = man.hand_open[i]
      h_closed[start + i] = man.hand_closed[i]
  return hand_slot, h_open, h_closed


def robot_geometry(embodiment: Union[str, registry.Embodiment], model: mujoco.MjModel | None = None,
                   prefix: str = "", chain: kinematics.Chain | None = None) -> RobotGeometry:
  """Build the :class:`RobotGeometry` of an embodiment.

  Args:
    embodiment: registry name or :class:`Embodiment`.
    model: the model the robot lives in (a scene, say); defaults to the
      embodiment's own MJCF.
    prefix: name prefix of the robot's elements inside ``model`` (e.g. the
      namespace ``dm_control.mjcf`` adds when attaching).
    chain: use this chain instead of building one; it must contain the
      anchor sites (its site order may differ: indices are looked up).
  """
  emb = _get_embodiment(embodiment)
  model = emb.model() if model is None else model
  sites = anchor_site_names(emb, prefix)
  if chain is None:
    chain = kinematics.chain_from_model(model, sites)
  elif tuple(chain.site_names) != sites:
    idx = [chain.site_index(s) for s in sites]
    chain = chain.replace(**{k: np.asarray(getattr(chain, k))[idx] for k in
                             ("site_node", "site_pos", "site_R", "site_valid", "ancestor")},
                          site_names=sites)
  slots = {prefix + j: s for s, j in emb.command_joints().items()}
  q_slot = np.array([slots.get(j, -1) for j in chain.joint_names], np.int32).reshape(chain.nq)
  q_to_slot = np.zeros((chain.nq, layout.COMMAND_DIM))
  for i, s in enumerate(q_slot):
    if s >= 0:
      q_to_slot[i, s] = 1.0
  # Chain joints without a slot stay at their reference position.
  qpos0_by_q = np.zeros(chain.nq)
  for n in range(chain.num_nodes):
    if chain.jnt_type[n] != kinematics.FIXED:
      qpos0_by_q[chain.jnt_qidx[n]] = chain.qpos0[n]
  q_default = np.where(q_slot >= 0, 0.0, qpos0_by_q)

  cmask = np.zeros(layout.COMMAND_DIM, bool)
  slot_adr = np.zeros(layout.COMMAND_DIM, np.int32)
  lo = np.full(layout.COMMAND_DIM, -np.inf)
  hi = np.full(layout.COMMAND_DIM, np.inf)
  for jname, s in slots.items():
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
    if jid < 0:
      raise KeyError(f"joint {jname!r} of embodiment {emb.name!r} is not in the model "
                     f"(prefix={prefix!r})")
    cmask[s] = True
    slot_adr[s] = model.jnt_qposadr[jid]
    if model.jnt_limited[jid]:
      lo[s], hi[s] = model.jnt_range[jid]
  hand_slot, h_open, h_closed = hand_maps(emb)
  return RobotGeometry(
      chain=chain, arm_valid=np.arange(2) < len(emb.manipulators), q_slot=q_slot,
      q_to_slot=q_to_slot, q_default=q_default, command_mask=cmask, slot_qpos_adr=slot_adr,
      hand_slot=hand_slot, hand_open=h_open, hand_closed=h_closed, q_lo=lo, q_hi=hi,
      name=emb.name)


def stack_geometries(geoms) -> RobotGeometry:
  """Stack several embodiments' geometries on axis 0 (chains padded)."""
  chains = kinematics.stack([g.chain for g in geoms])
  nq = chains.q_valid.shape[-1]

  def pad_q(x, value=0):
    x = np.asarray(x)
    widths = [(0, nq - x.shape[0])] + [(0, 0)] * (x.ndim - 1)
    return np.pad(x, widths, constant_values=value)

  rows = [g.replace(chain=None, q_slot=pad_q(g.q_slot, -1), q_to_slot=pad_q(g.q_to_slot),
                    q_default=pad_q(g.q_default), name="") for g in geoms]
  stacked = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *rows)
  return stacked.replace(chain=chains)


# ---- state <-> joints ----------------------------------------------------------------
def state_from_qpos(geom: RobotGeometry, qpos: jax.Array) -> jax.Array:
  """``(80,)`` proprioceptive state (zeros in masked slots) from a model ``qpos``."""
  return jnp.where(geom.command_mask, jnp.asarray(qpos)[geom.slot_qpos_adr], 0.0)


def chain_q(geom: RobotGeometry, state_80: jax.Array) -> jax.Array:
  """The anchor chain's joint vector ``(J,)`` from an ``(80,)`` state."""
  q = jnp.asarray(state_80)[jnp.maximum(geom.q_slot, 0)]
  return jnp.where(geom.q_slot >= 0, q, geom.q_default)


def gripper_openness(geom: RobotGeometry, state_80: jax.Array) -> jax.Array:
  """γ ``(2,)`` in [0, 1] per manipulator: mean normalised hand-joint opening.

  ``state_80`` is ``(80,)``; a manipulator without hand joints gets 0.
  """
  span = geom.hand_open - geom.hand_closed
  safe_span = jnp.where(jnp.abs(span) > 1e-12, span, 1.0)
  frac = jnp.clip((state_80 - geom.hand_closed) / safe_span, 0.0, 1.0)
  # Joints whose open and closed values coincide (a fixed thumb posture) say
  # nothing about openness and are left out of the mean.
  counts = geom.hand_slot & (jnp.abs(span) > 1e-12)
  n = jnp.sum(counts, axis=-1)
  return jnp.sum(jnp.where(counts, frac, 0.0), axis=-1) / jnp.maximum(n, 1)


@_pytree.dataclass
class Anchors:
  """Anchors of both manipulators at one instant (world frame).

  Attributes:
    p0, p1: ``(2, 3)`` wrist and grasp-centre positions (m).
    R: ``(2, 3, 3)`` manipulator frames (for Δψ).
    gripper: ``(2,)`` openness γ in [0, 1].
    valid: ``(2,)`` bool, which manipulators exist.
  """

  p0: jax.Array
  p1: jax.Array
  R: jax.Array
  gripper: jax.Array
  valid: jax.Array


def robot_anchors(geom: RobotGeometry, state_80: jax.Array) -> tuple[Anchors, jax.Array]:
  """Anchors from FK at a proprioceptive state.

  Args:
    geom: the embodiment's :class:`RobotGeometry`.
    state_80: ``(80,)`` joint positions in the command layout.

  Returns:
    ``(anchors, T_world_base (4, 4))``.
  """
  pos, R = kinematics.fk(geom.chain, chain_q(geom, state_80))
  idx0, idx1, idxf = jnp.array([1, 4]), jnp.array([2, 5]), jnp.array([3, 6])
  anchors = Anchors(p0=pos[idx0], p1=pos[idx1], R=R[idxf], gripper=gripper_openness(geom, state_80),
                    valid=jnp.asarray(geom.arm_valid))
  return anchors, geometry.se3_from_rt(R[SITE_BASE], pos[SITE_BASE])


def human_anchors(keypoints: jax.Array, grip_closed_m: float = HUMAN_GRIP_CLOSED_M,
                  grip_open_m: float = HUMAN_GRIP_OPEN_M) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
  """Anchors of a human hand from its 21 MediaPipe keypoints.

  Args:
    keypoints: ``(21, 3)`` in any metric frame (camera frame from a tracker).
    grip_closed_m, grip_open_m: thumb–index tip distances mapped to γ = 0, 1.

  Returns:
    ``p0 (3,)`` = kp0 (wrist); ``p1 (3,)`` = (kp4 + kp8) / 2; ``R (3, 3)``
    the hand frame (z from wrist to middle MCP, x across the palm from pinky
    MCP to index MCP, made orthogonal); ``gamma ()`` in [0, 1].
  """
  if keypoints.shape != (21, 3):
    raise ValueError(f"human keypoints must have shape (21, 3) in MediaPipe order, got "
                     f"{tuple(keypoints.shape)}")
  kp = jnp.asarray(keypoints)
  p0 = kp[0]
  p1 = 0.5 * (kp[4] + kp[8])
  z = geometry.normalize(kp[9] - kp[0])
  x = kp[5] - kp[17]
  x = geometry.normalize(x - jnp.dot(x, z) * z)
  R = jnp.stack([x, jnp.cross(z, x), z], axis=1)
  d = geometry.safe_norm(kp[4] - kp[8])
  gamma = jnp.clip((d - grip_closed_m) / (grip_open_m - grip_closed_m), 0.0, 1.0)
  return p0, p1, R, gamma


# ---- motion chunk ----------------------------------------------------------------------
def motion_chunk(p0_world: jax.Array, p1_world: jax.Array, R_world: jax.Array, gripper: jax.Array,
                 T_world_cam: jax.Array, t: jax.Array, *, arm_valid: jax.Array,
                 step_valid: jax.Array | None = None, channel_valid: jax.Array | None = None,
                 camera_moves: bool = False, horizon: int = layout.HORIZON,
                 ) -> tuple[jax.Array, jax.Array]:
  """The camera-centric target chunk starting at frame ``t``.

  Row ``h - 1`` holds step ``t + h`` for ``h = 1 .. H`` (paper §2.2 stage 4),
  relative to frame t and in the camera frame at t.

  Args:
    p0_world, p1_world: ``(T, 2, 3)`` anchor tracks, world frame (m).
    R_world: ``(T, 2, 3, 3)`` manipulator frames.
    gripper: ``(T, 2)`` openness γ.
    T_world_cam: ``(T, 4, 4)`` camera poses (OpenCV convention).
    t: scalar int, may be traced.
    arm_valid: ``(2,)`` bool, manipulators present (an unused arm's block is
      masked).
    step_valid: ``(T,)`` bool, frames that exist / are tracked (default all).
    channel_valid: ``(T, 2, 3)`` bool per frame and arm for the [xyz, rotation,
      gripper] channels (e.g. no depth ⇒ xyz False); default all True.
    camera_moves: static; if False the camera block is zero and masked.
    horizon: static H.

  Returns:
    ``g (H, 30)`` and ``mask (H, 30)`` bool; masked entries are zero.
  """
  T = p0_world.shape[0]
  for name, x, shape in (("p1_world", p1_world, (T, 2, 3)), ("p0_world", p0_world, (T, 2, 3)),
                         ("R_world", R_world, (T, 2, 3, 3)), ("gripper", gripper, (T, 2)),
                         ("T_world_cam", T_world_cam, (T, 4, 4))):
    if tuple(x.shape) != shape:
      raise ValueError(f"motion_chunk: {name} must have shape {shape}, got {tuple(x.shape)}")
  step_valid = jnp.ones(T, bool) if step_valid is None else jnp.asarray(step_valid, bool)
  channel_valid = jnp.ones((T, 2, 3), bool) if channel_valid is None else jnp.asarray(channel_valid, bool)
  t = jnp.asarray(t, jnp.int32)
  T_cam0_world = geometry.se3_inverse(T_world_cam[t])
  hs = t + jnp.arange(1, horizon + 1)
  in_range = (hs < T) & (t >= 0) & (t < T)
  idx = jnp.clip(hs, 0, T - 1)
  ok = in_range & step_valid[idx] & step_valid[jnp.clip(t, 0, T - 1)]  # (H,)

  to_cam0 = jax.vmap(jax.vmap(lambda p: geometry.se3_apply(T_cam0_world, p)))
  p0_ref = jax.vmap(lambda p: geometry.se3_apply(T_cam0_world, p))(p0_world[t])
  p1_ref = jax.vmap(lambda p: geometry.se3_apply(T_cam0_world, p))(p1_world[t])
  dp0 = to_cam0(p0_world[idx]) - p0_ref  # (H, 2, 3)
  dp1 = to_cam0(p1_world[idx]) - p1_ref
  R_c = T_cam0_world[:3, :3]
  R_ref = R_c @ R_world[t]  # (2, 3, 3)
  R_h = jnp.einsum("ij,hajk->haik", R_c, R_world[idx])
  dR = jnp.einsum("haij,akj->haik", R_h, R_ref)  # R_h R_ref^T
  z = jnp.array([0.0, 0.0, 1.0], dR.dtype)
  dpsi = jax.vmap(jax.vmap(lambda r: geometry.twist_angle(r, z)))(dR)  # (H, 2)
  arm = layout.pack_arm(dp0, dp1, jnp.sin(dpsi), jnp.cos(dpsi), gripper[idx])  # (H, 2, 10)

  ch = channel_valid[idx] & channel_valid[t][None]  # (H, 2, 3)
  f = layout.ARM_FIELDS
  ones = jnp.ones((horizon, 2), bool)
  arm_mask = jnp.concatenate([
      jnp.repeat(ch[..., 0:1], 6, axis=-1),  # dp0, dp1
      jnp.repeat(ch[..., 1:2], 2, axis=-1),  # sin, cos
      ch[..., 2:3],  # gripper
      jnp.zeros((horizon, 2, 1), bool),  # pad
  ], axis=-1) & (ones & jnp.asarray(arm_valid, bool)[None])[..., None] & ok[:, None, None]
  assert f["pad"].start == 9

  T_c0_ch = jax.vmap(lambda T_wc: geometry.se3_compose(T_cam0_world, T_wc))(T_world_cam[idx])
  cam = layout.pack_camera(T_c0_ch[:, :3, 3], jax.vmap(geometry.rot6d_from_matrix)(T_c0_ch[:, :3, :3]))
  cam_mask = jnp.broadcast_to((jnp.arange(10) < 9) & camera_moves, (horizon, 10)) & ok[:, None]

  g = layout.pack_motion(arm[:, 0], arm[:, 1], cam)
  mask = jnp.concatenate([arm_mask[:, 0], arm_mask[:, 1], cam_mask], axis=-1)
  return jnp.where(mask, g, 0.0), mask
