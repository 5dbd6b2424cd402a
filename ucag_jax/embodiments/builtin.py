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

Site names use ``_`` rather than ``/`` (``left_p0``), because
``dm_control.mjcf`` reserves ``/`` for the namespaces it adds when a robot is
attached to a scene (``aloha/left_p0``).
"""

from __future__ import annotations

import pathlib

from ucag_jax.embodiments.registry import Manipulator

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
         cameras=("wrist_cam",)),
    dict(name="aloha", mjcf_path=ASSETS_DIR / "aloha.xml", family="bimanual",
         base_site="base", manipulators=(_vx300s("left"), _vx300s("right")),
         cameras=("left_wrist_cam", "right_wrist_cam")),
    dict(name="arx", mjcf_path=ASSETS_DIR / "arx.xml", family="bimanual",
         base_site="base", manipulators=(_arx5("left"), _arx5("right")),
         cameras=("left_wrist_cam", "right_wrist_cam")),
    dict(name="gr1", mjcf_path=ASSETS_DIR / "gr1.xml", family="humanoid",
         base_site="base", manipulators=(_gr1_arm("left"), _gr1_arm("right")),
         waist_joints=("waist_yaw", "waist_pitch", "waist_roll"),
         cameras=("head_cam",)),
    dict(name="human_hand", mjcf_path=ASSETS_DIR / "human_hand.xml", family="human_hand",
         base_site="base",
         manipulators=(Manipulator(p0_site="kp00", p1_site="p1", arm_joints=()),),
         keypoint_sites=HUMAN_KEYPOINT_SITES),
)
