"""Training batches of the real shapes with random contents (benchmarks and smoke runs, no data needed).

Shapes: B batch (the rest: :class:`~ucag_jax.data.schema.Batch`).
"""

from __future__ import annotations

import numpy as np

from ucag_jax import layout
from ucag_jax.data import schema


def random_batch(B: int, cfg, seed: int = 0) -> schema.Batch:
  """A :class:`~ucag_jax.data.schema.Batch` of ``B`` samples for policy config ``cfg`` (its views, image
  side and horizon) with random contents and realistic masks (panda slots), fixed by ``seed``."""
  rng = np.random.default_rng(seed)
  b = schema.empty_batch(B, cfg.n_views, cfg.image_size, cfg.horizon)
  slots = layout.command_mask("panda")
  fill = {
      "rgb": rng.integers(0, 256, b.rgb.shape, dtype=np.uint8), "view_mask": np.ones(b.view_mask.shape, bool),
      "text": rng.integers(32, 127, b.text.shape, dtype=np.uint8), "text_mask": np.ones(b.text_mask.shape, bool),
      "proprio": rng.normal(size=b.proprio.shape).astype(np.float32) * slots,
      "proprio_mask": np.broadcast_to(slots, b.proprio_mask.shape).copy(),
      "g": rng.normal(scale=0.01, size=b.g.shape).astype(np.float32),
      "g_mask": np.broadcast_to(layout.motion_mask("panda"), b.g_mask.shape).copy(),
      "cmd": rng.normal(size=b.cmd.shape).astype(np.float32) * slots,
      "cmd_mask": np.broadcast_to(slots, b.cmd_mask.shape).copy(),
      "state": rng.normal(size=b.state.shape).astype(np.float32) * slots,
      "T_base_cam": np.broadcast_to(np.eye(4, dtype=np.float32), b.T_base_cam.shape).copy(),
      "J": rng.normal(scale=0.1, size=b.J.shape).astype(np.float32) * slots,
      "geo_valid": np.ones(B, bool), "slot_mask": np.broadcast_to(slots, b.slot_mask.shape).copy(),
      "anchor_px": rng.uniform(size=b.anchor_px.shape).astype(np.float32),
      "anchor_px_mask": np.ones(b.anchor_px_mask.shape, bool), "sample_valid": np.ones(B, bool),
  }
  return b.replace(**fill)
