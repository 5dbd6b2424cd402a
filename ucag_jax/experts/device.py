"""The batched expert on the device: reset, plan and every control step of a chunk in jitted calls (MJX).

:func:`~ucag_jax.experts.rollout.run` steps a batch from a host Python loop
(one dispatch per control step, re-planning on the host). Here a
:class:`DeviceExpert` runs a whole chunk of B episodes of one embodiment on
the device:

1. **reset and plan** (one jitted call): each episode's start from its seed
   through the evaluation's device reset (:func:`ucag_jax.eval.reset.episode_start`,
   no perturbation) plus the random arm start pose (``Env.start_pose``,
   the generator's ``start_noise_rad``), on an env whose task is a
   :class:`~ucag_jax.sim.tasks.TaskSwitch` over the embodiment's device
   tasks (the task per episode: one compile for all of them); then every
   task's plan for every episode (the episode's own kept, as
   :class:`~ucag_jax.eval.batch.SwitchOracle` does);
2. **the episode loop** (one jitted ``lax.while_loop``): observe (anchors,
   frames, Jacobian; no images), the expert's command (robots:
   :func:`~ucag_jax.experts.controller.robot_command`; the human hand:
   :func:`~ucag_jax.experts.hand.hand_ctrl`), the action noise of noisy
   rows, one control step, and the episode end as a per-episode mask
   (:mod:`ucag_jax.experts`, "Episode end": ``settle_steps`` successes in
   the end phase, else the plan's last step); it stops when every episode
   has ended. It records per frame only the state: ``qpos``, the targets in
   force, the mocap poses and, for noisy rows, the expert's arm commands;
3. **rendering** (:meth:`DeviceExpert.episode_run`): the kept episodes'
   frames, in calls of one fixed size, from their recorded ``qpos`` and
   mocap poses (kinematics, then :meth:`Env.observe_one
   <ucag_jax.sim.envs.Env.observe_one>`), into an
   :class:`~ucag_jax.experts.rollout.ExpertRun` that
   :func:`~ucag_jax.experts.episodes.to_episodes` turns into the same
   episodes the host path writes.

Agreement with :func:`~ucag_jax.experts.rollout.run` on the same seeds: the
same layouts, start poses and plans; the action noise is the same draws
(the host's per-episode NumPy stream, drawn ahead on the host). Differences,
all small: the physics is MJX (float32) against C MuJoCo (float64), the
observation inside the loop uses the MJX data's camera poses (as the
evaluation's oracle does), and the rendered frames are the kinematics of
the recorded ``qpos``, as on the C backend (the MJX host path renders the
data's poses, one substep behind). An episode that never settles ends at
its own plan's last step (the host path runs every such episode to the
batch's longest plan). ``tests/test_device_demos.py`` states the tolerance.

Plans with ``replan_phases`` (gr1 ``handover_object``) are re-planned on the
host mid-episode; they are refused here and stay on the host path
(:func:`device_tasks`, :func:`host_tasks`).

Shapes: B episodes of a chunk, T steps of its loop buffers, N frames
rendered, nq / nu model sizes, M mocap bodies, A arm command slots.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax.experts import controller as ctl_lib
from ucag_jax.experts import hand as hand_lib
from ucag_jax.experts import registry
from ucag_jax.experts.rollout import _OBS_FIELDS, DEFAULT_SETTLE_STEPS, Expert, ExpertRun, seed_keys

#: Loop buffers are sized to the chunk's longest plan rounded up to this many steps (a few compiles at most).
STEP_BUCKET = 64
#: Frames per rendering call (one compile; on a GPU raise it with the memory: ~30 kB per view and frame).
DEFAULT_RENDER_CHUNK = 512


def device_tasks(embodiment: str) -> tuple[str, ...]:
  """The demonstration tasks of ``embodiment`` that the device path runs: those with a plan made once."""
  return tuple(t for t in _planned(embodiment) if not registry.get(t, embodiment).replan_phases)


def host_tasks(embodiment: str) -> tuple[str, ...]:
  """The demonstration tasks of ``embodiment`` that stay on the host path: plans re-planned mid-episode
  (``replan_phases``, e.g. gr1 ``handover_object``: each stage re-planned on where the last left the object)."""
  return tuple(t for t in _planned(embodiment) if registry.get(t, embodiment).replan_phases)


def _planned(embodiment: str) -> list[str]:
  from ucag_jax.sim import tasks as tasks_lib  # noqa: PLC0415
  return [t.name for t in tasks_lib.demo_tasks_for(embodiment) if registry.has_plan(t.name, embodiment)]


@dataclasses.dataclass(frozen=True)
class ChunkRecord:
  """One chunk's rollout (host NumPy, leading B): the outcome and the recorded states.

  Attributes:
    seeds: ``(B,)`` int64; task: ``(B,)`` int32 index into :attr:`DeviceExpert.tasks`;
    action_noise_rad: ``(B,)`` σ of each row's action noise (0: clean).
    success: ``(B,)`` bool at each episode's end; n_frames: ``(B,)`` frames (steps + 1);
    success_step: ``(B,)`` first step with success (-1: none).
    qpos: ``(B, T + 1, nq)``; ctrl_80: ``(B, T + 1, 80)`` targets in force; mocap_pos ``(B, T + 1, M, 3)``,
    mocap_quat ``(B, T + 1, M, 4)``; label_arm: ``(B, T, A)`` the expert's command on the arm slots
    where it commanded them (else the targets in force), :attr:`DeviceExpert.arm_slots`.
    params: the rows' :class:`~ucag_jax.sim.tasks.TaskSwitchParams` (NumPy leaves).
    start_noise_rad: the chunk's start-pose σ.
  """

  seeds: np.ndarray
  task: np.ndarray
  action_noise_rad: np.ndarray
  success: np.ndarray
  n_frames: np.ndarray
  success_step: np.ndarray
  qpos: np.ndarray
  ctrl_80: np.ndarray
  mocap_pos: np.ndarray
  mocap_quat: np.ndarray
  label_arm: np.ndarray
  params: object
  start_noise_rad: float

  _PER_FRAME = ("qpos", "ctrl_80", "mocap_pos", "mocap_quat")

  def take(self, rows: Sequence[int]) -> "ChunkRecord":
    """The rows ``rows`` (indices), copied, their buffers cut to the longest of their episodes (a kept
    episode's record without the rest of its chunk)."""
    rows = np.asarray(rows, np.int64)
    T = int(self.n_frames[rows].max()) if len(rows) else 1
    cut = {k: getattr(self, k)[rows, :T].copy() for k in self._PER_FRAME}
    return dataclasses.replace(self, seeds=self.seeds[rows], task=self.task[rows],
                               action_noise_rad=self.action_noise_rad[rows], success=self.success[rows],
                               n_frames=self.n_frames[rows], success_step=self.success_step[rows],
                               label_arm=self.label_arm[rows, :max(T - 1, 1)].copy(),
                               params=jax.tree_util.tree_map(lambda x: x[rows], self.params), **cut)

  @staticmethod
  def concat(records: Sequence["ChunkRecord"]) -> "ChunkRecord":
    """The rows of ``records`` one after another (buffers padded with zeros to the longest; one start σ)."""
    if not records:
      raise ValueError("concat: no records")
    if len({r.start_noise_rad for r in records}) != 1:
      raise ValueError("concat: the records have different start-pose sigmas")
    T = max(r.qpos.shape[1] for r in records)

    def pad(x, n):
      return np.concatenate([x, np.zeros((x.shape[0], n - x.shape[1]) + x.shape[2:], x.dtype)], axis=1)

    cat = lambda name, n=None: np.concatenate([getattr(r, name) if n is None else pad(getattr(r, name), n)  # noqa: E731
                                               for r in records])
    return ChunkRecord(seeds=cat("seeds"), task=cat("task"), action_noise_rad=cat("action_noise_rad"),
                       success=cat("success"), n_frames=cat("n_frames"), success_step=cat("success_step"),
                       qpos=cat("qpos", T), ctrl_80=cat("ctrl_80", T), mocap_pos=cat("mocap_pos", T),
                       mocap_quat=cat("mocap_quat", T), label_arm=cat("label_arm", max(T - 1, 1)),
                       params=jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *[r.params for r in records]),
                       start_noise_rad=records[0].start_noise_rad)


class DeviceExpert:
  """The scripted experts of one embodiment's device tasks on MJX (module docstring).

  >>> dx = DeviceExpert("panda", ("pick_cube", "push_cube"))
  >>> rec = dx.run_chunk(seeds, task_ids, noise)      # (B,) each: one chunk
  >>> run = dx.episode_run(rec, rows, task_id=0)       # rows of task 0 -> ExpertRun
  >>> episodes, _ = experts.to_episodes(dx.task_envs[0], run, expert=dx.experts[0])

  Args:
    embodiment: registry name.
    tasks: task names (default :func:`device_tasks`); a plan with ``replan_phases`` is refused.
    image_size: square image side of the views.
    settle_steps: see :mod:`ucag_jax.experts` ("Episode end").
    render_chunk: frames per rendering call.

  Raises:
    ValueError: no tasks, a task re-planned mid-episode, or a task without a plan on this embodiment.
  """

  def __init__(self, embodiment: str, tasks: Sequence[str] | None = None, image_size: int = 64,
               settle_steps: int = DEFAULT_SETTLE_STEPS, render_chunk: int = DEFAULT_RENDER_CHUNK):
    from ucag_jax.eval import reset as reset_lib  # noqa: PLC0415  (eval imports experts)
    from ucag_jax.sim import envs as envs_lib  # noqa: PLC0415
    from ucag_jax.sim import tasks as tasks_lib  # noqa: PLC0415
    tasks = tuple(device_tasks(embodiment) if tasks is None else tasks)
    if not tasks:
      raise ValueError(f"no device tasks given for {embodiment!r} (its device tasks: {device_tasks(embodiment)})")
    for t in tasks:
      if not registry.has_plan(t, embodiment):
        registry.get(t, embodiment)  # the KeyError that lists the plans there are
      if registry.get(t, embodiment).replan_phases:
        raise ValueError(f"task {t!r} on {embodiment!r} is re-planned mid-episode (replan_phases "
                         f"{registry.get(t, embodiment).replan_phases}): it stays on the host path "
                         "(experts.run, the C generator)")
    if int(render_chunk) < 1 or int(settle_steps) < 1:
      raise ValueError(f"render_chunk and settle_steps must be >= 1, got {render_chunk}, {settle_steps}")
    self.embodiment, self.tasks = embodiment, tasks
    self.settle_steps, self.render_chunk = int(settle_steps), int(render_chunk)
    self.env = envs_lib.Env(embodiment, tasks_lib.TaskSwitch.of(tasks), backend="mjx", image_size=image_size)
    self.task_envs = tuple(envs_lib.Env(embodiment, tasks_lib.get_task(t), backend="mjx", image_size=image_size)
                           for t in tasks)
    self.experts = tuple(Expert(e, settle_steps=self.settle_steps) for e in self.task_envs)
    self.is_hand = self.env.scene.family == "human_hand"
    self._reset = reset_lib.for_env(self.env)
    self._no_perturb = reset_lib.EpisodeSpec.of([0]).family[0]  # "no perturbation" (noise at severity 0)
    env = self.env
    self.arm_slots = np.flatnonzero(np.asarray(env.robot.command_mask, bool)
                                    & layout.command_block_mask(("left_arm", "right_arm")))
    self._frozen = ctl_lib.frozen_slots(embodiment)
    self._acts = hand_lib.hand_actuators(env.scene) if self.is_hand else None
    self._cache: dict = {}

  # ---- one episode (pure; vmapped below) ----------------------------------------------------------
  def _start_one(self, key, task_id, start_noise_rad: float):
    """The episode's start state: the device reset without a perturbation, then the random start pose."""
    env = self.env
    params, qpos, ctrl, cam_path, _, case = self._reset_start(key, task_id)
    qpos, ctrl = env.start_pose(key, qpos, ctrl.astype(env._ctrl_dtype), start_noise_rad)
    return env.reset_from_one(params, qpos, cam_path, ctrl), case

  def _reset_start(self, key, task_id):
    from ucag_jax.eval import reset as reset_lib  # noqa: PLC0415
    dr = self._reset
    return reset_lib.episode_start(self.env, dr.consts, dr.table, key, key, jnp.int32(self._no_perturb),
                                   jnp.float32(0.0), task_id)

  def _observe(self, state):
    """The expert's observation: anchors, frames, Jacobian, camera poses; no images (it reads none)."""
    env = self.env
    return env.observe_one(state.qpos, *env.engine.poses(env.sys, state.physics), render_views=False)[0]

  def _anchors(self, state, obs):
    """``p0, p1 (2, 3)`` world: the observation's for robots, the hand's keypoint FK (both rows) for the hand."""
    if not self.is_hand:
      return obs.p0_world, obs.p1_world
    p0, p1 = hand_lib.hand_anchors(self._acts, state.qpos)
    return jnp.stack([p0, p0]), jnp.stack([p1, p1])

  def _plan_one(self, state, obs):
    """Every task's script for this episode, and its own task's end-phase start and last step ``()``."""
    _, p1 = self._anchors(state, obs)
    inner = state.task.inner()
    scripts, end_start, n_end = [], [], []
    for ex in self.experts:
      s = ex.spec.plan(ex.scene, ex.task, inner, p1, obs.R_world, state.qpos, ex.tuning)
      scripts.append(s)
      ends, k = s.phase_end, ex.end_phase_index(s)  # the host path's rule (Expert.end_start)
      end_start.append(ends[k - 1] if k > 0 else jnp.zeros((), ends.dtype))
      n_end.append(ends[-1])
    tid = state.task.task_id
    pick = lambda xs: jnp.asarray(xs, jnp.int32)[tid]  # noqa: E731
    return tuple(scripts), pick(end_start), pick(n_end)

  def _command_one(self, scripts, state, obs, t):
    """The episode's own task's ``(command (80,), mask (80,), ctrl (nu,))``: robots a command (ctrl
    unchanged), the hand its new actuator targets (an empty command)."""
    env, tid = self.env, state.task.task_id
    if self.is_hand:
      p0, p1 = self._anchors(state, obs)
      ctrl = state.ctrl
      for i, s in enumerate(scripts):
        tracked = (p0 if s.track_p0 else p1)[0]
        c = hand_lib.hand_ctrl(self._acts, s, t, state.ctrl, tracked, self.experts[i].controller.max_step_m,
                               (0.0, 0.0, 0.0), qpos=state.qpos)  # Controller's default hinge, as Expert's
        ctrl = jnp.where(tid == i, c.astype(ctrl.dtype), ctrl)
      zeros = jnp.zeros(layout.COMMAND_DIM)
      return zeros, zeros.astype(bool), ctrl
    tgt = ctl_lib.targets_80(env, state.ctrl)
    cmd = mask = None
    for i, s in enumerate(scripts):
      ctl = self.experts[i].controller
      c, m = ctl_lib.robot_command(s, env.robot, t, obs, tgt, ctl.view, ctl.max_step_m, self._frozen)
      cmd = c if cmd is None else jnp.where(tid == i, c, cmd)
      mask = m if mask is None else jnp.where(tid == i, m, mask)
    return cmd, mask, state.ctrl

  def _render_one(self, qpos, mocap_pos, mocap_quat):
    """One frame's observation fields from its ``qpos (nq,)`` and mocap poses (kinematics, as the C backend)."""
    env = self.env
    d = env.engine.init(env.sys, qpos, jnp.zeros(env.model.nu), mocap_pos, mocap_quat)
    obs = env.observe_one(qpos, *env.engine.poses(env.sys, d))[0]
    return {k: getattr(obs, k) for k in _OBS_FIELDS}

  # ---- the batched calls ----------------------------------------------------------------------------
  def _start_fn(self, start_noise_rad: float):
    def start(keys, task_ids):
      state, case = jax.vmap(lambda k, i: self._start_one(k, i, start_noise_rad))(keys, task_ids)
      obs = jax.vmap(self._observe)(state)
      scripts, end_start, n_end = jax.vmap(self._plan_one)(state, obs)
      return state, scripts, end_start, n_end, case
    return self._cached(("start", float(start_noise_rad)), lambda: jax.jit(start))

  def _loop_fn(self, T: int):
    """The jitted loop with buffers of ``T`` steps: ``(state, scripts, end_start, n_end, noise (B, T, A),
    limit ()) -> records``."""
    env, settle, arm = self.env, self.settle_steps, jnp.asarray(self.arm_slots)
    step = jax.vmap(env.step_one)
    observe = jax.vmap(self._observe)
    command = jax.vmap(self._command_one, in_axes=(0, 0, 0, None))

    def loop(state, scripts, end_start, n_end, noise_BxTxA, limit):
      B = state.step.shape[0]
      stop = jnp.minimum(limit, jnp.max(n_end))

      def put(buf, t, x):
        return jax.lax.dynamic_update_index_in_dim(buf, x.astype(buf.dtype), t, 0)

      def record(bufs, t, s):
        q, c, mp, mq = bufs
        return (put(q, t, s.qpos), put(c, t, ctl_lib.targets_80(env, s.ctrl)), put(mp, t, s.physics.mocap_pos),
                put(mq, t, s.physics.mocap_quat))

      d = state.physics
      bufs = (jnp.zeros((T + 1,) + state.qpos.shape, jnp.float32),
              jnp.zeros((T + 1, B, layout.COMMAND_DIM), jnp.float32),
              jnp.zeros((T + 1,) + d.mocap_pos.shape, jnp.float32),
              jnp.zeros((T + 1,) + d.mocap_quat.shape, jnp.float32))
      bufs = record(bufs, 0, state)
      labels = jnp.zeros((T, B, arm.shape[0]), jnp.float32)
      ints = lambda v: jnp.full((B,), v, jnp.int32)  # noqa: E731
      carry = (jnp.int32(0), state, ints(0), jnp.zeros(B, bool), n_end + 1, jnp.zeros(B, bool), ints(-1), bufs,
               labels)

      def cond(c):
        t, done = c[0], c[3]
        return (t < stop) & ~jnp.all(done)

      def body(c):
        t, s, streak, done, n_frames, success, first, bufs, labels = c
        obs = observe(s)
        cmd, mask, ctrl = command(scripts, s, obs, t)
        noise = jnp.zeros_like(cmd).at[:, arm].set(jax.lax.dynamic_index_in_dim(noise_BxTxA, t, 1, False))
        s = step(s.replace(ctrl=ctrl), cmd + noise * mask, mask)
        in_force = ctl_lib.targets_80(env, s.ctrl)
        labels = put(labels, t, jnp.where(mask[:, arm], cmd[:, arm], in_force[:, arm]))
        bufs = record(bufs, t + 1, s)
        ok = s.success
        first = jnp.where((first < 0) & ok & ~done, t + 1, first)
        streak = jnp.where(ok, streak + 1, 0)
        end = ~done & (t + 1 >= end_start) & (streak >= settle)
        n_frames = jnp.where(end, t + 2, n_frames)
        success = success | end
        done = done | end
        last = ~done & ((t + 1 >= n_end) | (t + 1 >= limit))  # its plan's last step (or the limit): unsettled
        n_frames = jnp.where(last, t + 2, n_frames)
        success = jnp.where(last, ok, success)
        return t + 1, s, streak, done | last, n_frames, success, first, bufs, labels

      t, s, _, done, n_frames, success, first, bufs, labels = jax.lax.while_loop(cond, body, carry)
      return success, n_frames, first, bufs, labels, s.task

    return self._cached(("loop", int(T)), lambda: jax.jit(loop))

  def _render_fn(self):
    return self._cached(("render",), lambda: jax.jit(jax.vmap(self._render_one)))

  def _cached(self, key, make):
    if key not in self._cache:
      self._cache[key] = make()
    return self._cache[key]

  # ---- host entry points ----------------------------------------------------------------------------
  def action_noise(self, seeds: np.ndarray, sigma_rad: np.ndarray, T: int) -> np.ndarray:
    """``(B, T, A)`` float32: each row's arm-slot action noise per step, the host path's draws.

    :func:`~ucag_jax.experts.rollout.run` draws ``normal(0, σ, 80)`` per step from
    ``np.random.default_rng(key)`` of the episode's key; the same stream drawn ahead (T × 80 values,
    in order) gives the same noise. Rows with σ = 0 (and the human hand) get zeros.
    """
    B = len(seeds)
    out = np.zeros((B, T, len(self.arm_slots)), np.float32)
    if self.is_hand:
      return out
    keys = seed_keys(seeds)
    for b in np.flatnonzero(np.asarray(sigma_rad) > 0):
      z = np.random.default_rng(np.asarray(keys[b], np.uint32).tolist()).normal(0.0, float(sigma_rad[b]),
                                                                                (T, layout.COMMAND_DIM))
      out[b] = z[:, self.arm_slots]
    return out

  def run_chunk(self, seeds, task_ids, action_noise_rad, start_noise_rad: float = 0.0,
                max_steps: int | None = None) -> ChunkRecord:
    """Roll one chunk of episodes to their ends on the device (module docstring, steps 1-2).

    Args:
      seeds: ``(B,)`` integer episode seeds (the generator's: the same layouts as its host path).
      task_ids: ``(B,)`` indices into :attr:`tasks`.
      action_noise_rad: ``(B,)`` σ of each row's action noise (0: clean; robots only).
      start_noise_rad: σ of the random arm start poses (one per chunk: a compile each; the human hand: 0).
      max_steps: stop every episode after this many steps (a truncated run, e.g. for a test); default
        each plan's end.

    Returns:
      the :class:`ChunkRecord` (its buffers ``T`` = the longest plan rounded up to :data:`STEP_BUCKET`).

    Raises:
      ValueError: inconsistent shapes, task indices out of range, negative σ or ``max_steps`` < 1.
    """
    seeds = np.asarray(seeds, np.int64).reshape(-1)
    B = len(seeds)
    task_ids = np.asarray(task_ids, np.int32)
    sigma = np.asarray(action_noise_rad, np.float64)
    if B < 1 or task_ids.shape != (B,) or sigma.shape != (B,):
      raise ValueError(f"seeds, task_ids and action_noise_rad must be (B,) with B >= 1, got {seeds.shape}, "
                       f"{task_ids.shape}, {sigma.shape}")
    if np.any((task_ids < 0) | (task_ids >= len(self.tasks))):
      raise ValueError(f"task ids must be in [0, {len(self.tasks)}) (tasks {self.tasks}), got {np.unique(task_ids)}")
    if not (np.all(np.isfinite(sigma)) and np.all(sigma >= 0)) or not (np.isfinite(start_noise_rad)
                                                                       and start_noise_rad >= 0):
      raise ValueError("action and start noise must be finite and >= 0")
    if max_steps is not None and int(max_steps) < 1:
      raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    start_noise = 0.0 if self.is_hand else float(start_noise_rad)
    keys = seed_keys(seeds)
    state, scripts, end_start, n_end, case = self._start_fn(start_noise)(jnp.asarray(keys), jnp.asarray(task_ids))
    self._reset.table.check(np.asarray(case), self.env.task)
    n_max = int(np.max(np.asarray(n_end)))
    if max_steps is not None:
      n_max = min(n_max, int(max_steps))
    T = max(STEP_BUCKET, math.ceil(n_max / STEP_BUCKET) * STEP_BUCKET)
    noise = self.action_noise(seeds, sigma, T)
    limit = jnp.int32(n_max)
    success, n_frames, first, bufs, labels, params = self._loop_fn(T)(state, scripts, end_start, n_end,
                                                                      jnp.asarray(noise), limit)
    sw = lambda x: np.swapaxes(np.asarray(x), 0, 1)  # noqa: E731  (T, B, ...) -> (B, T, ...)
    q, c, mp, mq = (sw(x) for x in bufs)
    return ChunkRecord(seeds=seeds, task=task_ids, action_noise_rad=sigma, success=np.asarray(success, bool),
                       n_frames=np.asarray(n_frames, np.int64), success_step=np.asarray(first, np.int64), qpos=q,
                       ctrl_80=c, mocap_pos=mp, mocap_quat=mq, label_arm=sw(labels),
                       params=jax.tree_util.tree_map(np.asarray, params), start_noise_rad=start_noise)

  def render(self, qpos, mocap_pos, mocap_quat) -> dict:
    """``{field: (N, ...)}``: the observation fields of N frames (``qpos (N, nq)``, ``mocap_pos (N, M, 3)``,
    ``mocap_quat (N, M, 4)``), in calls of :attr:`render_chunk` frames (the last padded)."""
    N = len(qpos)
    R = self.render_chunk
    fn = self._render_fn()
    parts = []
    for a in range(0, N, R):
      idx = np.minimum(np.arange(a, a + R), N - 1)
      out = fn(jnp.asarray(qpos[idx], jnp.float32), jnp.asarray(mocap_pos[idx], jnp.float32),
               jnp.asarray(mocap_quat[idx], jnp.float32))
      n = min(R, N - a)
      parts.append({k: np.asarray(v)[:n] for k, v in out.items()})
    return {k: np.concatenate([p[k] for p in parts]) for k in _OBS_FIELDS}

  def episode_run(self, rec: ChunkRecord, rows: Sequence[int], task_id: int, keep_failed: bool = False) -> ExpertRun:
    """The :class:`~ucag_jax.experts.rollout.ExpertRun` of ``rows`` of ``rec`` (all of task ``task_id``), their
    frames rendered (zeros past each one's end, to a multiple of :data:`STEP_BUCKET` frames): what
    :func:`~ucag_jax.experts.episodes.to_episodes` takes with ``self.task_envs[task_id]``. ``keep_failed``: mark
    every row a success (to inspect a truncated run); by default only the rows' successes become episodes.
    """
    rows = np.asarray(rows, np.int64)
    if not len(rows):
      raise ValueError("episode_run needs at least one row")
    if np.any(rec.task[rows] != task_id):
      raise ValueError(f"rows {rows[rec.task[rows] != task_id].tolist()} are not of task {task_id}")
    n = rec.n_frames[rows]
    # Frames padded (zeros) to a bucket of STEP_BUCKET: to_episodes' jitted label maps see few shapes
    # (a compile per shape), and trims each episode to its n_frames.
    T = math.ceil(int(n.max()) / STEP_BUCKET) * STEP_BUCKET

    def cut(x):
      x = x[rows, :T].astype(np.float64)
      return np.concatenate([x, np.zeros((len(rows), T - x.shape[1]) + x.shape[2:])], axis=1)

    frames = {k: cut(getattr(rec, k)) for k in ("qpos", "ctrl_80", "mocap_pos", "mocap_quat")}
    sel = np.concatenate([np.stack([np.full(k, j), np.arange(k)], 1) for j, k in enumerate(n)])  # (N, 2) live frames
    flat = self.render(frames["qpos"][sel[:, 0], sel[:, 1]], frames["mocap_pos"][sel[:, 0], sel[:, 1]],
                       frames["mocap_quat"][sel[:, 0], sel[:, 1]])
    for k, v in flat.items():
      full = np.zeros((len(rows), T) + v.shape[1:], v.dtype)
      full[sel[:, 0], sel[:, 1]] = v
      frames[k] = full
    noisy = bool(np.any(rec.action_noise_rad[rows] > 0)) and not self.is_hand
    if noisy:
      if not np.all(rec.action_noise_rad[rows] > 0):
        raise ValueError("episode_run: rows of one run must be all noisy or all clean (the label_80 frames)")
      label = frames["ctrl_80"][:, 1:].copy()  # off the arm slots: the targets in force after each step
      lab = rec.label_arm[rows, :T - 1]
      label[:, :lab.shape[1], self.arm_slots] = lab
      frames["label_80"] = label
    params = jax.tree_util.tree_map(lambda x: x[rows], rec.params).inner()
    sigma = float(rec.action_noise_rad[rows].max()) if noisy else 0.0
    return ExpertRun(embodiment=self.embodiment, task=self.tasks[task_id],
                     success=np.ones(len(rows), bool) if keep_failed else rec.success[rows], n_frames=n,
                     success_step=rec.success_step[rows], seeds=rec.seeds[rows], params=params, frames=frames,
                     action_noise_rad=sigma, start_noise_rad=rec.start_noise_rad)
