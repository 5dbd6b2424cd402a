"""Analytic translation of camera-frame anchor motion into joint commands.

``translate(g, state, T, J)`` is the zero-shot translator for a new body and
the prior the learned translator corrects:

1. camera-frame displacements ``Δp0, Δp1`` of each manipulator go to the base
   frame through ``R_base_cam`` (the rotation part of ``T = T_base_cam``);
   the in-plane rotation ``Δψ = atan2(sin, cos)`` becomes a constraint on the
   manipulator's angular velocity about the camera's optical axis;
2. the stacked task ``x (14,)`` — per arm 3 (p0) + 3 (p1) + 1 (ψ) rows — is
   solved for joint-slot displacements by damped least squares on the
   active columns of ``J``: ``Δu = Aᵀ (A Aᵀ + λ² I)⁻¹ x`` (one batched 14×14
   Cholesky over the H steps, with a scale-aware damping floor so it is finite
   for finite inputs of any magnitude or rank; exact as λ → 0 when A has full
   row rank);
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


def _array(name: str, x, what: str) -> jax.Array:
  """``x`` as a numeric JAX array, or a ValueError naming the argument and what it must be."""
  if isinstance(x, jax.Array):
    return x
  try:
    arr = jnp.asarray(x)
  except (TypeError, ValueError) as err:
    raise ValueError(f"{name} must be {what}; got {type(x).__name__} that is not an array ({err})") from None
  if not (jnp.issubdtype(arr.dtype, jnp.number) or arr.dtype == bool):
    raise ValueError(f"{name} must be {what}; got dtype {arr.dtype}")
  return arr


def _positive(name: str, v) -> None:
  """Raise unless ``v`` is > 0 and finite (skipped when ``v`` is traced: under jit it cannot be read)."""
  if isinstance(v, jax.core.Tracer):
    return
  try:
    f = float(v)
  except (TypeError, ValueError):
    raise ValueError(f"{name} must be a positive number (m), got {v!r}") from None
  if not (f > 0 and np.isfinite(f)):
    raise ValueError(f"{name} must be > 0 and finite (m), got {f}")


def _split_state(state, state_mask, J, robot):
  if isinstance(state, (tuple, list)) and len(state) != layout.COMMAND_DIM:
    if len(state) != 2:
      raise ValueError("state must be an (80,) array or a (values (80,), mask (80,)) pair")
    state, state_mask = state
  state = _array("state", state, "an (80,) array in the command layout")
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


def _rotation(T: jax.Array, dtype) -> jax.Array:
  """The rotation block ``R_base_cam (3, 3)`` of ``T``: checked when concrete, polished under jit.

  A concrete ``T`` whose block is not a rotation (``max |RᵀR - I| > 1e-3`` or
  ``det R < 0``) is refused with a ValueError. A traced one cannot be checked;
  it goes through one Newton–Schulz polar step ``R (3 I - RᵀR) / 2``, which
  leaves a rotation unchanged, makes a nearly orthonormal block (float32
  drift, a slightly scaled camera) orthonormal to second order in its error,
  and keeps any finite block finite (a zero block, e.g. a masked sample's
  ``T``, stays zero and moves nothing).
  """
  R = T[:3, :3].astype(dtype)
  if not isinstance(R, jax.core.Tracer):
    Rn = np.asarray(R, np.float64)
    finite = bool(np.isfinite(Rn).all())
    err = np.abs(Rn.T @ Rn - np.eye(3)).max() if finite else np.inf
    det = np.linalg.det(Rn) if finite else np.nan
    if not (err <= 1e-3 and det > 0):
      raise ValueError(f"T (T_base_cam) must have a rotation as its 3x3 block (orthonormal, det +1); got "
                       f"max |RᵀR - I| = {err:.3g}, det = {det:.3g}")
  # Elementwise 3x3 products (no dot ops): small enough to fuse with their neighbours.
  RtR = jnp.sum(R[:, :, None] * R[:, None, :], axis=0)
  return jnp.sum(R[:, :, None] * (1.5 * jnp.eye(3, dtype=dtype) - 0.5 * RtR)[None], axis=1)


# On a CPU the 14x14 factorisation is written out in jnp ops instead of ``lax.linalg.cholesky`` /
# ``triangular_solve``. There those lower to jaxlib 0.10's LAPACK kernels, which split a batch over
# XLA's intra-op thread pool and wait for the pieces from inside that pool: two such kernels at once
# (vmap turns the ``lax.cond`` below into both branches) can hold every thread of a small pool and
# wait forever. On this 2-core CPU the policy's batched translate hung from about 150 environments
# (``tests/test_translation.py::test_many_batched_translates_finish``, slow set). The loops cost
# what the kernels did in a batch and ~1.2x in a single call (``experiments/bench_factor.py``).
# GPUs keep ``lax.linalg``.
def _cholesky(M: jax.Array) -> jax.Array:
  """Lower Cholesky factor of SPD ``(*, n, n)`` (``M`` is symmetric by construction: no symmetrising).

  On a CPU :func:`_cholesky_loop` (see the note above); elsewhere ``lax.linalg.cholesky``.
  """
  return jax.lax.platform_dependent(M, cpu=_cholesky_loop,
                                    default=lambda M_: jax.lax.linalg.cholesky(M_, symmetrize_input=False))


def _cho_solve(L: jax.Array, b: jax.Array) -> jax.Array:
  """``(L Lᵀ)⁻¹ b`` for ``L (*, n, n)``, ``b (*, n, k)``: on a CPU :func:`_cho_solve_loop`, elsewhere
  two ``lax.linalg.triangular_solve``."""
  def lapack(L_, b_):
    y = jax.lax.linalg.triangular_solve(L_, b_, left_side=True, lower=True)
    return jax.lax.linalg.triangular_solve(L_, y, left_side=True, lower=True, transpose_a=True)
  return jax.lax.platform_dependent(L, b, cpu=_cho_solve_loop, default=lapack)


def _cholesky_loop(M: jax.Array) -> jax.Array:
  """:func:`_cholesky` without LAPACK: column by column (Cholesky-Crout) in a ``fori_loop`` over the n
  columns; column j is ``(M[:, j] - L L[j, :]ᵀ) / L[j, j]`` on and below the diagonal."""
  n = M.shape[-1]
  below = jnp.arange(n)

  def column(j, L):  # L holds the columns < j, zeros elsewhere
    row_j = jax.lax.dynamic_index_in_dim(L, j, axis=-2, keepdims=False)           # (*, n)
    c = jax.lax.dynamic_index_in_dim(M, j, axis=-1, keepdims=False) - jnp.einsum("...ik,...k->...i", L, row_j)
    d = jnp.sqrt(jax.lax.dynamic_index_in_dim(c, j, axis=-1))                     # (*, 1)
    return jax.lax.dynamic_update_index_in_dim(L, jnp.where(below >= j, c / d, 0)[..., None], j, axis=-1)

  return jax.lax.fori_loop(0, n, column, jnp.zeros_like(M))


def _cho_solve_loop(L: jax.Array, b: jax.Array) -> jax.Array:
  """:func:`_cho_solve` without LAPACK: forward then back substitution, one ``fori_loop`` each (the
  rows not solved yet are zero in the carry)."""
  n = L.shape[-1]
  diag = jnp.diagonal(L, axis1=-2, axis2=-1)[..., None]  # (*, n, 1)

  def solve(A, rhs, order):  # A triangular with diagonal `diag`; rows taken in `order(m)`
    def row(m, x):
      i = order(m)
      r = jax.lax.dynamic_index_in_dim(rhs, i, axis=-2) - jax.lax.dynamic_index_in_dim(A, i, axis=-2) @ x
      return jax.lax.dynamic_update_index_in_dim(x, r / jax.lax.dynamic_index_in_dim(diag, i, axis=-2), i, axis=-2)
    return jax.lax.fori_loop(0, n, row, jnp.zeros_like(rhs))

  y = solve(L, b, lambda m: m)                                   # L y = b
  return solve(jnp.swapaxes(L, -1, -2), y, lambda m: n - 1 - m)  # Lᵀ x = y


# Per arm, the 7 task rows are [p0 xyz, p1 xyz, ψ]; a row's mask is its anchor's (all three camera
# channels) or, for ψ, both of sin/cos Δψ. Row groups: p0, p1, ψ (index into the 7 rows).
_ROWS_PER_GROUP = (3, 3, 1)  # task rows of each group
_J_ROWS_PER_GROUP = (3, 3, 3)  # rows of J (p0, p1, angular) of each group


def _expand_groups(grp: jax.Array, reps: tuple[int, ...]) -> jax.Array:
  """``(..., 3)`` per-group values → ``(..., sum(reps))`` per row (slices, no gather)."""
  return jnp.concatenate([jnp.broadcast_to(grp[..., i:i + 1], grp.shape[:-1] + (n,)) for i, n in enumerate(reps)],
                         -1)


_N_ROWS = 14

# The motion layout's fields, by name (layout.ARM_FIELDS; p0 and p1 displacements are adjacent).
_F = layout.ARM_FIELDS
_DP0, _DP1 = _F["dp0"], _F["dp1"]
_DP = slice(_DP0.start, _DP1.stop)  # dp0 xyz then dp1 xyz
assert _DP0.stop == _DP1.start, "dp0 and dp1 must be adjacent in the arm block"
_SIN, _COS, _GRIP = _F["sin_dpsi"].start, _F["cos_dpsi"].start, _F["gripper"].start
_ARMS = slice(layout.MOTION_BLOCKS["left"].start, layout.MOTION_BLOCKS["right"].stop)  # left then right block
# Rows of the anchor Jacobian J (2, 9, 80) per arm (anchor_jacobian): p0 and p1 linear, then angular.
_J_LIN, _J_ANG = slice(0, 6), slice(6, 9)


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

  Masked-out data never reach the result: motion entries that ``motion_mask``
  marks invalid, ``J`` columns of slots outside the state mask (and the hand
  slots), rows of a manipulator that ``robot`` lacks or whose motion is never
  valid, and state / hand values of masked slots are *selected* away
  (``jnp.where``) before any arithmetic, so NaN or inf there change no valid
  output bit (and give no NaN gradient).

  Args:
    g: ``(H, 30)`` motion chunk (layout.MOTION_DIM), relative to the current
      frame, in the current camera frame.
    state: ``(80,)`` current joint positions in the command layout, or a
      ``(values (80,), mask (80,))`` pair.
    T: ``(4, 4)`` ``T_base_cam`` (camera points → base frame). Only its
      rotation block is used: a concrete ``T`` whose block is not a rotation
      (to 1e-3) is refused; under jit the block gets one Newton–Schulz polar
      step ``R (3 I - RᵀR) / 2`` (a rotation is unchanged, float32 drift is
      removed to second order; see :func:`_rotation`).
    J: ``(2, 9, 80)`` anchor Jacobian in the base frame (:func:`anchor_jacobian`).
    state_mask: ``(80,)`` bool valid slots; defaults to the pair's mask, then
      ``robot.command_mask``, then the slots with a nonzero column in ``J``.
    motion_mask: ``(H, 30)`` bool valid motion entries (default: all).
    robot: optional :class:`RobotGeometry` giving the hand open/closed maps,
      joint limits, present manipulators and mask in one argument.
    hand_open, hand_closed: ``(80,)`` joint values at γ = 1 / 0 in the hand
      slots. Without them (and without ``robot``) hand slots receive γ itself.
    clamp_to_limits: clamp to ``robot.q_lo / q_hi`` when ``robot`` is given.
    damping_m: λ > 0 of the damped least squares (m).
    rot_weight_m: weight (m per rad) of the Δψ row relative to position rows.

  Returns:
    ``commands (H, 80)`` and ``mask (H, 80)`` bool; masked slots are zero.

  The solve, for all H steps at once: with ``A (14, 80)`` the task rows on the
  joint columns, ``c = max(max|A|, λ)`` and ``A' = A / c``, step h solves
  ``(W_h A' A'ᵀ W_h + λ'² I) y_h = W_h x_h`` (``W_h`` the 0/1 row mask) by
  Cholesky — one factorisation with H right-hand sides when every step keeps
  the same rows (or none, like steps past an episode's end), else one batched
  over the steps — and ``Δu_h = A'ᵀ y_h / c``, which is exactly
  ``Aᵀ (A Aᵀ + λ² I)⁻¹ x`` on the kept rows. The damping is scale-aware:
  ``λ'² = max((λ / c)², 16 ε max diag(A' A'ᵀ))`` (ε the dtype's epsilon), so
  the factorisation stays positive definite for J of any magnitude or rank;
  at ordinary scale (``|J| ≲ 1 m``, λ = 5 mm) the floor is below (λ / c)²
  and the result is today's damped least squares.
  """
  g = _array("g", g, "an (H, 30) motion chunk")
  T = _array("T", T, "a (4, 4) T_base_cam array")
  J = _array("J", J, f"a {JACOBIAN_SHAPE} anchor Jacobian array")
  if g.ndim != 2 or g.shape[-1] != layout.MOTION_DIM:
    raise ValueError(f"g must have shape (H, 30), got {tuple(g.shape)}; vmap for batches")
  if tuple(T.shape) != (4, 4):
    raise ValueError(f"T (T_base_cam) must have shape (4, 4), got {tuple(T.shape)}")
  if tuple(J.shape) != JACOBIAN_SHAPE:
    raise ValueError(f"J must have shape {JACOBIAN_SHAPE} (arm, [p0 xyz, p1 xyz, ang xyz], slot), "
                     f"got {tuple(J.shape)}")
  _positive("damping_m", damping_m)
  state, smask = _split_state(state, state_mask, J, robot)
  H = g.shape[0]
  mmask = jnp.ones((H, layout.MOTION_DIM), bool) if motion_mask is None else jnp.asarray(motion_mask, bool)
  if mmask.shape != g.shape:
    raise ValueError(f"motion_mask must have shape {tuple(g.shape)}, got {tuple(mmask.shape)}")
  dtype = jnp.result_type(g.dtype, T.dtype, J.dtype, state.dtype)
  if not jnp.issubdtype(dtype, jnp.floating):
    dtype = jnp.result_type(dtype, jnp.float32)

  hand_slot = np.zeros((2, layout.COMMAND_DIM), bool)
  hand_slot[0, layout.CMD_BLOCKS["left_hand"]] = True
  hand_slot[1, layout.CMD_BLOCKS["right_hand"]] = True
  hand_slot = jnp.asarray(hand_slot) & smask[None]  # (2, 80)
  if robot is not None:
    hand_open = robot.hand_open if hand_open is None else hand_open
    hand_closed = robot.hand_closed if hand_closed is None else hand_closed
  hand_open = (jnp.ones(layout.COMMAND_DIM, dtype) if hand_open is None
               else _array("hand_open", hand_open, "an (80,) array of joint values at γ = 1"))
  hand_closed = (jnp.zeros(layout.COMMAND_DIM, dtype) if hand_closed is None
                 else _array("hand_closed", hand_closed, "an (80,) array of joint values at γ = 0"))
  for name, v in (("hand_open", hand_open), ("hand_closed", hand_closed)):
    if tuple(v.shape) != (layout.COMMAND_DIM,):
      raise ValueError(f"{name} must have shape (80,) in the command layout (joint values of the hand "
                       f"slots), got {tuple(v.shape)}")
  joint_cols = smask & ~jnp.any(hand_slot, axis=0)  # arm + waist (+ base) slots
  arm_ok = jnp.ones(2, bool) if robot is None else jnp.asarray(robot.arm_valid, bool)

  # Select, never multiply: 0 · NaN = NaN. Everything masked is replaced by 0 here, once.
  g = jnp.where(mmask, g, 0).astype(dtype)
  state = jnp.where(smask, state, 0).astype(dtype)
  hand_any = jnp.any(hand_slot, axis=0)
  hand_open = jnp.where(hand_any, hand_open, 0).astype(dtype)
  hand_closed = jnp.where(hand_any, hand_closed, 0).astype(dtype)

  # Task rows and their masks, per step: x (H, 2, 7), w (H, 2, 7).
  arms = g[:, _ARMS].reshape(H, 2, layout.BLOCK)
  marm = mmask[:, _ARMS].reshape(H, 2, layout.BLOCK)
  w_grp = jnp.stack([marm[..., _DP0].all(-1), marm[..., _DP1].all(-1), marm[..., _SIN] & marm[..., _COS]], -1)
  w_grp = w_grp & arm_ok[None, :, None]  # (H, 2, 3)
  grp_used = jnp.any(w_grp, axis=0)  # (2, 3): groups valid at some step
  w = _expand_groups(w_grp, _ROWS_PER_GROUP).reshape(H, _N_ROWS)

  R_bc = _rotation(T, dtype)
  axis_b = R_bc[:, 2]  # the camera's optical axis in the base frame
  dp = jnp.sum(arms[..., _DP].reshape(H, 2, 2, 1, 3) * R_bc, axis=-1)  # camera → base, (H, 2, 2, 3)
  dpsi = geometry.safe_atan2(arms[..., _SIN], arms[..., _COS])
  x = jnp.concatenate([dp.reshape(H, 2, 6), (rot_weight_m * dpsi)[..., None]], -1).reshape(H, _N_ROWS)
  x = jnp.where(w, x, 0)

  J_ok = _expand_groups(grp_used, _J_ROWS_PER_GROUP)[:, :, None] & joint_cols[None, None]  # (2, 9, 80)
  J = jnp.where(J_ok, J, 0).astype(dtype)
  A = jnp.concatenate([J[:, _J_LIN], rot_weight_m * jnp.sum(axis_b[:, None] * J[:, _J_ANG], axis=1, keepdims=True)],
                      axis=1).reshape(_N_ROWS, layout.COMMAND_DIM)

  # Scale-aware damped least squares (see the docstring): exact rescaling by c, relative floor on λ'².
  lam = jnp.asarray(damping_m, dtype)
  c = jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(A)), lam))
  A = A / c
  G = A @ A.T  # (14, 14)
  floor = 16 * jnp.finfo(dtype).eps * jax.lax.stop_gradient(jnp.max(jnp.sum(A * A, axis=1)))  # max diag G
  lam2 = jnp.maximum((lam / c) ** 2, floor)
  sx = jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(x), axis=1, keepdims=True), 1.0))  # (H, 1)
  eye = lam2 * jnp.eye(_N_ROWS, dtype=dtype)
  rhs = x / sx

  # Steps that keep no task row have x = 0, hence y = 0 under any factorisation: they never force the
  # per-step path (a window past the episode's end is the common case).
  w_any = jnp.any(w, axis=0)  # (14,) the rows some step keeps
  shared = jnp.all(jnp.all(w == w_any[None], axis=1) | ~jnp.any(w, axis=1))

  def shared_mask(_):  # every step keeps the same rows (or none): one factorisation, H right-hand sides
    L = _cholesky(jnp.where(w_any[:, None] & w_any[None, :], G, 0) + eye)
    return _cho_solve(L, rhs.T).T

  def per_step(_):  # one batched factorisation over the H steps
    L = _cholesky(jnp.where(w[:, :, None] & w[:, None, :], G, 0) + eye)  # (H, 14, 14)
    return _cho_solve(L, rhs[..., None])[..., 0]

  y = jax.lax.cond(shared, shared_mask, per_step, None)  # (H, 14)

  # Hands: closed + γ (open - closed) where γ is valid; elsewhere the joint solution. γ and its validity go
  # to the hand slots by a 0/1 product (exact: one arm per slot), which keeps the final elementwise
  # fusion small enough to run on the calling thread.
  gam_ok = marm[..., _GRIP]  # (H, 2)
  gam = jnp.where(gam_ok, jnp.clip(arms[..., _GRIP], 0.0, 1.0), 0.0)
  hs = hand_slot.astype(dtype)  # (2, 80)
  gam_slot, use_hand = jnp.split(jnp.concatenate([gam, gam_ok.astype(dtype)], axis=1)
                                 @ jnp.kron(jnp.eye(2, dtype=dtype), hs), 2, axis=1)  # (H, 80) each
  # (y sx) and A / c keep every factor in range for inputs up to 1e30 in float32 (y sx / c would not).
  du = (y * sx) @ (A / c)  # (H, 80)
  u = jnp.where(use_hand > 0.5, hand_closed + gam_slot * (hand_open - hand_closed), state + du)
  u = jnp.where(jnp.any(mmask, axis=1, keepdims=True), u, state)  # a fully masked step holds the state
  # Limits and the slot mask in one clip: masked slots are clipped to [0, 0].
  lo = jnp.where(smask, robot.q_lo if robot is not None and clamp_to_limits else -jnp.inf, 0.0)
  hi = jnp.where(smask, robot.q_hi if robot is not None and clamp_to_limits else jnp.inf, 0.0)
  mask = jnp.broadcast_to(smask, u.shape)
  return jnp.clip(u, lo.astype(dtype), hi.astype(dtype)), mask
