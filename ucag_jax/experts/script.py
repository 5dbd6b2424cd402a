"""What a plan builds: a :class:`Script` of named phases, and what it reads from the start state.

A :class:`Script` is one environment's schedule of phases: per phase a
world-frame target of each manipulator's grasp anchor p1, a gripper / hand
openness γ and optional orientation targets; the controller
(:mod:`ucag_jax.experts.controller`) follows it. Phases have **names**
(``Script.phase_names``): a plan spec (:mod:`ucag_jax.experts.registry`)
names the phases it is re-planned at or may end in, and a plan refers to its
own phases by name, so adding a phase shifts nothing that is looked up.

Two builders: :func:`script_from_phases` from a list of :class:`Phase` (the
single-arm and human-hand plans) and :class:`PhaseBuilder`, which keeps each
arm's last target, openness and orientation unless a phase gives new ones
(the bimanual and humanoid plans). :func:`splice_from` joins an old and a
re-planned script at a phase.

Shapes: P phases, O objects of the scene.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry

DEFAULT_MAX_STEP_M = 0.02  # per control step (0.4 m/s at 20 Hz)


@_pytree.dataclass
class Script:
  """A phased target schedule for the grasp anchors (one environment; stack for B).

  Attributes:
    target_world: ``(P, 2, 3)`` p1 target of each manipulator per phase (m).
    gamma: ``(P, 2)`` gripper openness per phase.
    phase_end: ``(P,)`` int32 first control step after each phase; the last
      phase holds for any later step.
    active: ``(2,)`` bool manipulators that are driven (a ``"hold"`` arm is driven
      to stay where it started; an absent second arm is not).
    yaw_target_rad: ``(2,)`` object yaw about world z the gripper lines up with.
    align: ``(P, 2)`` bool, phases in which it does.
    max_step_m: optional ``(P,)`` per-phase clip of the p1 step (m per control
      step); None: the controller's ``max_step_m``.
    hinge_rad: optional ``(P, 3)`` human hand only: wrist hinge targets (x, y,
      z) per phase, approached at :data:`ucag_jax.experts.hand.MAX_HINGE_STEP_RAD` per step; None:
      the fixed ``hinge_rad`` given to :func:`~ucag_jax.experts.hand.hand_ctrl` (set at once).
    yaw_period_rad: optional ``(2,)`` symmetry period of each object's yaw:
      the gripper's closing axis (its frame's x) lines up with the yaw target
      modulo this (pi: an elongated object, grasped across). None: a square
      footprint (``controller.yaw_error_rad``).
    approach_world: optional ``(P, 2, 3)`` unit direction (world) each
      manipulator frame's z axis (the approach, p0 → p1) turns towards in each
      phase, at most ``controller.MAX_TILT_STEP_RAD`` per step (``tilt_step_rad``);
      p0 then moves differently from p1 (a rigid rotation about p1). None: the
      frame keeps its approach (Δp0 = Δp1).
    closing_world: optional ``(P, 2, 3)``, with ``approach_world`` only: the
      direction the frame's x axis (a gripper's closing direction, a hand's
      palm normal) turns towards, made orthogonal to the approach; the frame
      then turns to the full orientation (``controller.orient_step_rad``).
    track_p0: static, human hand only: ``target_world`` is for the wrist p0
      (kp00), not p1 (curling the fingers moves p1 relative to the wrist, and
      a p1 target would drag the wrist along while the hand closes).
    phase_names: static, ``(P,)`` each phase's name ("" for an unnamed one);
      :meth:`phase_index` looks one up.
  """

  target_world: jax.Array
  gamma: jax.Array
  phase_end: jax.Array
  active: jax.Array
  yaw_target_rad: jax.Array
  align: jax.Array
  max_step_m: jax.Array | None = None
  hinge_rad: jax.Array | None = None
  yaw_period_rad: jax.Array | None = None
  approach_world: jax.Array | None = None
  closing_world: jax.Array | None = None
  track_p0: bool = _pytree.static_field(default=False)
  phase_names: tuple[str, ...] = _pytree.static_field(default=())

  def phase_index(self, name: str) -> int:
    """The position of the phase called ``name`` (static).

    Raises:
      KeyError: no phase has that name (the message lists the names).
    """
    if name and name in self.phase_names:
      return self.phase_names.index(name)
    raise KeyError(f"the script has no phase {name!r}; its phases: {[n for n in self.phase_names if n]}")


def phase_names(names: Sequence[str | None], n_phases: int) -> tuple[str, ...]:
  """``names`` as a script's ``phase_names`` ("" for None), checked: one per phase, named ones distinct."""
  out = tuple(n or "" for n in names)
  if len(out) != n_phases:
    raise ValueError(f"{len(out)} phase names for {n_phases} phases")
  named = [n for n in out if n]
  if len(set(named)) != len(named):
    raise ValueError(f"phase names repeat: {sorted(n for n in set(named) if named.count(n) > 1)}")
  return out


def phase_at(script: Script, t: jax.Array) -> jax.Array:
  """``()`` int: the phase in force at control step ``t`` (may be traced)."""
  return jnp.minimum(jnp.sum(t >= script.phase_end[:-1]), script.phase_end.shape[0] - 1)


def targets_at(script: Script, t: jax.Array) -> tuple[jax.Array, jax.Array]:
  """``p1 target (2, 3)`` and ``γ (2,)`` at control step ``t`` (int, may be traced)."""
  phase = phase_at(script, t)
  return script.target_world[phase], script.gamma[phase]


# ---- reading the start state ----------------------------------------------------------------------------


def yaw_rad(quat_wxyz: jax.Array) -> jax.Array:
  """Rotation about world z of a (near-upright) body, from its ``quat_wxyz (4,)``."""
  w, x, y, z = quat_wxyz
  return geometry.safe_atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def object_pose(scene, qpos: jax.Array, name: str) -> tuple[jax.Array, jax.Array]:
  """``pos (3,)`` (m) and yaw about world z ``()`` (rad) of object ``name`` in ``qpos (nq,)``."""
  pose = scene.static.object_poses(qpos)[scene.static.object_index(name)]
  return pose[:3], yaw_rad(pose[3:7])


def chosen_object(scene, qpos: jax.Array, names: Sequence[str], index: jax.Array) -> tuple[jax.Array, jax.Array]:
  """``pos (3,)`` and yaw ``()`` of ``names[index]`` (``index`` may be traced, e.g. ``params.choice[0]``)."""
  poses = scene.static.object_poses(qpos)[jnp.asarray([scene.static.object_index(n) for n in names])]
  pose = poses[index]
  return pose[:3], yaw_rad(pose[3:7])


# ---- building scripts: a list of phases -------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Phase:
  """One phase of a plan (the arrays may be traced; ``steps`` and ``align`` are static).

  Attributes:
    target_world: ``(2, 3)`` p1 target of each manipulator (m); a single
      manipulator may give ``(3,)`` (the second row copies it, inactive).
    gamma: ``(2,)`` or ``()`` gripper / hand openness in [0, 1].
    steps: control steps the phase lasts.
    align: per manipulator, line the gripper's yaw up with the object
      (``Script.yaw_target_rad``) during this phase.
    max_step_m: p1 step clip in this phase (m per control step).
    hinge_rad: ``(3,)`` human hand only: wrist hinge targets (rad).
    name: the phase's name (``Script.phase_names``); "" for one nothing looks up.
  """

  target_world: jax.Array
  gamma: jax.Array | float
  steps: int
  align: tuple[bool, bool] = (False, False)
  max_step_m: float = DEFAULT_MAX_STEP_M
  hinge_rad: jax.Array | tuple[float, float, float] = (0.0, 0.0, 0.0)
  name: str = ""


def script_from_phases(phases: Sequence[Phase], active: Sequence[bool] = (True, False),
                       yaw_target_rad: jax.Array | None = None,
                       yaw_period_rad: Sequence[float] | None = None, track_p0: bool = False,
                       approach_world: jax.Array | None = None) -> Script:
  """A :class:`Script` (P = ``len(phases)``) from its phases (one environment).

  Args:
    phases: in order; ``phase_end`` is the running sum of their ``steps``.
    active: ``(2,)`` static, manipulators that are driven.
    yaw_target_rad: ``(2,)`` object yaw each gripper aligns with (phases with
      ``align``); default zeros.
    yaw_period_rad: ``(2,)`` static symmetry period of those yaws (see
      :class:`Script`); default: square footprints.
    track_p0: static, human hand only: the targets are for the wrist p0.
    approach_world: ``(3,)`` one direction (world) every manipulator frame's
      approach axis (z, p0 → p1) turns towards in every phase
      (``Script.approach_world``; e.g. straight down for a top grasp, so a
      gripper that starts tilted comes upright); None: the frames keep
      their approach.
  """
  if not phases:
    raise ValueError("a plan needs at least one phase")
  targets, gammas = [], []
  for ph in phases:
    t = jnp.asarray(ph.target_world)
    if t.shape == (3,):
      t = jnp.stack([t, t])
    if t.shape != (2, 3):
      raise ValueError(f"Phase.target_world must have shape (3,) or (2, 3), got {t.shape}")
    targets.append(t)
    gammas.append(jnp.broadcast_to(jnp.asarray(ph.gamma, t.dtype), (2,)))
    if int(ph.steps) < 1:
      raise ValueError(f"Phase.steps must be >= 1, got {ph.steps}")
  target = jnp.stack(targets)
  dtype = target.dtype
  yaw = jnp.zeros(2, dtype) if yaw_target_rad is None else jnp.asarray(yaw_target_rad, dtype)
  approach = None
  if approach_world is not None:
    a = jnp.asarray(approach_world, dtype)
    if a.shape != (3,):
      raise ValueError(f"approach_world must have shape (3,), got {a.shape}")
    approach = jnp.broadcast_to(a, (len(phases), 2, 3))
  return Script(
      target_world=target, gamma=jnp.stack(gammas), approach_world=approach,
      phase_end=jnp.asarray(np.cumsum([int(p.steps) for p in phases]), jnp.int32),
      active=jnp.asarray(np.asarray(active, bool)), yaw_target_rad=yaw,
      align=jnp.asarray(np.array([p.align for p in phases], bool)),
      max_step_m=jnp.asarray([p.max_step_m for p in phases], dtype),
      hinge_rad=jnp.stack([jnp.asarray(p.hinge_rad, dtype) for p in phases]),
      yaw_period_rad=None if yaw_period_rad is None else jnp.asarray(yaw_period_rad, dtype), track_p0=track_p0,
      phase_names=phase_names([p.name for p in phases], len(phases)))



# ---- building scripts: phase by phase ---------------------------------------------------------------------


class PhaseBuilder:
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
    self.steps, self.aligns, self.max_steps, self.names = [], [], [], []

  def add(self, steps: int, left=None, right=None, gamma=(None, None), approach=(None, None),
          closing=(None, None), align=(False, False), max_step_m: float = DEFAULT_MAX_STEP_M,
          name: str = "") -> "PhaseBuilder":
    """One phase of ``steps`` control steps.

    Args:
      left, right: ``(3,)`` new p1 target of that arm (world, m).
      gamma: per arm, new openness in [0, 1].
      approach: per arm, new ``(3,)`` approach direction (world).
      closing: per arm, new ``(3,)`` direction of the frame's x axis (world; scripts with
        ``orient="full"``).
      align: per arm (bool, may be traced), turn the closing axis to the script's yaw target in
        this phase.
      max_step_m: clip of each p1 step in this phase (m per control step).
      name: the phase's name (``Script.phase_names``).
    """
    for key, new in (("target", (left, right)), ("gamma", gamma), ("approach", approach), ("closing", closing)):
      for m in range(2):
        if new[m] is not None:
          self._now[key][m] = jnp.asarray(new[m], jnp.float32)
      self._rows[key].append(jnp.stack(self._now[key]))
    self.steps.append(int(steps))
    self.aligns.append(jnp.stack([jnp.asarray(a, bool) for a in align]))
    self.max_steps.append(float(max_step_m))
    self.names.append(name)
    return self

  def script(self, yaw_target_rad, yaw_period_rad, orient: str = "approach", active=(True, True)) -> Script:
    """The :class:`Script` (``yaw_target_rad (2,)``, ``yaw_period_rad (2,)``: see there).

    Args:
      orient: ``"approach"``: the frames turn to / hold the phases' approach directions;
        ``"full"``: approach and closing axis; ``"none"``: no orientation targets (Δp0 = Δp1).
    """
    if orient not in ("approach", "full", "none"):
      raise ValueError(f"orient must be 'approach', 'full' or 'none', got {orient!r}")
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    rows = {k: f32(jnp.stack(v)) for k, v in self._rows.items()}
    return Script(
        target_world=rows["target"], gamma=rows["gamma"], phase_end=jnp.asarray(np.cumsum(self.steps), jnp.int32),
        active=jnp.asarray(active), yaw_target_rad=f32(yaw_target_rad), align=jnp.stack(self.aligns),
        yaw_period_rad=f32(yaw_period_rad), max_step_m=f32(self.max_steps),
        approach_world=None if orient == "none" else rows["approach"],
        closing_world=rows["closing"] if orient == "full" else None,
        phase_names=phase_names(self.names, len(self.steps)))


# ---- re-planning ----------------------------------------------------------------------------------------

#: The :class:`Script` fields with a phase axis (axis 1 when batched).
_PER_PHASE_FIELDS = ("target_world", "gamma", "align", "max_step_m", "hinge_rad", "approach_world", "closing_world")


def splice_from(old: Script, new: Script, phase: int) -> Script:
  """``old``'s phases before ``phase`` (static) and ``new``'s from it on (batched scripts, phase axis 1);
  the per-script fields (``active``, yaw targets and periods) are ``new``'s, ``phase_end`` and the
  phase names are shared."""
  def pick(a, b):
    if a is None:
      return None
    keep = (jnp.arange(a.shape[1]) < phase).reshape((1, -1) + (1,) * (a.ndim - 2))
    return jnp.where(keep, a, b)
  fields = {name: pick(getattr(old, name), getattr(new, name)) for name in _PER_PHASE_FIELDS}
  fields.update(active=new.active, yaw_target_rad=new.yaw_target_rad, yaw_period_rad=new.yaw_period_rad)
  return dataclasses.replace(old, **fields)
