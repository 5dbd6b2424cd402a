"""Shared tiny policy setup for test_policy.py and test_losses.py (compiled functions are cached per process)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import anchors
from ucag_jax import geometry
from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.policy import config as config_lib
from ucag_jax.policy import model
from ucag_jax.train import losses

B, K, S = 3, 2, 32
#: XLA's CPU backend at optimisation level 0 compiles these graphs ~10x faster
#: (a stage-2 gradient: 12 s -> 1.3 s on the shared 2-core CPU); they run a bit slower.
FAST = {"xla_backend_optimization_level": 0}
fast_jit = functools.partial(jax.jit, compiler_options=FAST)
#: Samples: a single arm, a bimanual rig, a human hand (no commands, no T/J).
EMBODIMENTS = ("panda", "aloha", "human_hand")
FAMILIES = ("single_arm", "bimanual", "human_hand")
DOMAINS = ("single_arm", "bimanual", "human")


def tiny_cfg(**overrides) -> config_lib.PolicyConfig:
  """Width 32, one main layer, 32×32 views with 8×8 patches."""
  kw = dict(width=32, depth=1, n_heads=2, text_layers=1, patch_size=8, image_size=S, n_views=K,
            action_width=32, action_heads=8, action_layers=2, aux_heads=2, prior="none")
  kw.update(overrides)
  return config_lib.get_config("tiny", **kw)


def random_batch(seed: int = 0, nan_masked: bool = False) -> schema.Batch:
  """A filled :func:`schema.empty_batch` with real slot/motion masks; NaN in masked targets if asked."""
  rng = np.random.default_rng(seed)
  b = schema.empty_batch(B, K, S)
  f = {k: np.array(getattr(b, k)) for k in schema.batch_shapes(B, K, S)}
  H = layout.HORIZON
  f["rgb"] = rng.integers(0, 256, f["rgb"].shape).astype(np.uint8)
  f["view_mask"] = np.array([[True, True], [True, False], [True, True]])
  n_text = (12, 0, 30)  # sample 1 has no instruction: every text key masked
  for i, n in enumerate(n_text):
    f["text"][i, :n] = rng.integers(32, 127, n)
    f["text_mask"][i, :n] = True
  for i, (emb, fam) in enumerate(zip(EMBODIMENTS, FAMILIES)):
    sm = layout.command_mask(emb)
    f["slot_mask"][i] = sm
    f["proprio_mask"][i] = sm
    f["proprio"][i] = np.where(sm, 0.5 * rng.normal(size=80), 0.0)
    gm = layout.family_motion_mask(fam, camera_moves=(fam == "human_hand"))
    f["g_mask"][i] = gm
    f["cmd_mask"][i] = sm
    if emb != "human_hand":
      _, f["hand_open"][i], f["hand_closed"][i] = anchors.hand_maps(emb)
  f["g_mask"][0, -5:] = False  # chunk running past the episode end
  f["cmd_mask"][0, -5:] = False
  f["state"] = f["proprio"].copy()
  f["g"] = np.where(f["g_mask"], 0.05 * rng.normal(size=f["g"].shape), 0.0).astype(np.float32)
  f["cmd"] = np.where(f["cmd_mask"], f["state"][:, None] + 0.1 * rng.normal(size=f["cmd"].shape),
                      0.0).astype(np.float32)
  T = np.asarray(geometry.look_at(np.array([1.2, 0.0, 0.8]), np.array([0.4, 0.0, 0.3])), np.float32)
  f["T_base_cam"][:2] = T
  f["geo_valid"] = np.array([True, True, False])
  f["J"] = np.where(f["slot_mask"][:, None, None, :], 0.3 * rng.normal(size=f["J"].shape), 0.0).astype(np.float32)
  f["J"][2] = 0.0
  f["anchor_px"] = rng.uniform(0, 1, f["anchor_px"].shape).astype(np.float32)
  f["anchor_px_mask"] = rng.random(f["anchor_px_mask"].shape) < 0.6
  f["anchor_px_mask"][0, 0, 0] = True
  f["domain"] = np.array([schema.domain_index(d) for d in DOMAINS], np.int32)
  f["sample_valid"] = np.ones(B, bool)
  f["weight"] = np.array([1.0, 2.0, 1.0], np.float32)  # sample 1: a decision frame
  f["target_px"] = rng.uniform(0, 1, f["target_px"].shape).astype(np.float32)
  f["target_cam"] = rng.normal(0, 0.3, f["target_cam"].shape).astype(np.float32)
  f["target_mask"] = np.array([[True, False], [True, False], [False, False]])
  f["goal_px"] = rng.uniform(0, 1, f["goal_px"].shape).astype(np.float32)
  f["goal_cam"] = rng.normal(0, 0.3, f["goal_cam"].shape).astype(np.float32)
  f["goal_mask"] = np.array([[True, True], [False, False], [True, False]])
  if nan_masked:
    for k in ("target", "goal"):
      f[f"{k}_px"] = np.where(f[f"{k}_mask"][..., None], f[f"{k}_px"], np.nan).astype(np.float32)
      f[f"{k}_cam"] = np.where(f[f"{k}_mask"][..., None], f[f"{k}_cam"], np.nan).astype(np.float32)
    f["g"] = np.where(f["g_mask"], f["g"], np.nan).astype(np.float32)
    f["cmd"] = np.where(f["cmd_mask"], f["cmd"], np.nan).astype(np.float32)
    f["anchor_px"] = np.where(f["anchor_px_mask"][..., None], f["anchor_px"], np.nan).astype(np.float32)
  return schema.check_batch(b.replace(**f))


@functools.lru_cache(maxsize=None)
def params(**overrides):
  cfg = tiny_cfg(**overrides)
  return fast_jit(model.init_policy, static_argnums=1)(jax.random.key(0), cfg)  # eager init: ~25 s


@functools.lru_cache(maxsize=None)
def jit_apply(stage: int, **overrides):
  """``jit(policy_apply)`` for the tiny config: ``f(params, batch) -> dict``."""
  cfg = tiny_cfg(**overrides)
  return fast_jit(lambda p, b: model.policy_apply(p, b, cfg, stage=stage))


@functools.lru_cache(maxsize=None)
def jit_grad(stage: int, **overrides):
  """``jit(value_and_grad(stage_loss))`` for the tiny config: ``f(params, batch) -> ((loss, metrics), grads)``."""
  cfg = tiny_cfg(**overrides)
  return fast_jit(jax.value_and_grad(lambda p, b: losses.stage_loss(p, b, cfg, stage), has_aux=True))


def policy_apply_eager(cfg, stage):
  """``policy_apply`` without ``jit`` (op by op)."""
  return lambda p, b: model.policy_apply(p, b, cfg, stage=stage)


def as_jax(batch):
  return jax.tree.map(jnp.asarray, batch)
