"""Embodiments the library knows: five built-ins and any robot a user registers.

>>> from ucag_jax import embodiments
>>> embodiments.names()
('aloha', 'arx', 'gr1', 'human_hand', 'panda')
>>> panda = embodiments.get("panda")
>>> panda.manipulators[0].arm_joints
('joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6', 'joint7')

A new robot is one call; everything it names is checked against the compiled
model, and a mistake is reported with what the model does have::

    embodiments.register(
        "my_arm", "/path/to/my_arm.xml", family="single_arm", base_site="base",
        manipulators=[embodiments.Manipulator(
            p0_site="flange", p1_site="tcp", arm_joints=("j1", "j2", "j3", "j4", "j5", "j6"),
            hand_joints=("finger",), hand_open=(0.04,), hand_closed=(0.0,))])

With a :class:`SceneSpec` (``scene=SceneSpec(base_xyz_m=..., home=..., views=...)``)
the same call gives the robot a tabletop scene, its family's tasks and evaluation
(``ucag_jax.sim.scenes.get_scene(name)``, ``ucag_jax.sim.envs.Env(name, task)``).

Relative MJCF paths are looked up in ``assets/robots/`` first, then in the
current directory. Family facts (slots, manipulator count, domain, tasks) are
one record per family: :mod:`ucag_jax.families`.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any, Iterable, Mapping, Sequence, Union

import mujoco

from ucag_jax import families as _families
from ucag_jax import layout as _layout
from ucag_jax.embodiments import builtin as _builtin
from ucag_jax.embodiments import registry as _registry
from ucag_jax.embodiments.registry import SCENE_CAMERAS, Embodiment, Manipulator, SceneSpec

__all__ = [
    "ASSETS_DIR",
    "Embodiment",
    "EmbodimentError",
    "FAMILIES",
    "Manipulator",
    "SCENE_CAMERAS",
    "SceneSpec",
    "UnknownEmbodimentError",
    "get",
    "names",
    "register",
    "unregister",
]

#: Directory of the built-in MJCF files (``<repo>/assets/robots``).
ASSETS_DIR: pathlib.Path = _builtin.ASSETS_DIR

#: The family names (their records: :mod:`ucag_jax.families`).
FAMILIES: tuple[str, ...] = _families.names()

_MAX_SLOTS = 10  # joints per command block (layout.CMD_BLOCKS are 10 wide)
_JOINT_TYPE_NAMES = {int(mujoco.mjtJoint.mjJNT_FREE): "free", int(mujoco.mjtJoint.mjJNT_BALL): "ball",
                     int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}
_ALLOWED_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))

_REGISTRY: dict[str, Embodiment] = {}


class UnknownEmbodimentError(KeyError):
  """:func:`get` was given a name that is not registered."""

  def __str__(self) -> str:  # KeyError would print the repr of the message
    return str(self.args[0]) if self.args else ""


class EmbodimentError(ValueError):
  """:func:`register` was given something the model or the layouts cannot hold."""


def names() -> tuple[str, ...]:
  """Registered embodiment names, sorted."""
  return tuple(sorted(_REGISTRY))


def get(name: str) -> Embodiment:
  """The registered :class:`Embodiment` called ``name``.

  Raises:
    UnknownEmbodimentError: (a ``KeyError``) listing the known names.
  """
  try:
    return _REGISTRY[name]
  except (KeyError, TypeError):
    raise UnknownEmbodimentError(
        f"unknown embodiment {name!r}; known: {', '.join(names())}. To add your own robot, "
        "call ucag_jax.embodiments.register(name, mjcf_path, family, base_site, "
        "manipulators, ...).") from None


def unregister(name: str) -> None:
  """Remove a registered embodiment (built-ins included); unknown names raise."""
  get(name)
  del _REGISTRY[name]


def register(
    name: str,
    mjcf_path: Union[str, os.PathLike],
    family: str,
    base_site: str,
    manipulators: Sequence[Union[Manipulator, Mapping[str, Any]]],
    waist_joints: Sequence[str] = (),
    cameras: Sequence[str] = (),
    keypoint_sites: Sequence[str] = (),
    scene: SceneSpec | Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Embodiment:
  """Register a robot (or hand) body from its MJCF and return its :class:`Embodiment`.

  Args:
    name: registry key.
    mjcf_path: the MJCF file; a relative path is looked up in
      :data:`ASSETS_DIR` first, then in the current directory.
    family: one of :data:`FAMILIES`; its record (:mod:`ucag_jax.families`)
      fixes how many manipulators there are and which command slots are active.
    base_site: site at the robot base; ``T_base_cam`` and ``J`` are expressed
      in its frame.
    manipulators: left first; :class:`Manipulator` objects or dicts of their
      fields. Arm and hand joints are listed in command-slot order (<= 10 each).
    waist_joints: waist joints in slot order (humanoid only, <= 10).
    cameras: cameras of the model that views may come from.
    keypoint_sites: the 21 MediaPipe keypoint sites (human hand only).
    scene: a :class:`SceneSpec` (or a dict of its fields): base pose, home
      pose, views and frozen joints of the robot's tabletop scene. Without
      one the robot has no scene (the geometry core still serves it).
    overwrite: replace an embodiment already registered under ``name``.

  Raises:
    EmbodimentError: (a ``ValueError``) naming what is wrong: a missing file,
      a model that does not compile, a site/joint/camera the model lacks (with
      the names it has), a joint that is not hinge/slide, too many joints for
      a block, a family/manipulator-count mismatch, a scene spec naming what
      the model lacks, or a name already taken.
  """
  if not isinstance(name, str) or not name:
    raise EmbodimentError(f"embodiment name must be a non-empty string, got {name!r}")
  if name in _REGISTRY and not overwrite:
    raise EmbodimentError(
        f"embodiment {name!r} is already registered (from {_REGISTRY[name].mjcf_path}); "
        "pass overwrite=True to replace it, or choose another name")
  emb = _build(name, mjcf_path, family, base_site, manipulators, waist_joints, cameras,
               keypoint_sites, scene)
  model = _compile(emb)
  _check_against_model(emb, model)
  _check_scene(emb, model)
  if name in _REGISTRY:
    _registry._load_model.cache_clear()  # the file may have changed since it was cached
  _REGISTRY[name] = emb
  return emb


# ---- validation ----------------------------------------------------------------


def _fail(name: str, message: str) -> EmbodimentError:
  return EmbodimentError(f"embodiment {name!r}: {message}")


def _resolve_path(name: str, mjcf_path) -> pathlib.Path:
  path = pathlib.Path(mjcf_path).expanduser()
  candidates = [path] if path.is_absolute() else [ASSETS_DIR / path, pathlib.Path.cwd() / path]
  for c in candidates:
    if c.is_file():
      return c.resolve()
  looked = ", ".join(str(c) for c in candidates)
  raise _fail(name, f"MJCF file {str(mjcf_path)!r} not found (looked for {looked})")


def _as_manipulator(name: str, i: int, m) -> Manipulator:
  if isinstance(m, Manipulator):
    return m
  if isinstance(m, Mapping):
    try:
      m = dict(m)
      for key in ("arm_joints", "hand_joints", "hand_open", "hand_closed"):
        if key in m:
          m[key] = tuple(m[key])
      return Manipulator(**m)
    except (TypeError, ValueError) as e:
      raise _fail(name, f"manipulator {i}: {e}") from None
  raise _fail(name, f"manipulator {i} must be a Manipulator or a dict of its fields, "
                    f"got {type(m).__name__}")


def _as_scene(name: str, scene) -> SceneSpec | None:
  if scene is None or isinstance(scene, SceneSpec):
    return scene
  if isinstance(scene, Mapping):
    try:
      return SceneSpec(**scene)
    except (TypeError, ValueError) as e:
      raise _fail(name, f"scene: {e}") from None
  raise _fail(name, f"scene must be a SceneSpec or a dict of its fields, got {type(scene).__name__}")


def _build(name, mjcf_path, family, base_site, manipulators, waist_joints, cameras,
           keypoint_sites, scene=None) -> Embodiment:
  """Checks that need no model, then the frozen Embodiment."""
  if family not in FAMILIES:
    raise _fail(name, f"unknown family {family!r}; expected one of {', '.join(FAMILIES)}")
  fam = _families.get(family)
  if isinstance(manipulators, (Manipulator, Mapping)):
    manipulators = (manipulators,)
  mans = tuple(_as_manipulator(name, i, m) for i, m in enumerate(manipulators))
  want = fam.n_manipulators
  if len(mans) != want:
    raise _fail(name, f"family {family!r} has {want} manipulator(s) (left first), "
                      f"got {len(mans)}")
  waist_joints, cameras, keypoint_sites = (
      tuple(_str_seq(name, label, v)) for label, v in
      (("waist_joints", waist_joints), ("cameras", cameras), ("keypoint_sites", keypoint_sites)))
  if len(waist_joints) > _MAX_SLOTS:
    raise _fail(name, f"{len(waist_joints)} waist joints do not fit the {_MAX_SLOTS}-slot "
                      f"waist block")
  if waist_joints and not fam.has_waist:
    raise _fail(name, f"waist joints are only used by the humanoid family (slots 60-69 are "
                      f"inactive for {family!r}); got {list(waist_joints)}")
  if fam.human:
    if len(keypoint_sites) != 21:
      raise _fail(name, f"a human_hand needs the 21 MediaPipe keypoint sites in order, got "
                        f"{len(keypoint_sites)}")
    if any(m.arm_joints or m.hand_joints for m in mans):
      raise _fail(name, "a human_hand has no command slots: leave arm_joints and hand_joints "
                        "empty")
  elif keypoint_sites:
    raise _fail(name, f"keypoint_sites are only used by the human_hand family, not {family!r}")
  all_joints = [j for m in mans for j in m.arm_joints + m.hand_joints] + list(waist_joints)
  dup = sorted({j for j in all_joints if all_joints.count(j) > 1})
  if dup:
    raise _fail(name, f"joint(s) {dup} appear in more than one command slot")
  try:
    return Embodiment(name=name, family=family, mjcf_path=_resolve_path(name, mjcf_path),
                      base_site=base_site, manipulators=mans, waist_joints=waist_joints,
                      cameras=cameras, keypoint_sites=keypoint_sites, scene=_as_scene(name, scene))
  except ValueError as e:
    raise _fail(name, str(e)) from None


def _str_seq(name: str, label: str, value) -> Iterable[str]:
  if isinstance(value, str):
    raise _fail(name, f"{label} must be a sequence of names, got the string {value!r}")
  return value


def _compile(emb: Embodiment) -> mujoco.MjModel:
  try:
    return mujoco.MjModel.from_xml_path(str(emb.mjcf_path))
  except Exception as e:  # mujoco raises ValueError with the parser's message
    raise _fail(emb.name, f"MJCF {emb.mjcf_path} does not compile: {e}") from None


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
  return [mujoco.mj_id2name(model, obj, i) or f"<unnamed {i}>" for i in range(count)]


def _require(emb: Embodiment, model: mujoco.MjModel, kind: str, names_: Iterable[str]) -> list[int]:
  obj, count = {"site": (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                "joint": (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                "camera": (mujoco.mjtObj.mjOBJ_CAMERA, model.ncam)}[kind]
  ids = []
  for n in names_:
    i = mujoco.mj_name2id(model, obj, n) if isinstance(n, str) else -1
    if i < 0:
      have = _names(model, obj, count)
      raise _fail(emb.name, f"{kind} {n!r} not found in {emb.mjcf_path.name}; the model's "
                            f"{kind}s are: {', '.join(have) if have else '(none)'}")
    ids.append(i)
  return ids


def _check_against_model(emb: Embodiment, model: mujoco.MjModel) -> None:
  site_names = [emb.base_site, *emb.keypoint_sites]
  for m in emb.manipulators:
    site_names += [m.p0_site, m.p1_site, m.rot_site]
  site_ids = _require(emb, model, "site", site_names)
  cam_ids = _require(emb, model, "camera", emb.cameras)

  for m in emb.manipulators:
    arm_ids = _require(emb, model, "joint", m.arm_joints)
    hand_ids = _require(emb, model, "joint", m.hand_joints)
    for j, jid in zip(m.arm_joints + m.hand_joints, arm_ids + hand_ids):
      _check_joint_type(emb, model, jid, f"command joint {j!r}")
    for j, jid, v_open, v_closed in zip(m.hand_joints, hand_ids, m.hand_open, m.hand_closed):
      if model.jnt_limited[jid]:
        lo, hi = model.jnt_range[jid]
        for label, v in (("hand_open", v_open), ("hand_closed", v_closed)):
          if not lo - 1e-9 <= v <= hi + 1e-9:
            raise _fail(emb.name, f"{label} value {v} of hand joint {j!r} is outside the "
                                  f"joint range [{lo}, {hi}]")
  for j, jid in zip(emb.waist_joints, _require(emb, model, "joint", emb.waist_joints)):
    _check_joint_type(emb, model, jid, f"waist joint {j!r}")

  # Every joint that moves a named site or camera must be hinge/slide too: the
  # kinematics module builds its chain through them.
  moved = [("site", n, model.site_bodyid[i]) for n, i in zip(site_names, site_ids)]
  moved += [("camera", n, model.cam_bodyid[i]) for n, i in zip(emb.cameras, cam_ids)]
  for kind, label, body in moved:
    b = int(body)
    while b > 0:
      for jid in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
        _check_joint_type(emb, model, jid, f"a joint that moves {kind} {label!r}")
      b = int(model.body_parentid[b])


def _check_scene(emb: Embodiment, model: mujoco.MjModel) -> None:
  """A scene spec names joints the model has and views the scene has."""
  spec = emb.scene
  if spec is None:
    return
  _require(emb, model, "joint", [j for j, _ in spec.home])
  slots = set(emb.command_joints().values())
  for j in spec.frozen_joints:
    if j not in slots:
      raise _fail(emb.name, f"frozen joint {j!r} is not a command joint; command joints: {sorted(slots)}")
  scene_cams = SCENE_CAMERAS if emb.family_record.human else SCENE_CAMERAS[:1]
  for v in spec.views:
    if v not in scene_cams and v not in emb.cameras:
      raise _fail(emb.name, f"view {v!r} is neither a scene camera {scene_cams} nor one of the "
                            f"embodiment's cameras {list(emb.cameras)}")
  if len(set(spec.views)) != len(spec.views):
    raise _fail(emb.name, f"views repeat a camera: {list(spec.views)}")


def _check_joint_type(emb: Embodiment, model: mujoco.MjModel, jid: int, what: str) -> None:
  t = int(model.jnt_type[jid])
  if t not in _ALLOWED_JOINTS:
    jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid) or f"<unnamed {jid}>"
    raise _fail(emb.name, f"{what} ({jname!r}) is a {_JOINT_TYPE_NAMES.get(t, t)} joint; only "
                          f"hinge and slide joints are supported (put the robot base on a "
                          f"fixed body; scenes place it)")


_layout.set_embodiment_lookup(get)  # layout.command_mask(name) / motion_mask(name) resolve here
for _spec in _builtin.BUILTINS:
  register(**_spec)
del _spec
