"""``PolicyConfig.scan_layers``: the scanned layers (``lax.scan`` over the encoders' stacked layers and
the motion head's residual blocks, stacked inside the traced function) equal the unrolled ones in
training loss, metrics and gradients (float32, 1e-5), and the parameter tree (the checkpoint format) is unchanged:
the shipped checkpoints predict the same with either."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucag_jax.data.synthetic import random_batch
from ucag_jax.eval import policies
from ucag_jax.policy import config as pconfig
from ucag_jax.policy import model
from ucag_jax.policy import nn
from ucag_jax.train import losses, loop

_CKPTS = os.path.join(os.path.dirname(__file__), "..", "assets", "checkpoints")
_TOL = 1e-5

# Small conv (tiny's layout: motion-head blocks and the translator's encoder repeat) and small ViT
# (its patch and text encoders repeat too) configs, float32; small so each test compiles in seconds.
_SMALL = dict(width=32, conv_channels=(8,), n_keypoints=8, gn_groups=4, text_width=16, n_heads=2, aux_heads=2,
              action_width=32, action_heads=2, action_layers=2, image_size=32, prior="none", compute_dtype="float32")
# (config, stage): stage 3 runs the translator's encoder and the motion head; the ViT's stage 1 its
# two encoders and the motion head.
_CONFIGS = {
    "conv_small": (pconfig.get_config("tiny", **_SMALL), 3),
    "vit_small": (pconfig.get_config("base", backbone="vit", depth=2, text_layers=2, **_SMALL), 1),
}


def _close(a, b):
  """Every leaf within 1e-5 of the other, relative to the leaf's largest magnitude (at least 1): the
  two paths sum in other orders, so an entry near zero beside large ones differs by their rounding."""
  assert jax.tree.structure(a) == jax.tree.structure(b)
  for (path, x), y in zip(jax.tree_util.tree_flatten_with_path(a)[0], jax.tree.leaves(b)):
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    scale = max(1.0, float(np.abs(y).max(initial=0.0)))
    err = float(np.abs(x - y).max(initial=0.0))
    assert err <= _TOL * scale, f"{jax.tree_util.keystr(path)}: max |scan - unrolled| {err:.3g} (scale {scale:.3g})"


def test_scan_layers_is_the_unrolled_loop():
  stacked = {"w": jnp.arange(12.0).reshape(3, 2, 2), "b": jnp.arange(6.0).reshape(3, 2)}
  f = lambda p, x, e: jnp.tanh(x @ p["w"] + p["b"] + e)  # noqa: E731
  extra = jnp.arange(3.0)[:, None] * jnp.ones((3, 2))
  x = jnp.ones((4, 2))
  _close(nn.scan_layers(f, x, stacked, extra=extra), nn.scan_layers(f, x, stacked, scan=False, extra=extra))
  blocks = [jax.tree.map(lambda a: a[i], stacked) for i in range(3)]
  _close(nn.stack_layers(blocks), stacked)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n.startswith("vit") else n for n in sorted(_CONFIGS)])
def test_scan_equals_unrolled_loss_metrics_and_gradients(name):
  cfg, stage = _CONFIGS[name]
  params = model.init_policy(jax.random.PRNGKey(0), cfg)
  batch = jax.tree.map(jnp.asarray, random_batch(2, cfg, seed=1))
  key = jax.random.PRNGKey(2)
  cfg = cfg.replace(dropout=0.1)

  def loss_and_grads(c):
    """The stage's loss (the trainer's objective, train mode: dropout keys), its metrics (every
    output's error) and its gradient."""
    return jax.jit(jax.value_and_grad(lambda p: losses.stage_loss(p, batch, c, stage, key=key), has_aux=True))(params)

  (v_on, out_on), g_on = loss_and_grads(cfg.replace(scan_layers=True))
  (v_off, out_off), g_off = loss_and_grads(cfg.replace(scan_layers=False))
  _close((v_on, out_on), (v_off, out_off))
  assert jax.tree.structure(g_on) == jax.tree.structure(params)  # the per-layer tree, as checkpoints hold it
  _close(g_on, g_off)
  assert float(loop.flat_norm(g_on)) > 0


@pytest.mark.parametrize("fname", ["reference.npz", "vit_gpu_run3.npz"])
def test_shipped_checkpoints_load_and_predict_the_same_scanned(fname):
  path = os.path.join(_CKPTS, fname)
  if not os.path.exists(path):
    pytest.skip(f"{fname} not shipped")
  params, cfg, _ = policies.load_checkpoint(path)
  cfg = cfg.replace(compute_dtype="float32", attention="einsum")
  B, K, S = 2, cfg.n_views, cfg.image_size
  rng = np.random.default_rng(0)
  slot_mask = np.zeros((B, 80), bool)
  slot_mask[:, [0, 1, 2, 3, 4, 5, 6, 20]] = True
  obs = dict(rgb=jnp.asarray(rng.integers(0, 256, (B, K, S, S, 3)), jnp.uint8), view_mask=jnp.ones((B, K), bool),
             text=jnp.asarray(rng.integers(97, 123, (B, cfg.text_len)), jnp.uint8),
             text_mask=jnp.ones((B, cfg.text_len), bool), proprio=jnp.asarray(rng.normal(size=(B, 80)) * 0.1),
             proprio_mask=jnp.asarray(slot_mask), T_base_cam=jnp.broadcast_to(jnp.eye(4), (B, 4, 4)),
             J=jnp.asarray(rng.normal(size=(B, 2, 9, 80)) * 0.1), slot_mask=jnp.asarray(slot_mask))

  def run(c):
    return jax.jit(lambda p, o: model.predict(p, c, **o))(params, obs)

  _close(run(cfg.replace(scan_layers=True)), run(cfg.replace(scan_layers=False)))
