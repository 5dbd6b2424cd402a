"""The closed loop: observe (render) → policy → a (H, 80) chunk → execute k steps → repeat.

One call of :func:`evaluate` runs a batch of B episodes of one
(embodiment, task[, perturbation]) to ``max_steps`` control steps. At every
re-planning point (every ``policy.k`` steps) the environments are observed
through :func:`observe_one` (the env's observation with the episode's
perturbed camera, lights and background, and the post-render noise), the
policy returns a chunk ``(B, k, 80)`` of joint position targets plus a mask
``(B, 80)`` (the embodiment's command mask), and its ``k`` steps are executed.

Success: an episode succeeds if the task's check (``EnvState.success``)
holds at *any* control step (``ever``, like LIBERO's stop-on-success);
the check at the last step (``final``) is reported too.

Backends: ``"c"`` — a Python loop over re-planning points with the jitted
batched policy and observation; ``"mjx"`` — the whole episode is one jitted
``lax.scan`` over re-planning points (an inner scan over the k steps),
observations from the MJX data poses, vmapped over environments. With several
devices the environments' batch axis is split over all of them
(:func:`shard_envs`; rendering, policy and MJX physics run where their
environments live, params replicated).

Determinism: an episode is a function of its seed (layout, camera path,
perturbation draws); the policies are deterministic (no sampling).

Perturbations (one family per batch, :mod:`ucag_jax.sim.perturb`) act where
they act in the world: ``camera`` moves view 0's camera (pose and intrinsics
used for rendering and for ``T_base_cam``), ``robot`` the initial joint state
(and its targets), ``language`` the instruction bytes, ``light`` the render
lights, ``background`` the background geoms' colours and a pattern after
rendering, ``noise`` the rendered image, ``layout`` the initial object poses
(and the task parameters that record them). The reset (:func:`start`) runs on
the device, one jitted call per env for a whole batch (:mod:`ucag_jax.eval.reset`).

This is the per-item path (the oracle of :mod:`ucag_jax.eval.batch`, which runs
every item of one embodiment as one batch: one compile per embodiment).

Shapes: B environments, K views, S image side, H horizon, k executed steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import types

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import experts
from ucag_jax import families
from ucag_jax.eval import reset as reset_lib
from ucag_jax.sim import envs as envs_lib
from ucag_jax.sim import perturb as perturb_lib

#: Control-step limit per task family (20 Hz): a view of ``families.Family.max_steps``.
MAX_STEPS = types.MappingProxyType({name: f.max_steps for name, f in families.FAMILIES.items()})
DEFAULT_K = 5


# ---- per-episode setup -------------------------------------------------------------------------
# The reset lives in ucag_jax.eval.reset (on the device); its records are re-exported here.
EvalSetup = reset_lib.EvalSetup
scene_info = reset_lib.scene_info
episode_perturbation = reset_lib.episode_perturbation


def start(env, seeds, perturbation=None, instructions: list[str] | None = None):
  """Reset a batch of episodes with their perturbations applied.

  One jitted, vmapped call per env (:mod:`ucag_jax.eval.reset`: layouts, robot
  start, the perturbation, the setup and, on MJX, the initial data; compiled
  once per env and batch size).

  Args:
    env: the :class:`~ucag_jax.sim.envs.Env`.
    seeds: ``(B,)`` integer episode seeds.
    perturbation: the item's :class:`perturb.Perturbation` (its seed a base) or None.
    instructions: override the instruction texts (default: paraphrase 0).

  Returns:
    ``(state, setup, instructions)``: the batched EnvState, :class:`EvalSetup`
    (leading B), and the B instruction strings actually given to the policy.
  """
  return reset_lib.reset(env, reset_lib.EpisodeSpec.of(seeds, perturbation), instructions)


# ---- observation ----------------------------------------------------------------------------------
def observe_one(env, setup: EvalSetup, post, qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat) -> envs_lib.Obs:
  """One environment's :class:`~ucag_jax.sim.envs.Obs` under its :class:`EvalSetup` (pure).

  ``post``: ``None`` or a static ``(family, severity, background_ids)`` for the
  post-render families (``noise``, ``background``).
  """
  obs, geom_id = env.observe_one(qpos, geom_xpos, geom_xmat, cam_xpos, cam_xmat, view0_delta=setup.cam_delta,
                                 K0=setup.K0, geom_rgba=setup.geom_rgba, lights=setup.lights)
  if post is not None:
    fam, sev, ids = post
    rgb = obs.rgb
    if fam == "noise":
      rgb = jax.vmap(lambda im: perturb_lib.perturb_image(setup.post_key, im, sev))(rgb)
    elif fam == "background":
      k = jax.random.split(setup.post_key)[1]
      rgb = jax.vmap(lambda im, g: perturb_lib.pattern_background(k, im, g, jnp.asarray(ids, jnp.int32), sev))(
          rgb, geom_id)
    obs = obs.replace(rgb=rgb)
  return obs


def post_spec(env, perturbation) -> tuple | None:
  """The static post-render part of a perturbation (see :func:`observe_one`)."""
  if perturbation is None or perturbation.family not in ("noise", "background"):
    return None
  ids = tuple(scene_info(env).background_geom_ids)
  return (perturbation.family, float(perturbation.severity), ids)


# ---- results ---------------------------------------------------------------------------------------
@dataclasses.dataclass
class EpisodeResults:
  """Host-side outcome of one batch.

  Attributes:
    seeds: ``(B,)``; success: ``(B,)`` ever succeeded; final_success: ``(B,)``
    at the last step; first_success_step: ``(B,)`` (-1: never); n_steps: steps run.
    instructions: the B instructions the policy saw.
    video: None or ``{"rgb": (V, T, K, S, S, 3), "p0"/"p1": (V, T, 2, 3),
    "K": (V, T, K, 3, 3), "T_world_cam": (V, T, K, 4, 4)}`` of the first V
    episodes at each re-planning point; fps the video rate.
  """

  seeds: np.ndarray
  success: np.ndarray
  final_success: np.ndarray
  first_success_step: np.ndarray
  n_steps: int
  instructions: list
  video: dict | None = None
  fps: float = envs_lib.CONTROL_HZ


def _video_slice(obs, n):
  return {"rgb": obs.rgb[:n], "p0": obs.p0_world[:n], "p1": obs.p1_world[:n], "K": obs.K[:n],
          "T_world_cam": obs.T_world_cam[:n]}


_CACHE: dict = {}


def env_sharding(n_envs: int, devices=None) -> jax.sharding.NamedSharding | None:
  """The environments' batch axis split over ``devices`` (default: every device); None for one device
  or when ``n_envs`` is not divisible by their number."""
  devices = list(jax.devices() if devices is None else devices)
  if len(devices) == 1 or n_envs % len(devices):
    return None
  mesh = jax.sharding.Mesh(np.array(devices), ("envs",))
  return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("envs"))


def shard_envs(tree, n_envs: int, devices=None):
  """Put a pytree whose leaves lead with the B environments on ``devices``, B split over them; with one
  device, on it (default: every device; a no-op when B is not divisible by their number)."""
  sh = env_sharding(n_envs, devices)
  if sh is None:
    return tree if devices is None or len(devices) != 1 else jax.device_put(tree, devices[0])
  return jax.device_put(tree, sh)


class _Clock:
  """Wall seconds per phase into ``timings`` (a dict), each phase ended by ``block_until_ready``; a no-op
  without one."""

  def __init__(self, timings: dict | None):
    self.timings, self.t = timings, time.perf_counter()

  def lap(self, name: str, results) -> None:
    if self.timings is None:
      return
    jax.block_until_ready(results)
    now = time.perf_counter()
    self.timings[name] = self.timings.get(name, 0.0) + now - self.t
    self.t = now


def _cached(key, make):
  """Jitted functions per (env, policy, post-render spec): one compile per env, not per batch."""
  if key not in _CACHE:
    _CACHE[key] = make()
  return _CACHE[key]


def evaluate(env, policy, seeds, *, perturbation=None, max_steps: int | None = None, n_video: int = 0,
             progress=None, devices=None, timings: dict | None = None) -> EpisodeResults:
  """Run the closed loop for a batch of episodes (module docstring).

  Args:
    env: an :class:`~ucag_jax.sim.envs.Env` whose image size matches the policy.
    policy: a :class:`~ucag_jax.eval.policies.Policy`.
    seeds: ``(B,)`` integer seeds.
    perturbation: the item's perturbation (its seed a base) or None.
    max_steps: control-step limit (default the task family's
      ``Family.max_steps``), rounded up to a multiple of ``policy.k``.
    n_video: record the first ``n_video`` episodes at each re-planning point.
    progress: optional callable ``(steps_done)`` called on the C backend.
    devices: the devices the environments are split over (default: every device).
    timings: a dict to fill with wall seconds per phase, each ended by ``block_until_ready`` on its
      results: ``reset`` (:func:`start`), ``setup`` (sharding, the first observation,
      ``policy.init``) and ``loop`` (every re-planning point, to the host-side success arrays);
      None (default): no blocking between phases.
  """
  seeds = np.asarray(seeds, np.int64)
  B = len(seeds)
  n_video = min(int(n_video), B)
  k = int(policy.k)
  max_steps = int(max_steps or families.get(env.task.family).max_steps)
  n_plan = math.ceil(max_steps / k)
  clock = _Clock(timings)
  state, setup, texts = start(env, seeds, perturbation)
  clock.lap("reset", (state, setup))
  shard = functools.partial(shard_envs, n_envs=B, devices=devices)
  setup = shard(setup)
  post = post_spec(env, perturbation)
  observe = observe_fn(env, post)
  obs0 = observe(setup, *shard(tuple(jnp.asarray(x) for x in ((state.qpos,) + tuple(env.poses(state))))))
  ctx = policy.init(env, state, obs0, setup)
  first = np.full(B, -1, np.int64)
  clock.lap("setup", (setup, ctx))
  if env.backend == "mjx":
    state, ever, final, first, vid = _mjx_loop(env, policy, ctx, shard(state), setup, n_plan, k, n_video, post)
  else:
    act = act_fn(policy)
    frames = []
    for i in range(n_plan):
      obs = observe(setup, *shard(tuple(np.asarray(x) for x in ((state.qpos,) + tuple(env.poses(state))))))
      if n_video:
        frames.append(jax.tree_util.tree_map(np.asarray, _video_slice(obs, n_video)))
      chunk, mask = act(ctx, obs, jnp.asarray(i * k, jnp.int32), experts.targets_80(env, jnp.asarray(state.ctrl)))
      chunk, mask = np.asarray(chunk, np.float64), np.asarray(mask)
      for j in range(k):
        state = env.step(state, chunk[:, j], mask)
        ok = np.asarray(state.success, bool)
        first = np.where((first < 0) & ok, i * k + j + 1, first)
      if progress is not None:
        progress(k)
    ever, final = np.asarray(state.ever_success, bool), np.asarray(state.success, bool)
    vid = jax.tree_util.tree_map(lambda *xs: np.stack(xs, 1), *frames) if frames else None
  clock.lap("loop", (ever, final, first))
  return EpisodeResults(seeds=seeds, success=np.asarray(ever, bool), final_success=np.asarray(final, bool),
                        first_success_step=np.asarray(first), n_steps=n_plan * k, instructions=texts,
                        video=vid, fps=envs_lib.CONTROL_HZ / k)


def observe_fn(env, post=None):
  """The jitted batched observation ``(setup, qpos (B, nq), *env.poses(state)) -> Obs`` under the per-episode
  :class:`EvalSetup` and the post-render spec ``post`` (:func:`post_spec`).

  :func:`observe_one` reads only the scene (robot, cameras, render model), not the task: one compile per
  embodiment, image size, backend and post-render spec serves every task of that scene.
  """
  return _cached(("obs", env.scene.embodiment, env.image_size, env.backend, post),
                 lambda: jax.jit(jax.vmap(lambda s, *a: observe_one(env, s, post, *a))))


def act_fn(policy):
  """C backend: the policy's jitted ``act`` that :func:`evaluate` calls (retraces per embodiment only)."""
  return _cached(("act", id(policy)), lambda: jax.jit(policy.act))


def episode_fn(env, policy, post, n_plan: int, k: int, n_video: int = 0):
  """MJX: the jitted episode ``(state, setup, ctx) -> ((state, first (B,)), video)`` that :func:`evaluate`
  runs: ``n_plan`` re-planning points of ``k`` steps (compiled once per env, policy, post-render spec,
  length and video count; lower and compile it ahead to time the compile apart)."""
  obs_fn = jax.vmap(lambda s, *a: observe_one(env, s, post, *a))
  step = jax.vmap(env.step_one)

  def episode(state, setup_, ctx_):
    def plan(carry, i):
      s, first = carry
      obs = obs_fn(setup_, env.engine.qpos(env.sys, s.physics), *env.poses(s))  # the physics' own qpos
      chunk, mask = policy.act(ctx_, obs, i * k, experts.targets_80(env, s.ctrl))

      def inner(c, j):
        s, first = c
        s = step(s, chunk[:, j], mask)
        first = jnp.where((first < 0) & s.success, i * k + j + 1, first)
        return (s, first), None

      (s, first), _ = jax.lax.scan(inner, (s, first), jnp.arange(k))
      return (s, first), (_video_slice(obs, n_video) if n_video else None)

    first = jnp.full(state.step.shape, -1, jnp.int32)
    return jax.lax.scan(plan, (state, first), jnp.arange(n_plan, dtype=jnp.int32))

  return _cached(("mjx", id(env), id(policy), post, n_plan, k, n_video), lambda: jax.jit(episode))


def _mjx_loop(env, policy, ctx, state, setup, n_plan, k, n_video, post):
  """The MJX episode (:func:`episode_fn`) run, its results on the host."""
  (state, first), vid = episode_fn(env, policy, post, n_plan, k, n_video)(state, setup, ctx)
  if vid is not None:
    vid = jax.tree_util.tree_map(lambda x: np.swapaxes(np.asarray(x), 0, 1), vid)
  return state, np.asarray(state.ever_success), np.asarray(state.success), np.asarray(first), vid
