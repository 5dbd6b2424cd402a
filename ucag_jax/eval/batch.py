"""One compile per embodiment: a whole suite (or every suite of one robot) as one batch.

The per-item path (:func:`ucag_jax.eval.rollout.evaluate`) runs one
(embodiment, task[, perturbation]) item per call, and on MJX compiles one
episode per item. Here everything that differs between the items of one
embodiment is per-episode data instead:

* the **task**: the env's task is a :class:`~ucag_jax.sim.tasks.TaskSwitch`
  over every task the embodiment's scene runs (:func:`suite_env`); each
  episode carries its task index, and the layout sampling and the success
  check dispatch on it with ``lax.switch``; the instruction is gathered from
  the stacked instruction table (:mod:`ucag_jax.eval.reset`);
* the **perturbation family and severity**: already per-episode in the
  reset; the post-render families (``noise``, ``background``) become a
  per-episode code and severity here (:func:`observe_mixed`);
* the **step limit**: every episode runs to the longest limit of the call and
  its ``success`` / ``final`` / ``first`` are frozen at its own limit
  (``ceil(max_steps / k) k`` steps, as the per-item path runs).

The episodes of all items are laid end to end and cut into chunks of one
fixed size (the last padded with copies of its last episode, dropped from
the results), so every chunk runs the same compiled programs: the reset, the
observation and, on MJX, the whole episode scan compile once per embodiment,
policy, chunk size and longest limit. With ``jax_compilation_cache_dir`` set
(``python -m ucag_jax.eval`` sets it) a repeat run loads them from disk.

The result is the per-item path's: the same seeds give each episode the same
start, observations, actions and success check as its item's own
:func:`~ucag_jax.eval.rollout.evaluate` (tested: ``tests/test_eval_batch.py``).

Policies must be task-agnostic in their compiled part (:class:`LearnedPolicy`
reads the instruction from the setup); the scripted oracle plans per task:
:class:`SwitchOracle` plans every task's script for every episode and keeps
the episode's own.

Shapes: N episodes of the call, B = chunk size, I items, k executed steps.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import experts
from ucag_jax import families
from ucag_jax.eval import policies as policies_lib
from ucag_jax.eval import reset as reset_lib
from ucag_jax.eval import rollout
from ucag_jax.sim import envs as envs_lib
from ucag_jax.sim import perturb as perturb_lib
from ucag_jax.sim import tasks as tasks_lib

#: Episodes per chunk by default: one compile, and memory bounded (on a GPU raise it to what fits).
DEFAULT_CHUNK = 256
#: Post-render codes of :func:`observe_mixed`.
POST_NONE, POST_NOISE, POST_BACKGROUND = 0, 1, 2
_POST = {"noise": POST_NOISE, "background": POST_BACKGROUND}

_ENVS: dict = {}


def suite_env(embodiment: str, backend: str | None = None, image_size: int = 64, **env_kw) -> envs_lib.Env:
  """The :class:`~ucag_jax.sim.envs.Env` of ``embodiment`` over a :class:`~ucag_jax.sim.tasks.TaskSwitch` of
  every task its scene runs (``tasks.tasks_for``), one per (embodiment, backend, image size) in this
  process: every suite of one robot shares it, and its compiled functions."""
  backend = backend or envs_lib.default_backend()
  key = (embodiment, backend, int(image_size), tuple(sorted(env_kw.items())))
  if key not in _ENVS:
    switch = tasks_lib.TaskSwitch(tasks_lib.tasks_for(embodiment))
    _ENVS[key] = envs_lib.Env(embodiment, switch, backend=backend, image_size=image_size, **env_kw)
  return _ENVS[key]


def by_embodiment(items: Sequence) -> dict[str, list]:
  """The items grouped by embodiment, each group in the given order (one :func:`evaluate_suite` call each)."""
  out: dict[str, list] = {}
  for it in items:
    out.setdefault(it.embodiment, []).append(it)
  return out


# ---- the episodes of a call --------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EpisodeRows:
  """Every episode of a call (host NumPy, leading N), items laid end to end.

  Attributes:
    spec: the :class:`~ucag_jax.eval.reset.EpisodeSpec` (task indices set).
    limit: ``(N,)`` int64 control steps of each episode (its item's).
    post: ``(N,)`` int32 post-render code (:data:`POST_NONE`, ...).
    item: ``(N,)`` int64 index of each episode's item.
    n_items: I.
  """

  spec: reset_lib.EpisodeSpec
  limit: np.ndarray
  post: np.ndarray
  item: np.ndarray
  n_items: int

  @property
  def post_severity(self) -> np.ndarray:
    """``(N,)`` float32: the severity where a post-render family acts, else 0."""
    return np.where(self.post != POST_NONE, self.spec.severity, 0.0).astype(np.float32)


def episode_rows(env, items: Sequence, n_episodes: int, k: int, max_steps=None) -> EpisodeRows:
  """The :class:`EpisodeRows` of ``items`` on a :func:`suite_env` (``n_episodes`` each: ``item.seeds(n)``).

  ``max_steps``: None (each task family's ``Family.max_steps``), an int for every item, or one per item
  (None entries: the family's); each rounded up to a multiple of ``k``.

  Raises:
    ValueError: no items, fewer than one episode, an unknown task name, items of several embodiments or of
      another embodiment than the env's, an env not over a :class:`~ucag_jax.sim.tasks.TaskSwitch`, or
      ``max_steps`` of another length than the items.
  """
  if not items:
    raise ValueError("no items to evaluate")
  per_item = list(max_steps) if isinstance(max_steps, (list, tuple, np.ndarray)) else [max_steps] * len(items)
  if len(per_item) != len(items):
    raise ValueError(f"max_steps has {len(per_item)} entries for {len(items)} items")
  if int(n_episodes) < 1:
    raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
  if not isinstance(env.task, tasks_lib.TaskSwitch):
    raise ValueError(f"one-batch evaluation needs an env over a TaskSwitch, got task "
                     f"{getattr(env.task, 'name', env.task)!r}: build it with batch.suite_env(embodiment)")
  embs = sorted({it.embodiment for it in items})
  if len(embs) > 1:
    raise ValueError(f"the items span embodiments {embs}; one batch runs one embodiment: call evaluate_suite once "
                     "per embodiment (batch.by_embodiment(items) groups them)")
  if embs[0] != env.scene.embodiment:
    raise ValueError(f"the items are of {embs[0]!r}, the env of {env.scene.embodiment!r}: build the env with "
                     f"batch.suite_env({embs[0]!r})")
  unknown = sorted({it.task for it in items} - set(tasks_lib.names()))
  if unknown:
    raise ValueError(f"unknown task names {unknown}; known: {', '.join(tasks_lib.names())}")
  specs, limit, post, item = [], [], [], []
  for i, (it, ms) in enumerate(zip(items, per_item)):
    task = env.task.tasks[env.task.index(it.task)]
    n_plan = math.ceil(int(ms or families.get(task.family).max_steps) / k)
    spec = reset_lib.EpisodeSpec.of(it.seeds(n_episodes), it.perturbation).with_task(env.task.index(it.task))
    specs.append(spec)
    fam = None if it.perturbation is None else it.perturbation.family
    limit.append(np.full(len(spec.seed), n_plan * k, np.int64))
    post.append(np.full(len(spec.seed), _POST.get(fam, POST_NONE), np.int32))
    item.append(np.full(len(spec.seed), i, np.int64))
  return EpisodeRows(reset_lib.EpisodeSpec.concat(specs), np.concatenate(limit), np.concatenate(post),
                     np.concatenate(item), len(items))


def chunks(n: int, size: int) -> list[np.ndarray]:
  """Row indices of ``n`` episodes in chunks of exactly ``min(size, n)`` (the last padded with its last row)."""
  size = min(int(size), n)
  if size < 1:
    raise ValueError(f"chunk size must be >= 1, got {size}")
  out = []
  for a in range(0, n, size):
    rows = np.arange(a, min(a + size, n))
    out.append(np.concatenate([rows, np.full(size - len(rows), rows[-1])]))
  return out


# ---- observation -------------------------------------------------------------------------------
def observe_mixed(env, setup: reset_lib.EvalSetup, post, severity, background_ids, qpos, geom_xpos, geom_xmat,
                  cam_xpos, cam_xmat) -> envs_lib.Obs:
  """One environment's :class:`~ucag_jax.sim.envs.Obs` with its post-render family as data (pure; vmap it).

  :func:`rollout.observe_one <ucag_jax.eval.rollout.observe_one>` with the static ``post`` replaced by
  ``post ()`` int32 (:data:`POST_NONE` / :data:`POST_NOISE` / :data:`POST_BACKGROUND`), ``severity ()``
  float32 and ``background_ids (Gb,)`` int32 (the scene's); under ``vmap`` both families run for every
  environment and its own is kept, the others' image untouched.
  """
  obs, geom_id = env.observe_one(qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat, view0_delta=setup.cam_delta,
                                 K0=setup.K0, geom_rgba=setup.geom_rgba, lights=setup.lights)
  rgb = obs.rgb
  noisy = jax.vmap(lambda im: perturb_lib.perturb_image(setup.post_key, im, severity))(rgb)
  k = jax.random.split(setup.post_key)[1]
  ids = jnp.asarray(background_ids, jnp.int32)
  pattern = jax.vmap(lambda im, g: perturb_lib.pattern_background(k, im, g, ids, severity))(rgb, geom_id)
  rgb = jnp.where(post == POST_NOISE, noisy, jnp.where(post == POST_BACKGROUND, pattern, rgb))
  return obs.replace(rgb=rgb)


def _obs_fn(env):
  ids = np.asarray(reset_lib.scene_info(env).background_geom_ids, np.int32)
  return jax.vmap(lambda s, p, sv, *a: observe_mixed(env, s, p, sv, ids, *a))


# ---- the oracle over a switch --------------------------------------------------------------------
class SwitchOracle:
  """The scripted expert (:class:`~ucag_jax.eval.policies.OraclePolicy`) of every task of a switch env.

  ``init`` plans every task's script for every episode; ``act`` runs each
  task's controller and keeps the episode's own task's command (k = 1).

  Args:
    env: a :func:`suite_env`; the per-task envs it builds share its backend and image size.
  """

  k = 1
  name = "oracle"

  def __init__(self, env):
    if not isinstance(env.task, tasks_lib.TaskSwitch):
      raise ValueError("SwitchOracle needs an env over a TaskSwitch (batch.suite_env); use OraclePolicy otherwise")
    self.oracles = tuple(policies_lib.OraclePolicy(envs_lib.Env(env.scene.embodiment, t, backend=env.backend,
                                                                image_size=env.image_size))
                         for t in env.task.tasks)

  def init(self, env, state, obs, setup):
    return {"scripts": tuple(o.init(env, state, obs, setup)["scripts"] for o in self.oracles),
            "task_id": jnp.asarray(state.task.task_id, jnp.int32)}

  def act(self, ctx, obs, t, targets_80):
    cmd = mask = None
    for i, (o, scripts) in enumerate(zip(self.oracles, ctx["scripts"])):
      c, m = o.act({"scripts": scripts}, obs, t, targets_80)
      mine = ctx["task_id"] == i
      cmd = c if cmd is None else jnp.where(mine[:, None, None], c, cmd)
      mask = m if mask is None else jnp.where(mine[:, None], m, mask)
    return cmd, mask


# ---- the closed loop of one chunk ------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ChunkResult:
  """One chunk's outcome (host NumPy, leading B): ever, final ``(B,)`` bool; first ``(B,)`` int (-1: never);
  texts the B instructions; video None or every episode's, as ``EpisodeResults.video`` (V = B)."""

  ever: np.ndarray
  final: np.ndarray
  first: np.ndarray
  texts: list
  video: dict | None = None


def run_chunk(env, policy, spec: reset_lib.EpisodeSpec, post: np.ndarray, post_severity: np.ndarray,
              limit: np.ndarray, n_plan: int, devices=None, video: bool = False) -> ChunkResult:
  """One chunk of B episodes to ``n_plan`` re-planning points, each frozen at its own ``limit (B,)`` steps.

  Args:
    env: a :func:`suite_env`; policy: a task-agnostic policy or :class:`SwitchOracle`.
    spec: the chunk's :class:`~ucag_jax.eval.reset.EpisodeSpec` (task indices set).
    post, post_severity: ``(B,)`` int32 / float32 (:attr:`EpisodeRows.post_severity`).
    limit: ``(B,)`` control steps of each episode, ``<= n_plan * policy.k``.
    n_plan: re-planning points run (the chunk's, the call's longest limit / k).
    devices: the devices the environments are split over (default: every device).
    video: record every episode at each re-planning point (``B × n_plan × K × S² × 3`` bytes of rgb).
  """
  k = int(policy.k)
  B = len(spec.seed)
  if np.any(limit > n_plan * k):
    raise ValueError(f"limits {np.unique(limit)} exceed the {n_plan * k} steps run")
  state, setup, texts = reset_lib.reset(env, spec)
  shard = lambda t: rollout.shard_envs(t, n_envs=B, devices=devices)  # noqa: E731
  setup = shard(setup)
  post_d = shard(jnp.asarray(post, jnp.int32))
  sev_d = shard(jnp.asarray(post_severity, jnp.float32))
  obs_fn = _obs_fn(env)
  observe = env.cached(("suite_observe",), lambda: jax.jit(obs_fn))
  obs0 = observe(setup, post_d, sev_d,
                 *shard(tuple(jnp.asarray(x) for x in ((state.qpos,) + tuple(env.poses(state))))))
  ctx = policy.init(env, state, obs0, setup)
  if env.backend == "mjx":
    return _mjx_chunk(env, policy, ctx, shard(state), setup, post_d, sev_d, shard(jnp.asarray(limit, jnp.int32)),
                      obs_fn, n_plan, k, texts, video)
  act = env.cached(("suite_act", id(policy)), lambda: jax.jit(policy.act))
  ever = np.asarray(state.ever_success, bool).copy()
  final = np.zeros(B, bool)
  first = np.full(B, -1, np.int64)
  frames = []
  for i in range(n_plan):
    obs = observe(setup, post_d, sev_d,
                  *shard(tuple(np.asarray(x) for x in ((state.qpos,) + tuple(env.poses(state))))))
    if video:
      frames.append(jax.tree_util.tree_map(np.asarray, rollout._video_slice(obs, B)))
    chunk, mask = act(ctx, obs, jnp.asarray(i * k, jnp.int32), experts.targets_80(env, jnp.asarray(state.ctrl)))
    chunk, mask = np.asarray(chunk, np.float64), np.asarray(mask)
    for j in range(k):
      state = env.step(state, chunk[:, j], mask)
      t = i * k + j + 1
      ok = np.asarray(state.success, bool)
      live = t <= limit
      ever |= ok & live
      first = np.where((first < 0) & ok & live, t, first)
      final = np.where(t == limit, ok, final)
  vid = jax.tree_util.tree_map(lambda *xs: np.stack(xs, 1), *frames) if frames else None
  return ChunkResult(ever, final, first, texts, vid)


def _mjx_chunk(env, policy, ctx, state, setup, post, sev, limit, obs_fn, n_plan, k, texts, video) -> ChunkResult:
  """The MJX chunk: one jitted ``lax.scan`` over re-planning points (compiled once per env, policy, length
  and chunk size; state, setup, context, post codes and limits are arguments)."""
  step = jax.vmap(env.step_one)

  def episode(state, setup_, ctx_, post_, sev_, limit_):
    def plan(carry, i):
      s, ever, final, first = carry
      obs = obs_fn(setup_, post_, sev_, env.engine.qpos(env.sys, s.physics), *env.poses(s))
      chunk, mask = policy.act(ctx_, obs, i * k, experts.targets_80(env, s.ctrl))

      def inner(c, j):
        s, ever, final, first = c
        s = step(s, chunk[:, j], mask)
        t = i * k + j + 1
        ok = s.success & (t <= limit_)
        first = jnp.where((first < 0) & ok, t, first)
        return (s, ever | ok, jnp.where(t == limit_, s.success, final), first), None

      carry = jax.lax.scan(inner, (s, ever, final, first), jnp.arange(k))[0]
      return carry, (rollout._video_slice(obs, obs.rgb.shape[0]) if video else None)

    B = state.step.shape
    init = (state, state.ever_success, jnp.zeros(B, bool), jnp.full(B, -1, jnp.int32))
    return jax.lax.scan(plan, init, jnp.arange(n_plan, dtype=jnp.int32))

  run = env.cached(("suite_mjx", id(policy), n_plan, k, bool(video)), lambda: jax.jit(episode))
  (_, ever, final, first), vid = run(state, setup, ctx, post, sev, limit)
  if vid is not None:
    vid = jax.tree_util.tree_map(lambda x: np.swapaxes(np.asarray(x), 0, 1), vid)
  return ChunkResult(np.asarray(ever, bool), np.asarray(final, bool), np.asarray(first, np.int64), texts, vid)


# ---- the public entry ------------------------------------------------------------------------------
def evaluate_suite(env, policy, items: Sequence, n_episodes: int, *, max_steps=None, chunk_size: int = DEFAULT_CHUNK,
                   n_video: int = 0, devices=None, progress=None) -> list[rollout.EpisodeResults]:
  """Every item's episodes of one embodiment as one batch in fixed-size chunks (module docstring).

  Args:
    env: :func:`suite_env` of the items' embodiment.
    policy: a task-agnostic policy (:class:`~ucag_jax.eval.policies.LearnedPolicy`) or a
      :class:`SwitchOracle` of ``env`` (an :class:`~ucag_jax.eval.policies.OraclePolicy` is refused: it
      plans one task).
    items: I :class:`~ucag_jax.eval.suites.SuiteItem` s (``embodiment``, ``task``, ``perturbation``,
      ``seeds(n)``), of one embodiment, any tasks of its scene and perturbations.
    n_episodes: episodes per item (item ``i``'s seeds ``items[i].seeds(n_episodes)``).
    max_steps: control-step limit of every item, or a sequence of one per item (default each task
      family's ``Family.max_steps``), rounded up to a multiple of ``policy.k``, as
      :func:`~ucag_jax.eval.rollout.evaluate` does; all run to the longest, each frozen at its own.
    chunk_size: B, episodes per compiled call (the last chunk padded; at most N).
    n_video: keep the first ``n_video`` episodes of each item at each re-planning point (the chunks
      that hold one record all their episodes; video frames past an item's limit are dropped).
    devices: the devices a chunk's environments are split over (default: every device).
    progress: optional callable ``(episodes_done)`` after each chunk.

  Returns:
    I :class:`~ucag_jax.eval.rollout.EpisodeResults`, one per item in order: seeds, success,
    final_success, first_success_step ``(n_episodes,)``, n_steps the item's limit, its instructions,
    video (``n_video`` > 0) as :func:`~ucag_jax.eval.rollout.evaluate` records it.

  Raises:
    ValueError: see :func:`episode_rows`; an :class:`OraclePolicy` (use :class:`SwitchOracle`).
  """
  if isinstance(policy, policies_lib.OraclePolicy):
    raise ValueError("an OraclePolicy plans one task; for one batch over a suite env pass batch.SwitchOracle(env)")
  k = int(policy.k)
  rows = episode_rows(env, items, n_episodes, k, max_steps)
  n_plan = int(rows.limit.max()) // k
  N = len(rows.limit)
  ever, final = np.zeros(N, bool), np.zeros(N, bool)
  first = np.full(N, -1, np.int64)
  texts: list = [None] * N
  n_video = min(int(n_video), int(n_episodes))
  wants_video = (np.arange(N) - np.searchsorted(rows.item, rows.item)) < n_video  # an item's first n_video
  frames: dict = {}
  sev = rows.post_severity
  for idx in chunks(N, chunk_size):
    r = run_chunk(env, policy, rows.spec.take(idx), rows.post[idx], sev[idx], rows.limit[idx], n_plan, devices,
                  video=bool(wants_video[idx].any()))
    ever[idx], final[idx], first[idx] = r.ever, r.final, r.first  # padded copies write their own row's values
    for j, row in enumerate(idx):
      texts[row] = r.texts[j]
      if wants_video[row] and r.video is not None:
        frames[row] = jax.tree_util.tree_map(lambda x: x[j, :rows.limit[row] // k], r.video)
    if progress is not None:
      progress(len(np.unique(idx)))
  out = []
  for i in range(rows.n_items):
    m = rows.item == i
    vid_rows = [frames[j] for j in np.flatnonzero(m) if j in frames]
    vid = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *vid_rows) if vid_rows else None
    out.append(rollout.EpisodeResults(seeds=rows.spec.seed[m], success=ever[m], final_success=final[m],
                                      first_success_step=first[m], n_steps=int(rows.limit[m][0]),
                                      instructions=[texts[j] for j in np.flatnonzero(m)], video=vid,
                                      fps=envs_lib.CONTROL_HZ / k))
  return out
