"""The batched expert: its controller, :class:`Expert` (plan, re-plan, end) and :func:`run`.

:func:`run` rolls a batch of environments of one :class:`~ucag_jax.sim.envs.Env`
to their ends (:mod:`ucag_jax.experts`, "Episode end"): the plan of the env's
task (:func:`ucag_jax.experts.registry.get`) is vmapped over the batch, the
:class:`Controller` follows the scripts one control step at a time, and at
the start of each re-plan phase the scripts are planned again on the state
of that moment.

Shapes: B environments, T frames, P phases, nq / nu model sizes, M mocap bodies.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors as anchors_lib
from ucag_jax import embodiments
from ucag_jax import kinematics
from ucag_jax import layout
from ucag_jax.experts import controller as ctl_lib
from ucag_jax.experts import hand as hand_lib
from ucag_jax.experts import registry
from ucag_jax.experts.script import DEFAULT_MAX_STEP_M, Script, splice_from

#: Consecutive successful control steps (in the end phase or later) that end an episode.
DEFAULT_SETTLE_STEPS = 5


class Controller:
  """Follows a batch of :class:`~ucag_jax.experts.script.Script` s in one :class:`~ucag_jax.sim.envs.Env`.

  >>> ctl = Controller(env)
  >>> state = env.reset_batch(keys); obs = env.observe(state)
  >>> scripts = ...  # (B, ...) e.g. Expert.scripts(state, obs)
  >>> for t in range(n_steps):
  ...   state = ctl.step(scripts, state, obs, t); obs = env.observe(state)

  Args:
    env: the environment (either backend).
    view: the camera whose frame robot motions are expressed in (0: main).
    max_step_m: per-step clip of the p1 displacement (phases without their own).
    hand_hinge_rad: human hand only: ``(3,)`` wrist hinge targets for scripts
      without ``hinge_rad`` of their own.
  """

  def __init__(self, env, view: int = 0, max_step_m: float = DEFAULT_MAX_STEP_M,
               hand_hinge_rad: Sequence[float] = (0.0, 0.0, 0.0)):
    self.env = env
    self.scene = env.scene
    self.is_hand = self.scene.family == "human_hand"
    self.max_step_m = float(max_step_m)
    self.view = int(view)
    if self.is_hand:
      acts = hand_lib.hand_actuators(self.scene)
      self._hand_anchors = jax.jit(jax.vmap(lambda q: hand_lib.hand_anchors(acts, q)))
      hinge = tuple(hand_hinge_rad)
      self._hand = jax.jit(jax.vmap(
          lambda s, t, c, p1, q: hand_lib.hand_ctrl(acts, s, t, c, p1, self.max_step_m, hinge, qpos=q),
          in_axes=(0, None, 0, 0, 0)))
    else:
      robot = env.robot
      frozen = ctl_lib.frozen_slots(self.scene.embodiment)
      self._robot = jax.jit(jax.vmap(
          lambda s, t, o, u: ctl_lib.robot_command(s, robot, t, o, u, self.view, self.max_step_m, frozen),
          in_axes=(0, None, 0, 0)))

  def anchors(self, state, obs) -> tuple[jax.Array, jax.Array]:
    """``p0_world, p1_world (B, 2, 3)``: ``Obs``'s for robots; for the human hand
    :func:`~ucag_jax.experts.hand.hand_anchors` from ``state.qpos`` (in both rows), since ``Obs``'s stay at home."""
    if not self.is_hand:
      return jnp.asarray(obs.p0_world), jnp.asarray(obs.p1_world)
    p0, p1 = self._hand_anchors(jnp.asarray(state.qpos))
    return jnp.stack([p0, p0], axis=1), jnp.stack([p1, p1], axis=1)

  def step(self, scripts: Script, state, obs, t: int):
    """One control step of every environment; returns the next ``EnvState``."""
    env = self.env
    B = np.shape(state.qpos)[0]
    t = jnp.asarray(t, jnp.int32)
    if self.is_hand:
      p0, p1 = self.anchors(state, obs)
      tracked = (p0 if scripts.track_p0 else p1)[:, 0]
      ctrl = self._hand(scripts, t, jnp.asarray(state.ctrl), tracked, jnp.asarray(state.qpos))
      ctrl = np.asarray(ctrl, np.float64) if env.backend == "c" else ctrl
      state = state.replace(ctrl=ctrl)
      zeros = np.zeros((B, layout.COMMAND_DIM))
      return env.step_batch(state, zeros, zeros.astype(bool))
    return env.step_batch(state, *self.command(scripts, state, obs, t))

  def command(self, scripts: Script, state, obs, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The robots' command at control step ``t``: targets ``(B, 80)`` float64 and their mask ``(B, 80)``."""
    if self.is_hand:
      raise ValueError("the human hand has no command slots")
    cmd, mask = self._robot(scripts, jnp.asarray(t, jnp.int32), obs, ctl_lib.targets_80(self.env, state.ctrl))
    return np.asarray(cmd, np.float64), np.asarray(mask)


class Expert:
  """The scripted expert of one :class:`~ucag_jax.sim.envs.Env` (its task and embodiment).

  >>> expert = Expert(env)
  >>> state = env.reset_batch(keys); obs = env.observe(state)
  >>> scripts = expert.scripts(state, obs)
  >>> state = expert.step(scripts, state, obs, t)  # t = 0, 1, ...

  Args:
    env: the environment (either backend).
    view: camera whose frame robot motions are expressed in.
    settle_steps: see :mod:`ucag_jax.experts` ("Episode end").
    tuning: the plan's tuned constants; default the spec's
      (``dataclasses.replace(spec.tuning, ...)`` gives a variant: a sweep).

  Raises:
    KeyError: there is no plan for the env's task on its embodiment.
  """

  def __init__(self, env, view: int = 0, settle_steps: int = DEFAULT_SETTLE_STEPS, tuning: Any = None):
    self.env = env
    self.scene = env.scene
    self.task = env.task
    self.embodiment = self.scene.embodiment
    self.spec = registry.get(self.task.name, self.embodiment)
    self.tuning = self.spec.tuning if tuning is None else tuning
    if tuning is not None and type(tuning) is not type(self.spec.tuning):
      raise TypeError(f"tuning for {self.task.name!r} on {self.embodiment!r} must be a "
                      f"{type(self.spec.tuning).__name__}, got {type(tuning).__name__}")
    self.replan_phases = self.spec.replan_phases
    self.end_phase = self.spec.end_phase
    self.settle_steps = int(settle_steps)
    self.is_hand = self.scene.family == "human_hand"
    self.controller = Controller(env, view=view)
    scene, task, plan_fn, tuning_ = self.scene, self.task, self.spec.plan, self.tuning
    self._plan = jax.jit(jax.vmap(lambda params, p1, R, q: plan_fn(scene, task, params, p1, R, q, tuning_)))
    self._splice = jax.jit(splice_from, static_argnums=2)
    emb = embodiments.get(self.embodiment)
    self._kp = None
    self.grip_span_m = hand_lib.hand_grip_span_m(self.scene) if self.is_hand else None
    if not self.is_hand:
      robot = env.robot
      self._openness = jax.jit(jax.vmap(lambda s80: anchors_lib.gripper_openness(robot, s80)))
    if emb.keypoint_sites:
      chain = kinematics.chain_from_model(self.scene.model, [self.scene.robot_prefix + k for k in emb.keypoint_sites])
      self._kp = jax.jit(jax.vmap(lambda q: kinematics.fk(chain, q[chain.qpos_adr])[0]))

  def scripts(self, state, obs) -> Script:
    """The batch's scripts (leading B axis) from the start state and observation."""
    _, p1 = self.controller.anchors(state, obs)
    return self._plan(state.task, p1, jnp.asarray(obs.R_world), jnp.asarray(state.qpos))

  def _phase_start(self, scripts: Script, name: str, what: str) -> np.ndarray:
    """``(B,)`` the control step at which phase ``name`` begins (``what``: the spec field, for errors)."""
    try:
      k = scripts.phase_index(name)
    except KeyError as e:
      raise KeyError(f"{what} {name!r} of {self.task.name!r} on {self.embodiment!r}: {e.args[0]}") from None
    ends = np.asarray(scripts.phase_end)
    return ends[..., k - 1].reshape(-1) if k > 0 else np.zeros(ends[..., 0].size, np.int64)

  def replan_steps(self, scripts: Script) -> tuple[int, ...]:
    """The control steps at which :meth:`replan` is due, one per ``replan_phases`` entry (the
    start of that phase); empty for a plan made once."""
    out = []
    for name in self.replan_phases:
      at = self._phase_start(scripts, name, "replan phase")
      if scripts.phase_index(name) == 0:
        raise ValueError(f"replan phase {name!r} of {self.task.name!r} is its first phase (the plan itself)")
      if (at != at[0]).any():
        raise ValueError("a re-planned task needs the same phase lengths in every environment")
      out.append(int(at[0]))
    if list(out) != sorted(out):
      raise ValueError(f"replan phases {self.replan_phases} of {self.task.name!r} are not in the order they come")
    return tuple(out)

  def end_phase_index(self, scripts: Script) -> int:
    """The index of the phase from whose start a settled success ends an episode: ``end_phase``
    (default the last phase). Works on one episode's scripts or a batch's (traced or not)."""
    if self.end_phase is None:
      return int(scripts.phase_end.shape[-1]) - 1
    try:
      return scripts.phase_index(self.end_phase)
    except KeyError as e:
      raise KeyError(f"end phase {self.end_phase!r} of {self.task.name!r} on {self.embodiment!r}: {e.args[0]}") from None

  def end_start(self, scripts: Script) -> np.ndarray:
    """``(B,)`` the control step from which a settled success ends each episode: the start of
    phase :meth:`end_phase_index`."""
    k = self.end_phase_index(scripts)
    ends = np.asarray(scripts.phase_end)
    return ends[..., k - 1].reshape(-1) if k > 0 else np.zeros(ends[..., 0].size, np.int64)

  def replan(self, scripts: Script, state, p1_start: jax.Array, R_start: jax.Array,
             phase: str | None = None) -> Script:
    """``scripts`` with phases from ``phase`` on planned again on ``state``'s object poses.

    Args:
      scripts: the batch's current scripts (leading B).
      state: the batch's ``EnvState`` now (its ``qpos`` gives the object poses).
      p1_start: ``(B, 2, 3)`` the grasp anchors the first plan was made with (world, m).
      R_start: ``(B, 2, 3, 3)`` the manipulator frames it was made with.
      phase: one of ``replan_phases`` (a name); default the first.
    """
    if not self.replan_phases:
      return scripts
    phase = self.replan_phases[0] if phase is None else phase
    if phase not in self.replan_phases:
      raise ValueError(f"phase {phase!r} is not a re-plan phase of {self.task.name!r} on {self.embodiment!r} "
                       f"({self.replan_phases})")
    new = self._plan(state.task, jnp.asarray(p1_start), jnp.asarray(R_start), jnp.asarray(state.qpos))
    return self._splice(scripts, new, scripts.phase_index(phase))

  def step(self, scripts: Script, state, obs, t: int):
    """One control step of every environment; returns the next ``EnvState``."""
    return self.controller.step(scripts, state, obs, t)

  def commanded_gripper(self, targets_80: np.ndarray) -> np.ndarray:
    """``(N, 2)`` γ of robot joint targets ``(N, 80)``: each manipulator's hand slots mapped to
    [0, 1] by its ``hand_open`` / ``hand_closed`` (the inverse of ``translate``'s γ map)."""
    if self.is_hand:
      raise ValueError("the human hand has no command slots; use hand_gripper")
    return np.asarray(self._openness(jnp.asarray(targets_80)))

  def hand_gripper(self, keypoints_world: np.ndarray) -> np.ndarray:
    """``(N,)`` γ of the human hand from its keypoints ``(N, 21, 3)``: the thumb–index tip
    distance normalised by this hand's own closed / open distances (:func:`ucag_jax.experts.hand.hand_grip_span_m`)."""
    closed_m, open_m = self.grip_span_m
    d = np.linalg.norm(keypoints_world[:, 4] - keypoints_world[:, 8], axis=-1)
    return np.clip((d - closed_m) / (open_m - closed_m), 0.0, 1.0)

  def keypoints_world(self, qpos: np.ndarray) -> np.ndarray:
    """``(N, 21, 3)`` the hand's MediaPipe keypoints (world, m) from ``qpos (N, nq)``; human hand only."""
    if self._kp is None:
      raise ValueError(f"{self.embodiment!r} has no hand keypoints")
    return np.asarray(self._kp(jnp.asarray(qpos)))


@dataclasses.dataclass(frozen=True)
class ExpertRun:
  """A rolled-out batch (host side, numpy).

  Attributes:
    embodiment, task: names.
    success: ``(B,)`` bool, the success check at each episode's end.
    n_frames: ``(B,)`` int frames of each episode (steps taken + 1).
    success_step: ``(B,)`` int first control step with success, -1 if none.
    seeds: ``(B,)`` int seeds (-1 when only keys were given).
    params: the batch's ``TaskParams`` (numpy leaves, leading B).
    frames: None (``record=False``) or per-field arrays ``(B, T_max, ...)``:
      the :class:`~ucag_jax.sim.envs.Obs` fields, ``qpos (B, T_max, nq)``,
      ``ctrl_80 (B, T_max, 80)`` targets in force at each frame, ``mocap_pos``,
      ``mocap_quat``, and with action noise ``label_80 (B, T_max - 1, 80)``
      the expert's command at each step; frames from ``n_frames`` on were
      stepped after that episode had ended (the batch runs in lockstep) and
      are not part of it.
    action_noise_rad: the σ the run's arm targets were perturbed with (0: none).
    start_noise_rad: the σ of the run's random arm start poses (0: home).
  """

  embodiment: str
  task: str
  success: np.ndarray
  n_frames: np.ndarray
  success_step: np.ndarray
  seeds: np.ndarray
  params: object
  frames: dict | None = None
  action_noise_rad: float = 0.0
  start_noise_rad: float = 0.0

  @property
  def n_steps(self) -> np.ndarray:
    """``(B,)`` control steps of each episode."""
    return self.n_frames - 1


_OBS_FIELDS = ("rgb", "depth_m", "view_mask", "proprio", "T_world_cam", "T_base_cam", "K", "J", "p0_world",
               "p1_world", "R_world", "gripper")


def seed_keys(seeds: Sequence[int]) -> np.ndarray:
  """``(B, 2)`` uint32 PRNG keys of integer seeds (what :func:`run` and ``Env.reset_batch`` take)."""
  return np.asarray(jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.asarray(seeds, np.int64), jnp.uint32)))


def run(env, keys, record: bool = True, *, seeds: Sequence[int] | None = None, expert: Expert | None = None,
        settle_steps: int | None = None, action_noise_rad: float = 0.0,
        start_noise_rad: float = 0.0) -> ExpertRun:
  """Roll a batch of expert episodes to their ends (:mod:`ucag_jax.experts`, "Episode end").

  Args:
    env: the environment.
    keys: ``(B, 2)`` PRNG keys, one per episode (:func:`seed_keys`).
    record: keep every frame's observation and state (for :func:`to_episodes`).
      Without it nothing is kept but the outcome (render with a small
      ``image_size`` then: the controller still observes every step).
    seeds: ``(B,)`` the integer seeds behind ``keys``, stored in the episodes.
    expert: reuse an :class:`Expert` of this env (saves its compilation).
    settle_steps: default the expert's.
    action_noise_rad: σ of the noise added to the executed arm targets
      (:mod:`ucag_jax.experts`, "Noise injection"); 0 (default): none.
    start_noise_rad: σ of the random arm start pose (:mod:`ucag_jax.experts`, "Start
      poses"); 0 (default): every episode starts at home.
  """
  if not (np.isfinite(action_noise_rad) and action_noise_rad >= 0):
    raise ValueError(f"action_noise_rad must be a finite number >= 0, got {action_noise_rad}")
  expert = expert or Expert(env)
  settle = expert.settle_steps if settle_steps is None else int(settle_steps)
  keys = np.asarray(keys)
  B = keys.shape[0]
  seeds = np.full(B, -1, np.int64) if seeds is None else np.asarray(seeds, np.int64)
  if seeds.shape != (B,):
    raise ValueError(f"seeds must have shape ({B},), got {seeds.shape}")
  state = env.reset_batch(keys, start_noise_rad=start_noise_rad)
  obs = env.observe(state)
  scripts = expert.scripts(state, obs)
  p1_start, R_start = expert.controller.anchors(state, obs)[1], jnp.asarray(obs.R_world)  # what the plan saw
  replan_at = dict(zip(expert.replan_steps(scripts), expert.replan_phases))  # control step -> phase
  phase_end = np.asarray(scripts.phase_end)
  n_max = int(phase_end[:, -1].max())
  last_start = expert.end_start(scripts)
  streak = np.zeros(B, np.int64)
  done = np.zeros(B, bool)
  n_frames = np.full(B, n_max + 1, np.int64)
  success = np.zeros(B, bool)
  success_step = np.full(B, -1, np.int64)
  rec: dict[str, list] = {}

  def snapshot(state, obs):
    if not record:
      return
    for k in _OBS_FIELDS:
      rec.setdefault(k, []).append(np.asarray(getattr(obs, k)))
    rec.setdefault("qpos", []).append(np.asarray(state.qpos, np.float64))
    rec.setdefault("ctrl_80", []).append(np.asarray(ctl_lib.targets_80(env, jnp.asarray(state.ctrl))))
    mpos, mquat = env.mocap_poses(state)
    rec.setdefault("mocap_pos", []).append(mpos)
    rec.setdefault("mocap_quat", []).append(mquat)

  noisy = action_noise_rad > 0 and not expert.controller.is_hand
  if noisy:
    arm = np.asarray(env.robot.command_mask) & layout.command_block_mask(("left_arm", "right_arm"))
    rngs = [np.random.default_rng(np.asarray(k, np.uint32).tolist()) for k in keys]  # per episode: by its key

  snapshot(state, obs)
  for t in range(n_max):
    if t in replan_at:
      scripts = expert.replan(scripts, state, p1_start, R_start, replan_at[t])
    if noisy:
      cmd, mask = expert.controller.command(scripts, state, obs, t)
      noise = np.stack([r.normal(0.0, action_noise_rad, layout.COMMAND_DIM) for r in rngs]) * (arm & mask)
      state = env.step_batch(state, cmd + noise, mask)
    else:
      state = expert.step(scripts, state, obs, t)
    obs = env.observe(state)
    snapshot(state, obs)
    if noisy and record:  # the expert's command where noise went in, the targets in force (just recorded) elsewhere
      rec.setdefault("label_80", []).append(np.where(arm & mask, cmd, rec["ctrl_80"][-1]))
    ok = np.asarray(state.success, bool)
    success_step = np.where((success_step < 0) & ok & ~done, t + 1, success_step)
    streak = np.where(ok, streak + 1, 0)
    end = ~done & (t + 1 >= last_start) & (streak >= settle)
    n_frames = np.where(end, t + 2, n_frames)
    success = np.where(end, True, success)
    done |= end
    if done.all():
      break
  # Episodes that ran to the end: success is the check at the last step.
  success = np.where(done, success, np.asarray(state.success, bool))
  frames = None
  if record:
    frames = {k: np.stack(v, axis=1) for k, v in rec.items()}
  params = jax.tree_util.tree_map(np.asarray, state.task)
  return ExpertRun(embodiment=expert.embodiment, task=expert.task.name, success=success, n_frames=n_frames,
                   success_step=success_step, seeds=seeds, params=params, frames=frames,
                   action_noise_rad=float(action_noise_rad) if noisy else 0.0,
                   start_noise_rad=float(start_noise_rad) if not expert.controller.is_hand else 0.0)


