"""The five built-in embodiments, as arguments to :func:`ucag_jax.embodiments.register`.

Each entry names an MJCF under ``assets/robots/`` (see the comment at the top of
each file for its sources and conventions) and lists, in command-slot order,
the joints that fill the 80-d command layout:

============  ==========  ============================================  ==========
name          family      arm / hand slots per manipulator               waist
============  ==========  ============================================  ==========
panda         single_arm  7 arm (joint1..7), 1 hand (finger_joint1)      —
aloha         bimanual    2 × (6 arm, 1 gripper)                         —
arx           bimanual    2 × (6 arm, 1 gripper), other kinematics       —
gr1           humanoid    2 × (7 arm, 6 hand)                            3
human_hand    human_hand  none (21 MediaPipe keypoint sites instead)     —
============  ==========  ============================================  ==========

Each also carries its :class:`SceneSpec`: where its base stands at the table
(x, y world; z above the table top), its home pose, its views in slot order and
the joints the scripted experts leave alone.

Site names use ``_`` rather than ``/`` (``left_p0``), because
``dm_control.mjcf`` reserves ``/`` for the namespaces it adds when a robot is
attached to a scene (``aloha/left_p0``).
"""

from __future__ import annotations

import pathlib

from ucag_jax.embodiments.registry import Manipulator, SceneSpec

ASSETS_DIR = pathlib.Path(__file__).resolve().parents[2] / "assets" / "robots"


def _vx300s(side: str) -> Manipulator:
  return Manipulator(
      p0_site=f"{side}_p0", p1_site=f"{side}_p1",
      arm_joints=tuple(f"{side}_{j}" for j in (
          "waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")),
      # Real ALOHA software limits: 0.037 m open; 0.0 closes the jaws fully.
      hand_joints=(f"{side}_finger",), hand_open=(0.037,), hand_closed=(0.0,))


def _arx5(side: str) -> Manipulator:
  return Manipulator(
      p0_site=f"{side}_p0", p1_site=f"{side}_p1",
      arm_joints=tuple(f"{side}_{j}" for j in (
          "base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_roll")),
      hand_joints=(f"{side}_finger",), hand_open=(0.044,), hand_closed=(0.0,))


# Thumb yaw stays opposed (1.35 rad, in front of the palm) at every γ; closing flexes
# the thumb pitch and the four fingers towards each other. Objects of 3-5 cm between
# thumb and fingers (at the p1 site) are squeezed well before γ = 0 is reached.
_GR1_HAND_JOINTS = ("thumb_yaw", "thumb_pitch", "index_proximal", "middle_proximal",
                    "ring_proximal", "pinky_proximal")
_GR1_HAND_OPEN = (1.35, 0.0, 0.0, 0.0, 0.0, 0.0)
_GR1_HAND_CLOSED = (1.35, 0.6, 1.0, 1.0, 1.0, 1.0)


def _gr1_arm(side: str) -> Manipulator:
  return Manipulator(
      p0_site=f"{side}_p0", p1_site=f"{side}_p1",
      arm_joints=tuple(f"{side}_{j}" for j in (
          "shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch",
          "wrist_yaw", "wrist_roll", "wrist_pitch")),
      hand_joints=tuple(f"{side}_{j}" for j in _GR1_HAND_JOINTS),
      hand_open=_GR1_HAND_OPEN, hand_closed=_GR1_HAND_CLOSED)


# GR1 home: torso pitched 0.35 rad forward (the head camera then sees the workspace), hands
# above the table's far half. Left arm values; the right arm mirrors them (axis signs differ).
_GR1_ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow_pitch", "wrist_yaw", "wrist_roll",
                   "wrist_pitch")
_GR1_HOME_ARM = (0.4, -0.25, 0.0, 1.5, 0.0, 0.0, 0.0)  # shoulder p/r/y, elbow, wrist y/r/p
_GR1_MIRROR = (-1, -1, -1, -1, -1, 1, 1)
_GR1_HOME = {**{f"left_{j}": v for j, v in zip(_GR1_ARM_JOINTS, _GR1_HOME_ARM)},
             **{f"right_{j}": s * v for j, v, s in zip(_GR1_ARM_JOINTS, _GR1_HOME_ARM, _GR1_MIRROR)},
             "waist_pitch": 0.35, "left_thumb_yaw": 1.2, "right_thumb_yaw": 1.2}


def _bimanual_home(joints: tuple[str, ...], values: tuple[float, ...]) -> dict[str, float]:
  return {f"{s}_{j}": v for s in ("left", "right") for j, v in zip(joints, values)}


#: MediaPipe hand landmarks 0..20 (0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index
#: MCP, PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky).
HUMAN_KEYPOINT_SITES = tuple(f"kp{i:02d}" for i in range(21))

BUILTINS: tuple[dict, ...] = (
    dict(name="panda", mjcf_path=ASSETS_DIR / "panda.xml", family="single_arm",
         base_site="base",
         manipulators=(Manipulator(
             p0_site="p0", p1_site="p1",
             arm_joints=tuple(f"joint{i}" for i in range(1, 8)),
             hand_joints=("finger_joint1",), hand_open=(0.04,), hand_closed=(0.0,)),),
         cameras=("wrist_cam",),
         scene=SceneSpec(
             base_xyz_m=(-0.45, 0.0, 0.0),
             home={**{f"joint{i + 1}": v for i, v in enumerate((0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785))},
                   "finger_joint1": 0.04, "finger_joint2": 0.04},
             views=("front", "wrist_cam"))),
    dict(name="aloha", mjcf_path=ASSETS_DIR / "aloha.xml", family="bimanual",
         base_site="base", manipulators=(_vx300s("left"), _vx300s("right")),
         cameras=("left_wrist_cam", "right_wrist_cam"),
         scene=SceneSpec(
             base_xyz_m=(0.0, 0.0, 0.0),
             home=_bimanual_home(("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate",
                                  "finger", "finger_mimic"), (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.037, 0.037)),
             views=("front", "left_wrist_cam", "right_wrist_cam"))),
    dict(name="arx", mjcf_path=ASSETS_DIR / "arx.xml", family="bimanual",
         base_site="base", manipulators=(_arx5("left"), _arx5("right")),
         cameras=("left_wrist_cam", "right_wrist_cam"),
         scene=SceneSpec(
             base_xyz_m=(0.0, 0.0, 0.0),
             home=_bimanual_home(("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw",
                                  "wrist_roll", "finger", "finger_mimic"), (0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.044, 0.044)),
             views=("front", "left_wrist_cam", "right_wrist_cam"))),
    dict(name="gr1", mjcf_path=ASSETS_DIR / "gr1.xml", family="humanoid",
         base_site="base", manipulators=(_gr1_arm("left"), _gr1_arm("right")),
         waist_joints=("waist_yaw", "waist_pitch", "waist_roll"),
         cameras=("head_cam",),
         # GR1's waist yaw and roll have so much leverage that damped least squares twists the
         # torso to reach; with the whole waist frozen, the wrist (roll/pitch within +-0.37 rad)
         # cannot keep the hand's orientation and the hand turns over. Waist pitch stays free.
         scene=SceneSpec(base_xyz_m=(-0.35, 0.0, 0.0), home=_GR1_HOME, views=("front", "head_cam"),
                         frozen_joints=("waist_roll",))),
    dict(name="human_hand", mjcf_path=ASSETS_DIR / "human_hand.xml", family="human_hand",
         base_site="base",
         manipulators=(Manipulator(p0_site="kp00", p1_site="p1", arm_joints=()),),
         keypoint_sites=HUMAN_KEYPOINT_SITES,
         scene=SceneSpec(base_xyz_m=(-0.3, -0.05, 0.2), views=("ego", "front"))),
)
