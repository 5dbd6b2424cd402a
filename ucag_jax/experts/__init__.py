"""Scripted experts: per-task phase plans, their controller, batched rollouts, and the episodes they make.

Where things are (one concept per module):

* :mod:`~ucag_jax.experts.script` — what a plan returns: a
  :class:`Script` of **named** phases (``Phase`` / ``script_from_phases``,
  ``PhaseBuilder``) and the start-state readers plans use.
* :mod:`~ucag_jax.experts.registry` — the one registry of :class:`PlanSpec`
  (plan function, tuned constants, re-plan phases, end phase) per task and
  embodiment family: ``register``, ``get``, ``registered``.
* :mod:`~ucag_jax.experts.plans` — the built-in plans by family:
  ``single_arm`` (panda), ``human_hand``, ``bimanual`` (aloha, arx),
  ``humanoid`` (gr1) and ``handover`` (gr1's handover on its own), each with
  its tuned constants in a frozen dataclass (:mod:`~ucag_jax.experts.tuning`).
* :mod:`~ucag_jax.experts.controller` (robots, through ``ucag_jax.translate``)
  and :mod:`~ucag_jax.experts.hand` (the human hand's direct actuator
  targets) — one environment, one control step.
* :mod:`~ucag_jax.experts.rollout` — the batched :class:`Controller`,
  :class:`Expert` and :func:`run`; :mod:`~ucag_jax.experts.episodes` —
  :func:`to_episodes`; :mod:`~ucag_jax.experts.success` —
  :func:`success_rate` (what ``experiments/`` report).
* :mod:`~ucag_jax.experts.demo` — the viewer's demo motion per embodiment.

To add an expert: write ``plan(scene, task, params, p1_world, R_world, qpos,
tuning) -> Script`` (see :mod:`~ucag_jax.experts.registry`) and decorate it
with ``@register(task_name, family, tuning=..., replan_phases=...,
end_phase=...)``.

Episode end. An episode ends once the task's success check (``EnvState.success``)
has held for ``settle_steps`` consecutive control steps while the plan's last
phase is in force (so a place ends after the release, not when the cube first
touches the plate), or at ``phase_end[-1]``. It is a success if the check holds
at its end. A plan registered with an ``end_phase`` (a phase name) may end from
that phase on: its later phases are a second attempt, run only by episodes the
first one did not finish. A plan registered with ``replan_phases`` (phase
names) is planned again when each of those phases begins
(:meth:`Expert.replan`). :func:`run` rolls a batch to the end;
:func:`to_episodes` turns its successful environments into schema-valid
episodes (failures are counted, not stored).

Frames. Episode frame ``t`` holds the observation after ``t`` control steps
and ``command[t]``, the joint targets in force during the next step (the last
frame repeats the targets in force). T = steps taken + 1.

Noise injection (DART-style recovery labels). With ``run(..., action_noise_rad=σ)``
each step's arm targets get i.i.d. N(0, σ²) noise (per episode, seeded by its
key) before they are executed, so the episode visits states off the clean
path; ``command[t]`` on those slots is then the expert's own command for the
state it was in, not the noisy target executed. Hand and other slots are not
perturbed. The human hand has no commands and takes no noise.

Start poses. With ``run(..., start_noise_rad=σ)`` every episode starts from
a random arm configuration near home (each arm joint uniform within ±σ rad,
clipped to its limits, its actuator target set to it; fixed by the episode's
key, the layout unchanged: ``Env.start_pose``), so the state at ``t = 0`` does
not tell where the arm will go. The plans start from the anchors they are
given. The human hand has no arm joints and always starts at home.

Gripper labels. ``Episode.gripper`` (γ, 1 open, 0 closed) of a robot is the
*commanded* gripper: the hand-slot targets in force at each frame (frame 0:
the start targets; frame ``t >= 1``: ``command[t - 1]``), mapped to [0, 1] by
the robot's ``hand_open`` / ``hand_closed`` values (``anchors.gripper_openness``)
— the inverse of what ``ucag_jax.translate`` does with γ, so translating a
label chunk gives back the commanded gripper slots. (The measured finger
opening would read γ ≈ 0.5 on a grasped 4 cm cube, which translates to no
squeeze.) The observation's ``Obs.gripper`` stays the measured opening. The
human hand's γ is its thumb–index tip distance normalised by that hand's own
open (fingers straight) and closed (tips nearest) distances
(:func:`~ucag_jax.experts.hand.hand_grip_span_m`), so 1 is open and 0 closed as for the robots.

Human hand (domain ``"human"``): no commands (``command`` zeros, every mask
False), no proprioception, no base (``base_valid`` False) and no Jacobian
(``J`` zeros, ``J_valid`` False); ``keypoints_cam (T, 21, 3)`` are the 21
MediaPipe keypoints in view 0's camera frame (the egocentric camera, as a
hand tracker returns them) and ``keypoints_px (T, 21, 2)`` their pixels in
view 0. ``depth=False`` gives the RGB-only variant: no ``depth_m``, no
``keypoints_cam``, the xyz channel invalid.

Shapes: B environments, T frames, K views, S image side, P phases, nq/nu model
sizes, M mocap bodies.
"""

from ucag_jax.experts import registry
from ucag_jax.experts.controller import frozen_slots, robot_command, targets_80
from ucag_jax.experts.episodes import to_episodes
from ucag_jax.experts.registry import PlanSpec, get, has_plan, register, registered
from ucag_jax.experts.rollout import DEFAULT_SETTLE_STEPS, Controller, Expert, ExpertRun, run, seed_keys
from ucag_jax.experts.script import Phase, PhaseBuilder, Script, script_from_phases
from ucag_jax.experts.success import success_rate

__all__ = [
    "DEFAULT_SETTLE_STEPS",
    "Controller",
    "Expert",
    "ExpertRun",
    "Phase",
    "PhaseBuilder",
    "PlanSpec",
    "Script",
    "frozen_slots",
    "get",
    "has_plan",
    "register",
    "registered",
    "registry",
    "robot_command",
    "run",
    "script_from_phases",
    "seed_keys",
    "success_rate",
    "targets_80",
    "to_episodes",
]
