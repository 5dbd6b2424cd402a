"""The fixed-width layouts of UCAG-P (paper Appendix A.3, Tables A.1–A.3).

Motion, per step, ``g_h`` is ``(30,)`` (``MOTION_DIM``)::

  block   slots   content
  left    0–9     Δp0 xyz, Δp1 xyz, sin Δψ, cos Δψ, γ, pad
  right   10–19   same
  camera  20–29   Δt xyz, r6(ΔR) (first two columns of ΔR), pad

Command (and proprioceptive state), per step, ``u_h`` is ``(80,)``
(``COMMAND_DIM``)::

  L-arm 0–9 · L-ee 10–19 (xyz + r6 + pad) · L-hand 20–29 · R-arm 30–39 ·
  R-ee 40–49 · R-hand 50–59 · waist 60–69 · base 70–79

Valid values occupy the leading slots of a block, in the embodiment's joint
order. Block activation per family (``families.Family.cmd_blocks``) follows Table A.3: single arm 0–9, 20–29;
bimanual 0–9, 20–39, 50–59; humanoid 0–9, 20–39, 50–69; the human hand has no
executable command, so every command slot is masked. Within an active block
only the slots of joints that exist are valid (``command_mask``).

Shape legend used across the package: B batch, E embodiment, H horizon,
K views, J joints, S sites, T time.
"""

from __future__ import annotations

import types
from typing import Any, Callable, Mapping

import numpy as np

from ucag_jax import families

MOTION_DIM = 30
COMMAND_DIM = 80
BLOCK = 10
HORIZON = 30

# ---- motion layout (Table A.1) ------------------------------------------------
MOTION_BLOCKS: Mapping[str, slice] = types.MappingProxyType({
    "left": slice(0, 10),
    "right": slice(10, 20),
    "camera": slice(20, 30),
})
# Offsets inside a manipulator block.
ARM_FIELDS: Mapping[str, slice] = types.MappingProxyType({
    "dp0": slice(0, 3),
    "dp1": slice(3, 6),
    "sin_dpsi": slice(6, 7),
    "cos_dpsi": slice(7, 8),
    "gripper": slice(8, 9),
    "pad": slice(9, 10),
})
# Offsets inside the camera block.
CAMERA_FIELDS: Mapping[str, slice] = types.MappingProxyType({
    "dt": slice(0, 3),
    "r6": slice(3, 9),
    "pad": slice(9, 10),
})

# ---- command layout (Table A.2) -----------------------------------------------
CMD_BLOCKS: Mapping[str, slice] = types.MappingProxyType({
    "left_arm": slice(0, 10),
    "left_ee": slice(10, 20),
    "left_hand": slice(20, 30),
    "right_arm": slice(30, 40),
    "right_ee": slice(40, 50),
    "right_hand": slice(50, 60),
    "waist": slice(60, 70),
    "base": slice(70, 80),
})
EE_FIELDS: Mapping[str, slice] = types.MappingProxyType({
    "xyz": slice(0, 3),
    "r6": slice(3, 9),
    "pad": slice(9, 10),
})

# ---- slot activation (Table A.3) ----------------------------------------------
# The active blocks of each family are fields of its record (``families.Family.cmd_blocks``,
# ``motion_arms``); every function below takes a family name or record.


def _slot_ranges(blocks: Mapping[str, slice], names) -> list[tuple[int, int]]:
  return [(blocks[n].start, blocks[n].stop - 1) for n in names]


def active_command_ranges(family: str | families.Family) -> list[tuple[int, int]]:
  """Inclusive slot ranges of the active command blocks (Table A.3 columns).

  Adjacent blocks are merged, so ``active_command_ranges("bimanual")`` is
  ``[(0, 9), (20, 39), (50, 59)]`` exactly as the paper prints it.
  """
  ranges = sorted(_slot_ranges(CMD_BLOCKS, families.get(family).cmd_blocks))
  merged: list[tuple[int, int]] = []
  for lo, hi in ranges:
    if merged and lo == merged[-1][1] + 1:
      merged[-1] = (merged[-1][0], hi)
    else:
      merged.append((lo, hi))
  return merged


# ---- the embodiment registry, seen from below ----------------------------------
# layout sits below ``ucag_jax.embodiments`` (which reads the block offsets here) and imports
# nothing of it: the registry installs its lookup when it is imported, so that the masks
# below also take a registered name.
_embodiment_lookup: Callable[[str], Any] | None = None


def set_embodiment_lookup(get: Callable[[str], Any]) -> None:
  """Install the name -> embodiment lookup of :func:`command_mask` / :func:`motion_mask`
  (``ucag_jax.embodiments`` does, on import)."""
  global _embodiment_lookup
  _embodiment_lookup = get


def _embodiment(embodiment):
  if not isinstance(embodiment, str):
    return embodiment
  if _embodiment_lookup is None:
    raise RuntimeError("no embodiment registry: import ucag_jax.embodiments first")
  return _embodiment_lookup(embodiment)


# ---- masks --------------------------------------------------------------------
def command_block_mask(names) -> np.ndarray:
  """``(80,)`` bool: every slot of the named :data:`CMD_BLOCKS` (e.g. ``("left_hand", "right_hand")``)."""
  m = np.zeros(COMMAND_DIM, bool)
  for name in names:
    m[CMD_BLOCKS[name]] = True
  return m


def family_command_mask(family: str | families.Family) -> np.ndarray:
  """``(80,)`` bool: every slot of the family's active blocks (Table A.3)."""
  return command_block_mask(families.get(family).cmd_blocks)


def command_mask(embodiment) -> np.ndarray:
  """``(80,)`` bool: the command slots that exist for a registered embodiment.

  ``embodiment``: its registry name or its ``Embodiment``. Active blocks come
  from the family (Table A.3); inside a block only the leading slots that hold
  one of the embodiment's joints are valid (a 7-DoF arm has slots 0–6, its
  one-slot gripper slot 20). The human hand has none.
  """
  emb = _embodiment(embodiment)
  m = np.zeros(COMMAND_DIM, bool)
  for slot in emb.command_joints():
    m[slot] = True
  assert not (m & ~family_command_mask(emb.family)).any(), emb.name
  return m


def motion_mask(embodiment, camera_moves: bool = False) -> np.ndarray:
  """``(30,)`` bool: the motion channels an embodiment (name or ``Embodiment``) provides.

  Every field of each present manipulator block except the pad; the camera
  block (without its pad) only when the observing camera moves.
  """
  emb = _embodiment(embodiment)
  return family_motion_mask(emb.family, camera_moves=camera_moves)


def family_motion_mask(family: str | families.Family, camera_moves: bool = False) -> np.ndarray:
  """``(30,)`` bool motion mask for a family; see :func:`motion_mask`."""
  m = np.zeros(MOTION_DIM, bool)
  for arm in families.get(family).motion_arms:
    m[MOTION_BLOCKS[arm]] = True
    m[MOTION_BLOCKS[arm].start + ARM_FIELDS["pad"].start] = False
  if camera_moves:
    m[MOTION_BLOCKS["camera"]] = True
    m[MOTION_BLOCKS["camera"].start + CAMERA_FIELDS["pad"].start] = False
  return m


# ---- pack / unpack -------------------------------------------------------------
def _xp(x):
  """numpy for numpy inputs, jax.numpy otherwise (so packing works in jit)."""
  if isinstance(x, np.ndarray) or np.isscalar(x):
    return np
  import jax.numpy as jnp
  return jnp


def pack_arm(dp0, dp1, sin_dpsi, cos_dpsi, gripper):
  """Pack one manipulator block.

  Args:
    dp0, dp1: ``(*, 3)`` anchor displacements in the camera frame (m).
    sin_dpsi, cos_dpsi, gripper: ``(*,)``.

  Returns:
    ``(*, 10)``; the pad slot is zero.
  """
  xp = _xp(dp0)
  z = xp.zeros_like(sin_dpsi)
  return xp.concatenate([dp0, dp1, sin_dpsi[..., None], cos_dpsi[..., None],
                         gripper[..., None], z[..., None]], axis=-1)


def pack_camera(dt, r6):
  """Pack the camera block: ``dt (*, 3)`` m, ``r6 (*, 6)`` -> ``(*, 10)``."""
  xp = _xp(dt)
  return xp.concatenate([dt, r6, xp.zeros_like(dt[..., :1])], axis=-1)


def pack_motion(left, right, camera):
  """Concatenate three ``(*, 10)`` blocks into ``(*, 30)``."""
  xp = _xp(left)
  return xp.concatenate([left, right, camera], axis=-1)


def unpack_motion(g) -> dict:
  """``(*, 30)`` -> dict of named fields.

  Keys: ``left``/``right`` (each a dict with ``dp0 (*, 3)``, ``dp1 (*, 3)``,
  ``sin_dpsi (*,)``, ``cos_dpsi (*,)``, ``gripper (*,)``) and ``camera``
  (``dt (*, 3)``, ``r6 (*, 6)``).
  """
  _check_last(g, MOTION_DIM, "g")
  out = {}
  for arm in ("left", "right"):
    b = g[..., MOTION_BLOCKS[arm]]
    out[arm] = {
        "dp0": b[..., ARM_FIELDS["dp0"]],
        "dp1": b[..., ARM_FIELDS["dp1"]],
        "sin_dpsi": b[..., ARM_FIELDS["sin_dpsi"].start],
        "cos_dpsi": b[..., ARM_FIELDS["cos_dpsi"].start],
        "gripper": b[..., ARM_FIELDS["gripper"].start],
    }
  c = g[..., MOTION_BLOCKS["camera"]]
  out["camera"] = {"dt": c[..., CAMERA_FIELDS["dt"]], "r6": c[..., CAMERA_FIELDS["r6"]]}
  return out


def pack_command(blocks: Mapping[str, object], batch_shape=()):
  """Scatter per-block values into ``(*, 80)``.

  Args:
    blocks: block name -> ``(*, n)`` array with ``n <= 10``; values go to the
      block's leading slots, everything else is zero.
    batch_shape: leading shape, used when ``blocks`` is empty.

  Returns:
    ``(u, mask)``: ``(*, 80)`` values and ``(*, 80)`` bool mask of written slots.
  """
  unknown = set(blocks) - set(CMD_BLOCKS)
  if unknown:
    raise ValueError(f"unknown command blocks {sorted(unknown)}; known: {list(CMD_BLOCKS)}")
  first = next(iter(blocks.values()), None)
  xp = np if first is None else _xp(first)
  if first is not None:
    batch_shape = first.shape[:-1]
  pieces, masks = [], []
  for name, sl in CMD_BLOCKS.items():
    v = blocks.get(name)
    n = 0 if v is None else v.shape[-1]
    if n > BLOCK:
      raise ValueError(f"block {name!r} holds at most {BLOCK} values, got {n}")
    if v is None:
      v = xp.zeros(tuple(batch_shape) + (0,))
    pad = xp.zeros(tuple(batch_shape) + (BLOCK - n,), dtype=v.dtype)
    pieces.append(xp.concatenate([v, pad], axis=-1))
    masks.append(np.arange(BLOCK) < n)
  u = xp.concatenate(pieces, axis=-1)
  mask = np.broadcast_to(np.concatenate(masks), tuple(batch_shape) + (COMMAND_DIM,))
  return u, xp.asarray(mask)


def unpack_command(u, counts: Mapping[str, int]) -> dict:
  """``(*, 80)`` -> block name -> ``(*, counts[name])`` leading slots."""
  _check_last(u, COMMAND_DIM, "u")
  return {n: u[..., CMD_BLOCKS[n].start:CMD_BLOCKS[n].start + c] for n, c in counts.items()}


def _check_last(x, n, name):
  if x.shape[-1] != n:
    raise ValueError(f"{name} must have last dimension {n}, got shape {tuple(x.shape)}")
