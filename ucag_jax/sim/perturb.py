"""LIBERO-Plus perturbations (paper Table 4), one family at a time, graded by severity.

The seven families and what each one changes (nothing else):

===========  ==========================================  ===============================
family       changes                                     function
===========  ==========================================  ===============================
camera       ``T_world_cam (4, 4)``, ``K (3, 3)``        :func:`perturb_camera`
robot        initial state ``(80,)`` on masked slots     :func:`perturb_init_state`
language     the instruction string (host Python)        :func:`perturb_instruction`
light        :class:`~ucag_jax.sim.render.Lights`         :func:`perturb_lights`
background   background geoms' ``geom_rgba`` + a         :func:`perturb_background`,
             pattern on their pixels                     :func:`pattern_background`
noise        the rendered uint8 image                    :func:`perturb_image`
layout       object qpos ``(n, 7)``                      :func:`perturb_layout`
===========  ==========================================  ===============================

Severity is a float ``s`` in [0, 1]; ``s = 0`` is exactly the identity (bit for
bit) and ``Perturbation.from_level`` maps LIBERO-Plus-style levels 0..4 to
``s = level / 4``. Every random draw is made once per key and then scaled by
``s`` (common random numbers), so for a fixed key the change grows
monotonically with ``s``. Magnitudes at ``s = 1`` (module constants):

* camera: centre shifted by exactly ``0.10 s`` m in a uniformly random
  direction; then rotated by exactly ``10 s`` deg about a uniformly random
  axis (camera frame); focal length ×``1.25^(±s)`` (random sign: zoom in or
  out, fov about ×0.81..×1.22 at a 45 deg fovy). With ``target_world`` the
  camera is first turned so the target keeps its camera-frame direction
  through the shift (it keeps looking at the workspace).
* robot: joint noise ``N(0, (0.10 s rad)^2)`` per masked slot, clipped to
  ``[q_lo, q_hi]`` when given.
* language: ``level = round(4 s)``; 1: a held-out paraphrase; 2: + a trailing
  distractor clause (", then stay still"); 3: a leading one ("ignore the plate
  and ..."); 4: both.
* light: each light's direction rotated by exactly ``60 s`` deg (about an axis
  perpendicular to it); intensity ×``2^(s u)``, ``u ~ U[-1, 1]``; colour
  ×``(1 - 0.6 s v)`` per channel, ``v ~ U[0, 1]``; ambient ×``2^(s w)``,
  ``w ~ U[-1, 1]``.
* background: colour ``(1 - s) rgb + s c``, ``c ~ U[0, 1]^3`` per geom; the
  pattern (checker or stripes, random period S/16..S/4 px, random angle and
  phase) darkens alternate cells by ``0.5 s``.
* noise: blur (Gaussian, ``sigma = 1.5 s`` px), Gaussian noise (``std = 0.08 s``
  of full scale, i.e. 20.4 s levels), JPEG-like compression (8x8 block DCT in
  YCbCr 4:4:4, libjpeg tables at quality ``100 - 90 s``), in that order.
* layout: offsets of the other objects from the region centre scaled per axis
  by ``1 + s a``, ``a ~ U[0.5, 1]`` (capped so they stay in the region; scaling
  by >= 1 never makes objects closer); ``ceil(s n_d)`` of the ``n_d``
  distractors move from their parked pose to random spots of the region at
  least ``min_dist_m`` from every object on the table, upright, random yaw.

Array functions are pure JAX, written for one example (one camera, one image,
one layout): ``jit`` them and ``vmap`` over keys at the call site. The language
family is host-side Python (strings), deterministic in ``seed``.

The evaluation suite applies one family at a time through :func:`apply`
(before rendering: camera, robot, language, light, background colours, layout)
and :func:`apply_to_frame` (after rendering: background pattern, noise), each
the identity for the other families.

Shape legend (this module): S image side (px), G geoms, Gb background geoms,
L lights, N objects, M placement candidates.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import random
from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax.layout import COMMAND_DIM
from ucag_jax.sim.render import Lights, RenderModel
# The image-space halves of "background" and "noise" (re-exported: they belong to this API).
from ucag_jax.sim.perturb_image import (  # noqa: F401
    BACKGROUND_PATTERN_CONTRAST,
    BACKGROUND_PERIOD_FRAC,
    BLUR_SIGMA_PX,
    JPEG_QUALITY_MIN,
    NOISE_KINDS,
    NOISE_STD,
    gaussian_blur,
    gaussian_noise,
    jpeg_compress,
    jpeg_tables,
    pattern_background,
    perturb_image,
)

FAMILIES = ("camera", "robot", "language", "light", "background", "noise", "layout")
N_LEVELS = 5  # levels 0..4, severity = level / (N_LEVELS - 1)

# Magnitudes at severity 1 (see the module docstring).
CAMERA_SHIFT_M = 0.10
CAMERA_ROT_RAD = math.radians(10.0)
CAMERA_FOCAL_SCALE = 1.25
ROBOT_JOINT_STD_RAD = 0.10
LIGHT_DIR_RAD = math.radians(60.0)
LIGHT_INTENSITY_SCALE = 2.0
LIGHT_TINT = 0.6
LIGHT_AMBIENT_SCALE = 2.0
LAYOUT_SPREAD = 1.0
LAYOUT_CANDIDATES = 64

TRAILING_CLAUSES = (", then stay still", ", and then do nothing else", ", then wait", ", then keep the arm still")
LEADING_CLAUSES = ("ignore the {obj} and ", "do not touch the {obj}; ", "never mind the {obj}, just ")
DISTRACTOR_NOUNS = ("plate", "bowl", "mug", "towel", "ketchup bottle")


# ---- the perturbation and the entry points -----------------------------------------
@dataclasses.dataclass(frozen=True)
class Perturbation:
  """One family at one severity with one seed.

  Attributes:
    family: one of :data:`FAMILIES`.
    severity: in [0, 1]; 0 is the identity.
    seed: integer seed; :meth:`key` derives the family's PRNG key from it.
  """

  family: str
  severity: float
  seed: int = 0

  def __post_init__(self):
    if self.family not in FAMILIES:
      raise ValueError(f"unknown perturbation family {self.family!r}; expected one of {FAMILIES}")
    if not 0.0 <= float(self.severity) <= 1.0:
      raise ValueError(f"severity must be in [0, 1], got {self.severity}")

  @staticmethod
  def from_level(family: str, level: int, seed: int = 0) -> "Perturbation":
    """Level ``0..N_LEVELS-1`` -> severity ``level / (N_LEVELS - 1)``."""
    if not 0 <= int(level) < N_LEVELS:
      raise ValueError(f"level must be in [0, {N_LEVELS - 1}], got {level}")
    return Perturbation(family, int(level) / (N_LEVELS - 1), seed)

  def key(self) -> jax.Array:
    """``PRNGKey(seed)`` folded with the family index (families draw independently)."""
    return jax.random.fold_in(jax.random.PRNGKey(self.seed), FAMILIES.index(self.family))


def batch_keys(seeds, family_index) -> jax.Array:
  """:meth:`Perturbation.key` of many episodes at once.

  Args:
    seeds: ``(B,)`` integer seeds, any int64 (as ``PRNGKey``: their low 32
      bits, and the high 32 bits too when ``jax_enable_x64`` is on).
    family_index: ``(B,)`` indices into :data:`FAMILIES`.

  Returns:
    ``(B, 2)`` uint32 keys, equal row by row to ``Perturbation(FAMILIES[f], s, seed).key()``.
  """
  return _batch_keys(jnp.asarray(seed_keys(seeds)), jnp.asarray(np.asarray(family_index, np.int32)))


def seed_keys(seeds) -> np.ndarray:
  """``PRNGKey(seed)`` of many seeds at once, in NumPy (no JAX dispatch).

  Args:
    seeds: ``(B,)`` integer seeds, any int64 (their low 32 bits, and the high
      32 bits too when ``jax_enable_x64`` is on).

  Returns:
    ``(B, 2)`` uint32 raw keys; ``jax.random.fold_in(key, FAMILIES.index(f))``
    of a row is :meth:`Perturbation.key` (:func:`batch_keys` does it).
  """
  u = np.asarray(seeds, np.int64).view(np.uint64)
  hi = u >> np.uint64(32) if jax.config.jax_enable_x64 else np.zeros_like(u)
  return np.stack([hi, u & np.uint64(0xFFFFFFFF)], axis=-1).astype(np.uint32)


@jax.jit
def _batch_keys(raw_keys, family_index):
  return jax.vmap(jax.random.fold_in)(raw_keys, family_index)


@_pytree.dataclass
class EpisodeSetup:
  """What one evaluation episode starts from: the pieces perturbations change.

  Attributes:
    T_world_cam: ``(4, 4)`` OpenCV pose of the perturbed (third-person) camera.
    K: ``(3, 3)`` its intrinsics.
    init_state: ``(80,)`` initial command-layout state (joint positions).
    state_mask: ``(80,)`` bool, the slots robot noise may touch.
    obj_qpos: ``(N, 7)`` object free-joint qpos (xyz, quat_wxyz), world frame.
    lights: :class:`~ucag_jax.sim.render.Lights`.
    render_model: :class:`~ucag_jax.sim.render.RenderModel`.
    instruction: the task instruction (static).
    heldout_paraphrases: the task's held-out paraphrases (static).
  """

  T_world_cam: jax.Array
  K: jax.Array
  init_state: jax.Array
  state_mask: jax.Array
  obj_qpos: jax.Array
  lights: Lights
  render_model: RenderModel
  instruction: str = _pytree.static_field(default="")
  heldout_paraphrases: tuple[str, ...] = _pytree.static_field(default=())


@dataclasses.dataclass(frozen=True)
class SceneInfo:
  """Static facts about a scene that some families need.

  Attributes:
    background_geom_ids: geom ids of the background (floor, table); add -1 to
      also pattern pixels where nothing is hit.
    region_xy: ``(xmin, xmax, ymin, ymax)`` table region for object centres (m).
    rest_z_m: ``(N,)`` object origin height when resting upright on the table (m).
    distractor_mask: ``(N,)`` bool, objects parked off the table until layout
      perturbation brings them in; ``None`` for none.
    min_dist_m: smallest centre distance between objects on the table (m).
    target_world: ``(3,)`` workspace point whose camera-frame direction the
      shift keeps (see :func:`perturb_camera`); ``None`` for a pure shift.
    q_lo, q_hi: ``(80,)`` joint limits in the command layout, or ``None``.
    distractor_nouns: nouns for the language family's distractor clauses.
  """

  background_geom_ids: tuple[int, ...] = ()
  region_xy: tuple[float, float, float, float] = (-0.3, 0.3, -0.3, 0.3)
  rest_z_m: tuple[float, ...] | None = None
  distractor_mask: tuple[bool, ...] | None = None
  min_dist_m: float = 0.08
  target_world: tuple[float, float, float] | None = None
  q_lo: np.ndarray | None = None
  q_hi: np.ndarray | None = None
  distractor_nouns: tuple[str, ...] = DISTRACTOR_NOUNS


@functools.cache
def _jit(fn):
  """The jitted kernel :func:`apply` calls (severity traced: one compile per shape)."""
  return jax.jit(fn)


def apply(p: Perturbation, setup: EpisodeSetup, info: SceneInfo = SceneInfo()) -> EpisodeSetup:
  """Apply ``p``'s family to the pieces it changes; every other field is returned as is.

  Pre-render families: camera, robot, language, light, background (colours),
  layout. ``noise`` returns ``setup`` unchanged (see :func:`apply_to_frame`).
  """
  key, s = p.key(), p.severity
  if p.family == "camera":
    target = None if info.target_world is None else jnp.asarray(info.target_world, setup.T_world_cam.dtype)
    T, K = _jit(perturb_camera)(key, setup.T_world_cam, setup.K, s, target_world=target)
    return setup.replace(T_world_cam=T, K=K)
  if p.family == "robot":
    state = _jit(perturb_init_state)(key, setup.init_state, setup.state_mask, s, info.q_lo, info.q_hi)
    return setup.replace(init_state=state)
  if p.family == "language":
    return setup.replace(instruction=perturb_instruction(setup.instruction, setup.heldout_paraphrases, s, p.seed,
                                                         info.distractor_nouns))
  if p.family == "light":
    return setup.replace(lights=_jit(perturb_lights)(key, setup.lights, s))
  if p.family == "background":
    k_colour, _ = jax.random.split(key)
    ids = np.asarray(info.background_geom_ids, np.int32)
    return setup.replace(render_model=_jit(perturb_background)(k_colour, setup.render_model, ids, s))
  if p.family == "layout":
    n = setup.obj_qpos.shape[0]
    mask = np.zeros(n, bool) if info.distractor_mask is None else np.asarray(info.distractor_mask, bool)
    if mask.any() and info.rest_z_m is None:
      raise ValueError("layout perturbation with distractors needs SceneInfo.rest_z_m")
    rest = setup.obj_qpos[:, 2] if info.rest_z_m is None else jnp.asarray(info.rest_z_m, setup.obj_qpos.dtype)
    qpos = _jit(perturb_layout)(key, setup.obj_qpos, info.region_xy, s, mask, rest, info.min_dist_m)
    return setup.replace(obj_qpos=qpos)
  return setup  # noise acts on images


def apply_to_frame(p: Perturbation, rgb: jax.Array, geom_id_img: jax.Array, info: SceneInfo = SceneInfo()
                   ) -> jax.Array:
  """Post-render part: background pattern or sensor noise; identity for other families.

  ``rgb (S, S, 3)`` uint8 and ``geom_id_img (S, S)`` int32 from
  :func:`~ucag_jax.sim.render.render`. Returns ``(S, S, 3)`` uint8.
  """
  key, s = p.key(), p.severity
  if p.family == "background":
    _, k_pattern = jax.random.split(key)
    return _jit(pattern_background)(k_pattern, rgb, geom_id_img, np.asarray(info.background_geom_ids, np.int32), s)
  if p.family == "noise":
    return _jit(perturb_image)(key, rgb, s)
  return rgb


def geom_ids_by_prefix(model: mujoco.MjModel, prefixes: Sequence[str] = ("floor", "table")) -> tuple[int, ...]:
  """Ids of the geoms whose name starts with one of ``prefixes`` (host helper)."""
  names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(model.ngeom)]
  return tuple(g for g, n in enumerate(names) if n and any(n.startswith(p) for p in prefixes))


# ---- helpers -------------------------------------------------------------------------
def _unit_vectors(key: jax.Array, shape: tuple[int, ...], dtype) -> jax.Array:
  """Uniform directions on the sphere, ``(*shape, 3)`` (Gaussian, normalised; 0 w.p. 0)."""
  return geometry.normalize(jax.random.normal(key, shape + (3,), dtype))


def _align_rotation(a: jax.Array, b: jax.Array) -> jax.Array:
  """Smallest rotation taking direction ``a (3,)`` to ``b (3,)``. -> ``(3, 3)``.

  ``normalize`` returns 0 for a zero cross product, so parallel inputs give
  the identity exactly (``cross(a, a)`` is exactly 0 in floating point).
  """
  a, b = geometry.normalize(a), geometry.normalize(b)
  c = jnp.cross(a, b)
  angle = geometry.safe_atan2(geometry.safe_norm(c), jnp.dot(a, b))
  return geometry.so3_exp(geometry.normalize(c) * angle)


# ---- camera --------------------------------------------------------------------------
def perturb_camera(key: jax.Array, T_world_cam: jax.Array, K: jax.Array, severity: float | jax.Array,
                   target_world: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
  """Shift, turn and zoom one camera.

  Args:
    key: PRNG key.
    T_world_cam: ``(4, 4)`` OpenCV camera pose.
    K: ``(3, 3)`` intrinsics; the focal terms (upper-left 2x2) are scaled, the
      principal point kept.
    severity: ``()`` in [0, 1].
    target_world: ``(3,)`` optional world point whose camera-frame direction
      (its pixel, before the zoom) the shift keeps: the camera turns by the
      smallest rotation that does it, before the random rotation.

  Returns:
    ``(T_world_cam (4, 4), K (3, 3))``; ``|Δcentre| = 0.10 s`` m and the
    random rotation is ``10 s`` deg exactly.
  """
  k_t, k_r, k_f = jax.random.split(key, 3)
  dtype = T_world_cam.dtype
  s = jnp.asarray(severity, dtype)
  eye0, R = T_world_cam[:3, 3], T_world_cam[:3, :3]
  eye = eye0 + s * CAMERA_SHIFT_M * _unit_vectors(k_t, (), dtype)
  if target_world is not None:
    R = _align_rotation(target_world - eye0, target_world - eye) @ R
  R = R @ geometry.so3_exp(s * CAMERA_ROT_RAD * _unit_vectors(k_r, (), dtype))
  sign = jnp.where(jax.random.bernoulli(k_f), 1.0, -1.0).astype(K.dtype)
  f_scale = jnp.asarray(CAMERA_FOCAL_SCALE, K.dtype) ** (jnp.asarray(severity, K.dtype) * sign)
  K_new = K.at[:2, :2].multiply(f_scale)
  return geometry.se3_from_rt(R, eye), K_new


# ---- robot initial state ---------------------------------------------------------------
def perturb_init_state(key: jax.Array, state_80: jax.Array, mask_80: jax.Array, severity: float | jax.Array,
                       q_lo_80: jax.Array | None = None, q_hi_80: jax.Array | None = None) -> jax.Array:
  """Gaussian joint noise on the masked slots of an ``(80,)`` initial state.

  Args:
    key: PRNG key.
    state_80: ``(80,)`` initial joint positions in the command layout (rad or m).
    mask_80: ``(80,)`` bool; only these slots change (pass the arm slots only
      to leave grippers alone).
    severity: ``()``; noise std ``0.10 s`` rad.
    q_lo_80, q_hi_80: optional ``(80,)`` limits; a noisy value is clipped to
      them (widened to include the unperturbed value, so ``s = 0`` is exact).

  Returns:
    ``(80,)``, equal to ``state_80`` outside ``mask_80``.
  """
  if state_80.shape != (COMMAND_DIM,) or mask_80.shape != (COMMAND_DIM,):
    raise ValueError(f"state and mask must be ({COMMAND_DIM},), got {state_80.shape}, {mask_80.shape}")
  s = jnp.asarray(severity, state_80.dtype)
  q = state_80 + s * ROBOT_JOINT_STD_RAD * jax.random.normal(key, state_80.shape, state_80.dtype)
  if q_lo_80 is not None:
    q = jnp.maximum(q, jnp.minimum(jnp.asarray(q_lo_80, q.dtype), state_80))
  if q_hi_80 is not None:
    q = jnp.minimum(q, jnp.maximum(jnp.asarray(q_hi_80, q.dtype), state_80))
  return jnp.where(mask_80, q, state_80)


# ---- language (host side) -----------------------------------------------------------
def _lower_first(text: str) -> str:
  return text[:1].lower() + text[1:] if text[:1].isupper() and not text[1:2].isupper() else text


def perturb_instruction(instruction: str, heldout_paraphrases: Sequence[str], severity: float, seed: int,
                        distractor_nouns: Sequence[str] = DISTRACTOR_NOUNS) -> str:
  """Held-out paraphrase plus distractor clauses; deterministic in ``seed``.

  ``level = round(4 severity)``: 0 returns ``instruction``; 1 a held-out
  paraphrase (``instruction`` itself if the list is empty); 2 adds a trailing
  clause from :data:`TRAILING_CLAUSES`; 3 a leading one from
  :data:`LEADING_CLAUSES` (naming one of ``distractor_nouns`` that the
  instruction does not mention) instead; 4 both. Host-side Python.
  """
  level = int(round(4 * float(severity)))
  if level == 0:
    return instruction
  rng = random.Random(int(seed))
  text = rng.choice(list(heldout_paraphrases)) if heldout_paraphrases else instruction
  text = text.strip().rstrip(".")
  nouns = [n for n in distractor_nouns if n not in instruction.lower()] or list(distractor_nouns)
  trailing, leading, noun = rng.choice(TRAILING_CLAUSES), rng.choice(LEADING_CLAUSES), rng.choice(nouns)
  if level in (2, 4):
    text = text + trailing
  if level >= 3:
    text = leading.format(obj=noun) + _lower_first(text)
    text = text[:1].upper() + text[1:]
  return text


# ---- light ---------------------------------------------------------------------------
def perturb_lights(key: jax.Array, lights: Lights, severity: float | jax.Array) -> Lights:
  """Turn, dim or brighten and tint the lights (every :class:`Lights` leaf).

  ``(L, ...)`` lights in, the same shapes out. Each direction turns by exactly
  ``60 s`` deg about a random axis perpendicular to it; intensity
  ×``2^(s u)``; colour ×``(1 - 0.6 s v)``; ambient ×``2^(s w)``.
  """
  k_axis, k_int, k_tint, k_amb = jax.random.split(key, 4)
  dtype = lights.dir_world.dtype
  s = jnp.asarray(severity, dtype)
  L = lights.dir_world.shape[0]
  d_Lx3 = lights.dir_world
  a_Lx3 = jax.random.normal(k_axis, (L, 3), dtype)
  axis_Lx3 = geometry.normalize(a_Lx3 - jnp.sum(a_Lx3 * d_Lx3, -1, keepdims=True) * d_Lx3)
  dir_Lx3 = jax.vmap(lambda ax, d: geometry.so3_exp(s * LIGHT_DIR_RAD * ax) @ d)(axis_Lx3, d_Lx3)
  u_L = jax.random.uniform(k_int, (L,), dtype, -1.0, 1.0)
  v_Lx3 = jax.random.uniform(k_tint, (L, 3), dtype)
  w = jax.random.uniform(k_amb, (), dtype, -1.0, 1.0)
  return lights.replace(
      dir_world=dir_Lx3,  # a rotation keeps unit length (no renormalising: s = 0 stays exact)
      intensity=lights.intensity * LIGHT_INTENSITY_SCALE ** (s * u_L),
      rgb=lights.rgb * (1.0 - s * LIGHT_TINT * v_Lx3),
      ambient_rgb=lights.ambient_rgb * LIGHT_AMBIENT_SCALE ** (s * w),  # the renderer clips colours
  )


# ---- background ------------------------------------------------------------------------
def perturb_background(key: jax.Array, rm: RenderModel, background_geom_ids: jax.Array,
                       severity: float | jax.Array) -> RenderModel:
  """Recolour the background geoms: ``rgb <- (1 - s) rgb + s c``, ``c ~ U[0, 1]^3``.

  ``background_geom_ids (Gb,)`` int; negative ids (the ``-1`` that
  :class:`SceneInfo` adds for the pattern's "nothing hit" pixels) name no
  geom and are skipped. Alpha and every other geom are kept. Returns a
  :class:`RenderModel` differing only in those ``geom_rgba`` rows.
  """
  ids = jnp.asarray(background_geom_ids, jnp.int32)
  G = rm.geom_rgba.shape[0]
  rows = jnp.where(ids >= 0, ids, G)  # out of range: dropped by the scatter (a -1 would wrap to the last geom)
  s = jnp.asarray(severity, rm.geom_rgba.dtype)
  c_Gbx3 = jax.random.uniform(key, (ids.shape[0], 3), rm.geom_rgba.dtype)
  old_Gbx3 = rm.geom_rgba[jnp.clip(rows, 0, G - 1), :3]
  new_Gbx3 = old_Gbx3 + s * (c_Gbx3 - old_Gbx3)
  return rm.replace(geom_rgba=rm.geom_rgba.at[rows, :3].set(new_Gbx3, mode="drop"))


# ---- layout -------------------------------------------------------------------------------
def perturb_layout(key: jax.Array, obj_qpos_Nx7: jax.Array, region_xy: Sequence[float], severity: float | jax.Array,
                   distractor_mask_N: jax.Array, rest_z_N: jax.Array, min_dist_m: float,
                   n_candidates: int = LAYOUT_CANDIDATES) -> jax.Array:
  """Spread the task objects and bring distractors onto the table.

  Args:
    key: PRNG key.
    obj_qpos_Nx7: ``(N, 7)`` free-joint qpos (xyz m, quat_wxyz), world frame;
      the task objects start inside the region and ``min_dist_m`` apart.
    region_xy: ``(xmin, xmax, ymin, ymax)`` allowed object centres on the table (m).
    severity: ``()`` in [0, 1].
    distractor_mask_N: ``(N,)`` bool, objects parked off the table.
    rest_z_N: ``(N,)`` origin height of each object resting upright on the
      table (m); read for distractors only.
    min_dist_m: smallest centre distance of a placed distractor to any object
      on the table (m).
    n_candidates: M random spots tried per distractor (static); the first one
      far enough is taken, else the farthest (best effort).

  Returns:
    ``(N, 7)``. Task objects: xy offsets from the region centre scaled per axis
    by ``1 + s a`` (capped to the region), z and orientation kept.
    Distractors: ``ceil(s n_d)`` of them (a random subset, nested in ``s``) at
    ``(x, y, rest_z)`` with a random yaw; the rest stay parked.
  """
  dtype = obj_qpos_Nx7.dtype
  N = obj_qpos_Nx7.shape[0]
  lo = jnp.asarray([region_xy[0], region_xy[2]], dtype)
  hi = jnp.asarray([region_xy[1], region_xy[3]], dtype)
  centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
  s = jnp.asarray(severity, dtype)
  is_d_N = jnp.asarray(distractor_mask_N, bool)
  k_spread, k_order, k_place = jax.random.split(key, 3)

  # Task objects: per-axis scale >= 1 about the centre; pairwise distances never shrink.
  off_Nx2 = obj_qpos_Nx7[:, :2] - centre[None]
  reach_2 = jnp.max(jnp.where(is_d_N[:, None], 0.0, jnp.abs(off_Nx2)), axis=0)
  # Largest scale that keeps every task object inside; guarded where no offset.
  fit_2 = jnp.where(reach_2 > 0, half / jnp.where(reach_2 > 0, reach_2, 1.0), jnp.inf)
  want_2 = 1.0 + s * LAYOUT_SPREAD * jax.random.uniform(k_spread, (2,), dtype, 0.5, 1.0)
  scale_2 = jnp.minimum(want_2, jnp.maximum(fit_2, 1.0))
  # xy + off (scale - 1), not centre + off scale: exact at s = 0.
  xy_Nx2 = jnp.where(is_d_N[:, None], obj_qpos_Nx7[:, :2], obj_qpos_Nx7[:, :2] + off_Nx2 * (scale_2 - 1.0)[None])

  # Distractors: a random order; the first ceil(s n_d) are placed (nested in s).
  prio_N = jax.random.uniform(k_order, (N,))
  rank_N = jnp.sum(is_d_N[None, :] & (prio_N[None, :] < prio_N[:, None]), axis=1)
  n_place = jnp.ceil(s * jnp.sum(is_d_N) - 1e-6)
  place_N = is_d_N & (rank_N < n_place)

  def place(carry, i):
    xy, on_table = carry
    k_xy, k_yaw = jax.random.split(jax.random.fold_in(k_place, i))
    cand_Mx2 = lo[None] + (hi - lo)[None] * jax.random.uniform(k_xy, (n_candidates, 2), dtype)
    d_MxN = geometry.safe_norm(cand_Mx2[:, None, :] - xy[None, :, :])
    near_M = jnp.min(jnp.where(on_table[None, :], d_MxN, jnp.inf), axis=1)
    ok_M = near_M >= min_dist_m
    best = jnp.where(jnp.any(ok_M), jnp.argmax(ok_M), jnp.argmax(near_M))
    xy = jnp.where(place_N[i], xy.at[i].set(cand_Mx2[best]), xy)
    on_table = on_table.at[i].set(on_table[i] | place_N[i])
    return (xy, on_table), jax.random.uniform(k_yaw, (), dtype, -jnp.pi, jnp.pi)

  (xy_Nx2, _), yaw_N = jax.lax.scan(place, (xy_Nx2, ~is_d_N), jnp.arange(N))
  quat_Nx4 = jnp.stack([jnp.cos(0.5 * yaw_N), jnp.zeros_like(yaw_N), jnp.zeros_like(yaw_N), jnp.sin(0.5 * yaw_N)], -1)
  z_N = jnp.where(place_N, jnp.asarray(rest_z_N, dtype), obj_qpos_Nx7[:, 2])
  quat_Nx4 = jnp.where(place_N[:, None], quat_Nx4, obj_qpos_Nx7[:, 3:])
  return jnp.concatenate([xy_Nx2, z_N[:, None], quat_Nx4], axis=1)


#: An object whose centre lies farther than this outside the region (or below the floor) is parked.
PARKED_MARGIN_M = 0.25


def distractor_mask(obj_qpos_Nx7: jax.Array, region_xy: Sequence[float]) -> jax.Array:
  """Which objects are parked off the task region: the distractors :func:`perturb_layout` brings in.

  Args:
    obj_qpos_Nx7: ``(N, 7)`` free-joint qpos (xyz m, quat_wxyz), world frame.
    region_xy: ``(xmin, xmax, ymin, ymax)`` the table region (m).

  Returns:
    ``(N,)`` bool: centre more than :data:`PARKED_MARGIN_M` outside the region
    in x or y, or at ``z <= 0`` (pure jnp).
  """
  x0, x1, y0, y1 = region_xy
  x, y, z = obj_qpos_Nx7[:, 0], obj_qpos_Nx7[:, 1], obj_qpos_Nx7[:, 2]
  m = PARKED_MARGIN_M
  inside = (x > x0 - m) & (x < x1 + m) & (y > y0 - m) & (y < y1 + m) & (z > 0.0)
  return ~inside
