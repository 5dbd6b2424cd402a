"""Host-side builders of solved states (C MuJoCo kinematics and IK): what ``place_success_state`` uses.

Kinematic states, not physically settled ones: objects are put where a task
wants them and, for held objects, the robot is moved by damped least-squares
IK when its home pose does not already hold the grasp point high enough.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ucag_jax.sim import scenes as scenes_lib
from ucag_jax.sim.tasks.predicates import LIFT_M

LIFTED_STATE_M = 0.12  # how high place_success_state lifts a held object
#: The human hand's wrist slides: what IK moves to reach with it.
HAND_SLIDES = ("hand_tx", "hand_ty", "hand_tz")


def reach(scene: scenes_lib.Scene, qpos: np.ndarray, targets: dict[int, np.ndarray], iters: int = 300,
           tol: float = 2e-3) -> np.ndarray:
  """Damped least-squares IK: move manipulators' grasp points to world targets ``{m: (3,)}``."""
  m = scene.model
  emb = scene.emb
  d = mujoco.MjData(m)
  d.qpos[:] = qpos
  jac = np.zeros((3, m.nv))
  for _ in range(iters):
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    err_max = 0.0
    for man, target in targets.items():
      if emb.family_record.human:
        joints = HAND_SLIDES
      else:
        joints = emb.manipulators[man].arm_joints
      jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, scene.robot_prefix + j) for j in joints]
      sids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in scene.grasp_sites[man]]
      p = np.mean([d.site_xpos[s] for s in sids], axis=0)
      J = np.zeros((3, len(jids)))
      for s in sids:
        mujoco.mj_jacSite(m, d, jac, None, s)
        J += jac[:, m.jnt_dofadr[jids]] / len(sids)
      e = np.asarray(target) - p
      err_max = max(err_max, float(np.linalg.norm(e)))
      dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), e)
      for jid, v in zip(jids, dq):
        a = m.jnt_qposadr[jid]
        d.qpos[a] = np.clip(d.qpos[a] + v, *m.jnt_range[jid]) if m.jnt_limited[jid] else d.qpos[a] + v
    if err_max < tol * 0.1:
      break
  mujoco.mj_kinematics(m, d)
  if err_max > tol:
    raise RuntimeError(f"{scene.name}: IK did not reach {targets} (error {err_max:.4f} m)")
  return d.qpos.copy()


def grasp_points_np(scene: scenes_lib.Scene, qpos: np.ndarray) -> np.ndarray:
  """``(M, 3)`` grasp points by C MuJoCo kinematics (host side)."""
  d = mujoco.MjData(scene.model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(scene.model, d)
  sid = lambda s: mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, s)
  return np.array([np.mean([d.site_xpos[sid(s)] for s in group], axis=0) for group in scene.grasp_sites])


def lift_held(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, man: int, height: float = LIFTED_STATE_M,
               ik: bool = True) -> np.ndarray:
  """``qpos`` with ``obj`` lifted at manipulator ``man``'s grasp point.

  The robot keeps its home pose when its grasp point is already high enough
  (``ik=False`` or the home grasp point is lifted); otherwise IK brings it
  above the object's start.
  """
  st = scene.static
  i = st.object_index(obj)
  a = st.object_qpos_adr[i]
  rest_z = scene.table_top_z + st.obj_half[i, 2]
  g = grasp_points_np(scene, qpos)[man]
  if g[2] - rest_z < LIFT_M + 0.02:
    if not ik:
      raise RuntimeError("grasp point too low and IK disabled")
    target = np.array([qpos[a], qpos[a + 1], rest_z + height])
    qpos = reach(scene, qpos, {man: target})
    g = grasp_points_np(scene, qpos)[man]
  out = qpos.copy()
  out[a:a + 3] = g
  return out


def set_pose(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, pos, quat) -> np.ndarray:
  a = scene.static.object_qpos_adr[scene.static.object_index(obj)]
  out = qpos.copy()
  out[a:a + 3] = pos
  out[a + 3:a + 7] = quat
  return out


def pose(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str) -> tuple[np.ndarray, np.ndarray]:
  a = scene.static.object_qpos_adr[scene.static.object_index(obj)]
  return qpos[a:a + 3].copy(), qpos[a + 3:a + 7].copy()


def put_on(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str, support: str,
            offset_xy=(0.0, 0.0)) -> np.ndarray:
  """Place ``obj`` resting on ``support`` (or on its floor, for the box) at a body-frame xy offset."""
  st = scene.static
  i, k = st.object_index(obj), st.object_index(support)
  p, q = pose(scene, qpos, support)
  R = np.zeros(9)
  mujoco.mju_quat2Mat(R, q)
  local = np.array([offset_xy[0], offset_xy[1], st.obj_support_z[k] + st.obj_half[i, 2]])
  return set_pose(scene, qpos, obj, p + R.reshape(3, 3) @ local, q)



def hand_of_side(scene: scenes_lib.Scene, qpos: np.ndarray, obj: str) -> int:
  """The manipulator (0 left, 1 right) on the object's side of the body (+y is left)."""
  p, _ = pose(scene, qpos, obj)
  base = scene.model.site(scene.robot_prefix + scene.emb.base_site)
  d = mujoco.MjData(scene.model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(scene.model, d)
  return 0 if p[1] >= d.site_xpos[base.id][1] else 1
