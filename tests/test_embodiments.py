"""Embodiment registry and the five built-in MJCF models.

Each test asserts one property: the models compile for MuJoCo and MJX, name
what the registry says, fill the command slots their family expects, keep
their links out of each other's way while the pads can grasp, have plausible
gripper geometry, stay finite and track position targets, and the registry
accepts a user's robot in one call and explains every mistake.
"""

import re

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from ucag_jax import embodiments as E
from ucag_jax import families

BUILTIN = ("aloha", "arx", "gr1", "human_hand", "panda")
HINGE, SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
PRIMITIVES = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE),
              int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_PLANE)}


def _model(name):
  return mujoco.MjModel.from_xml_path(str(E.get(name).mjcf_path))


def _command_joints(emb):
  out = list(emb.waist_joints)
  for m in emb.manipulators:
    out += list(m.arm_joints) + list(m.hand_joints)
  return out


# ---- the built-in models ---------------------------------------------------------


def test_names_are_the_five_builtins_sorted():
  assert E.names() == BUILTIN
  assert all(isinstance(E.get(n), E.Embodiment) for n in BUILTIN)


@pytest.mark.parametrize("name", BUILTIN)
def test_model_compiles_and_puts_on_mjx(name):
  m = _model(name)
  mx = mjx.put_model(m)
  assert mx.nq == m.nq and mx.ngeom == m.ngeom
  assert m.nmat >= 1, "mjx.ray needs at least one material"
  assert set(np.unique(m.geom_type)) <= PRIMITIVES, "primitive geoms only"
  assert set(np.unique(m.jnt_type)) <= {HINGE, SLIDE}
  assert m.jnt_limited.all() and (m.jnt_range[:, 1] > m.jnt_range[:, 0]).all()


@pytest.mark.parametrize("name", BUILTIN)
def test_every_named_site_joint_camera_exists(name):
  emb = E.get(name)
  m = _model(name)
  sites = [emb.base_site, *emb.keypoint_sites]
  for man in emb.manipulators:
    sites += [man.p0_site, man.p1_site, man.rot_site]
  for s in sites:
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) >= 0, s
  for j in _command_joints(emb):
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0, j
  for c in emb.cameras:
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) >= 0, c
  # the base site sits at the model origin; scenes place the robot
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  np.testing.assert_allclose(d.site(emb.base_site).xpos, 0.0, atol=1e-12)


@pytest.mark.parametrize("name, family, arm, hand, waist, keypoints", [
    ("panda", "single_arm", (7,), (1,), 0, 0),
    ("aloha", "bimanual", (6, 6), (1, 1), 0, 0),
    ("arx", "bimanual", (6, 6), (1, 1), 0, 0),
    ("gr1", "humanoid", (7, 7), (6, 6), 3, 0),
    ("human_hand", "human_hand", (0,), (0,), 0, 21),
])
def test_slot_counts_per_family(name, family, arm, hand, waist, keypoints):
  emb = E.get(name)
  assert emb.family == family
  assert tuple(len(m.arm_joints) for m in emb.manipulators) == arm
  assert tuple(len(m.hand_joints) for m in emb.manipulators) == hand
  assert len(emb.waist_joints) == waist
  assert len(emb.keypoint_sites) == keypoints
  if name != "human_hand":
    assert len(emb.command_joints()) == sum(arm) + sum(hand) + waist


@pytest.mark.parametrize("name", BUILTIN)
def test_command_joints_have_position_actuators_over_their_range(name):
  emb = E.get(name)
  m = _model(name)
  by_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)
              if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
  for j in _command_joints(emb):
    jid = m.joint(j).id
    assert jid in by_joint, f"{name}: no actuator on {j}"
    a = by_joint[jid]
    assert m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE  # <position>
    assert m.actuator_gainprm[a, 0] > 0 and m.actuator_biasprm[a, 1] == -m.actuator_gainprm[a, 0]
    np.testing.assert_allclose(m.actuator_ctrlrange[a], m.jnt_range[jid], err_msg=j)
  for man in emb.manipulators:  # γ maps into the joint ranges and moves the hand
    for j, v_open, v_closed in zip(man.hand_joints, man.hand_open, man.hand_closed):
      lo, hi = m.jnt_range[m.joint(j).id]
      assert lo <= v_open <= hi and lo <= v_closed <= hi, j
    if man.hand_joints:
      assert np.abs(np.subtract(man.hand_open, man.hand_closed)).max() > 0


def _can_collide(m, i, k):
  return bool((m.geom_contype[i] & m.geom_conaffinity[k]) or (m.geom_contype[k] & m.geom_conaffinity[i]))


@pytest.mark.parametrize("name", BUILTIN)
def test_links_never_collide_but_pads_meet_objects(name):
  m = _model(name)
  self_pairs = [(m.geom(i).name, m.geom(k).name) for i in range(m.ngeom)
                for k in range(i + 1, m.ngeom) if _can_collide(m, i, k)]
  assert self_pairs == []
  # an ordinary object (contype=1 conaffinity=1) touches only the pads
  pads = [m.geom(i).name for i in range(m.ngeom) if (m.geom_contype[i] | m.geom_conaffinity[i]) & 1]
  n_man = len(E.get(name).manipulators)
  assert 2 * n_man <= len(pads) <= 6 * n_man, pads
  assert all(m.geom(p).friction[0] >= 1.0 for p in pads)


# ---- geometry ----------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN)
def test_p1_lies_a_gripper_length_ahead_of_p0(name):
  emb = E.get(name)
  m = _model(name)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  for man in emb.manipulators:
    p0, p1 = d.site(man.p0_site), d.site(man.p1_site)
    gap = p1.xpos - p0.xpos
    assert 0.08 < np.linalg.norm(gap) < 0.2
    approach = p0.xmat.reshape(3, 3)[:, 2]  # the manipulator frame's z
    assert gap @ approach > 0.8 * np.linalg.norm(gap)


def _left_arm_chain(m, p0_site):
  """Body offsets and joint axes from the base to a site (root first)."""
  bodies = []
  b = m.site_bodyid[m.site(p0_site).id]
  while b > 0:
    bodies.append(b)
    b = m.body_parentid[b]
  bodies = bodies[::-1]
  joints = [j for b in bodies for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])]
  return m.body_pos[bodies], m.jnt_axis[joints]


def test_arx_differs_from_aloha_in_link_lengths_and_joint_axes():
  aloha, arx = _model("aloha"), _model("arx")
  pos_a, axes_a = _left_arm_chain(aloha, "left_p0")
  pos_x, axes_x = _left_arm_chain(arx, "left_p0")
  assert len(axes_a) == len(axes_x) == 6
  assert not np.allclose(axes_a, axes_x), "joint axes/order must differ"
  assert np.abs(axes_x[3]) @ [1, 0, 0] < 0.5 < np.abs(axes_a[3]) @ [1, 0, 0]  # ALOHA 4th = roll
  # shoulder->elbow and elbow->wrist: ARX5 0.264/0.245 m against ViperX 0.3/0.3 m
  longest_link = lambda pos: np.linalg.norm(pos[2:], axis=1).max()  # after rig and mount
  assert longest_link(pos_x) < 0.27 < 0.30 <= longest_link(pos_a)
  # same mounting: both bases at the same place on the rig
  for side in ("left", "right"):
    np.testing.assert_allclose(aloha.body(f"{side}_base_link").pos, arx.body(f"{side}_base_link").pos)
    np.testing.assert_allclose(aloha.body(f"{side}_base_link").quat, arx.body(f"{side}_base_link").quat)


def test_bimanual_arms_face_each_other():
  for name in ("aloha", "arx"):
    m = _model(name)
    left, right = m.body("left_base_link"), m.body("right_base_link")
    assert left.pos[0] < 0 < right.pos[0]
    np.testing.assert_allclose(left.pos[1:], right.pos[1:])
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    x_left = d.body("left_base_link").xmat.reshape(3, 3)[:, 0]
    x_right = d.body("right_base_link").xmat.reshape(3, 3)[:, 0]
    np.testing.assert_allclose(x_left, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(x_right, [-1, 0, 0], atol=1e-9)


@pytest.mark.parametrize("joint", ["waist_yaw", "waist_pitch", "waist_roll"])
def test_gr1_head_camera_moves_with_the_waist(joint):
  m = _model("gr1")
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  mujoco.mj_camlight(m, d)
  pos0, mat0 = d.cam("head_cam").xpos.copy(), d.cam("head_cam").xmat.copy()
  d.qpos[m.joint(joint).qposadr[0]] = 0.3
  mujoco.mj_kinematics(m, d)
  mujoco.mj_camlight(m, d)
  assert np.linalg.norm(d.cam("head_cam").xpos - pos0) > 0.02
  assert np.abs(d.cam("head_cam").xmat - mat0).max() > 0.1


def _apply_joint_couplings(m, d, prefix=""):
  """qpos of each <equality joint=...> follower from its leader (linear polycoef)."""
  for e in range(m.neq):
    if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT:
      follower, leader = m.jnt_qposadr[m.eq_obj1id[e]], m.jnt_qposadr[m.eq_obj2id[e]]
      d.qpos[follower] = m.eq_data[e, 0] + m.eq_data[e, 1] * d.qpos[leader]


GRASP_POSES = {  # arm poses that put each gripper in free space, pointing forward or down
    "panda": {"joint4": -2.0, "joint6": 1.9},
    "aloha": {"left_shoulder": 0.3, "right_shoulder": 0.3},
    "arx": {"left_shoulder_pitch": 1.0, "left_elbow_pitch": 1.2,
            "right_shoulder_pitch": 1.0, "right_elbow_pitch": 1.2},
    "gr1": {"left_shoulder_pitch": 0.8, "left_elbow_pitch": 0.8,
            "right_shoulder_pitch": -0.8, "right_elbow_pitch": -0.8},
}


@pytest.mark.filterwarnings("ignore:.*DISPLAY")  # dm_control probes for a GL window
@pytest.mark.parametrize("name", list(GRASP_POSES))
def test_pads_hold_a_4cm_box_against_gravity(name):
  """A box floating at p1 is squeezed as γ goes 1 -> 0 and stays put once it has weight."""
  from dm_control import mjcf
  emb = E.get(name)
  for man in emb.manipulators:
    arena = mjcf.RootElement(model="grasp")
    arena.compiler.angle = "radian"
    arena.option.timestep, arena.option.integrator = 0.005, "implicitfast"
    arena.attach(mjcf.from_path(str(emb.mjcf_path)))
    box = arena.worldbody.add("body", name="box", gravcomp=1)
    box.add("freejoint")
    box.add("geom", type="box", size=[0.02] * 3, mass=0.1)
    m = mjcf.Physics.from_mjcf_model(arena).model.ptr
    d = mujoco.MjData(m)
    pre = emb.name + "/"
    for j, v in GRASP_POSES[name].items():
      d.qpos[m.joint(pre + j).qposadr[0]] = v
    for j, v in zip(man.hand_joints, man.hand_open):
      d.qpos[m.joint(pre + j).qposadr[0]] = v
    _apply_joint_couplings(m, d)
    mujoco.mj_kinematics(m, d)
    p1 = d.site(pre + man.p1_site)
    adr = m.jnt_qposadr[m.body("box").jntadr[0]]
    d.qpos[adr:adr + 3] = p1.xpos
    mujoco.mju_mat2Quat(d.qpos[adr + 3:adr + 7], p1.xmat)
    d.ctrl[:] = d.qpos[m.jnt_qposadr[m.actuator_trnid[:, 0]]]
    mujoco.mj_forward(m, d)
    assert d.ncon == 0, "the open gripper must not touch the box"
    start = d.qpos[adr:adr + 3].copy()
    for k in range(120):  # close over 0.6 s
      gamma = 1.0 - (k + 1) / 120
      for j, o, c in zip(man.hand_joints, man.hand_open, man.hand_closed):
        d.ctrl[m.actuator(pre + j).id] = c + gamma * (o - c)
      mujoco.mj_step(m, d)
    held = d.qpos[adr:adr + 3].copy()
    m.body_gravcomp[m.body("box").id] = 0.0
    for _ in range(200):  # 1 s with gravity
      mujoco.mj_step(m, d)
    assert np.linalg.norm(held - start) < 0.03, f"{man.p1_site}: closing pushed the box away"
    assert np.linalg.norm(d.qpos[adr:adr + 3] - held) < 0.02, f"{man.p1_site}: box slipped"


def test_human_hand_keypoints_follow_mediapipe_order():
  from ucag_jax import anchors
  emb, m = E.get("human_hand"), _model("human_hand")
  assert emb.keypoint_sites == tuple(f"kp{i:02d}" for i in range(21))
  assert emb.manipulators[0].p0_site == "kp00" and emb.manipulators[0].arm_joints == ()
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  kp = np.stack([d.site(s).xpos for s in emb.keypoint_sites])
  wrist_dist = np.linalg.norm(kp - kp[0], axis=1)
  for base in (1, 5, 9, 13, 17):  # each digit runs away from the wrist, base to tip
    assert np.all(np.diff(wrist_dist[base:base + 4]) > 0)
  assert 0.17 < wrist_dist[12] < 0.21                       # hand length, wrist to middle tip
  assert 0.06 < np.linalg.norm(kp[5] - kp[17]) < 0.09       # knuckle breadth, index to pinky
  assert np.linalg.norm(kp[4] - kp[8]) > anchors.HUMAN_GRIP_OPEN_M  # rest pose reads as open
  # the thumb is on the radial side (+y), the pinky on the ulnar side
  assert kp[4, 1] > kp[8, 1] > kp[12, 1] > kp[16, 1] > kp[20, 1]


def test_human_hand_wrist_is_posed_by_slides_and_hinges():
  m = _model("human_hand")
  types = [int(m.jnt_type[m.joint(j).id]) for j in
           ("hand_tx", "hand_ty", "hand_tz", "hand_rx", "hand_ry", "hand_rz")]
  assert types == [SLIDE] * 3 + [HINGE] * 3
  assert m.nu == m.njnt  # every joint has a position actuator
  assert {m.joint(i).name for i in range(m.njnt)} >= {
      "thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp", "thumb_ip",
      *(f"{f}_{j}" for f in ("index", "middle", "ring", "pinky")
        for j in ("mcp_abd", "mcp_flex", "pip", "dip"))}


# ---- dynamics ----------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("integrator, dt, tol", [
    ("euler", 0.002, 0.1),          # MuJoCo's defaults: stable, still settling after 0.4 s
    ("implicitfast", 0.005, 0.01),  # MuJoCo Playground's manipulation settings
])
def test_position_actuators_track_mid_range_without_nans(name, integrator, dt, tol):
  m = _model(name)
  m.opt.timestep = dt
  m.opt.integrator = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                      "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}[integrator]
  d = mujoco.MjData(m)
  lo, hi = m.jnt_range.T
  d.qpos[m.jnt_qposadr] = lo + 0.6 * (hi - lo)  # start 10% of the range off target
  d.ctrl[:] = m.actuator_ctrlrange.mean(axis=1)
  for _ in range(200):
    mujoco.mj_step(m, d)
  assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
  q = d.qpos[m.jnt_qposadr[m.actuator_trnid[:, 0]]]
  err = np.abs(q - d.ctrl)
  assert err.max() < tol, m.actuator(int(err.argmax())).name


@pytest.mark.filterwarnings("ignore:.*DISPLAY")  # dm_control probes for a GL window
def test_builtins_attach_to_a_dm_control_scene():
  from dm_control import mjcf
  arena = mjcf.RootElement(model="arena")
  arena.compiler.angle = "radian"
  for name in BUILTIN:
    arena.attach(mjcf.from_path(str(E.get(name).mjcf_path)))
  m = mjcf.Physics.from_mjcf_model(arena).model.ptr
  assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "aloha/left_p0") >= 0
  assert m.nu == sum(_model(n).nu for n in BUILTIN)


# ---- the registry ------------------------------------------------------------------


def test_unknown_name_lists_the_known_ones():
  with pytest.raises(KeyError) as info:
    E.get("xyz")
  msg = str(info.value)
  assert "unknown embodiment 'xyz'; known: aloha, arx, gr1, human_hand, panda" in msg
  assert "ucag_jax.embodiments.register" in msg
  assert isinstance(info.value, E.UnknownEmbodimentError)


USER_XML = """
<mujoco model="user_arm">
  <compiler angle="radian"/>
  <asset><material name="m" rgba="0.5 0.5 0.5 1"/></asset>
  <worldbody>
    <body name="base_body">
      <site name="base"/>
      <body name="l1" pos="0 0 0.1">
        <joint name="j1" axis="0 0 1" range="-3 3"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" contype="0" conaffinity="0"/>
        <body name="l2" pos="0.3 0 0">
          <joint name="j2" axis="0 1 0" range="-2 2"/>
          {extra_joint}
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" contype="0" conaffinity="0"/>
          <site name="flange" pos="0.2 0 0" xyaxes="0 1 0 0 0 1"/>
          <site name="tcp" pos="0.3 0 0" xyaxes="0 1 0 0 0 1"/>
          <camera name="cam" pos="0.2 0 0.05"/>
          <body name="finger" pos="0.25 0 0">
            <joint name="grip" type="slide" axis="0 1 0" range="0 0.04"/>
            <geom type="box" size="0.01 0.01 0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="j1" kp="10" ctrlrange="-3 3"/>
    <position joint="j2" kp="10" ctrlrange="-2 2"/>
    <position joint="grip" kp="100" ctrlrange="0 0.04"/>
  </actuator>
</mujoco>
"""


@pytest.fixture
def user_xml(tmp_path):
  def write(extra_joint="", text=None, name="user_arm.xml"):
    path = tmp_path / name
    path.write_text(text if text is not None else USER_XML.format(extra_joint=extra_joint))
    return path
  yield write
  for n in [n for n in E.names() if n.startswith("test_")]:
    E.unregister(n)


def _arm(**kw):
  fields = dict(p0_site="flange", p1_site="tcp", arm_joints=("j1", "j2"),
                hand_joints=("grip",), hand_open=(0.04,), hand_closed=(0.0,))
  fields.update(kw)
  return E.Manipulator(**fields)


def test_register_a_user_robot_in_one_call(user_xml):
  path = user_xml()
  emb = E.register("test_arm", path, family="single_arm", base_site="base",
                   manipulators=[_arm()], cameras=["cam"])
  assert E.get("test_arm") is emb and "test_arm" in E.names()
  assert emb.mjcf_path == path.resolve() and emb.cameras == ("cam",)
  assert emb.command_joints() == {0: "j1", 1: "j2", 20: "grip"}
  lo, hi = emb.joint_limits()
  assert (lo[0], hi[1], hi[20]) == (-3.0, 2.0, 0.04)
  # dicts work as manipulators too, and re-registering needs overwrite=True
  with pytest.raises(ValueError, match="already registered.*overwrite=True"):
    E.register("test_arm", path, "single_arm", "base", [_arm()])
  emb2 = E.register("test_arm", path, "single_arm", "base",
                    [dict(p0_site="flange", p1_site="tcp", arm_joints=["j1"])], overwrite=True)
  assert E.get("test_arm") is emb2 and emb2.manipulators[0].arm_joints == ("j1",)
  with pytest.raises(ValueError, match="already registered"):
    E.register("panda", E.get("panda").mjcf_path, "single_arm", "base", [_arm()])


@pytest.mark.parametrize("kwargs, extra_joint, pattern", [
    (dict(mjcf_path="no/such/robot.xml"), "", r"MJCF file 'no/such/robot.xml' not found"),
    (dict(family="quadruped"), "", r"unknown family 'quadruped'; expected one of single_arm, "
                                    r"bimanual, humanoid, human_hand"),
    (dict(family="bimanual"), "", r"family 'bimanual' has 2 manipulator\(s\).*got 1"),
    (dict(base_site="root"), "", r"site 'root' not found in user_arm.xml; the model's sites "
                                  r"are: base, flange, tcp"),
    (dict(manipulators=[_arm(p1_site="tip")]), "", r"site 'tip' not found.*base, flange, tcp"),
    (dict(manipulators=[_arm(arm_joints=("j1", "j3"))]), "",
     r"joint 'j3' not found in user_arm.xml; the model's joints are: j1, j2, grip"),
    (dict(cameras=["wrist"]), "", r"camera 'wrist' not found.*cameras are: cam"),
    (dict(manipulators=[_arm(arm_joints=("j1", "ball"))]), '<joint name="ball" type="ball"/>',
     r"command joint 'ball' \('ball'\) is a ball joint; only hinge and slide"),
    (dict(), '<joint name="ball" type="ball"/>', r"moves site 'flange'.*ball joint"),
    (dict(manipulators=[dict(p0_site="flange", p1_site="tcp", arm_joints=[f"j{i}" for i in range(11)])]),
     "", r"manipulator 0: a manipulator has at most 10 arm and 10 hand joints \(got 11 and 0\)"),
    (dict(manipulators=[_arm(arm_joints=("j1", "j2", "j1"))]), "",
     r"joint\(s\) \['j1'\] appear in more than one command slot"),
    (dict(manipulators=[_arm(hand_open=(0.08,))]), "",
     r"hand_open value 0.08 of hand joint 'grip' is outside the joint range \[0.0, 0.04\]"),
    (dict(waist_joints=["j1"], manipulators=[_arm(arm_joints=("j2",))]), "",
     r"waist joints are only used by the humanoid family"),
    (dict(family="human_hand"), "", r"human_hand needs the 21 MediaPipe keypoint sites"),
])
def test_register_rejects_mistakes_with_a_clear_message(user_xml, kwargs, extra_joint, pattern):
  path = user_xml(extra_joint)
  args = dict(name="test_bad", mjcf_path=path, family="single_arm", base_site="base",
              manipulators=[_arm()])
  args.update(kwargs)
  with pytest.raises(E.EmbodimentError, match=pattern):
    E.register(**args)
  assert "test_bad" not in E.names()


def test_register_reports_a_model_that_does_not_compile(user_xml):
  path = user_xml(text="<mujoco><worldbody><body><geom type='sphere'/></body></worldbody>")
  with pytest.raises(E.EmbodimentError, match=r"does not compile: .*XML"):
    E.register("test_broken", path, "single_arm", "base", [_arm()])


def test_relative_paths_resolve_in_assets_then_cwd(user_xml, tmp_path, monkeypatch):
  assert E.get("panda").mjcf_path == (E.ASSETS_DIR / "panda.xml").resolve()
  emb = E.register("test_assets", "panda.xml", "single_arm", "base",
                   [E.Manipulator("p0", "p1", ("joint1",))])
  assert emb.mjcf_path == E.get("panda").mjcf_path
  user_xml(name="mine.xml")
  monkeypatch.chdir(tmp_path)
  emb = E.register("test_cwd", "mine.xml", "single_arm", "base", [_arm()])
  assert emb.mjcf_path == (tmp_path / "mine.xml").resolve()


def test_public_surface():
  assert E.FAMILIES == ("single_arm", "bimanual", "humanoid", "human_hand")
  assert {f: families.get(f).n_manipulators for f in E.FAMILIES} == {
      "single_arm": 1, "bimanual": 2, "humanoid": 2, "human_hand": 1}
  assert issubclass(E.EmbodimentError, ValueError)
  assert issubclass(E.UnknownEmbodimentError, KeyError)
  assert re.fullmatch(r".*assets/robots", str(E.ASSETS_DIR))
