"""Expert plans of the humanoid (gr1, family ``humanoid``): one hand at a time, on the object's side.

* ``lift_object``: the hand on the object's side picks it and lifts it;
* ``object_in_box``: picks it, carries it over the box (on the same side) and lets it down;
* ``tray_to_plate``: picks it off the plate-side half of the tray, puts it on the plate.

The handover (``handover_object``) is :mod:`ucag_jax.experts.plans.handover`;
it shares this module's grasp (:func:`frames`, :func:`grasp_offset`) and
:class:`HumanoidTuning`.

GR1's hands point forward with the palms facing each other (left palm -y,
right palm +y); each reaches (with that orientation) across the midline by
~2 cm at most, and only at x >= 0.08 m (shoulder-roll and elbow limits; near
the body, x ~ 0, to about y = +-0.07), so every plan works with the hand on
the object's side, and the layouts (``tasks._humanoid_layout``) keep what a
task needs on that hand's side. The open thumb reaches ~4 cm off the
fingers, 4-5 cm above p1, the closed hand encloses ~3.5 cm; the carton (4 cm
square) and the bread (4 cm wide, long axis along x) are sized for it. A hand
grasps from beside the object: above it, straight down, close, up. While it
does, its palm normal (the frame's x) is tilted ``tilt_rad`` down (a wrist
roll): the pinky rises off the table and the thumb comes down onto the far
shoulder of the loaf's rounded top instead of riding on it, so p1 can go
down to the loaf's centre (with a level palm the closing fingers push the
loaf away from under the thumb: bread 80 %). Success rates:
``experiments/results/expert_success_humanoid_cpu.md``.

Shapes: P phases (static per task), O objects of the scene.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts.plans._common import E_Z, pick, rest_z, side_select, support_top_z
from ucag_jax.experts.registry import register
from ucag_jax.experts.script import PhaseBuilder, Script, chosen_object
from ucag_jax.experts.tuning import f32

#: The humanoid tasks' objects, in the order of their ``choice[0]``.
OBJECTS = ("bread", "carton")


@dataclasses.dataclass(frozen=True)
class HumanoidTuning:
  """The humanoid plans' tuned constants; per object (bread, carton) where a field is a pair.

  ``grasp``: p1 relative to the object's centre when closing, per object: along the left
  and the right hand's frame x (m), then world up (m) (the hands are not mirror images).
  The carton is taken 1.5 cm above its centre: lower, it tips 15-30 deg in the hand as it is
  carried and falls over when set down (tray_to_plate carton 48 % at its centre, 96 % here,
  seeds 0-99); the loaf 0.8 cm up. ``hold_gamma``: the openness the hand closes to, so that the
  fingers stop on the object: fully closed (γ = 0) the squeeze against the thumb tips the carton
  35-50 deg and pushes the loaf out (bread 88 %); at 0.5 both are held upright (lift_object
  seeds 0-199: 97.5 %).
  """

  grasp: tuple = ((0.005, 0.005, 0.008), (0.0, -0.005, 0.015))  # float32 (object, [left x, right x, up]): see above
  tilt_rad: float = 0.3  # palm normal below the horizontal while grasping (wrist roll limit 0.37 rad)
  above_m: float = 0.10  # approach height above the grasp point
  slow_m: float = 0.012  # p1 step clip while holding (m per control step)
  carry_m: float = 0.02  # p1 step clip carrying sideways (fast: a slow carry lets the object creep and tilt in the hand)
  carry_steps: int = 20  # control steps of a sideways carry
  hold_gamma: float = 0.5  # openness the hand closes to (see above)
  release_dz_m: float = 0.008  # a placed object's centre above its resting height when the hand opens
  creep_m: tuple = (0.04, 0.01)  # a held object creeps this far towards the thumb (palm normal) by the put-down
  creep_fwd_m: tuple = (0.015, 0.0)  # ... and forward (along the fingers)
  place_tilt_rad: tuple = (0.15, 0.1)  # palm tilt carrying and placing (object_in_box bread 18/23 at 0.3, 21/23 at 0.15)
  rim_clear_m: float = 0.05  # a carried object's bottom above the box rim / tray handles


TUNING = HumanoidTuning()


def frames(R_world: jax.Array, tilt_rad) -> tuple[jax.Array, jax.Array]:
  """``approach (2, 3), closing (2, 3)`` of each hand while grasping (world): the palm normal
  turned ``tilt_rad`` below the horizontal about the hand's forward axis, the approach
  (fingers forward) kept as at the start, made orthogonal to it."""
  x = R_world[:, :, 0].at[:, 2].set(0.0)
  x = x / geometry.safe_norm(x, axis=-1, keepdims=True)  # safe: the palm normal is near horizontal
  closing = jnp.cos(tilt_rad) * x - jnp.sin(tilt_rad) * E_Z
  a = R_world[:, :, 2]
  a = a - jnp.sum(a * closing, axis=-1, keepdims=True) * closing
  return a / geometry.safe_norm(a, axis=-1, keepdims=True), closing


def grasp_offset(t: HumanoidTuning, params, R_world, side) -> jax.Array:
  """``(3,)`` p1 minus the object's centre when the hand on ``side`` closes on object ``choice[0]``."""
  off = jnp.asarray(f32(t.grasp))[params.choice[0]]
  return pick([off[0] * R_world[0, :, 0], off[1] * R_world[1, :, 0]], side) + off[2] * E_Z


def _one_hand(t: HumanoidTuning, ph: PhaseBuilder, side, p1_world, R_world, seq) -> PhaseBuilder:
  """Phases in which the hand on ``side`` (traced) follows ``seq``, ``(name, steps, target (3,), γ,
  max_step_m[, tilt_rad])`` each, turned to its grasping frame (:func:`frames`; tilt default
  ``t.tilt_rad``); the other hand holds still, open, in its start pose."""
  for name, steps, tgt, g, max_step, *tilt in seq:
    approach, closing = frames(R_world, tilt[0] if tilt else t.tilt_rad)
    appr = side_select(side, approach[side], R_world[0, :, 2], R_world[1, :, 2])
    clos = side_select(side, closing[side], R_world[0, :, 0], R_world[1, :, 0])
    left, right = side_select(side, tgt, p1_world[0], p1_world[1])
    ph.add(steps, left=left, right=right, gamma=side_select(side, g, 1.0, 1.0), approach=appr, closing=clos,
           max_step_m=max_step, name=name)
  return ph


def _pick_rows(t: HumanoidTuning, at: jax.Array, lift_to, g) -> list:
  """The hand's pick: above ``at`` (p1 when closing), straight down, close to ``g``, up to world z ``lift_to``."""
  return [("above", 25, at + t.above_m * E_Z, 1.0, 0.02), ("down", 20, at, 1.0, 0.02),
          ("close", 20, at, g, t.slow_m), ("lift", 30, at.at[2].set(lift_to), g, t.slow_m)]


def _place_rows(t: HumanoidTuning, at: jax.Array, place: jax.Array, carry_z, g, tilt) -> list:
  """Carry the held object from its pick (p1 at ``at``, already up at ``carry_z``) over ``place``
  (p1 there at release), down, open, up."""
  over = place.at[2].set(carry_z)
  return [("carry", t.carry_steps, over, g, t.carry_m, tilt), ("lower", 20, place, g, 0.008, tilt),
          ("release", 15, place, 1.0, 0.02, tilt), ("retreat", 20, place + 0.10 * E_Z, 1.0, 0.02, tilt)]


def script(ph: PhaseBuilder) -> Script:
  """The humanoid's :class:`~ucag_jax.experts.script.Script` of its phases (full orientation targets)."""
  return ph.script(yaw_target_rad=jnp.zeros(2), yaw_period_rad=jnp.full(2, np.pi), orient="full")


@register("lift_object", "humanoid", tuning=TUNING)
def plan_lift_object(scene, task, params, p1_world, R_world, qpos, t: HumanoidTuning) -> Script:
  """The hand on the object's side (``choice[1]``): above it, down beside it, close, lift; the
  other hand holds still."""
  pos, _ = chosen_object(scene, qpos, OBJECTS, params.choice[0])
  side = params.choice[1]
  at = pos + grasp_offset(t, params, R_world, side)
  g = t.hold_gamma
  seq = _pick_rows(t, at, at[2] + 0.10, g) + [("hold", 10, at + 0.10 * E_Z, g, t.slow_m)]
  return script(_one_hand(t, PhaseBuilder(p1_world, R_world), side, p1_world, R_world, seq))


def _put(t: HumanoidTuning, params, R_world, side, centre_world, off) -> jax.Array:
  """``(3,)`` p1 that puts the held object ``choice[0]`` down centred on ``centre_world (3,)``."""
  n = pick([R_world[0, :, 0], R_world[1, :, 0]], side).at[2].set(0.0)
  n = n / geometry.safe_norm(n, keepdims=True)  # safe: the palm normal is near horizontal
  a = pick([R_world[0, :, 2], R_world[1, :, 2]], side).at[2].set(0.0)
  a = a / geometry.safe_norm(a, keepdims=True)  # safe: the fingers point near horizontally
  return (centre_world + off - jnp.asarray(f32(t.creep_m))[params.choice[0]] * n
          - jnp.asarray(f32(t.creep_fwd_m))[params.choice[0]] * a)


def _carry_z(t: HumanoidTuning, scene, qpos, obj_index, top_z, offset) -> jax.Array:
  """World z of p1 carrying object ``obj_index`` (traced) with its bottom ``t.rim_clear_m`` above ``top_z``."""
  half_z = jnp.asarray(scene.static.obj_half)[jnp.asarray([scene.static.object_index(n) for n in OBJECTS]), 2]
  return top_z + t.rim_clear_m + half_z[obj_index] + offset[2]


def rest_z_of(scene, obj_index, support_top_z) -> jax.Array:
  """World z of object ``obj_index``'s (traced) centre resting upright on a surface at ``support_top_z``."""
  return pick([rest_z(scene, n, support_top_z) for n in OBJECTS], obj_index)


def _pick_and_place(t: HumanoidTuning, scene, params, p1_world, R_world, qpos, clear_top_z, onto: str) -> Script:
  """The hand on side ``choice[1]`` picks object ``choice[0]``, carries it with its bottom above
  ``clear_top_z`` (world z) over the centre of object ``onto``, lowers it onto ``onto``'s support
  surface and lets go; the other hand holds still."""
  pos, _ = chosen_object(scene, qpos, OBJECTS, params.choice[0])
  side = params.choice[1]
  off = grasp_offset(t, params, R_world, side)
  at = pos + off
  st = scene.static
  carry_z = _carry_z(t, scene, qpos, params.choice[0], clear_top_z, off)
  target = st.object_poses(qpos)[st.object_index(onto)]
  place = _put(t, params, R_world, side, target[:3].at[2].set(
      rest_z_of(scene, params.choice[0], support_top_z(scene, qpos, onto)) + t.release_dz_m), off)
  g = t.hold_gamma
  tilt = jnp.asarray(f32(t.place_tilt_rad))[params.choice[0]]
  seq = _pick_rows(t, at, carry_z, g) + _place_rows(t, at, place, carry_z, g, tilt)
  return script(_one_hand(t, PhaseBuilder(p1_world, R_world), side, p1_world, R_world, seq))


@register("object_in_box", "humanoid", tuning=TUNING)
def plan_object_in_box(scene, task, params, p1_world, R_world, qpos, t: HumanoidTuning) -> Script:
  """The hand on the object's side (the box is on that side too) picks it, carries it over the
  box's centre with its bottom above the rim, lowers it onto the floor and lets go."""
  st = scene.static
  box = st.object_poses(qpos)[st.object_index("box")]
  return _pick_and_place(t, scene, params, p1_world, R_world, qpos,
                         box[2] + st.obj_wall_top_z[st.object_index("box")], "box")


@register("tray_to_plate", "humanoid", tuning=TUNING)
def plan_tray_to_plate(scene, task, params, p1_world, R_world, qpos, t: HumanoidTuning) -> Script:
  """The hand on the plate's side (``choice[1]``; the object lies on that half of the tray) picks
  the object off the tray, carries it over the plate's centre with its bottom above the tray's
  handles, lowers it onto the plate and lets go."""
  st = scene.static
  tray = st.object_poses(qpos)[st.object_index("tray")]
  return _pick_and_place(t, scene, params, p1_world, R_world, qpos,
                         tray[2] + st.obj_half[st.object_index("tray"), 2], "plate")
