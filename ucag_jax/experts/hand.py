"""The human hand's controller: direct actuator targets (the hand has no command slots).

``Env`` maps no command slot of the ``human_hand`` to its actuators, so
:func:`hand_ctrl` writes ``EnvState.ctrl`` directly: the wrist's three slide
actuators move by ``A⁻¹ Δp_world`` (``A`` the slides' world axes: the
resolved-rate rule of :mod:`ucag_jax.experts.controller` with the exact,
constant Jacobian of p1 on the slides), the wrist hinges follow the plan's
angles and the finger flexion actuators follow ``(1 - γ) * curl``. The
hand's anchors are p0 = kp00 and p1 = (kp04 + kp08) / 2 by FK
(:func:`hand_anchors`), not ``Obs``'s (see there).

Shapes: nq / nu model sizes, F finger actuators.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import kinematics
from ucag_jax.experts.controller import clipped_step, step_limit_m
from ucag_jax.experts.script import DEFAULT_MAX_STEP_M, Script, phase_at, targets_at

MAX_HINGE_STEP_RAD = 0.1  # per control step, wrist hinges following Script.hinge_rad
MAX_CURL_STEP_RAD = 0.1  # per control step, finger flexion (scripts with hinge_rad)
MAX_SLIDE_LEAD_M = 0.03  # wrist slide targets never lead the slides by more

_HAND_SLIDES = ("hand_tx", "hand_ty", "hand_tz")
_HAND_HINGES = ("hand_rx", "hand_ry", "hand_rz")
# Flexion joints and their value at γ = 0 (a loose fist); abduction joints stay at 0. The
# thumb flexes only a little: further, it tucks under a grasped cube, which then rides on it
# and is flung off as the hand opens.
_HAND_CURL = {"thumb_cmc_flex": 0.2, "thumb_mcp": 0.24, "thumb_ip": 0.24,
              **{f"{f}_{j}": v for f in ("index", "middle", "ring", "pinky")
                 for j, v in (("mcp_flex", 1.2), ("pip", 1.4), ("dip", 1.0))}}


def hand_grip_span_m(scene, n: int = 41) -> tuple[float, float]:
  """The human hand's own ``(closed_m, open_m)`` thumb–index tip distances (host side).

  ``open_m``: fingers straight (the home pose, γ = 1); ``closed_m``: the
  nearest the tips come as the flexion joints curl from straight to
  :data:`_HAND_CURL` (γ = 0) in ``n`` even steps — the distance is not
  monotonic in the curl (fully curled, the index tip passes the thumb's),
  so the minimum, not the end, is "closed". γ labels of the hand normalise
  by these (the tips of this hand cannot meet: ``closed_m`` is ~4 cm).
  """
  m = scene.model
  d = mujoco.MjData(m)
  sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, scene.robot_prefix + k) for k in ("kp04", "kp08")]
  adr = [scene.robot_joint_qpos_adr(j) for j in _HAND_CURL]
  curl = np.array(list(_HAND_CURL.values()))
  dist = []
  for c in np.linspace(0.0, 1.0, n):
    d.qpos[:] = scene.home_qpos
    d.qpos[adr] = c * curl
    mujoco.mj_kinematics(m, d)
    dist.append(float(np.linalg.norm(d.site_xpos[sites[0]] - d.site_xpos[sites[1]])))
  return min(dist), dist[0]


@_pytree.dataclass
class HandActuators:
  """The human hand's actuators (``human_hand`` scene) and its anchor sites.

  Attributes:
    anchor_chain: kinematics chain of the MediaPipe sites kp00 (wrist), kp04
      (thumb tip), kp08 (index tip), FK from the model ``qpos``.
    slide_act: ``(3,)`` int32 actuator ids of the wrist slides (x, y, z).
    slide_axes_world: ``(3, 3)`` columns: each slide's axis in the world frame
      (the Jacobian of p1 on the slides: they precede every hinge).
    hinge_act: ``(3,)`` int32 wrist hinge actuators (held at the plan's angles).
    finger_act: ``(F,)`` int32 finger flexion actuators.
    finger_curl_rad: ``(F,)`` their targets at γ = 0.
    slide_qpos_adr: ``(3,)`` int32 ``qpos`` addresses of the wrist slides.
  """

  anchor_chain: kinematics.Chain
  slide_act: jax.Array
  slide_axes_world: jax.Array
  hinge_act: jax.Array
  finger_act: jax.Array
  finger_curl_rad: jax.Array
  slide_qpos_adr: jax.Array


def hand_actuators(scene) -> HandActuators:
  """Look up the human hand's actuators in its scene (host side)."""
  m = scene.model

  def act(joint):
    name = scene.robot_prefix + joint
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
    if a < 0:
      raise KeyError(f"no actuator {name!r} in scene {scene.name!r}")
    return a

  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  axes = np.stack([d.xaxis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, scene.robot_prefix + j)]
                   for j in _HAND_SLIDES], axis=1)
  chain = kinematics.chain_from_model(m, [scene.robot_prefix + k for k in ("kp00", "kp04", "kp08")])
  return HandActuators(
      anchor_chain=chain, slide_act=np.array([act(j) for j in _HAND_SLIDES], np.int32), slide_axes_world=axes,
      hinge_act=np.array([act(j) for j in _HAND_HINGES], np.int32),
      finger_act=np.array([act(j) for j in _HAND_CURL], np.int32),
      finger_curl_rad=np.array(list(_HAND_CURL.values())),
      slide_qpos_adr=np.array([scene.robot_joint_qpos_adr(j) for j in _HAND_SLIDES], np.int32))


def hand_anchors(acts: HandActuators, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
  """The human hand's ``p0 (3,)`` = kp00 and ``p1 (3,)`` = (kp04 + kp08) / 2 (world, m) from ``qpos (nq,)``.

  The paper's human anchors (:func:`ucag_jax.anchors.human_anchors`), by FK of the hand model.
  ``Env.observe`` cannot give them: the hand has no command slots, so its
  ``Obs.p0_world / p1_world`` come from FK at the chain's reference pose and
  stay at home whatever the hand does.
  """
  pos, _ = kinematics.fk(acts.anchor_chain, jnp.asarray(qpos)[acts.anchor_chain.qpos_adr])
  return pos[0], 0.5 * (pos[1] + pos[2])


def hand_ctrl(acts: HandActuators, script: Script, t: jax.Array, ctrl: jax.Array, p1_world: jax.Array,
              max_step_m: float = DEFAULT_MAX_STEP_M, hinge_rad: Sequence[float] = (0.0, 0.0, 0.0),
              qpos: jax.Array | None = None) -> jax.Array:
  """The human hand's new actuator targets ``(nu,)`` for step ``t`` (one environment).

  Args:
    ctrl: ``(nu,)`` targets in force (``EnvState.ctrl``).
    p1_world: ``(3,)`` the hand's grasp anchor now (:func:`hand_anchors`), or its
      wrist p0 for a script with ``track_p0``.
    hinge_rad: ``(3,)`` wrist hinge targets (the plan's ``hand_hinge_rad``), used
      when the script has no ``hinge_rad`` of its own.
    qpos: ``(nq,)`` model positions now; if given, the slide targets stay within
      :data:`MAX_SLIDE_LEAD_M` of the slides (a blocked hand does not wind its
      targets up and then jump when it comes free).
  """
  target, gamma = targets_at(script, t)
  phase = phase_at(script, t)
  dp_world = clipped_step(p1_world, target[0], step_limit_m(script, phase, max_step_m))
  d_slide = jnp.linalg.solve(jnp.asarray(acts.slide_axes_world, dp_world.dtype), dp_world)
  ctrl = jnp.asarray(ctrl)
  ctrl = ctrl.at[acts.slide_act].add(d_slide.astype(ctrl.dtype) * script.active[0])
  if qpos is not None:
    q = jnp.asarray(qpos)[acts.slide_qpos_adr].astype(ctrl.dtype)
    ctrl = ctrl.at[acts.slide_act].set(jnp.clip(ctrl[acts.slide_act], q - MAX_SLIDE_LEAD_M, q + MAX_SLIDE_LEAD_M))
  if script.hinge_rad is None:
    ctrl = ctrl.at[acts.hinge_act].set(jnp.asarray(hinge_rad, ctrl.dtype))
  else:  # rate-limited towards the phase's targets (a jump would swing p1 about the wrist)
    now = ctrl[acts.hinge_act]
    step = jnp.clip(jnp.asarray(script.hinge_rad[phase], ctrl.dtype) - now, -MAX_HINGE_STEP_RAD, MAX_HINGE_STEP_RAD)
    ctrl = ctrl.at[acts.hinge_act].set(now + step)
  curl = ((1.0 - gamma[0]) * acts.finger_curl_rad).astype(ctrl.dtype)
  if script.hinge_rad is not None:  # close and open at a bounded rate (a snap shoves the object away)
    now = ctrl[acts.finger_act]
    curl = now + jnp.clip(curl - now, -MAX_CURL_STEP_RAD, MAX_CURL_STEP_RAD)
  return ctrl.at[acts.finger_act].set(curl)

