"""Expert plans of the bimanual robots (aloha, arx: family ``bimanual``; they run the same plans).

Top-down grasps (the gripper turns from its horizontal home pose through
``Script.approach_world``, the closing axis lines up with the cube faces or
across the tray handles); grasps are friction only:

* ``handover_block``: left picks, holds the cube up near the middle by its x
  faces; the right gripper, horizontal as at home, takes it by its y faces;
  the left opens and backs off;
* ``lift_tray``: both grippers on the handle walls, close, lift level;
* ``place_cube_side_plate``: the arm on that side picks and places;
* ``cubes_in_box``: each arm lowers the cube on its side into its half of the box.

At home both grippers point horizontally at each other (approach +x for the
left arm, -x for the right), jaws closing along world y. For top grasps a
plan turns the approach straight down while moving above the object, and
lines the closing axis up with the object's faces (yaw alignment) before
going down. Success rates: ``experiments/results/expert_success_bimanual_cpu.md``.

Shapes: P phases (static per task), O objects of the scene.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ucag_jax import geometry
from ucag_jax.experts.plans._common import DOWN, E_X, E_Z, rest_z, side_select, support_top_z
from ucag_jax.experts.registry import register
from ucag_jax.experts.script import PhaseBuilder, Script, chosen_object, yaw_rad


@dataclasses.dataclass(frozen=True)
class BimanualTuning:
  """The bimanual plans' tuned constants (world frame, m; γ in [0, 1])."""

  above_m: float = 0.10  # approach height above the grasp point
  carry_z_m: float = 0.90  # carrying height of a held cube's centre (world z)
  mid_y_m: float = -0.019  # the arms' mounting line (world y): the handover point's y
  handover_z_m: float = 0.90  # the held cube's centre at the handover (world z)
  handover_x_m: float = -0.08  # the handover point's x: nearer the left arm (ARX: the middle is at its reach)
  grasp_dz_m: float = 0.010  # p1 above a cube's centre when closing (the pads clear the table and plate rims)
  release_dz_m: float = 0.006  # a placed cube's centre above its resting height when the jaws open
  handle_open: float = 0.7  # gripper openness above a tray handle (2.4 cm wall; aloha 2.6, arx 3.1 cm per jaw)


TUNING = BimanualTuning()

_BI_CUBES = ("cube_red", "cube_blue")


@register("handover_block", "bimanual", tuning=TUNING)
def plan_handover_block(scene, task, params, p1_world, R_world, qpos, t: BimanualTuning) -> Script:
  """The left arm picks the cube ``choice[0]`` top-down (jaws across its x faces) and holds it up
  in the middle; the right arm, pointing across as at home, takes it by its y faces; the left
  lets go and backs off upwards."""
  cube, yaw = chosen_object(scene, qpos, _BI_CUBES, params.choice[0])
  grasp_l = cube + jnp.array([0.0, 0.0, 0.008])  # pads on the upper part: room for the right jaws
  mid = jnp.array([t.handover_x_m, t.mid_y_m, t.handover_z_m])
  take_r = mid + jnp.array([0.006, 0.0, 0.0])  # right jaws across the y faces, the left's on the x faces
  ph = PhaseBuilder(p1_world, R_world)
  ph.add(25, left=grasp_l + t.above_m * E_Z, right=take_r + 0.14 * E_X, approach=(DOWN, None), name="reach")
  ph.add(10, align=(True, False), name="align")
  ph.add(18, left=grasp_l, align=(True, False), name="descend")
  ph.add(12, gamma=(0.0, None), name="close")
  ph.add(20, left=grasp_l.at[2].set(t.carry_z_m + 0.008), name="lift")
  ph.add(25, left=mid + jnp.array([0.0, 0.0, 0.008]), name="to_middle")
  ph.add(22, right=take_r, name="reach_right")
  ph.add(12, gamma=(None, 0.0), name="close_right")
  ph.add(12, gamma=(1.0, None), name="release_left")
  ph.add(20, left=mid + jnp.array([-0.05, 0.0, 0.15]), name="back_off")
  # Left jaws across the cube's x faces: its x axis at the cube's yaw, mod pi.
  return ph.script(yaw_target_rad=jnp.stack([yaw, jnp.zeros(())]), yaw_period_rad=jnp.array([np.pi, np.pi]))




@register("place_cube_side_plate", "bimanual", tuning=TUNING)
def plan_place_cube_side_plate(scene, task, params, p1_world, R_world, qpos, t: BimanualTuning) -> Script:
  """The arm on side ``choice[1]`` picks cube ``choice[0]`` top-down and puts it on that side's
  plate; the other arm holds still."""
  cube, yaw = chosen_object(scene, qpos, _BI_CUBES, params.choice[0])
  side = params.choice[1]
  plate, _ = chosen_object(scene, qpos, ("plate_left", "plate_right"), side)
  plate_top_z = plate[2] + scene.static.obj_support_z[scene.static.object_index("plate_left")]  # plates alike
  grasp = cube + t.grasp_dz_m * E_Z
  place = plate.at[2].set(rest_z(scene, "cube_red", plate_top_z) + t.grasp_dz_m + t.release_dz_m)
  carry_z = t.carry_z_m - 0.05
  worker = [grasp + t.above_m * E_Z, grasp + t.above_m * E_Z, grasp, grasp, grasp.at[2].set(carry_z),
            place.at[2].set(carry_z), place, place, place + 0.12 * E_Z]
  gam = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
  steps = [25, 10, 18, 12, 15, 25, 20, 10, 20]
  aligns = [False, True, True, False, False, False, False, False, False]
  max_steps = [0.02, 0.02, 0.015, 0.02, 0.012, 0.012, 0.008, 0.02, 0.02]
  names = ["above", "align", "descend", "close", "lift", "carry", "lower", "release", "retreat"]
  ph = PhaseBuilder(p1_world, R_world)
  for tgt, g, n, al, ms, name in zip(worker, gam, steps, aligns, max_steps, names):
    left, right = side_select(side, tgt, p1_world[0], p1_world[1])
    ph.add(n, left=left, right=right, gamma=side_select(side, g, 1.0, 1.0),
           approach=side_select(side, DOWN, R_world[0, :, 2], R_world[1, :, 2]),
           align=side_select(side, al, False, False), max_step_m=ms, name=name)
  return ph.script(yaw_target_rad=jnp.stack([yaw, yaw]), yaw_period_rad=jnp.full(2, np.pi / 2))




@register("lift_tray", "bimanual", tuning=TUNING)
def plan_lift_tray(scene, task, params, p1_world, R_world, qpos, t: BimanualTuning) -> Script:
  """Both arms top-down on the tray's handle walls (jaws across them, along the tray's x),
  close together and lift it level."""
  st = scene.static
  i = st.object_index("tray")
  pose = st.object_poses(qpos)[i]
  R_tray = geometry.quat_to_matrix(geometry.quat_normalize(pose[3:7]))
  yaw = yaw_rad(pose[3:7])
  handles = pose[:3] + jnp.asarray(st.obj_handles[i]) @ R_tray.T  # (2, 3): -x end (left arm) first
  grasp = handles + 0.008 * E_Z
  lift = grasp + 0.12 * E_Z
  ph = PhaseBuilder(p1_world, R_world)
  # Jaws opened part way only: a wide-open ARX pad would land on a cube beside the tray.
  ph.add(25, left=grasp[0] + t.above_m * E_Z, right=grasp[1] + t.above_m * E_Z, approach=(DOWN, DOWN),
         gamma=(t.handle_open, t.handle_open), name="above")
  ph.add(10, align=(True, True), name="align")
  ph.add(18, left=grasp[0], right=grasp[1], align=(True, True), max_step_m=0.015, name="descend")
  ph.add(12, gamma=(0.0, 0.0), name="close")
  ph.add(30, left=lift[0], right=lift[1], max_step_m=0.008, name="lift")
  ph.add(15, name="hold")
  return ph.script(yaw_target_rad=jnp.stack([yaw, yaw]), yaw_period_rad=jnp.full(2, np.pi))


@register("cubes_in_box", "bimanual", tuning=TUNING)
def plan_cubes_in_box(scene, task, params, p1_world, R_world, qpos, t: BimanualTuning) -> Script:
  """Each arm picks the cube on its side top-down and lowers it into its half of the box."""
  red_side = params.choice[0]
  (red, red_yaw), (blue, blue_yaw) = (chosen_object(scene, qpos, (c,), 0) for c in _BI_CUBES)
  cubes = jnp.where(red_side == 0, jnp.stack([red, blue]), jnp.stack([blue, red]))  # (2, 3) left arm's first
  yaws = jnp.where(red_side == 0, jnp.stack([red_yaw, blue_yaw]), jnp.stack([blue_yaw, red_yaw]))
  st = scene.static
  box = st.object_poses(qpos)[st.object_index("box")]
  R_box = geometry.quat_to_matrix(geometry.quat_normalize(box[3:7]))
  floor_z = support_top_z(scene, qpos, "box")
  drop = box[:3] + jnp.array([[-0.04, 0.0, 0.0], [0.04, 0.0, 0.0]]) @ R_box.T
  drop = drop.at[:, 2].set(rest_z(scene, "cube_red", floor_z) + t.grasp_dz_m + t.release_dz_m)
  grasp = cubes + t.grasp_dz_m * E_Z
  carry_z = box[2] + st.obj_wall_top_z[st.object_index("box")] + 0.07  # cube bottom well above the rim
  ph = PhaseBuilder(p1_world, R_world)
  both = lambda x: dict(left=x[0], right=x[1])
  ph.add(25, **both(grasp + t.above_m * E_Z), approach=(DOWN, DOWN), name="above")
  ph.add(10, align=(True, True), name="align")
  ph.add(18, **both(grasp), align=(True, True), max_step_m=0.015, name="descend")
  ph.add(12, gamma=(0.0, 0.0), name="close")
  ph.add(15, **both(grasp.at[:, 2].set(carry_z)), max_step_m=0.012, name="lift")
  ph.add(25, **both(drop.at[:, 2].set(carry_z)), max_step_m=0.012, name="carry")
  ph.add(20, **both(drop), max_step_m=0.008, name="lower")
  ph.add(10, gamma=(0.6, 0.6), name="release")
  ph.add(20, **both(drop.at[:, 2].set(carry_z)), name="retreat")
  return ph.script(yaw_target_rad=yaws, yaw_period_rad=jnp.full(2, np.pi / 2))


