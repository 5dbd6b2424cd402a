"""Scripted expert plans for the bimanual (aloha, arx) and humanoid (gr1) tasks.

A plan turns one environment's start (task params, anchors, frames, ``qpos``)
into a :class:`~ucag_jax.sim.scripted.Script`: a fixed number of phases per
task, each with a world-frame target of each grasp anchor p1 and a gripper
openness γ. :func:`ucag_jax.sim.scripted.robot_command` follows it through
``ucag_jax.translate`` (resolved rate, one step at a time). Grasps are
friction only.

Signature of every plan (pure jnp in the arrays; ``jax.vmap`` over a batch):
``plan(scene, task, params, p1_world (2, 3), R_world (2, 3, 3), qpos (nq,)) -> Script``.
:data:`PLANS` maps task names to plans, :data:`FAMILIES` to their embodiment
families; importing the module registers them with
:func:`ucag_jax.data.experts.register`.

Bimanual (aloha and arx run the same plans): top-down grasps (the gripper
turns from its horizontal home pose through ``Script.approach_world``, the
closing axis lines up with the cube faces or across the tray handles):

* ``handover_block``: left picks, holds the cube up near the middle by its x
  faces; the right gripper, horizontal as at home, takes it by its y faces;
  the left opens and backs off;
* ``lift_tray``: both grippers on the handle walls, close, lift level;
* ``place_cube_side_plate``: the arm on that side picks and places;
* ``cubes_in_box``: each arm lowers the cube on its side into its half of the box.

Humanoid (gr1): one hand at a time, on the object's side, grasping from beside
the object with the palm tilted down (see the section's comment):

* ``lift_object``: the hand on the object's side picks it and lifts it;
* ``object_in_box``: picks it, carries it over the box (on the same side) and lets it down;
* ``tray_to_plate``: picks it off the plate-side half of the tray, puts it on the plate;
* ``handover_object``: the giver sets the object down at the midline and withdraws, the
  receiver picks it up there (the two hands cannot both close round it at once); the
  receiver's phases are re-planned on where the object came to rest (``replan_phase``).

Success rates: ``experiments/results/expert_success_humanoid_cpu.md``.

Shapes: P phases (static per task), O objects of the scene.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.data import experts
from ucag_jax.sim import scripted

PlanFn = Callable[..., scripted.Script]


class _Phases:
  """Builds a :class:`Script` phase by phase; an arm keeps its last target, openness and
  approach unless a phase gives new ones.

  Args:
    p1_world: ``(2, 3)`` grasp anchors at the start (each arm's first target).
    R_world: ``(2, 3, 3)`` manipulator frames at the start (each arm's first approach: its z).
  """

  def __init__(self, p1_world: jax.Array, R_world: jax.Array):
    self._now = {"target": [p1_world[0], p1_world[1]], "gamma": [jnp.ones(()), jnp.ones(())],
                 "approach": [R_world[0, :, 2], R_world[1, :, 2]],
                 "closing": [R_world[0, :, 0], R_world[1, :, 0]]}
    self._rows = {k: [] for k in self._now}
    self.steps, self.aligns, self.max_steps = [], [], []

  def add(self, steps: int, left=None, right=None, gamma=(None, None), approach=(None, None),
          closing=(None, None), align=(False, False), max_step_m: float = scripted.DEFAULT_MAX_STEP_M):
    """One phase of ``steps`` control steps.

    Args:
      left, right: ``(3,)`` new p1 target of that arm (world, m).
      gamma: per arm, new openness in [0, 1].
      approach: per arm, new ``(3,)`` approach direction (world).
      closing: per arm, new ``(3,)`` direction of the frame's x axis (world; scripts with
        ``orient=True``).
      align: per arm (bool, may be traced), turn the closing axis to the script's yaw target in
        this phase.
      max_step_m: clip of each p1 step in this phase (m per control step).
    """
    for key, new in (("target", (left, right)), ("gamma", gamma), ("approach", approach), ("closing", closing)):
      for m in range(2):
        if new[m] is not None:
          self._now[key][m] = jnp.asarray(new[m], jnp.float32)
      self._rows[key].append(jnp.stack(self._now[key]))
    self.steps.append(int(steps))
    self.aligns.append(jnp.stack([jnp.asarray(a, bool) for a in align]))
    self.max_steps.append(float(max_step_m))
    return self

  def script(self, yaw_target_rad, yaw_period_rad, orient: str = "approach",
             active=(True, True)) -> scripted.Script:
    """The :class:`~ucag_jax.sim.scripted.Script` (``yaw_target_rad (2,)``, ``yaw_period_rad (2,)``: see there).

    Args:
      orient: ``"approach"``: the frames turn to / hold the phases' approach directions;
        ``"full"``: approach and closing axis; ``"none"``: no orientation targets (Δp0 = Δp1).
    """
    if orient not in ("approach", "full", "none"):
      raise ValueError(f"orient must be 'approach', 'full' or 'none', got {orient!r}")
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    rows = {k: f32(jnp.stack(v)) for k, v in self._rows.items()}
    return scripted.Script(
        target_world=rows["target"], gamma=rows["gamma"], phase_end=jnp.asarray(np.cumsum(self.steps), jnp.int32),
        active=jnp.asarray(active), yaw_target_rad=f32(yaw_target_rad), align=jnp.stack(self.aligns),
        yaw_period_rad=f32(yaw_period_rad), max_step_m=f32(self.max_steps),
        approach_world=None if orient == "none" else rows["approach"],
        closing_world=rows["closing"] if orient == "full" else None)


def _obj_pose(scene, qpos: jax.Array, names: Sequence[str], index=0) -> tuple[jax.Array, jax.Array]:
  """``pos (3,)`` (world, m) and yaw ``()`` (rad) of ``names[index]`` (``index`` may be traced)."""
  poses = scene.static.object_poses(qpos)[jnp.asarray([scene.static.object_index(n) for n in names])]
  pose = poses[index]
  return pose[:3], scripted._yaw_rad(pose[3:7])


def _pick(choices: Sequence[jax.Array], index) -> jax.Array:
  """``choices[index]`` for a traced integer ``index`` (arrays of one shape)."""
  return jnp.stack(choices)[index]


def _side_select(side, value, hold_left, hold_right):
  """Per arm: ``value`` for the arm on ``side`` (0 left, traced), the ``hold_*`` value for the other."""
  return jnp.where(side == 0, value, hold_left), jnp.where(side == 1, value, hold_right)


_E_X = jnp.array([1.0, 0.0, 0.0])
_E_Z = jnp.array([0.0, 0.0, 1.0])

# ---- bimanual (aloha, arx) --------------------------------------------------------------------------
# At home both grippers point horizontally at each other (approach +x for the left arm, -x for
# the right), jaws closing along world y. For top grasps a plan turns the approach straight down
# (Script.approach_world) while moving above the object, and lines the closing axis up with the
# object's faces (yaw alignment) before going down.
_BI_CUBES = ("cube_red", "cube_blue")
_DOWN = jnp.array([0.0, 0.0, -1.0])
_BI_ABOVE_M = 0.10  # approach height above the grasp point
_BI_CARRY_Z_M = 0.90  # carrying height of a held cube's centre (world z)
_BI_MID_Y_M = -0.019  # the arms' mounting line (world y): the handover point's y
_BI_HANDOVER_Z_M = 0.90  # the held cube's centre at the handover (world z)
_BI_HANDOVER_X_M = -0.08  # the handover point's x: nearer the left arm (ARX: the middle is at its reach)


def plan_handover_block(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The left arm picks the cube ``choice[0]`` top-down (jaws across its x faces) and holds it up
  in the middle; the right arm, pointing across as at home, takes it by its y faces; the left
  lets go and backs off upwards."""
  cube, yaw = _obj_pose(scene, qpos, _BI_CUBES, params.choice[0])
  grasp_l = cube + jnp.array([0.0, 0.0, 0.008])  # pads on the upper part: room for the right jaws
  mid = jnp.array([_BI_HANDOVER_X_M, _BI_MID_Y_M, _BI_HANDOVER_Z_M])
  take_r = mid + jnp.array([0.006, 0.0, 0.0])  # right jaws across the y faces, the left's on the x faces
  ph = _Phases(p1_world, R_world)
  ph.add(25, left=grasp_l + _BI_ABOVE_M * _E_Z, right=take_r + 0.14 * _E_X, approach=(_DOWN, None))
  ph.add(10, align=(True, False))
  ph.add(18, left=grasp_l, align=(True, False))
  ph.add(12, gamma=(0.0, None))
  ph.add(20, left=grasp_l.at[2].set(_BI_CARRY_Z_M + 0.008))
  ph.add(25, left=mid + jnp.array([0.0, 0.0, 0.008]))
  ph.add(22, right=take_r)
  ph.add(12, gamma=(None, 0.0))
  ph.add(12, gamma=(1.0, None))
  ph.add(20, left=mid + jnp.array([-0.05, 0.0, 0.15]))
  # Left jaws across the cube's x faces: its x axis at the cube's yaw, mod pi.
  return ph.script(yaw_target_rad=jnp.stack([yaw, jnp.zeros(())]), yaw_period_rad=jnp.array([np.pi, np.pi]))


def _rest_z(scene, obj: str, support_top_z) -> jax.Array:
  """World z of ``obj``'s origin resting upright on a surface at ``support_top_z``."""
  return support_top_z + scene.static.obj_half[scene.static.object_index(obj), 2]


def _support_top_z(scene, qpos, support: str) -> jax.Array:
  """World z of the surface things rest on in ``support`` (plate / tray top, box floor)."""
  st = scene.static
  i = st.object_index(support)
  return st.object_poses(qpos)[i, 2] + st.obj_support_z[i]


_BI_GRASP_DZ_M = 0.010  # p1 above a cube's centre when closing (the pads clear the table and plate rims)
_BI_RELEASE_DZ_M = 0.006  # a placed cube's centre above its resting height when the jaws open


def plan_place_cube_side_plate(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The arm on side ``choice[1]`` picks cube ``choice[0]`` top-down and puts it on that side's
  plate; the other arm holds still."""
  cube, yaw = _obj_pose(scene, qpos, _BI_CUBES, params.choice[0])
  side = params.choice[1]
  plate, _ = _obj_pose(scene, qpos, ("plate_left", "plate_right"), side)
  plate_top_z = plate[2] + scene.static.obj_support_z[scene.static.object_index("plate_left")]  # plates alike
  grasp = cube + _BI_GRASP_DZ_M * _E_Z
  place = plate.at[2].set(_rest_z(scene, "cube_red", plate_top_z) + _BI_GRASP_DZ_M + _BI_RELEASE_DZ_M)
  carry_z = _BI_CARRY_Z_M - 0.05
  worker = [grasp + _BI_ABOVE_M * _E_Z, grasp + _BI_ABOVE_M * _E_Z, grasp, grasp, grasp.at[2].set(carry_z),
            place.at[2].set(carry_z), place, place, place + 0.12 * _E_Z]
  gam = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
  steps = [25, 10, 18, 12, 15, 25, 20, 10, 20]
  aligns = [False, True, True, False, False, False, False, False, False]
  max_steps = [0.02, 0.02, 0.015, 0.02, 0.012, 0.012, 0.008, 0.02, 0.02]
  ph = _Phases(p1_world, R_world)
  for tgt, g, n, al, ms in zip(worker, gam, steps, aligns, max_steps):
    left, right = _side_select(side, tgt, p1_world[0], p1_world[1])
    ph.add(n, left=left, right=right, gamma=_side_select(side, g, 1.0, 1.0),
           approach=_side_select(side, _DOWN, R_world[0, :, 2], R_world[1, :, 2]),
           align=_side_select(side, al, False, False), max_step_m=ms)
  return ph.script(yaw_target_rad=jnp.stack([yaw, yaw]), yaw_period_rad=jnp.full(2, np.pi / 2))


_BI_HANDLE_OPEN = 0.7  # gripper openness above a tray handle (2.4 cm wall; aloha 2.6, arx 3.1 cm per jaw)


def plan_lift_tray(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """Both arms top-down on the tray's handle walls (jaws across them, along the tray's x),
  close together and lift it level."""
  st = scene.static
  i = st.object_index("tray")
  pose = st.object_poses(qpos)[i]
  R_tray = geometry.quat_to_matrix(geometry.quat_normalize(pose[3:7]))
  yaw = scripted._yaw_rad(pose[3:7])
  handles = pose[:3] + jnp.asarray(st.obj_handles[i]) @ R_tray.T  # (2, 3): -x end (left arm) first
  grasp = handles + 0.008 * _E_Z
  lift = grasp + 0.12 * _E_Z
  ph = _Phases(p1_world, R_world)
  # Jaws opened part way only: a wide-open ARX pad would land on a cube beside the tray.
  ph.add(25, left=grasp[0] + _BI_ABOVE_M * _E_Z, right=grasp[1] + _BI_ABOVE_M * _E_Z, approach=(_DOWN, _DOWN),
         gamma=(_BI_HANDLE_OPEN, _BI_HANDLE_OPEN))
  ph.add(10, align=(True, True))
  ph.add(18, left=grasp[0], right=grasp[1], align=(True, True), max_step_m=0.015)
  ph.add(12, gamma=(0.0, 0.0))
  ph.add(30, left=lift[0], right=lift[1], max_step_m=0.008)
  ph.add(15)
  return ph.script(yaw_target_rad=jnp.stack([yaw, yaw]), yaw_period_rad=jnp.full(2, np.pi))


def plan_cubes_in_box(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """Each arm picks the cube on its side top-down and lowers it into its half of the box."""
  red_side = params.choice[0]
  (red, red_yaw), (blue, blue_yaw) = (_obj_pose(scene, qpos, (c,)) for c in _BI_CUBES)
  cubes = jnp.where(red_side == 0, jnp.stack([red, blue]), jnp.stack([blue, red]))  # (2, 3) left arm's first
  yaws = jnp.where(red_side == 0, jnp.stack([red_yaw, blue_yaw]), jnp.stack([blue_yaw, red_yaw]))
  st = scene.static
  box = st.object_poses(qpos)[st.object_index("box")]
  R_box = geometry.quat_to_matrix(geometry.quat_normalize(box[3:7]))
  floor_z = _support_top_z(scene, qpos, "box")
  drop = box[:3] + jnp.array([[-0.04, 0.0, 0.0], [0.04, 0.0, 0.0]]) @ R_box.T
  drop = drop.at[:, 2].set(_rest_z(scene, "cube_red", floor_z) + _BI_GRASP_DZ_M + _BI_RELEASE_DZ_M)
  grasp = cubes + _BI_GRASP_DZ_M * _E_Z
  carry_z = box[2] + st.obj_wall_top_z[st.object_index("box")] + 0.07  # cube bottom well above the rim
  ph = _Phases(p1_world, R_world)
  both = lambda x: dict(left=x[0], right=x[1])
  ph.add(25, **both(grasp + _BI_ABOVE_M * _E_Z), approach=(_DOWN, _DOWN))
  ph.add(10, align=(True, True))
  ph.add(18, **both(grasp), align=(True, True), max_step_m=0.015)
  ph.add(12, gamma=(0.0, 0.0))
  ph.add(15, **both(grasp.at[:, 2].set(carry_z)), max_step_m=0.012)
  ph.add(25, **both(drop.at[:, 2].set(carry_z)), max_step_m=0.012)
  ph.add(20, **both(drop), max_step_m=0.008)
  ph.add(10, gamma=(0.6, 0.6))
  ph.add(20, **both(drop.at[:, 2].set(carry_z)))
  return ph.script(yaw_target_rad=yaws, yaw_period_rad=jnp.full(2, np.pi / 2))


# ---- humanoid (gr1) ---------------------------------------------------------------------------------
# GR1's hands point forward with the palms facing each other (left palm -y, right palm +y); each
# reaches (with that orientation) across the midline by ~2 cm at most, and only at x >= 0.08 m
# (shoulder-roll and elbow limits; near the body, x ~ 0, to about y = +-0.07), so every plan
# works with the hand on the object's side, and the layouts (tasks._humanoid_layout) keep what a
# task needs on that hand's side. The open thumb reaches ~4 cm off the fingers, 4-5 cm above p1,
# the closed hand encloses ~3.5 cm; the carton (4 cm square) and the bread (4 cm wide, long axis
# along x) are sized for it. A hand grasps from beside the object: above it, straight down,
# close, up. While it does, its palm normal (the frame's x) is tilted :data:`_HU_TILT_RAD` down
# (a wrist roll): the pinky rises off the table and the thumb comes down onto the far shoulder of
# the loaf's rounded top instead of riding on it, so p1 can go down to the loaf's centre (with a
# level palm the closing fingers push the loaf away from under the thumb: bread 80 %).
_HU_OBJECTS = ("bread", "carton")
# p1 relative to the object's centre when closing, per object (bread, carton): along the left and
# the right hand's frame x (m), then world up (m) (the hands are not mirror images). The carton is
# taken 1.5 cm above its centre: lower, it tips 15-30 deg in the hand as it is carried and falls over
# when set down (tray_to_plate carton 48 % at its centre, 96 % here, seeds 0-99); the loaf 0.8 cm up.
_HU_GRASP = np.array([[0.005, 0.005, 0.008], [0.0, -0.005, 0.015]], np.float32)
_HU_TILT_RAD = 0.3  # palm normal below the horizontal while grasping (wrist roll limit 0.37 rad)
_HU_ABOVE_M = 0.10  # approach height above the grasp point
_HU_SLOW_M = 0.012  # p1 step clip while holding (m per control step)
_HU_CARRY_M = 0.02  # p1 step clip carrying sideways (fast: a slow carry lets the object creep and tilt in the hand)
_HU_CARRY_STEPS = 20
# Openness the hand closes to: the fingers stop on the object instead of pressing on. Fully closed
# (γ = 0), the fingers' squeeze against the thumb tips the carton 35-50 deg in the hand and pushes
# the loaf out (bread 88 %); at 0.5 both are held upright (lift_object seeds 0-199: 97.5 %).
_HU_HOLD_GAMMA = 0.5


def _hu_frames(R_world: jax.Array, tilt_rad=_HU_TILT_RAD) -> tuple[jax.Array, jax.Array]:
  """``approach (2, 3), closing (2, 3)`` of each hand while grasping (world): the palm normal
  turned ``tilt_rad`` below the horizontal about the hand's forward axis, the approach
  (fingers forward) kept as at the start, made orthogonal to it."""
  x = R_world[:, :, 0].at[:, 2].set(0.0)
  x = x / geometry.safe_norm(x, axis=-1, keepdims=True)  # safe: the palm normal is near horizontal
  closing = jnp.cos(tilt_rad) * x - jnp.sin(tilt_rad) * _E_Z
  a = R_world[:, :, 2]
  a = a - jnp.sum(a * closing, axis=-1, keepdims=True) * closing
  return a / geometry.safe_norm(a, axis=-1, keepdims=True), closing


def _hu_grasp_offset(params, R_world, side) -> jax.Array:
  """``(3,)`` p1 minus the object's centre when the hand on ``side`` closes on object ``choice[0]``."""
  off = jnp.asarray(_HU_GRASP)[params.choice[0]]
  return _pick([off[0] * R_world[0, :, 0], off[1] * R_world[1, :, 0]], side) + off[2] * _E_Z


def _hu_one_hand(ph: _Phases, side, p1_world, R_world, seq) -> _Phases:
  """Phases in which the hand on ``side`` (traced) follows ``seq``, ``(steps, target (3,), γ,
  max_step_m)`` each, turned to its grasping frame (:func:`_hu_frames`); the other hand holds
  still, open, in its start pose."""
  for steps, tgt, g, max_step, *tilt in seq:
    approach, closing = _hu_frames(R_world, *tilt)
    appr = _side_select(side, approach[side], R_world[0, :, 2], R_world[1, :, 2])
    clos = _side_select(side, closing[side], R_world[0, :, 0], R_world[1, :, 0])
    left, right = _side_select(side, tgt, p1_world[0], p1_world[1])
    ph.add(steps, left=left, right=right, gamma=_side_select(side, g, 1.0, 1.0), approach=appr, closing=clos,
           max_step_m=max_step)
  return ph


def _hu_pick(at: jax.Array, lift_to, g) -> list:
  """The hand's pick: above ``at`` (p1 when closing), straight down, close to ``g``, up to world z ``lift_to``."""
  return [(25, at + _HU_ABOVE_M * _E_Z, 1.0, 0.02), (20, at, 1.0, 0.02), (20, at, g, _HU_SLOW_M),
          (30, at.at[2].set(lift_to), g, _HU_SLOW_M)]


def _hu_place(at: jax.Array, place: jax.Array, carry_z, g, tilt=_HU_TILT_RAD) -> list:
  """Carry the held object from its pick (p1 at ``at``, already up at ``carry_z``) over ``place``
  (p1 there at release), down, open, up."""
  over, t = place.at[2].set(carry_z), tilt
  return [(_HU_CARRY_STEPS, over, g, _HU_CARRY_M, t), (20, place, g, 0.008, t), (15, place, 1.0, 0.02, t),
          (20, place + 0.10 * _E_Z, 1.0, 0.02, t)]


def _hu_script(ph: _Phases) -> scripted.Script:
  return ph.script(yaw_target_rad=jnp.zeros(2), yaw_period_rad=jnp.full(2, np.pi), orient="full")


def plan_lift_object(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The hand on the object's side (``choice[1]``): above it, down beside it, close, lift; the
  other hand holds still."""
  pos, _ = _obj_pose(scene, qpos, _HU_OBJECTS, params.choice[0])
  side = params.choice[1]
  at = pos + _hu_grasp_offset(params, R_world, side)
  g = _HU_HOLD_GAMMA
  seq = _hu_pick(at, at[2] + 0.10, g) + [(10, at + 0.10 * _E_Z, g, _HU_SLOW_M)]
  return _hu_script(_hu_one_hand(_Phases(p1_world, R_world), side, p1_world, R_world, seq))


_HU_RELEASE_DZ_M = 0.008  # a placed object's centre above its resting height when the hand opens
# How far a held object creeps towards the thumb (along the palm normal) by the time it is put
# down, per object (bread, carton), m: placing targets p1 that much back towards the palm.
_HU_CREEP_M = np.array([0.04, 0.01], np.float32)
_HU_CREEP_FWD_M = np.array([0.015, 0.0], np.float32)  # and forward (along the fingers)
# Palm tilt (rad) while carrying and placing, per object (bread, carton): less than while grasping
# (a held object tips less; object_in_box bread 18/23 with 0.3, 21/23 with 0.15, seeds 0-49).
_HU_PLACE_TILT_RAD = np.array([0.15, 0.1], np.float32)


def _hu_put(params, R_world, side, centre_world, off) -> jax.Array:
  """``(3,)`` p1 that puts the held object ``choice[0]`` down centred on ``centre_world (3,)``."""
  n = _pick([R_world[0, :, 0], R_world[1, :, 0]], side).at[2].set(0.0)
  n = n / geometry.safe_norm(n, keepdims=True)  # safe: the palm normal is near horizontal
  a = _pick([R_world[0, :, 2], R_world[1, :, 2]], side).at[2].set(0.0)
  a = a / geometry.safe_norm(a, keepdims=True)  # safe: the fingers point near horizontally
  return (centre_world + off - jnp.asarray(_HU_CREEP_M)[params.choice[0]] * n
          - jnp.asarray(_HU_CREEP_FWD_M)[params.choice[0]] * a)


_HU_RIM_CLEAR_M = 0.05  # a carried object's bottom above the box rim / tray handles


def _hu_carry_z(scene, qpos, obj_index, top_z, offset) -> jax.Array:
  """World z of p1 carrying object ``obj_index`` (traced) with its bottom :data:`_HU_RIM_CLEAR_M` above ``top_z``."""
  half_z = jnp.asarray(scene.static.obj_half)[jnp.asarray([scene.static.object_index(n) for n in _HU_OBJECTS]), 2]
  return top_z + _HU_RIM_CLEAR_M + half_z[obj_index] + offset[2]


def _hu_rest_z(scene, obj_index, support_top_z) -> jax.Array:
  """World z of object ``obj_index``'s (traced) centre resting upright on a surface at ``support_top_z``."""
  return _pick([_rest_z(scene, n, support_top_z) for n in _HU_OBJECTS], obj_index)


def _hu_pick_and_place(scene, params, p1_world, R_world, qpos, clear_top_z, onto: str) -> scripted.Script:
  """The hand on side ``choice[1]`` picks object ``choice[0]``, carries it with its bottom above
  ``clear_top_z`` (world z) over the centre of object ``onto``, lowers it onto ``onto``'s support
  surface and lets go; the other hand holds still."""
  pos, _ = _obj_pose(scene, qpos, _HU_OBJECTS, params.choice[0])
  side = params.choice[1]
  off = _hu_grasp_offset(params, R_world, side)
  at = pos + off
  st = scene.static
  carry_z = _hu_carry_z(scene, qpos, params.choice[0], clear_top_z, off)
  target = st.object_poses(qpos)[st.object_index(onto)]
  place = _hu_put(params, R_world, side, target[:3].at[2].set(
      _hu_rest_z(scene, params.choice[0], _support_top_z(scene, qpos, onto)) + _HU_RELEASE_DZ_M), off)
  g = _HU_HOLD_GAMMA
  tilt = jnp.asarray(_HU_PLACE_TILT_RAD)[params.choice[0]]
  seq = _hu_pick(at, carry_z, g) + _hu_place(at, place, carry_z, g, tilt)
  return _hu_script(_hu_one_hand(_Phases(p1_world, R_world), side, p1_world, R_world, seq))


def plan_object_in_box(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The hand on the object's side (the box is on that side too) picks it, carries it over the
  box's centre with its bottom above the rim, lowers it onto the floor and lets go."""
  st = scene.static
  box = st.object_poses(qpos)[st.object_index("box")]
  return _hu_pick_and_place(scene, params, p1_world, R_world, qpos,
                            box[2] + st.obj_wall_top_z[st.object_index("box")], "box")


def plan_tray_to_plate(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The hand on the plate's side (``choice[1]``; the object lies on that half of the tray) picks
  the object off the tray, carries it over the plate's centre with its bottom above the tray's
  handles, lowers it onto the plate and lets go."""
  st = scene.static
  tray = st.object_poses(qpos)[st.object_index("tray")]
  return _hu_pick_and_place(scene, params, p1_world, R_world, qpos,
                            tray[2] + st.obj_half[st.object_index("tray"), 2], "plate")


# handover_object: GR1's two hands cannot both close round a 4 cm object at once (each hand's thumb
# sits on the side the other hand's fingers need, and the carton is too short to take by two
# heights), so the giver sets the object down upright on the table at the midline, lets go and
# withdraws, and the receiver picks it up there. The set-down spot (world xy, per object: bread,
# carton) lies in front of the tray (the layout moves the tray back for this task), where both
# hands reach, at x = 0.115, where the receiver's hand keeps its fingers pointing forward (at
# x ~0.09 they turn inwards and push the loaf away as the hand closes). The carton, set down there
# and dragged back a little by the withdrawing hand, rests at x ~0.08-0.105, 0.5-3 cm on the
# receiver's side (seeds 0-39; set down at x = 0.10 it ended at x ~0.07, out of the receiver's reach).
_HU_HANDOVER_XY_M = np.array([[0.115, 0.0], [0.115, 0.0]], np.float32)
_HU_BACK_OFF_M = 0.06  # the giver's opened hand is first drawn back this far along its fingers (lifted or moved sideways it drags the object over)
# Where the object's centre ends up, relative to the giver's p1 minus its grasp offset, once set
# down and released, per object (bread, carton): along the giver's palm normal (towards the
# receiver; the turned loaf lies ~2.5 cm across the midline from the giver's p1) and world x.
_HU_HANDOVER_CREEP_M = np.array([[-0.015, -0.012], [-0.008, -0.012]], np.float32)
_HU_HANDOVER_NEAR_M = 0.06  # an object this close (xy) to the spot has been set down there
_HU_HANDOVER_REPLAN_PHASE = 19  # the receiver's first phase: re-planned on where the object came to rest
# A receiver whose first grasp does not hold the object (its hold phase, _HU_RECV_HELD_PHASE, ends
# without the task's success) lets go, rises and takes it again where it lies, its phases
# re-planned at _HU_RETRY_PHASE; a success in the first hold phase ends the episode there
# (``end_phase``), so the second attempt runs only for those that need it. Seeds 0-199: it holds 5
# of the 9 objects the first grasp does not (seeds 48, 69, 80, 92, 116: 196/200 with it; when it
# came, 4 of 10: 194 against 190); the others lie tipped over or out of the receiver's reach by then.
_HU_RECV_HELD_PHASE = 24
_HU_RETRY_PHASE = 27
_HU_REDRAG_PHASE = 12  # the giver's second drag (a loaf left diagonal): re-planned on where the loaf lies
# The loaf turns ~50 deg about z in the giver's hand (the thumb on its top, the fingers curling
# round its front end; taken 1.5 cm higher than for lift_object it turns 45-55 deg instead of
# ~60). Set down and released 2 cm above its resting height it drops upright and free of the hand
# (lower, the palm rests on its top and presses it into the table, ~50 N, and the withdrawing hand
# drags it about). The opened hand, palm upright and 2 cm lower, then presses across against its
# back end (_HU_PUSH_M, a target the hand does not reach: it stalls against the loaf) and eases
# off (_HU_RELIEF_M); drawn back along its fingers it then drags the loaf's back end with it,
# which turns the loaf back to lie along x (within ~15 deg when it was set down at <= ~55 deg),
# ~1 cm on the receiver's side. Per object (bread, carton); the carton keeps the plain set-down.
_HU_GIVE_DZ_M = np.array([0.015, 0.0], np.float32)  # giver's grasp this much higher than _HU_GRASP
_HU_GIVE_RELEASE_DZ_M = np.array([0.02, 0.0], np.float32)  # released this much higher than _HU_RELEASE_DZ_M
_HU_PUSH_M = np.array([0.03, 0.0], np.float32)  # open hand's target across (along its palm normal)
_HU_PUSH_DZ_M = np.array([-0.02, 0.0], np.float32)  # and down
_HU_PUSH_TILT_RAD = np.array([0.0, 0.0], np.float32)  # its palm tilt while pushing and withdrawing
_HU_RELIEF_M = np.array([0.02, 0.0], np.float32)  # eased back from the push target (along -palm normal)
_HU_PUSH_STEPS = 30
_HU_REDRAG_YAW_RAD = np.radians(np.array([28.0, 62.0], np.float32))
_HU_LOAF_HALF_L_M = 0.055
_HU_REL_C_M = np.array([-0.006, 0.026], np.float32)  # release centre from the spot: along x, along n_g
_HU_REL_YAW = np.radians(50.0)
_HU_REDRAG_CLIP_M = 0.03
# The second push starts this far back across (along -n_g) from the set-down pose shifted with the
# loaf's back end. Seeds 0-199 / 200-399 by 0 / 1 / 2 / 3 cm: 195 / 194 / 192 / 186 and 186 / 188 /
# 184 / 177 of 200 (further back the hand comes down on the loaf's side and tips it over); held-out
# seeds 1000-1199: 179 with 1 cm, 176 with 2 (experiments/sweeps/handover_object_*.jsonl).
_HU_REDRAG_START_M = 0.01
_HU_RELIEF_STEPS = 10
# A loaf the push turned on past ~60 deg lies across the midline (yaw 70-85 deg at the re-plan,
# ~1 in 9 loaves) and the receiver takes it by its end, across the loaf's 4 cm width: aimed at its
# centre, its descending hand pushes the loaf 3-4 cm towards the giver and closes on its end (3/11
# of those in seeds 0-99 held). Aimed _HU_RECV_END_M from the centre towards its own end: 8/11 (by
# 0 / 1 / 1.5 / 2 / 2.5 / 3.5 cm: 3 / 6 / 8 / 7 / 5 / 3 of 11; further out the thumb, 2 cm past p1,
# comes down on the loaf). A loaf counts as across when its axis is within 35 deg of the
# receiver's palm normal (_HU_RECV_ACROSS_RAD).
_HU_RECV_END_M = 0.015
_HU_RECV_ACROSS_RAD = np.radians(55.0)  # the loaf's axis at least this far from world x
# The receiver takes a loaf lying along x _HU_RECV_DZ_M higher than _HU_GRASP: it still turns
# ~50-60 deg in the hand, but its centre ends 4-5.5 cm from p1 instead of 6.2-7.6 cm (the check
# allows 7 cm), and a loaf within ~1 cm of the midline no longer holds the descending hand 3 cm up
# on its top, which then lifted at its reach drifting 4-8 cm back and out (loaves of seeds 0-199:
# by +0 / 2 / 2.5 / 3 / 3.5 cm, 59 / 68 / 70 / 67 / 54 of 95; -0.5 cm: 5/16 of seeds 0-39, from 12).
_HU_RECV_DZ_M = 0.025
# The receiver's last phase (lifted, held): long enough for a hand near its reach, which lifts
# slowly (the episode ends 5 steps after success in it).
_HU_RECV_HOLD_STEPS = 40
# ... and _HU_RECV_IN_M further towards the midline (along its palm normal): aimed at the loaf's
# centre, its closing hand pushed a loaf lying along x 3.5-4 cm across the midline and turned it
# 30-60 deg (7 of the 25 failures left after the second drag). By -1 / 0 / 1 / 2 / 3 cm on 12
# such loaves: 3 / 4 / 7 / 11 / 8 held; seeds 0-199 by 1.5 / 2 / 2.5 cm: 183 / 182 / 176 of 200 (175 before).
_HU_RECV_IN_M = 0.015
# The giver's palm tilt while it carries the object over, sets it down and lets go (its phases
# _HU_GIVE_CARRY_PHASES), per object (bread, carton). The carton is carried with the palm upright:
# held against a palm tilted 0.3 rad its top leans 10-20 deg towards the receiver once set down,
# it rests on the open hand and is dragged 2-3.5 cm back onto the giver's side as the hand
# withdraws (carton 50/105 with 0.3, 90/105 with 0.1, 94/105 with 0; seeds 0-199, with the
# carton's set-down spot at x = 0.115). The loaf keeps _HU_TILT_RAD (with 0.15: bread 1/16, seeds 0-39).
_HU_GIVE_CARRY_TILT_RAD = np.array([_HU_TILT_RAD, 0.0], np.float32)
_HU_GIVE_CARRY_PHASES = (5, 6, 7)
# How far the giver lifts the object above where it took it to carry it over, per object (bread,
# carton). The loaf is carried low, its bottom ~1 cm off the table: lifted 6 cm (as the carton), it
# swung on in the hand as it went, and ~1 in 6 loaves came down turned 58-66 deg instead of ~50
# (47 of 301 loaves of seeds 0-399 and 1000-1199), from where the first drag turned them on to
# lie across (27 of those 47 held). Seeds 0-199 / 200-399 / 1000-1199 by 6 / 1 / 0 cm: 194 / 195
# / 194, 188 / 186 / 185 and 179 / 191 / 189 of 200 (1 cm up: 14 of 305 loaves turned >= 56 deg).
_HU_GIVE_CARRY_DZ_M = np.array([0.01, 0.06], np.float32)
# How far the loaf turns in the giver's hand depends on its yaw relative to the fingers as it is
# taken: ~50 deg when it points a few degrees the way it then turns (+z in the right hand), 60-65
# deg when it points the other way (from there the drag no longer turns it back). The giver's hand
# is turned about z towards the loaf's start yaw, _HU_GIVE_YAW_SHORT_RAD short of it (its fingers
# nearer to straight ahead than the loaf), while it comes down and closes (its first
# _HU_GIVE_YAW_PHASES phases), then back as it lifts. Per object (bread, carton). Turned that much
# past the yaw of a loaf pointing outwards (against the way it turns), as for one pointing
# inwards, the closing fingers pushed it 1.3-2 cm forward in the hand, and it turned ~65 deg by
# the set-down (~51 for the others): 16 of the 95 loaves of seeds 0-199, which the first push then
# turned on to lie across (the end grasp held 10); turned 0.05 rad short of it, 192/200 against
# 184. With the low carry (_HU_GIVE_CARRY_DZ_M) a loaf pointing outwards by > 5 deg within 9 cm of
# the midline is still pushed 2 cm forward as the hand closes, unless the hand stops further
# short: 25 / 30 / 32 / 32 of 34 such loaves (seeds 0-399, 1000-1199) held at 0.05 / 0.08 / 0.10
# / 0.12 rad short; with 0.10, seeds 0-199 / 200-399 / 1000-1199 / 2000-2199: 196 / 191 / 191 /
# 190 of 200 (0.05: 195 / 186 / 191 / -; 0.12: 195 / 192 / - / -).
_HU_GIVE_YAW_ON = np.array([1.0, 0.0], np.float32)
_HU_GIVE_YAW_SHORT_RAD = np.array([0.10, 0.0], np.float32)
_HU_GIVE_YAW_MAX_RAD = 0.35  # the loaf starts within 0.2 rad of x
# The carton (square: its yaw taken modulo 90 deg) tips 12-30 deg in the giver's hand, and falls
# when set down or lies out of the receiver's reach, when it starts within a band of yaws
# relative to the fingers, a different band for each hand (the hands are not mirror images):
# start yaws (signed the way the loaf turns, +z in the right hand) of -5..+10 deg for the right
# hand (5 of its 10 such cartons failed in seeds 0-199, 5 of the carton's 11 failures), -36..-23
# deg for the left (5 of 7). There the giver's hand is turned about z while it comes down and
# closes so that the carton points _HU_GIVE_CARTON_REL_RAD against that way, relative to the
# fingers: it tips ~5 deg instead (now 10 of 10 and 6 of 7). Elsewhere the hand is not turned
# (turned for every carton towards one relative yaw, 35 deg, with the turn clipped to 20 deg, it
# knocks cartons over as it comes down: carton 73/105).
_HU_GIVE_CARTON_BAND_RAD = np.radians(np.array([[-36.0, -23.0], [-5.0, 10.0]], np.float32))  # per giver (left, right)
_HU_GIVE_CARTON_REL_RAD = np.radians(20.0)
_HU_GIVE_YAW_PHASES = 4


def plan_handover_object(scene, task, params, p1_world, R_world, qpos) -> scripted.Script:
  """The giver (``choice[1]``) picks the object, sets it down at the midline spot and withdraws
  home (the loaf: pushed and dragged back to lie along x first); the receiver then picks it up
  there and lifts it."""
  obj = params.choice[0]
  pos, yaw0 = _obj_pose(scene, qpos, _HU_OBJECTS, obj)
  giver = params.choice[1]
  recv = 1 - giver
  g_hold = _HU_HOLD_GAMMA
  off_g = _hu_grasp_offset(params, R_world, giver) + jnp.asarray(_HU_GIVE_DZ_M)[obj] * _E_Z
  off_r = _hu_grasp_offset(params, R_world, recv)
  st = scene.static
  rest_z = _hu_rest_z(scene, obj, st.table_top_z)
  spot_xy = jnp.asarray(_HU_HANDOVER_XY_M)[obj]
  spot = jnp.array([spot_xy[0], spot_xy[1], rest_z])
  # The giver's palm normal at the spot points across the midline (towards the receiver's side).
  n_g = _pick([R_world[0, :, 0], R_world[1, :, 0]], giver).at[2].set(0.0)
  n_g = n_g / geometry.safe_norm(n_g, keepdims=True)  # safe: the palm normal is near horizontal
  creep = jnp.asarray(_HU_HANDOVER_CREEP_M)[obj]
  put = (spot - creep[0] * n_g + off_g
         + (_HU_RELEASE_DZ_M + jnp.asarray(_HU_GIVE_RELEASE_DZ_M)[obj]) * _E_Z)
  at_g = pos + off_g
  carry_z = at_g[2] + jnp.asarray(_HU_GIVE_CARRY_DZ_M)[obj]
  push = put + jnp.asarray(_HU_PUSH_M)[obj] * n_g + jnp.asarray(_HU_PUSH_DZ_M)[obj] * _E_Z
  relief = push - jnp.asarray(_HU_RELIEF_M)[obj] * n_g
  # The receiver grasps the object where it lies once it is down at the spot (the re-plan at
  # phase _HU_HANDOVER_REPLAN_PHASE sees it there); the first plan, made while the object is still
  # on the giver's side, aims at where it is expected to come to rest.
  expected = spot + creep[1] * _E_X
  down = jnp.linalg.norm((pos - spot)[:2]) < _HU_HANDOVER_NEAR_M
  at_r = jnp.where(down, pos.at[2].set(rest_z), expected) + off_r
  n_r = _pick([R_world[0, :, 0], R_world[1, :, 0]], recv).at[2].set(0.0)
  n_r = n_r / geometry.safe_norm(n_r, keepdims=True)  # safe: the palm normal is near horizontal
  u = jnp.stack([jnp.cos(yaw0), jnp.sin(yaw0), jnp.zeros(())])  # the loaf's axis (where it lies)
  along_n = jnp.sum(u * n_r)
  lies_across = (jnp.abs(along_n) > np.sin(_HU_RECV_ACROSS_RAD)) & (obj == 0)

  def loaf_grasp(at, along, across):
    """The receiver's grasp point ``at`` moved for a loaf lying along x or across."""
    at = at + jnp.where(along, _HU_RECV_DZ_M, 0.0) * _E_Z
    at = at + jnp.where(along, _HU_RECV_IN_M, 0.0) * n_r  # towards the midline
    return at - jnp.where(across, _HU_RECV_END_M * jnp.sign(along_n), 0.0) * u  # towards the receiver's end

  across = lies_across & down
  at_r = loaf_grasp(at_r, down & (obj == 0) & ~across, across)
  # The second attempt (re-planned at _HU_RETRY_PHASE) takes the object wherever it lies now.
  at_r2 = loaf_grasp(pos.at[2].set(rest_z) + off_r, (obj == 0) & ~lies_across, lies_across)
  a_g = _pick([R_world[0, :, 2], R_world[1, :, 2]], giver).at[2].set(0.0)
  back_off = -_HU_BACK_OFF_M * a_g / geometry.safe_norm(a_g, keepdims=True) + 0.01 * _E_Z  # safe: near horizontal
  home_g, home_r = p1_world[giver], p1_world[recv]
  # Second drag: a loaf lying 30-60 deg the way it turns in the giver's hand once the first drag is
  # done. The hand repeats the push and drag shifted by where the loaf's back end lies now against
  # where it lies after a release that the first drag turns back (centre _HU_REL_C_M, yaw _HU_REL_YAW).
  sgn_g = jnp.where(giver == 1, 1.0, -1.0)
  yaw_m = jnp.mod(yaw0 + np.pi / 2, np.pi) - np.pi / 2
  diag = down & (obj == 0) & (sgn_g * yaw_m > _HU_REDRAG_YAW_RAD[0]) & (sgn_g * yaw_m < _HU_REDRAG_YAW_RAD[1])
  half_l = _HU_LOAF_HALF_L_M
  b_now = pos[:2] - half_l * jnp.stack([jnp.cos(yaw_m), jnp.sin(yaw_m)])
  c_ref = spot[:2] + _HU_REL_C_M[1] * n_g[:2] + jnp.array([_HU_REL_C_M[0], 0.0])
  b_ref = c_ref - half_l * jnp.stack([jnp.cos(_HU_REL_YAW), sgn_g * jnp.sin(_HU_REL_YAW)])
  shift = jnp.clip(b_now - b_ref, -_HU_REDRAG_CLIP_M, _HU_REDRAG_CLIP_M)
  shift = jnp.concatenate([shift, jnp.zeros(1)])
  up2 = jnp.where(diag, put + shift - _HU_REDRAG_START_M * n_g, home_g)
  push2 = jnp.where(diag, push + shift, up2)
  relief2 = jnp.where(diag, relief + shift, up2)
  back2 = jnp.where(diag, back_off, jnp.zeros(3))
  lift2 = jnp.where(diag, relief2 + back2 + 0.08 * _E_Z, home_g)
  role = lambda v_g, v_r: (jnp.where(giver == 0, v_g, v_r), jnp.where(giver == 1, v_g, v_r))
  T, Tp = _HU_TILT_RAD, jnp.asarray(_HU_PUSH_TILT_RAD)[obj]
  Tc = jnp.asarray(_HU_GIVE_CARRY_TILT_RAD)[obj]
  seq = [  # (steps, giver target, giver γ, receiver target, receiver γ, max step, giver palm tilt)
      (1, home_g, 1.0, home_r, 1.0, 0.02, T),
      (24, at_g + _HU_ABOVE_M * _E_Z, 1.0, home_r, 1.0, 0.02, T),
      (20, at_g, 1.0, home_r, 1.0, 0.02, T),
      (20, at_g, g_hold, home_r, 1.0, _HU_SLOW_M, T),
      (20, at_g.at[2].set(carry_z), g_hold, home_r, 1.0, _HU_SLOW_M, T),
      (_HU_CARRY_STEPS, put.at[2].set(carry_z), g_hold, home_r, 1.0, _HU_CARRY_M, T),
      (20, put, g_hold, home_r, 1.0, 0.008, T),
      (15, put, 1.0, home_r, 1.0, 0.02, T),  # let go
      (_HU_PUSH_STEPS, push, 1.0, home_r, 1.0, 0.004, Tp),  # pressed across (the loaf)
      (_HU_RELIEF_STEPS, relief, 1.0, home_r, 1.0, 0.004, Tp),  # eased off
      (15, relief + back_off, 1.0, home_r, 1.0, 0.01, Tp),  # drawn back out along the fingers
      (15, relief + back_off + 0.08 * _E_Z, 1.0, home_r, 1.0, 0.02, Tp),
      # a loaf left diagonal: the push, ease-off and drag again, shifted with its back end (re-planned)
      (20, up2 + 0.08 * _E_Z, 1.0, home_r, 1.0, 0.02, Tp),
      (15, up2, 1.0, home_r, 1.0, 0.01, Tp),
      (_HU_PUSH_STEPS, push2, 1.0, home_r, 1.0, 0.004, Tp),
      (_HU_RELIEF_STEPS, relief2, 1.0, home_r, 1.0, 0.004, Tp),
      (15, relief2 + back2, 1.0, home_r, 1.0, 0.01, Tp),
      (15, lift2, 1.0, home_r, 1.0, 0.02, Tp),
      (20, home_g, 1.0, home_r, 1.0, 0.02, Tp),
      (25, home_g, 1.0, at_r + _HU_ABOVE_M * _E_Z, 1.0, 0.02, Tp),  # the receiver (re-planned)
      (20, home_g, 1.0, at_r, 1.0, 0.02, Tp),
      (16, home_g, 1.0, at_r, 1.0, 0.01, Tp),
      (20, home_g, 1.0, at_r, g_hold, _HU_SLOW_M, Tp),
      (30, home_g, 1.0, at_r + 0.10 * _E_Z, g_hold, _HU_SLOW_M, Tp),
      (_HU_RECV_HOLD_STEPS, home_g, 1.0, at_r + 0.10 * _E_Z, g_hold, _HU_SLOW_M, Tp),
      # not held: the receiver lets go, rises and takes the object again where it lies (re-planned)
      (15, home_g, 1.0, at_r + 0.10 * _E_Z, 1.0, 0.01, Tp),
      (15, home_g, 1.0, at_r + 0.16 * _E_Z, 1.0, 0.02, Tp),
      (25, home_g, 1.0, at_r2 + _HU_ABOVE_M * _E_Z, 1.0, 0.02, Tp),
      (20, home_g, 1.0, at_r2, 1.0, 0.02, Tp),
      (16, home_g, 1.0, at_r2, 1.0, 0.01, Tp),
      (20, home_g, 1.0, at_r2, g_hold, _HU_SLOW_M, Tp),
      (30, home_g, 1.0, at_r2 + 0.10 * _E_Z, g_hold, _HU_SLOW_M, Tp),
      (_HU_RECV_HOLD_STEPS, home_g, 1.0, at_r2 + 0.10 * _E_Z, g_hold, _HU_SLOW_M, Tp),
  ]
  approach, closing = _hu_frames(R_world)
  sgn = jnp.where(giver == 1, 1.0, -1.0)  # the way the loaf turns in the giver's hand (about +z: right hand)
  yaw_s = jnp.mod(yaw0 + np.pi / 2, np.pi) - np.pi / 2  # the loaf's yaw, modulo its symmetry
  psi_g = jnp.clip(yaw_s - jnp.sign(yaw_s) * jnp.asarray(_HU_GIVE_YAW_SHORT_RAD)[obj],
                   -_HU_GIVE_YAW_MAX_RAD, _HU_GIVE_YAW_MAX_RAD) * jnp.asarray(_HU_GIVE_YAW_ON)[obj]
  w = jnp.mod(yaw0 + np.pi / 4, np.pi / 2) - np.pi / 4  # the carton's yaw modulo its square's symmetry
  band = jnp.asarray(_HU_GIVE_CARTON_BAND_RAD)[giver]
  turn_c = (sgn * w >= band[0]) & (sgn * w <= band[1]) & (obj == 1)
  psi_c = jnp.clip(w + sgn * _HU_GIVE_CARTON_REL_RAD, -_HU_GIVE_YAW_MAX_RAD, _HU_GIVE_YAW_MAX_RAD)
  psi_g = jnp.where(turn_c, psi_c, psi_g)
  Rzg = geometry.so3_exp(psi_g * _E_Z)  # the giver's hand turned by psi_g about world z
  ph = _Phases(p1_world, R_world)
  for k, (steps, t_g, gam_g, t_r, gam_r, max_step, tilt_g) in enumerate(seq):
    if k in _HU_GIVE_CARRY_PHASES:
      tilt_g = Tc
    a_t, c_t = _hu_frames(R_world, tilt_g)
    if k < _HU_GIVE_YAW_PHASES:
      a_t, c_t = a_t @ Rzg.T, c_t @ Rzg.T
    left, right = role(t_g, t_r)
    ph.add(steps, left=left, right=right, gamma=role(gam_g, gam_r), max_step_m=max_step,
           approach=role(a_t[giver], approach[recv]), closing=role(c_t[giver], closing[recv]))
  return _hu_script(ph)


PLANS: dict[str, PlanFn] = {
    "handover_block": plan_handover_block,
    "lift_tray": plan_lift_tray,
    "place_cube_side_plate": plan_place_cube_side_plate,
    "cubes_in_box": plan_cubes_in_box,
    "lift_object": plan_lift_object,
    "object_in_box": plan_object_in_box,
    "tray_to_plate": plan_tray_to_plate,
    "handover_object": plan_handover_object,
}
_HUMANOID_TASKS = ("tray_to_plate", "lift_object", "object_in_box", "handover_object")
FAMILIES: dict[str, tuple[str, ...]] = {
    name: ("humanoid",) if name in _HUMANOID_TASKS else ("bimanual",) for name in PLANS}

REPLAN_PHASE: dict[str, int | tuple] = {"handover_object": (_HU_REDRAG_PHASE, _HU_HANDOVER_REPLAN_PHASE, _HU_RETRY_PHASE)}
END_PHASE: dict[str, int] = {"handover_object": _HU_RECV_HELD_PHASE}

for _name, _fn in PLANS.items():
  experts.register(_name, FAMILIES[_name], replan_phase=REPLAN_PHASE.get(_name), end_phase=END_PHASE.get(_name))(_fn)
