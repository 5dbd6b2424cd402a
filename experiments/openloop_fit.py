"""How well a checkpoint's chunks fit demonstrations, open loop, against the baselines that matter.

  python experiments/openloop_fit.py CKPT DATA_ROOT [--batches 4] [--batch 64] [--first 5]

For batches of the store's samples (no augmentation), per domain and command block (arm joints:
``left_arm``/``right_arm``/``waist``; hands: ``left_hand``/``right_hand``), the mean |error| in
radians (metres for prismatic fingers) of the first ``--first`` steps of the chunk (the steps
the closed loop executes) against the demonstration's commands, for:

* ``learned``: the checkpoint's command chunk (stage-3 path: motion head → translator);
* ``analytic(g_pred)``: the checkpoint's motion ``g`` through ``ucag_jax.translate``;
* ``analytic(g_true)``: the demonstration's own ``g`` through ``ucag_jax.translate`` (what a
  perfect motion head gives the analytic translator);
* ``hold``: the current joint state repeated (a policy that does nothing).

A learned chunk no better than ``hold`` means the translator has not learned the task's motion
yet, whatever its training loss; the motion error ``geo`` is printed beside it.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax import translation
from ucag_jax.data import loader as loader_lib
from ucag_jax.data import schema
from ucag_jax.eval import policies
from ucag_jax.policy import model as model_lib
from ucag_jax.sim import scenes
from ucag_jax.train import losses

#: The embodiment whose robot geometry (hand maps, limits) translates a domain's samples.
DOMAIN_ROBOT = {"single_arm": "panda", "bimanual": "aloha", "humanoid": "gr1"}
BLOCKS = {"arm": ("left_arm", "right_arm", "waist"), "hand": ("left_hand", "right_hand")}


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("ckpt")
  ap.add_argument("data")
  ap.add_argument("--batches", type=int, default=4)
  ap.add_argument("--batch", type=int, default=64)
  ap.add_argument("--first", type=int, default=5, help="chunk steps compared (the closed loop's k)")
  ap.add_argument("--seed", type=int, default=0)
  a = ap.parse_args(argv)
  params, cfg, path = policies.load_checkpoint(a.ckpt)
  params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
  lc = loader_lib.LoaderConfig(batch_size=a.batch, n_views=cfg.n_views, image_size=cfg.image_size,
                               colour_jitter=0.0, paraphrase_prob=0.0)
  ld = loader_lib.Loader(a.data, lc, seed=a.seed)
  apply = jax.jit(lambda p, b: model_lib.policy_apply(p, b, cfg, stage=3))
  robots = {d: scenes.get_scene(e).robot_geometry() for d, e in DOMAIN_ROBOT.items()}
  tr = {d: jax.jit(jax.vmap(lambda g, s, T, J, r=r: translation.translate(g, (s, r.command_mask), T, J, robot=r)[0]))
        for d, r in robots.items()}
  sums: dict = {}
  geo = [0.0, 0.0]
  for i in range(a.batches):
    b = ld.batch(10_000 * a.seed + i)
    out = apply(params, b)
    masks = losses.loss_masks(b)
    gm = np.asarray(masks["geo"])
    geo[0] += float(np.abs(np.asarray(out["g_pred"]) - np.asarray(b.g))[gm].sum())
    geo[1] += float(gm.sum())
    cm = np.asarray(masks["cmd"]).copy()
    cm[:, a.first:] = False
    dom = np.asarray(b.domain)
    for d in DOMAIN_ROBOT:
      sel = dom == schema.DOMAINS.index(d)
      if not sel.any():
        continue
      args = [jnp.asarray(x)[sel] for x in (b.state, b.T_base_cam, b.J)]
      tgt = np.asarray(b.cmd)[sel]
      preds = {
          "learned": np.asarray(out["cmd_pred"])[sel],
          "analytic(g_pred)": np.asarray(tr[d](out["g_pred"][sel], *args)),
          "analytic(g_true)": np.asarray(tr[d](jnp.asarray(b.g)[sel], *args)),
          "hold": np.broadcast_to(np.asarray(b.state)[sel][:, None, :], tgt.shape),
      }
      for blk, names in BLOCKS.items():
        m = cm[sel] & layout.command_block_mask(names)
        if not m.any():
          continue
        for k, p in preds.items():
          s = sums.setdefault((d, blk, k), [0.0, 0])
          s[0] += float(np.abs(p - tgt)[m].sum())
          s[1] += int(m.sum())
  print(f"checkpoint {path}  ({cfg.name}, prior={cfg.prior}); data {a.data}; {a.batches} x {a.batch} samples; "
        f"first {a.first} chunk steps")
  print(f"motion L1 (all steps, masked): {geo[0] / max(1.0, geo[1]):.4f}\n")
  print("| domain | block | learned | analytic(g_pred) | analytic(g_true) | hold | elements |")
  print("|---|---|---:|---:|---:|---:|---:|")
  for d in DOMAIN_ROBOT:
    for blk in BLOCKS:
      if (d, blk, "hold") not in sums:
        continue
      row = [sums[(d, blk, k)][0] / sums[(d, blk, k)][1] for k in ("learned", "analytic(g_pred)",
                                                                   "analytic(g_true)", "hold")]
      print(f"| {d} | {blk} | " + " | ".join(f"{v:.4f}" for v in row) + f" | {sums[(d, blk, 'hold')][1]} |")


if __name__ == "__main__":
  main()
