"""The shipped checkpoint (``assets/checkpoints/reference.npz``, float32 on disk; bfloat16 files load
as float32 too) loads with its config as the README shows, and predicts finite motion and commands of the
documented shapes."""

import os

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax.eval import policies
from ucag_jax.policy import model

_PATH = os.path.join(os.path.dirname(__file__), "..", "assets", "checkpoints", "reference.npz")


def test_shipped_checkpoint_loads_and_predicts():
  assert os.path.getsize(_PATH) <= 16 * 10**6  # one shippable file
  params, cfg, _ = policies.load_checkpoint(_PATH)
  B, K, S = 1, cfg.n_views, cfg.image_size
  slot_mask = np.zeros((B, 80), bool)
  slot_mask[:, [0, 1, 2, 3, 4, 5, 6, 20]] = True  # panda: arm 0-6, gripper 20
  g, u = jax.jit(lambda p, **x: model.predict(p, cfg, **x))(
      params, rgb=jnp.zeros((B, K, S, S, 3), jnp.uint8), view_mask=jnp.ones((B, K), bool),
      text=jnp.zeros((B, cfg.text_len), jnp.uint8), text_mask=jnp.ones((B, cfg.text_len), bool),
      proprio=jnp.zeros((B, 80)), proprio_mask=jnp.asarray(slot_mask), T_base_cam=jnp.eye(4)[None],
      J=jnp.zeros((B, 2, 9, 80)), slot_mask=jnp.asarray(slot_mask))
  assert g.shape == (B, cfg.horizon, 30) and u.shape == (B, cfg.horizon, 80)
  assert np.isfinite(np.asarray(g)).all() and np.isfinite(np.asarray(u)).all()
  assert not np.asarray(u)[:, :, ~slot_mask[0]].any()  # zero outside the embodiment's slots


def test_shipped_checkpoint_looks_at_the_named_cube():
  """Its grounding head finds the named cube on unseen pick_cube layouts (a learning threshold),
  and the checkpoint records the eval mode it works in."""
  from ucag_jax.data import grounding
  from ucag_jax.eval import policies, probe
  from ucag_jax.train import checkpoint as ckpt
  params, cfg, _ = policies.load_checkpoint(_PATH)
  assert ckpt.read_meta(_PATH)["config"]["eval_mode"]["mode"] in ("learned", "analytic")
  rep = probe.grounding_report(params, cfg, ["panda"], n_per_task=8, seed_base=grounding.HELDOUT_SEED_BASE + 777,
                               cache_dir=None, tasks=["pick_cube"])
  s = rep["panda"]["pick_cube"]
  assert s["n"] == 8 and s["err_m_mean"] < 0.06 and s["right_object"] >= 0.75, s
