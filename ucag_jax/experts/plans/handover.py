"""Expert plan of gr1's ``handover_object``: set down at the midline, re-planned pickup, a second attempt.

GR1's two hands cannot both close round a 4 cm object at once (each hand's
thumb sits on the side the other hand's fingers need, and the carton is too
short to take by two heights), so the giver (``choice[1]``) picks the object,
sets it down upright on the table at a spot at the midline, lets go and
withdraws; the receiver then picks it up there and lifts it. The spot lies in
front of the tray (the layout moves the tray back for this task), where both
hands reach and the receiver's fingers still point forward.

The loaf turns ~50 deg about z in the giver's hand. Released above its
resting height it drops upright and free of the hand; the opened hand then
presses across against its back end (``push_m``, a target the hand does not
reach: it stalls against the loaf), eases off (``relief_m``) and, drawn back
along its fingers, drags the loaf's back end with it, which turns the loaf
back to lie along x, ~1 cm on the receiver's side. A loaf still diagonal
after that gets the push and drag again, shifted with its back end (the
``redrag_*`` phases, re-planned on where the loaf lies). The receiver's
phases are re-planned on where the object came to rest (``receive_above``);
a receiver whose first grasp does not hold the object lets go, rises and
takes it again where it lies (``retry_*``, re-planned at ``retry_above``); a
success in the first hold phase (``receive_hold``, the spec's ``end_phase``)
ends the episode there, so the second attempt runs only for those that need
it. Phases are named; nothing here refers to a phase by position.

Why each constant has its value: :class:`HandoverTuning` (one line each) and
``experiments/results/expert_tuning_log.md`` (the sweeps).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts.plans import humanoid
from ucag_jax.experts.plans._common import E_X, E_Z, pick
from ucag_jax.experts.registry import register
from ucag_jax.experts.script import PhaseBuilder, Script, chosen_object
from ucag_jax.experts.tuning import f32, f32_tuple

#: The giver's phases with the carry tilt (``give_carry_tilt_rad``) instead of its grasp tilt.
GIVE_CARRY_PHASES = ("carry", "set_down", "let_go")
#: The giver's phases with its hand turned about z towards the object's yaw (``give_yaw_*``).
GIVE_YAW_PHASES = ("start", "above", "down", "close")


@dataclasses.dataclass(frozen=True)
class HandoverTuning:
  """The handover plan's tuned constants; a pair is per object (bread, carton); m, rad, control steps.

  Float tuples are used as float32. ``humanoid``: the grasp it shares with the humanoid plans.
  """

  humanoid: humanoid.HumanoidTuning = humanoid.TUNING  # grasp offsets, tilt, hold openness, step clips
  handover_xy_m: tuple = ((0.115, 0.0), (0.115, 0.0))  # set-down spot (world xy): both reach, receiver's fingers forward
  back_off_m: float = 0.06  # opened giver hand drawn back along its fingers first (sideways it drags the object)
  handover_creep_m: tuple = ((-0.015, -0.012), (-0.008, -0.012))  # released centre vs giver p1: along palm normal, x
  handover_near_m: float = 0.06  # an object this close (xy) to the spot has been set down there
  give_dz_m: tuple = (0.015, 0.0)  # giver's grasp higher than the humanoid grasp: the loaf turns 45-55 deg, not ~60
  give_release_dz_m: tuple = (0.02, 0.0)  # released higher: the loaf drops upright, free of the palm
  push_m: tuple = (0.03, 0.0)  # open hand's target across its back end (along its palm normal; it stalls there)
  push_dz_m: tuple = (-0.02, 0.0)  # ... and down
  push_tilt_rad: tuple = (0.0, 0.0)  # palm tilt while pushing and withdrawing (upright)
  relief_m: tuple = (0.02, 0.0)  # eased back from the push target (along -palm normal)
  push_steps: int = 30  # control steps of a push
  redrag_yaw_rad: tuple = f32_tuple(np.radians(np.array([28.0, 62.0], np.float32)))  # loaf yaws that get a 2nd drag
  loaf_half_l_m: float = 0.055  # half the loaf's length (its back end from its centre)
  rel_c_m: tuple = (-0.006, 0.026)  # release centre from the spot after the first drag: along x, along n_g
  rel_yaw_rad: float = float(np.radians(50.0))  # the loaf's yaw at release that the first drag turns back
  redrag_clip_m: float = 0.03  # largest shift of the second drag (with the loaf's back end)
  redrag_start_m: float = 0.01  # second push starts this far back across (further: comes down on the loaf)
  relief_steps: int = 10  # control steps of an ease-off
  recv_end_m: float = 0.015  # a loaf lying across is taken this far from its centre towards the receiver's end
  recv_across_rad: float = float(np.radians(55.0))  # a loaf lies across when its axis is this far from world x
  recv_dz_m: float = 0.025  # the receiver takes a loaf lying along x this much higher (no drift at its reach)
  recv_hold_steps: int = 40  # the receiver's hold phase: long enough for a hand near its reach, which lifts slowly
  recv_in_m: float = 0.015  # ... and this much towards the midline (its closing hand does not push it across)
  give_carry_tilt_rad: tuple = (0.3, 0.0)  # giver's palm tilt carrying / setting down (carton upright: it leans less)
  give_carry_dz_m: tuple = (0.01, 0.06)  # lift above the take for the carry (loaf low: it swings on less)
  give_yaw_on: tuple = (1.0, 0.0)  # whether the giver's hand turns towards the object's yaw (the loaf)
  give_yaw_short_rad: tuple = (0.10, 0.0)  # ... stopping this much short of it (not pushed forward in the hand)
  give_yaw_max_rad: float = 0.35  # largest such turn (the loaf starts within 0.2 rad of x)
  give_carton_band_rad: tuple = f32_tuple(np.radians(np.array([[-36.0, -23.0], [-5.0, 10.0]], np.float32)))  # tipping yaws per giver
  give_carton_rel_rad: float = float(np.radians(20.0))  # a carton in its band is turned to point this much against


TUNING = HandoverTuning()


class _Geometry(NamedTuple):
  """Where the handover's phases go (world, m) and the giver's tilts, from one environment's start."""

  home_g: jax.Array
  home_r: jax.Array
  at_g: jax.Array
  carry_z: jax.Array
  put: jax.Array
  push: jax.Array
  relief: jax.Array
  back_off: jax.Array
  up2: jax.Array
  push2: jax.Array
  relief2: jax.Array
  back2: jax.Array
  lift2: jax.Array
  at_r: jax.Array
  at_r2: jax.Array
  g_hold: float
  tilt: float
  push_tilt: jax.Array


class Row(NamedTuple):
  """One phase of the handover: both hands' targets and openness, the step clip, the giver's palm tilt."""

  name: str
  steps: int
  t_g: jax.Array
  gam_g: float
  t_r: jax.Array
  gam_r: float
  max_step_m: float
  tilt_g: jax.Array | float


def _rows(t: HandoverTuning, g: _Geometry) -> list[Row]:
  """The handover's phases, in order (giver: pick, set down, push and drag twice; then the receiver)."""
  hu = t.humanoid
  home_g, home_r, g_hold, T, Tp = g.home_g, g.home_r, g.g_hold, g.tilt, g.push_tilt
  return [Row(*r) for r in (
      ("start", 1, home_g, 1.0, home_r, 1.0, 0.02, T),
      ("above", 24, g.at_g + hu.above_m * E_Z, 1.0, home_r, 1.0, 0.02, T),
      ("down", 20, g.at_g, 1.0, home_r, 1.0, 0.02, T),
      ("close", 20, g.at_g, g_hold, home_r, 1.0, hu.slow_m, T),
      ("lift", 20, g.at_g.at[2].set(g.carry_z), g_hold, home_r, 1.0, hu.slow_m, T),
      ("carry", hu.carry_steps, g.put.at[2].set(g.carry_z), g_hold, home_r, 1.0, hu.carry_m, T),
      ("set_down", 20, g.put, g_hold, home_r, 1.0, 0.008, T),
      ("let_go", 15, g.put, 1.0, home_r, 1.0, 0.02, T),
      ("push", t.push_steps, g.push, 1.0, home_r, 1.0, 0.004, Tp),  # pressed across (the loaf)
      ("ease_off", t.relief_steps, g.relief, 1.0, home_r, 1.0, 0.004, Tp),
      ("draw_back", 15, g.relief + g.back_off, 1.0, home_r, 1.0, 0.01, Tp),  # drawn back out along the fingers
      ("rise", 15, g.relief + g.back_off + 0.08 * E_Z, 1.0, home_r, 1.0, 0.02, Tp),
      # a loaf left diagonal: the push, ease-off and drag again, shifted with its back end (re-planned)
      ("redrag_above", 20, g.up2 + 0.08 * E_Z, 1.0, home_r, 1.0, 0.02, Tp),
      ("redrag_down", 15, g.up2, 1.0, home_r, 1.0, 0.01, Tp),
      ("redrag_push", t.push_steps, g.push2, 1.0, home_r, 1.0, 0.004, Tp),
      ("redrag_ease_off", t.relief_steps, g.relief2, 1.0, home_r, 1.0, 0.004, Tp),
      ("redrag_draw_back", 15, g.relief2 + g.back2, 1.0, home_r, 1.0, 0.01, Tp),
      ("redrag_rise", 15, g.lift2, 1.0, home_r, 1.0, 0.02, Tp),
      ("giver_home", 20, home_g, 1.0, home_r, 1.0, 0.02, Tp),
      ("receive_above", 25, home_g, 1.0, g.at_r + hu.above_m * E_Z, 1.0, 0.02, Tp),  # the receiver (re-planned)
      ("receive_down", 20, home_g, 1.0, g.at_r, 1.0, 0.02, Tp),
      ("receive_approach", 16, home_g, 1.0, g.at_r, 1.0, 0.01, Tp),
      ("receive_close", 20, home_g, 1.0, g.at_r, g_hold, hu.slow_m, Tp),
      ("receive_lift", 30, home_g, 1.0, g.at_r + 0.10 * E_Z, g_hold, hu.slow_m, Tp),
      ("receive_hold", t.recv_hold_steps, home_g, 1.0, g.at_r + 0.10 * E_Z, g_hold, hu.slow_m, Tp),
      # not held: the receiver lets go, rises and takes the object again where it lies (re-planned)
      ("retry_let_go", 15, home_g, 1.0, g.at_r + 0.10 * E_Z, 1.0, 0.01, Tp),
      ("retry_rise", 15, home_g, 1.0, g.at_r + 0.16 * E_Z, 1.0, 0.02, Tp),
      ("retry_above", 25, home_g, 1.0, g.at_r2 + hu.above_m * E_Z, 1.0, 0.02, Tp),
      ("retry_down", 20, home_g, 1.0, g.at_r2, 1.0, 0.02, Tp),
      ("retry_approach", 16, home_g, 1.0, g.at_r2, 1.0, 0.01, Tp),
      ("retry_close", 20, home_g, 1.0, g.at_r2, g_hold, hu.slow_m, Tp),
      ("retry_lift", 30, home_g, 1.0, g.at_r2 + 0.10 * E_Z, g_hold, hu.slow_m, Tp),
      ("retry_hold", t.recv_hold_steps, home_g, 1.0, g.at_r2 + 0.10 * E_Z, g_hold, hu.slow_m, Tp),
  )]


@register("handover_object", "humanoid", tuning=TUNING,
          replan_phases=("redrag_above", "receive_above", "retry_above"), end_phase="receive_hold")
def plan_handover_object(scene, task, params, p1_world, R_world, qpos, t: HandoverTuning) -> Script:
  """The giver (``choice[1]``) picks the object, sets it down at the midline spot and withdraws
  home (the loaf: pushed and dragged back to lie along x first); the receiver then picks it up
  there and lifts it."""
  hu = t.humanoid
  obj = params.choice[0]
  pos, yaw0 = chosen_object(scene, qpos, humanoid.OBJECTS, obj)
  giver = params.choice[1]
  recv = 1 - giver
  g_hold = hu.hold_gamma
  off_g = humanoid.grasp_offset(hu, params, R_world, giver) + jnp.asarray(f32(t.give_dz_m))[obj] * E_Z
  off_r = humanoid.grasp_offset(hu, params, R_world, recv)
  st = scene.static
  rest_z = humanoid.rest_z_of(scene, obj, st.table_top_z)
  spot_xy = jnp.asarray(f32(t.handover_xy_m))[obj]
  spot = jnp.array([spot_xy[0], spot_xy[1], rest_z])
  # The giver's palm normal at the spot points across the midline (towards the receiver's side).
  n_g = pick([R_world[0, :, 0], R_world[1, :, 0]], giver).at[2].set(0.0)
  n_g = n_g / geometry.safe_norm(n_g, keepdims=True)  # safe: the palm normal is near horizontal
  creep = jnp.asarray(f32(t.handover_creep_m))[obj]
  put = (spot - creep[0] * n_g + off_g
         + (hu.release_dz_m + jnp.asarray(f32(t.give_release_dz_m))[obj]) * E_Z)
  at_g = pos + off_g
  carry_z = at_g[2] + jnp.asarray(f32(t.give_carry_dz_m))[obj]
  push = put + jnp.asarray(f32(t.push_m))[obj] * n_g + jnp.asarray(f32(t.push_dz_m))[obj] * E_Z
  relief = push - jnp.asarray(f32(t.relief_m))[obj] * n_g
  # The receiver grasps the object where it lies once it is down at the spot (the re-plan at
  # "receive_above" sees it there); the first plan, made while the object is still on the
  # giver's side, aims at where it is expected to come to rest.
  expected = spot + creep[1] * E_X
  down = jnp.linalg.norm((pos - spot)[:2]) < t.handover_near_m
  at_r = jnp.where(down, pos.at[2].set(rest_z), expected) + off_r
  n_r = pick([R_world[0, :, 0], R_world[1, :, 0]], recv).at[2].set(0.0)
  n_r = n_r / geometry.safe_norm(n_r, keepdims=True)  # safe: the palm normal is near horizontal
  u = jnp.stack([jnp.cos(yaw0), jnp.sin(yaw0), jnp.zeros(())])  # the loaf's axis (where it lies)
  along_n = jnp.sum(u * n_r)
  lies_across = (jnp.abs(along_n) > np.sin(t.recv_across_rad)) & (obj == 0)

  def loaf_grasp(at, along, across):
    """The receiver's grasp point ``at`` moved for a loaf lying along x or across."""
    at = at + jnp.where(along, t.recv_dz_m, 0.0) * E_Z
    at = at + jnp.where(along, t.recv_in_m, 0.0) * n_r  # towards the midline
    return at - jnp.where(across, t.recv_end_m * jnp.sign(along_n), 0.0) * u  # towards the receiver's end

  across = lies_across & down
  at_r = loaf_grasp(at_r, down & (obj == 0) & ~across, across)
  # The second attempt (re-planned at "retry_above") takes the object wherever it lies now.
  at_r2 = loaf_grasp(pos.at[2].set(rest_z) + off_r, (obj == 0) & ~lies_across, lies_across)
  a_g = pick([R_world[0, :, 2], R_world[1, :, 2]], giver).at[2].set(0.0)
  back_off = -t.back_off_m * a_g / geometry.safe_norm(a_g, keepdims=True) + 0.01 * E_Z  # safe: near horizontal
  home_g, home_r = p1_world[giver], p1_world[recv]
  # Second drag: a loaf lying 30-60 deg the way it turns in the giver's hand once the first drag is
  # done. The hand repeats the push and drag shifted by where the loaf's back end lies now against
  # where it lies after a release that the first drag turns back (centre rel_c_m, yaw rel_yaw_rad).
  sgn_g = jnp.where(giver == 1, 1.0, -1.0)
  yaw_m = jnp.mod(yaw0 + np.pi / 2, np.pi) - np.pi / 2
  redrag_yaw = f32(t.redrag_yaw_rad)
  diag = down & (obj == 0) & (sgn_g * yaw_m > redrag_yaw[0]) & (sgn_g * yaw_m < redrag_yaw[1])
  half_l = t.loaf_half_l_m
  rel_c = f32(t.rel_c_m)
  b_now = pos[:2] - half_l * jnp.stack([jnp.cos(yaw_m), jnp.sin(yaw_m)])
  c_ref = spot[:2] + rel_c[1] * n_g[:2] + jnp.array([rel_c[0], 0.0])
  b_ref = c_ref - half_l * jnp.stack([jnp.cos(t.rel_yaw_rad), sgn_g * jnp.sin(t.rel_yaw_rad)])
  shift = jnp.clip(b_now - b_ref, -t.redrag_clip_m, t.redrag_clip_m)
  shift = jnp.concatenate([shift, jnp.zeros(1)])
  up2 = jnp.where(diag, put + shift - t.redrag_start_m * n_g, home_g)
  push2 = jnp.where(diag, push + shift, up2)
  relief2 = jnp.where(diag, relief + shift, up2)
  back2 = jnp.where(diag, back_off, jnp.zeros(3))
  lift2 = jnp.where(diag, relief2 + back2 + 0.08 * E_Z, home_g)
  geo = _Geometry(home_g=home_g, home_r=home_r, at_g=at_g, carry_z=carry_z, put=put, push=push, relief=relief,
                  back_off=back_off, up2=up2, push2=push2, relief2=relief2, back2=back2, lift2=lift2, at_r=at_r,
                  at_r2=at_r2, g_hold=g_hold, tilt=hu.tilt_rad, push_tilt=jnp.asarray(f32(t.push_tilt_rad))[obj])
  role = lambda v_g, v_r: (jnp.where(giver == 0, v_g, v_r), jnp.where(giver == 1, v_g, v_r))
  Tc = jnp.asarray(f32(t.give_carry_tilt_rad))[obj]
  approach, closing = humanoid.frames(R_world, hu.tilt_rad)
  sgn = jnp.where(giver == 1, 1.0, -1.0)  # the way the loaf turns in the giver's hand (about +z: right hand)
  yaw_s = jnp.mod(yaw0 + np.pi / 2, np.pi) - np.pi / 2  # the loaf's yaw, modulo its symmetry
  psi_g = jnp.clip(yaw_s - jnp.sign(yaw_s) * jnp.asarray(f32(t.give_yaw_short_rad))[obj],
                   -t.give_yaw_max_rad, t.give_yaw_max_rad) * jnp.asarray(f32(t.give_yaw_on))[obj]
  w = jnp.mod(yaw0 + np.pi / 4, np.pi / 2) - np.pi / 4  # the carton's yaw modulo its square's symmetry
  band = jnp.asarray(f32(t.give_carton_band_rad))[giver]
  turn_c = (sgn * w >= band[0]) & (sgn * w <= band[1]) & (obj == 1)
  psi_c = jnp.clip(w + sgn * t.give_carton_rel_rad, -t.give_yaw_max_rad, t.give_yaw_max_rad)
  psi_g = jnp.where(turn_c, psi_c, psi_g)
  Rzg = geometry.so3_exp(psi_g * E_Z)  # the giver's hand turned by psi_g about world z
  ph = PhaseBuilder(p1_world, R_world)
  for row in _rows(t, geo):
    tilt_g = Tc if row.name in GIVE_CARRY_PHASES else row.tilt_g
    a_t, c_t = humanoid.frames(R_world, tilt_g)
    if row.name in GIVE_YAW_PHASES:
      a_t, c_t = a_t @ Rzg.T, c_t @ Rzg.T
    left, right = role(row.t_g, row.t_r)
    ph.add(row.steps, left=left, right=right, gamma=role(row.gam_g, row.gam_r), max_step_m=row.max_step_m,
           approach=role(a_t[giver], approach[recv]), closing=role(c_t[giver], closing[recv]), name=row.name)
  return humanoid.script(ph)
