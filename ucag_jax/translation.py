"""Analytic translation of camera-frame anchor motion into joint commands.

``translate(g, state, T, J)`` is the zero-shot translator for a new body and
the prior the learned translator corrects:

1. camera-frame displacements ``Δp0, Δp1`` of each manipulator go to the base
   frame through ``R_base_cam`` (the rotation part of ``T = T_base_cam``);
   the in-plane rotation ``Δψ = atan2(sin, cos)`` becomes a constraint on the
   manipulator's angular velocity about the camera's optical axis;
2. the stacked task ``x (14,)`` — per arm 3 (p0) + 3 (p1) + 1 (ψ) rows — is
   solved for joint-slot displacements by damped least squares on the
   active columns of ``J``: ``Δu = Aᵀ (A Aᵀ + λ² I)⁻¹ x`` (a 14×14 Cholesky
   solve per step, finite for any finite input, exact as λ → 0 when A has
   full row rank);
3. ``u_h = state + Δu_h`` on arm/waist slots; gripper/hand slots get
   ``closed + γ (open - closed)``; optional clamping to joint limits.

The map is first order (``J`` at the current state); motion masked for a step
or a channel drops those rows, and a fully masked step holds the state.

``J`` has shape ``(2, 9, 80)``: per manipulator (L, R), rows 0–2 ∂p0/∂u,
3–5 ∂p1/∂u, 6–8 the manipulator frame's angular Jacobian, all in the base
frame, with columns in the 80-d command layout. :func:`anchor_jacobian`
builds it from a chain.
"""

from __future__ import annotations

from typing import Union

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors as anchors_lib
from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax import layout

JACOBIAN_SHAPE = (2, 9, layout.COMMAND_DIM)
DEFAULT_DAMPING_M = 5e-3
DEFAULT_ROT_WEIGHT_M = 0.1


def anchor_jacobian(chain: kinematics.Chain, q: jax.Array,
                    embodiment: anchors_lib.EmbodimentLike) -> jax.Array:
  """The anchors' base-frame Jacobian in the command layout.

  Args:
    chain: a chain containing the embodiment's anchor sites (any order), e.g.
      ``robot_geometry(name).chain`` or ``chain_from_model(model, sites)``.
    q: ``(J,)`` the chain's joint positions.
    embodiment: registry name, :class:`Embodiment`, or a
      :class:`~ucag_jax.anchors.RobotGeometry` (use the latter, stacked, to
      vmap over embodiments).

  Returns:
    ``J (2, 9, 80)``; rows of a missing manipulator and columns of slots the
    embodiment lacks are zero.
  """
  if isinstance(embodiment, anchors_lib.RobotGeometry):
    geom = embodiment
  else:
    geom = anchors_lib.robot_geometry(embodiment, chain=chain)
    chain = geom.chain
  pos, R, jac = kinematics.fk_and_jacobian(chain, q)  # jac (S, 6, J), world frame
  R_base_world = R[anchors_lib.SITE_BASE].T
  lin = jnp.einsum("ij,sjq->siq", R_base_world, jac[:, :3])  # (S, 3, J)
  ang = jnp.einsum("ij,sjq->siq", R_base_world, jac[:, 3:])
  rows = []
  for m in range(2):
    rows.append(jnp.concatenate([lin[anchors_lib.site_p0(m)], lin[anchors_lib.site_p1(m)],
                                 ang[anchors_lib.site_frame(m)]], axis=0))  # (9, J)
  J = jnp.stack(rows) @ jnp.asarray(geom.q_to_slot, lin.dtype)  # (2, 9, 80)
  return J * jnp.asarray(geom.arm_valid, J.dtype)[:, None, None]


def _split_state(state, state_mask, J, robot):
  if isinstance(state, (tuple, list)):
    if len(state) != 2:
      raise ValueError("state must be an (80,) array or a (values (80,), mask (80,)) pair")
    state, state_mask = state
  state = jnp.asarray(state)
  if state.shape != (layout.COMMAND_DIM,):
    raise ValueError(f"state must have shape (80,) in the command layout, got {tuple(state.shape)}")
  if state_mask is None:
    if robot is not None:
      state_mask = robot.command_mask
    else:
      # Without a mask, the slots that move an anchor are the active ones.
      state_mask = jnp.any(J != 0, axis=(0, 1))
  state_mask = jnp.asarray(state_mask, bool)
  if state_mask.shape != (layout.COMMAND_DIM,):
    raise ValueError(f"state mask must have shape (80,), got {tuple(state_mask.shape)}")
  return state, state_mask


def translate(g: jax.Array, state, T: jax.Array, J: jax.Array, *,
              state_mask: jax.Array | None = None,
              motion_mask: jax.Array | None = None,
              robot: anchors_lib.RobotGeometry | None = None,
              hand_open: jax.Array | None = None,
              hand_closed: jax.Array | None = None,
              clamp_to_limits: bool = True,
              damping_m: float = DEFAULT_DAMPING_M,
              rot_weight_m: float = DEFAULT_ROT_WEIGHT_M) -> tuple[jax.Array, jax.Array]:
  """Camera-frame motion ``g`` → joint-command chunk.

  Args:
    g: ``(H, 30)`` motion chunk (layout.MOTION_DIM), relative to the current
      frame, in the current camera frame.
    state: ``(80,)`` current joint positions in the command layout, or a
      ``(values (80,), mask (80,))`` pair.
    T: ``(4, 4)`` ``T_base_cam`` (camera points → base frame).
    J: ``(2, 9, 80)`` anchor Jacobian in the base frame (:func:`anchor_jacobian`).
    state_mask: ``(80,)`` bool valid slots; defaults to the pair's mask, then
      ``robot.command_mask``, then the slots with a nonzero column in ``J``.
    motion_mask: ``(H, 30)`` bool valid motion entries (default: all).
    robot: optional :class:`RobotGeometry` giving the hand open/closed maps,
      joint limits and mask in one argument.
    hand_open, hand_closed: ``(80,)`` joint values at γ = 1 / 0 in the hand
      slots. Without them (and without ``robot``) hand slots receive γ itself.
    clamp_to_limits: clamp to ``robot.q_lo / q_hi`` when ``robot`` is given.
    damping_m: λ of the damped least squares (m).
    rot_weight_m: weight (m per rad) of the Δψ row relative to position rows.

  Returns:
    ``commands (H, 80)`` and ``mask (H, 80)`` bool; masked slots are zero.
  """
  g = jnp.asarray(g)
  if g.ndim != 2 or g.shape[-1] != layout.MOTION_DIM:
    raise ValueError(f"g must have shape (H, 30), got {tuple(g.shape)}; vmap for batches")
  if tuple(T.shape) != (4, 4):
    raise ValueError(f"T (T_base_cam) must have shape (4, 4), got {tuple(T.shape)}")
  if tuple(J.shape) != JACOBIAN_SHAPE:
    raise ValueError(f"J must have shape {JACOBIAN_SHAPE} (arm, [p0 xyz, p1 xyz, ang xyz], slot), "
                     f"got {tuple(J.shape)}")
  state, smask = _split_state(state, state_mask, J, robot)
  H = g.shape[0]
  mmask = jnp.ones((H, layout.MOTION_DIM), bool) if motion_mask is None else jnp.asarray(motion_mask, bool)
  if mmask.shape != g.shape:
    raise ValueError(f"motion_mask must have shape {tuple(g.shape)}, got {tuple(mmask.shape)}")
  dtype = jnp.result_type(g.dtype, T.dtype, J.dtype, state.dtype)

  hand_slot = jnp.zeros((2, layout.COMMAND_DIM), bool)
  hand_slot = hand_slot.at[0, layout.CMD_BLOCKS["left_hand"]].set(True)
  hand_slot = hand_slot.at[1, layout.CMD_BLOCKS["right_hand"]].set(True)
  hand_slot = hand_slot & smask[None]
  if robot is not None:
    hand_open = robot.hand_open if hand_open is None else hand_open
    hand_closed = robot.hand_closed if hand_closed is None else hand_closed
  if hand_open is None:
    hand_open = jnp.ones(layout.COMMAND_DIM, dtype)
  if hand_closed is None:
    hand_closed = jnp.zeros(layout.COMMAND_DIM, dtype)
  joint_cols = smask & ~jnp.any(hand_slot, axis=0)  # arm + waist (+ base) slots

  R_bc = T[:3, :3].astype(dtype)
  axis_b = R_bc[:, 2]  # the camera's optical axis in the base frame
  Jc = J.astype(dtype) * joint_cols.astype(dtype)  # (2, 9, 80)
  A_rows = jnp.concatenate([
      jnp.concatenate([Jc[m, 0:3], Jc[m, 3:6], rot_weight_m * (axis_b @ Jc[m, 6:9])[None]], axis=0)
      for m in range(2)], axis=0)  # (14, 80)

  def one_step(g_h, m_h):
    rows_x, rows_w = [], []
    for m, side in enumerate(("left", "right")):
      b = layout.MOTION_BLOCKS[side].start
      dp0 = R_bc @ g_h[b:b + 3]
      dp1 = R_bc @ g_h[b + 3:b + 6]
      dpsi = geometry.safe_atan2(g_h[b + 6], g_h[b + 7])
      rows_x += [dp0, dp1, (rot_weight_m * dpsi)[None]]
      rows_w += [m_h[b:b + 3], m_h[b + 3:b + 6], (m_h[b + 6] & m_h[b + 7])[None]]
    x = jnp.concatenate(rows_x)
    w = jnp.concatenate(rows_w).astype(dtype)
    # Rows are in base coordinates now, but a mask entry belongs to a camera
    # axis: a row is kept when all three camera channels of its anchor are.
    w = w.reshape(-1)
    w3 = jnp.concatenate([jnp.repeat(jnp.min(w[0:3]), 3), jnp.repeat(jnp.min(w[3:6]), 3), w[6:7],
                          jnp.repeat(jnp.min(w[7:10]), 3), jnp.repeat(jnp.min(w[10:13]), 3), w[13:14]])
    A = A_rows * w3[:, None]
    M = A @ A.T + (damping_m ** 2) * jnp.eye(A.shape[0], dtype=dtype)
    y = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), w3 * x)
    du = A.T @ y  # (80,)
    gam = jnp.stack([g_h[layout.MOTION_BLOCKS[s].start + 8] for s in ("left", "right")])
    gam_ok = jnp.stack([m_h[layout.MOTION_BLOCKS[s].start + 8] for s in ("left", "right")])
    gam = jnp.clip(gam, 0.0, 1.0)
    hand_cmd = hand_closed + jnp.einsum("m,mk->k", gam, hand_slot.astype(dtype)) * (hand_open - hand_closed)
    use_hand = jnp.any(hand_slot & gam_ok[:, None], axis=0)
    u = jnp.where(use_hand, hand_cmd, state + du)
    step_any = jnp.any(m_h)
    u = jnp.where(step_any, u, state)
    return u

  u = jax.vmap(one_step)(g, mmask)
  if robot is not None and clamp_to_limits:
    u = jnp.clip(u, robot.q_lo, robot.q_hi)
  mask = jnp.broadcast_to(smask, u.shape)
  return jnp.where(mask, u, 0.0).astype(dtype), mask
