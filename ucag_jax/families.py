"""Embodiment families: one record of everything the library decides by a body's family.

A :class:`Family` says which command blocks and motion arms a body of the
family fills (paper Table A.3), how many manipulators it has, which data
domain its episodes belong to, whose tasks its scenes run (and in which
scene they are sampled by default), and how many control steps an
evaluation episode may take. Look a family up once (:func:`get`, or
``embodiments.get(name).family_record``) and pass the record on.

>>> from ucag_jax import families
>>> families.get("bimanual").cmd_blocks
('left_arm', 'left_hand', 'right_arm', 'right_hand')
>>> families.get("human_hand").task_family
'single_arm'

This module imports nothing from the package: ``layout`` and
``embodiments`` both read it.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Mapping


@dataclasses.dataclass(frozen=True)
class Family:
  """The facts shared by every body of one family.

  Attributes:
    name: ``"single_arm" | "bimanual" | "humanoid" | "human_hand"``.
    n_manipulators: manipulators per body (left first); a single arm and the
      human hand use the LEFT blocks.
    cmd_blocks: the active command blocks (``layout.CMD_BLOCKS`` names,
      Table A.3); empty for the human hand (no executable command).
    motion_arms: the motion blocks its manipulators fill (``"left"``, ``"right"``).
    domain: the data domain of its episodes (``schema.DOMAINS``).
    task_family: the family whose tasks (and table layout) its scenes use.
    reference_embodiment: the body whose scene task layouts are sampled in
      when no scene is given (layouts are shared within a task family).
    max_steps: control-step limit of an evaluation episode (20 Hz).
    human: anchors come from the 21 hand keypoints (no command slots, the
      egocentric camera rides a mocap body).
  """

  name: str
  n_manipulators: int
  cmd_blocks: tuple[str, ...]
  motion_arms: tuple[str, ...]
  domain: str
  task_family: str
  reference_embodiment: str
  max_steps: int
  human: bool = False

  @property
  def has_waist(self) -> bool:
    """Waist joints fill command block ``"waist"`` (humanoid only)."""
    return "waist" in self.cmd_blocks


FAMILIES: Mapping[str, Family] = types.MappingProxyType({f.name: f for f in (
    Family("single_arm", 1, ("left_arm", "left_hand"), ("left",), "single_arm", "single_arm", "panda", 200),
    Family("bimanual", 2, ("left_arm", "left_hand", "right_arm", "right_hand"), ("left", "right"), "bimanual",
           "bimanual", "aloha", 300),
    Family("humanoid", 2, ("left_arm", "left_hand", "right_arm", "right_hand", "waist"), ("left", "right"),
           "humanoid", "humanoid", "gr1", 300),
    Family("human_hand", 1, (), ("left",), "human", "single_arm", "panda", 200, human=True),
)})


def names() -> tuple[str, ...]:
  """Family names, in definition order."""
  return tuple(FAMILIES)


def get(family: str | Family) -> Family:
  """The :class:`Family` called ``family`` (a record is returned as is).

  Raises:
    ValueError: for an unknown name, listing the known ones.
  """
  if isinstance(family, Family):
    return family
  try:
    return FAMILIES[family]
  except (KeyError, TypeError):
    raise ValueError(f"unknown embodiment family {family!r}; expected one of {names()}") from None
