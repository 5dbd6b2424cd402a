"""Embodiment registry: what the library knows about each robot body.

An :class:`Embodiment` names everything the geometry core needs to turn a MuJoCo
model into the shared layouts: the MJCF file, the joints in command-slot order,
the p0/p1 sites of each manipulator, how gripper/hand openness γ ∈ [0, 1] maps
to hand joints, the waist joints, and the cameras. Joint limits are read from
the model itself, so they can never disagree with the physics.

Manipulators are listed left first. A single arm (and the human hand) has one
manipulator, which lives in the LEFT blocks of both layouts (paper A.3).
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
from typing import Mapping, Sequence

import mujoco
import numpy as np

from ucag_jax import families
from ucag_jax import layout


@dataclasses.dataclass(frozen=True)
class Manipulator:
  """One arm (or hand) of an embodiment.

  Attributes:
    p0_site: site at the wrist / flange (anchor p0).
    p1_site: site at the gripper or grasp centre (anchor p1). For the human
      hand this is the site between thumb and index tips, kept only for
      visualisation: human p1 comes from keypoints (``anchors.human_anchors``).
    arm_joints: arm joint names in command-slot order (<= 10).
    hand_joints: actuated gripper/hand joint names in command-slot order
      (<= 10); coupled/passive finger joints are not listed.
    hand_open: joint value of each hand joint at γ = 1 (fully open).
    hand_closed: joint value of each hand joint at γ = 0 (closed).
    frame_site: site whose orientation is the manipulator frame used for the
      in-plane rotation Δψ; defaults to ``p0_site``.
  """

  p0_site: str
  p1_site: str
  arm_joints: tuple[str, ...]
  hand_joints: tuple[str, ...] = ()
  hand_open: tuple[float, ...] = ()
  hand_closed: tuple[float, ...] = ()
  frame_site: str | None = None

  def __post_init__(self):
    if len(self.arm_joints) > 10 or len(self.hand_joints) > 10:
      raise ValueError("a manipulator has at most 10 arm and 10 hand joints "
                       f"(got {len(self.arm_joints)} and {len(self.hand_joints)})")
    if not (len(self.hand_joints) == len(self.hand_open) == len(self.hand_closed)):
      raise ValueError("hand_joints, hand_open and hand_closed must have the same "
                       f"length (got {len(self.hand_joints)}, {len(self.hand_open)}, "
                       f"{len(self.hand_closed)})")

  @property
  def rot_site(self) -> str:
    return self.frame_site or self.p0_site


@dataclasses.dataclass(frozen=True)
class SceneSpec:
  """Where a robot stands in its tabletop scene, how it starts, and how the scene is seen.

  The table, its objects and the tasks come from the family (``Family.task_family``);
  these are the facts of the robot itself. ``ucag_jax.sim.scenes`` composes the scene.

  Attributes:
    base_xyz_m: ``(3,)`` where the base site goes: world x, y and the height
      above the table top (m).
    base_yaw_rad: the robot's turn about world z (rad).
    home: ``((joint, value), ...)`` home positions of robot joints (robot MJCF
      names; rad or m); the others stay at the model's ``qpos0``. A dict is
      accepted.
    views: the K views in slot order (slot 0 the main view): ``"front"`` (the
      scene's fixed camera), ``"ego"`` (the human hand's head camera), or a
      camera of the embodiment (its MJCF name).
    frozen_joints: robot joints the scripted experts leave alone (e.g. GR1's
      waist roll: too much leverage for damped least squares).
  """

  base_xyz_m: tuple[float, float, float]
  base_yaw_rad: float = 0.0
  home: tuple[tuple[str, float], ...] = ()
  views: tuple[str, ...] = ("front",)
  frozen_joints: tuple[str, ...] = ()

  def __post_init__(self):
    home = self.home.items() if isinstance(self.home, Mapping) else self.home
    object.__setattr__(self, "home", tuple((str(j), float(v)) for j, v in home))
    object.__setattr__(self, "base_xyz_m", tuple(float(x) for x in self.base_xyz_m))
    object.__setattr__(self, "views", tuple(self.views))
    object.__setattr__(self, "frozen_joints", tuple(self.frozen_joints))
    if len(self.base_xyz_m) != 3:
      raise ValueError(f"base_xyz_m must have 3 values, got {self.base_xyz_m}")
    if not self.views:
      raise ValueError("a scene needs at least one view")


#: Scene cameras a :class:`SceneSpec` view may name besides the robot's own: the fixed
#: third-person camera, and the human hand's egocentric one (``human_hand`` family only).
SCENE_CAMERAS = ("front", "ego")


@dataclasses.dataclass(frozen=True)
class Embodiment:
  """A registered robot (or human) body.

  Attributes:
    name: registry key, e.g. ``"panda"``.
    family: a family name (``ucag_jax.families``); its record is :attr:`family_record`.
    mjcf_path: path of the MJCF file.
    base_site: site at the robot base; ``T_base_cam`` and the Jacobian ``J``
      are expressed in this site's frame.
    manipulators: left first; 1 for single arm / human hand, 2 otherwise.
    waist_joints: waist joint names in slot order (humanoid only, <= 10).
    cameras: names of cameras defined in the MJCF (wrist, head, ...).
    keypoint_sites: for the human hand, the 21 MediaPipe keypoint sites in
      MediaPipe order; empty for robots.
    scene: where it stands in its tabletop scene (:class:`SceneSpec`); None:
      no scene (no tasks, no evaluation).
  """

  name: str
  family: str
  mjcf_path: pathlib.Path
  base_site: str
  manipulators: tuple[Manipulator, ...]
  waist_joints: tuple[str, ...] = ()
  cameras: tuple[str, ...] = ()
  keypoint_sites: tuple[str, ...] = ()
  scene: SceneSpec | None = None

  def __post_init__(self):
    families.get(self.family)  # raises for an unknown family
    if not 1 <= len(self.manipulators) <= 2:
      raise ValueError(f"{self.name}: 1 or 2 manipulators, got {len(self.manipulators)}")
    if len(self.waist_joints) > 10:
      raise ValueError(f"{self.name}: at most 10 waist joints")

  # ---- derived ----------------------------------------------------------------
  @property
  def family_record(self) -> families.Family:
    """The :class:`~ucag_jax.families.Family` of this body."""
    return families.get(self.family)

  def model(self) -> mujoco.MjModel:
    """The compiled MuJoCo model (cached per path)."""
    return _load_model(str(self.mjcf_path))

  def command_joints(self) -> dict[int, str]:
    """Map command slot (0..79) -> joint name, in the 80-d layout."""
    slots: dict[int, str] = {}
    for side, m in zip(("left", "right"), self.manipulators):
      for i, j in enumerate(m.arm_joints):
        slots[layout.CMD_BLOCKS[f"{side}_arm"].start + i] = j
      for i, j in enumerate(m.hand_joints):
        slots[layout.CMD_BLOCKS[f"{side}_hand"].start + i] = j
    for i, j in enumerate(self.waist_joints):
      slots[layout.CMD_BLOCKS["waist"].start + i] = j
    return slots

  def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
    """(80,) lower and (80,) upper limits in the command layout (rad or m).

    Unlimited joints and unused slots get -inf / +inf.
    """
    m = self.model()
    lo = np.full(80, -np.inf)
    hi = np.full(80, np.inf)
    for slot, jname in self.command_joints().items():
      jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
      if m.jnt_limited[jid]:
        lo[slot], hi[slot] = m.jnt_range[jid]
    return lo, hi


@functools.lru_cache(maxsize=None)
def _load_model(path: str) -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_path(path)
