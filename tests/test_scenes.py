"""Properties of the tabletop scenes (``ucag_jax.sim.scenes``), checked with C MuJoCo.

One MJX test (marked slow: its compile takes 30-45 s on 2 CPU cores) jits a
single ``mjx.step`` of the panda scene and compares it with C MuJoCo's step
(float32 vs float64: 1e-3 in qpos after one 5 ms step from rest); every scene
goes through ``mjx.put_model``. Everything else runs C MuJoCo at the scenes'
control rate (``N_SUBSTEPS`` physics steps per control step).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np
import pytest

from ucag_jax import embodiments
from ucag_jax import geometry
from ucag_jax.sim import render
from ucag_jax.sim import scenes

NAMES = scenes.SCENE_EMBODIMENTS
_COLLIDABLE_TYPES = {int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_BOX),
                     int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}


def _step(scene, d, n_control: int = 1):
  for _ in range(n_control * scene.n_substeps):
    mujoco.mj_step(scene.model, d)


def _robot_joint_qpos(scene) -> np.ndarray:
  m = scene.model
  return np.array([m.jnt_qposadr[j] for j in range(m.njnt)
                   if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j).startswith(scene.robot_prefix)])


def test_committed_xml_matches_builder(tmp_path):
  """assets/scenes/*.xml are what build_all() writes (regenerate after editing scenes.py)."""
  for path in scenes.build_all(tmp_path):
    committed = scenes.SCENES_DIR / path.name
    assert committed.read_text() == path.read_text(), f"{committed} is stale: run scenes.build_all()"


def test_unknown_scene_lists_known():
  with pytest.raises(KeyError, match="panda"):
    scenes.get_scene("nope")


@pytest.mark.parametrize("name", NAMES)
def test_scene_contents(name):
  s = scenes.get_scene(name)
  m = s.model
  assert s is scenes.get_scene(name)  # cached
  assert s.xml_path.is_file() and s.xml_path.name == f"{name}_table.xml"
  assert m.nmat >= 1  # mjx.ray needs a material
  assert m.opt.timestep == scenes.TIMESTEP and s.control_dt == pytest.approx(scenes.CONTROL_DT)
  assert 1 <= len(s.objects) <= 6
  for obj in s.objects:
    jid = s.object_joint_id(obj)
    assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE
    assert m.jnt_bodyid[jid] == s.object_body_id(obj)
  for cam in s.cameras:
    s.camera_id(cam)
  assert s.cameras[0] == ("ego" if name == "human_hand" else "front")
  for cam in embodiments.get(name).cameras:  # the robot's own cameras survive the attachment
    assert s.robot_prefix + cam in s.cameras
  if name == "human_hand":
    assert m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, s.moving_camera_body)] >= 0
  else:
    assert s.moving_camera_body is None
  # The anchor chain builds inside the scene (prefixed names).
  geom = s.robot_geometry()
  assert geom.name == name


@pytest.mark.parametrize("name", NAMES)
def test_collisions_are_mjx_primitives_and_robot_links_are_inert(name):
  s = scenes.get_scene(name)
  m = s.model
  mjx.put_model(m)  # raises NotImplementedError on a pair MJX cannot collide
  for g in range(m.ngeom):
    if m.geom_contype[g] or m.geom_conaffinity[g]:
      assert int(m.geom_type[g]) in _COLLIDABLE_TYPES, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
  robot_bodies = {b for b in range(m.nbody)
                  if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b).startswith(s.robot_prefix)}
  from mujoco.mjx._src import collision_driver  # the pair list MJX compiles
  pairs = list(collision_driver.geom_pairs(m))
  assert pairs
  for g1, g2, _ in pairs:
    b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
    assert not (b1 in robot_bodies and b2 in robot_bodies)  # no robot self-collision
    for g, b in ((g1, b1), (g2, b2)):
      if b in robot_bodies:  # only the robot's contact pads (contype 2, conaffinity 1) touch
        assert (m.geom_contype[g], m.geom_conaffinity[g]) == (2, 1)


def _contact_rows(dims: np.ndarray) -> int:
  """Constraint rows of MJX contacts of these condims (pyramidal cones: 2 (condim - 1) each)."""
  return int(np.sum(np.where(dims > 1, 2 * (dims - 1), 1)))


@pytest.mark.parametrize("name", NAMES)
def test_contacts_are_the_ones_tasks_need(name):
  """The scene carries ``scenes.CONTACTS``: its solver iterations, no floor pairs (objects only fail
  off the table), pads of one condim (their robot MJCF's), and MJX contacts within the cap: fewer
  constraint rows than with the settings before issue 19 (``LEGACY_CONTACTS``)."""
  from mujoco.mjx._src import collision_driver  # the pair list and contact sizes MJX compiles
  m = scenes.get_scene(name).model
  c = scenes.CONTACTS
  assert (m.opt.iterations, m.opt.ls_iterations) == (c.iterations, c.ls_iterations)
  floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  touched = {g for g1, g2, _ in collision_driver.geom_pairs(m) for g in (g1, g2)}
  assert (floor in touched) == c.floor_collides
  pads = [g for g in range(m.ngeom) if (m.geom_contype[g], m.geom_conaffinity[g]) == (2, 1)]
  pad_condims = {int(m.geom_condim[g]) for g in pads}
  assert pads and len(pad_condims) == 1 and (c.pad_condim is None or pad_condims == {c.pad_condim})
  assert pad_condims == ({4} if name == "gr1" else {3})  # gr1's hands need torsional friction (its MJCF)
  dims = collision_driver.make_condim(m)
  assert len(dims) <= c.max_contact_points * len(set(dims.tolist()))
  legacy = collision_driver.make_condim(scenes.compile_model(name, scenes.LEGACY_CONTACTS))
  assert _contact_rows(dims) < _contact_rows(legacy)


def test_static_fk_matches_mujoco():
  """SceneStatic.grasp_points / object_poses (JAX, float32) agree with C MuJoCo at random poses (1e-5 m)."""
  from _util import random_qpos
  rng = np.random.default_rng(3)
  for name in ("aloha", "human_hand"):  # two p1 sites; a thumb-index midpoint on slide joints
    s = scenes.get_scene(name)
    m = s.model
    d = mujoco.MjData(m)
    grasp = jax.jit(s.static.grasp_points)
    for _ in range(2):
      d.qpos[:] = random_qpos(m, rng)
      mujoco.mj_kinematics(m, d)
      want = [np.mean([d.site(site).xpos for site in group], axis=0) for group in s.grasp_sites]
      np.testing.assert_allclose(grasp(d.qpos), want, atol=1e-5)
      poses = np.asarray(s.static.object_poses(d.qpos))
      for i, obj in enumerate(s.objects):
        np.testing.assert_allclose(poses[i, :3], d.body(obj).xpos, atol=1e-6)


def test_camera_intrinsics_follow_fovy():
  for name in NAMES:
    s = scenes.get_scene(name)
    rm = render.RenderModel.from_mujoco(s.model)
    front = s.camera_id("front")
    assert s.model.cam_fovy[front] == scenes.FRONT_FOVY_DEG
    K = render.camera_intrinsics(rm, front, 96)
    np.testing.assert_allclose(K, geometry.intrinsics_from_fovy(np.deg2rad(scenes.FRONT_FOVY_DEG), 96, 96),
                               rtol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_home_pose_is_held(name):
  """Position actuators hold the home keyframe: 2 s of physics, nothing drifts."""
  s = scenes.get_scene(name)
  d = s.make_data()
  _step(s, d, n_control=40)
  rq = _robot_joint_qpos(s)
  np.testing.assert_allclose(d.qpos[rq], s.home_qpos[rq], atol=1e-3)
  for obj in s.objects:
    a = s.object_qpos_adr(obj)
    np.testing.assert_allclose(d.qpos[a:a + 3], s.home_qpos[a:a + 3], atol=1e-3)
  assert np.abs(d.qvel).max() < 1e-2


@pytest.mark.parametrize("name", NAMES)
def test_random_targets_stay_finite(name):
  """200 control steps, a fresh random target in ctrlrange every step: no NaN, no solver warnings."""
  s = scenes.get_scene(name)
  m = s.model
  d = s.make_data()
  rng = np.random.default_rng(0)
  lo, hi = m.actuator_ctrlrange.T
  for _ in range(200):
    d.ctrl[:] = rng.uniform(lo, hi)
    _step(s, d)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
  assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
  rq = _robot_joint_qpos(s)
  jr = m.jnt_range[[j for j in range(m.njnt) if m.jnt_qposadr[j] in set(rq)]]
  assert np.all(d.qpos[rq] >= jr[:, 0] - 0.05) and np.all(d.qpos[rq] <= jr[:, 1] + 0.05)


def test_egocentric_camera_follows_its_mocap_body():
  s = scenes.get_scene("human_hand")
  m = s.model
  d = s.make_data()
  eye, target = np.array([-0.5, 0.2, 1.3]), np.array([0.05, -0.05, scenes.TABLE_TOP_Z])
  d.mocap_pos[s.mocap_id] = eye
  d.mocap_quat[s.mocap_id] = scenes.look_at_quat(eye, target)
  mujoco.mj_forward(m, d)
  cam = s.camera_id("ego")
  np.testing.assert_allclose(d.cam_xpos[cam], eye, atol=1e-9)
  forward = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
  np.testing.assert_allclose(forward, (target - eye) / np.linalg.norm(target - eye), atol=1e-9)


def _ik_p1(m, d, site, target, R_target, joints, iters=200):
  """Position + orientation DLS IK on the panda arm (test helper)."""
  jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
  dof = [m.jnt_dofadr[j] for j in joints]
  adr = [m.jnt_qposadr[j] for j in joints]
  for _ in range(iters):
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    R = d.site_xmat[site].reshape(3, 3)
    e = np.concatenate([target - d.site_xpos[site],
                        0.5 * sum(np.cross(R[:, k], R_target[:, k]) for k in range(3))])
    mujoco.mj_jacSite(m, d, jac_p, jac_r, site)
    J = np.vstack([jac_p[:, dof], jac_r[:, dof]])
    q = d.qpos[adr] + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e)
    d.qpos[adr] = np.clip(q, m.jnt_range[joints, 0], m.jnt_range[joints, 1])
  mujoco.mj_kinematics(m, d)
  assert np.linalg.norm(target - d.site_xpos[site]) < 1e-3
  return d.qpos[adr].copy()


# Top-down pinch of a 4 cm cube with the (left) gripper: where the cube sits, and the p1
# frame's target orientation (z down the approach, x along the closing direction).
_GRASPS = {
    "panda": ((0.05, 0.0), np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])),
    "aloha": ((-0.22, 0.05), np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])),
    "arx": ((-0.22, 0.05), np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])),
}


@pytest.mark.parametrize("name", sorted(_GRASPS))
def test_friction_grasp_holds_and_releases(name):
  """A cube between the pads, gripper closing, arm lifting 15 cm over 2 s: the cube rises with
  the gripper (friction only; no welds), and drops when the gripper opens."""
  s = scenes.get_scene(name)
  m = s.model
  assert all(m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT for e in range(m.neq))  # finger couplings only
  man = embodiments.get(name).manipulators[0]
  jid = lambda j: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, s.robot_prefix + j)
  act_of = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
  arm = [jid(j) for j in man.arm_joints]
  arm_act = [act_of[j] for j in arm]
  hand = jid(man.hand_joints[0])
  coupled = [int(m.eq_obj1id[e]) for e in range(m.neq) if m.eq_obj2id[e] == hand]
  site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s.robot_prefix + man.p1_site)
  xy, R_down = _GRASPS[name]
  cube = "cube_red"
  a = s.object_qpos_adr(cube)
  half = s.object_info[s.object_index(cube)].half_extents
  start = np.array([xy[0], xy[1], s.table_top_z + half[2]])
  d = s.make_data()
  path = []
  for k in range(41):  # the IK path first (it moves d.qpos), then set the grasp state
    path.append(_ik_p1(m, d, site, start + [0.0, 0.0, 0.15 * k / 40], R_down, arm, iters=300 if k == 0 else 40))
  d.qpos[:] = s.home_qpos
  d.qpos[a:a + 7] = [*start, 1, 0, 0, 0]
  d.qpos[[m.jnt_qposadr[j] for j in arm]] = path[0]
  d.qpos[[m.jnt_qposadr[j] for j in [hand] + coupled]] = half[1]  # pads on the cube faces
  d.qvel[:] = 0
  mujoco.mj_forward(m, d)
  np.testing.assert_allclose(d.site_xpos[site], start, atol=1e-3)
  d.ctrl[arm_act] = path[0]
  d.ctrl[act_of[hand]] = man.hand_closed[0]  # close: squeeze
  _step(s, d, n_control=10)
  for q in path[1:] + [path[-1]] * 20:
    d.ctrl[arm_act] = q
    _step(s, d)
  lifted = d.qpos[a + 2] - start[2]
  assert lifted > 0.14, lifted
  assert np.linalg.norm(d.qpos[a:a + 3] - d.site_xpos[site]) < 0.01  # did not slip in the grasp
  d.ctrl[act_of[hand]] = man.hand_open[0]  # open: the cube falls back to the table
  _step(s, d, n_control=30)
  assert abs(d.qpos[a + 2] - start[2]) < 0.01


@pytest.mark.slow  # 30-45 s of XLA compile on 2 CPU cores; tests/test_envs.py runs MJX on this scene in make test
def test_mjx_step_matches_c_step():
  """One jitted mjx.step of the panda scene: finite and within 1e-3 of C MuJoCo's step."""
  s = scenes.get_scene("panda")
  m = s.model
  mx = mjx.put_model(m)
  d = mjx.make_data(mx)
  d = d.replace(qpos=jnp.asarray(s.home_qpos, d.qpos.dtype), ctrl=jnp.asarray(s.home_ctrl, d.ctrl.dtype))
  d1 = jax.jit(mjx.step)(mx, d)
  c = s.make_data()
  mujoco.mj_step(m, c)
  q = np.asarray(d1.qpos)
  assert np.isfinite(q).all()
  np.testing.assert_allclose(q, c.qpos, atol=1e-3)
