"""``python -m ucag_jax.train.export RUN_OR_CKPT OUT.npz``: a training checkpoint → a shippable file.

Reads the newest ``step_*.npz`` of a run directory (or the file given), and
writes its params only, in bfloat16 by default (:func:`checkpoint.export_params`),
with the run's config and data statistics and the cumulative record of what the
params have seen across runs (``extra["cumulative"]``: updates, demonstrations,
store shards, seed ranges; :func:`checkpoint.cumulative`), so that
``ucag_jax.eval.policies.load_checkpoint(OUT)`` restores a ready policy. Prints
the file's size; refuses to overwrite the source.

::

  python -m ucag_jax.train.export runs/train/stage3 assets/checkpoints/reference.npz
"""

from __future__ import annotations

import argparse
import os
import sys


def export(src: str, out: str, dtype: str = "bfloat16", eval_mode: str = "", why: str = "") -> str:
  """Export ``src`` (a run directory or ``*.npz``) to ``out``; returns ``out``.

  ``eval_mode`` ("learned" / "analytic", with a one-line ``why``) is recorded as
  ``config["eval_mode"]``: the mode ``python -m ucag_jax.eval`` uses by default.
  """
  from ucag_jax.eval import policies  # noqa: PLC0415
  if eval_mode and eval_mode not in policies.MODES:
    raise ValueError(f"eval_mode must be one of {policies.MODES}, got {eval_mode!r}")
  import jax.numpy as jnp  # noqa: PLC0415

  from ucag_jax.train import checkpoint as ckpt_lib  # noqa: PLC0415
  path = ckpt_lib.require_latest(src) if os.path.isdir(src) else src
  if os.path.abspath(path) == os.path.abspath(out):
    raise ValueError(f"refusing to overwrite the source checkpoint {path}")
  ck = ckpt_lib.restore(path)
  config = dict(ck.config or {})
  config["exported_from"] = path
  if eval_mode:
    config["eval_mode"] = {"mode": eval_mode, "why": why}
  total = {k: v for k, v in ckpt_lib.cumulative(ck).items() if k != "checkpoint"}
  return ckpt_lib.export_params(out, ck.params, step=ck.step, config=config, data_stats=ck.data_stats,
                                dtype=jnp.dtype(dtype), extra={"cumulative": total})


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.train.export", description=__doc__.split("\n\n")[0])
  ap.add_argument("src", help="a run directory (its newest step_*.npz) or a checkpoint file")
  ap.add_argument("out", help="the *.npz to write")
  ap.add_argument("--dtype", default="bfloat16", choices=("bfloat16", "float32"))
  ap.add_argument("--eval-mode", default="", choices=("", "learned", "analytic"),
                  help="record the mode eval uses by default for this file")
  ap.add_argument("--why", default="", help="one line: why that mode (recorded with it)")
  a = ap.parse_args(argv)
  from ucag_jax.train import checkpoint as ckpt_lib  # noqa: PLC0415
  try:
    out = export(a.src, a.out, a.dtype, a.eval_mode, a.why)
  except (FileNotFoundError, ValueError, ckpt_lib.CheckpointError) as e:
    print(f"[export] error: {e}", file=sys.stderr)
    return 1
  total = ckpt_lib.cumulative(out)
  print(f"{out}: {os.path.getsize(out) / 1e6:.1f} MB ({a.dtype}); its params have seen {total['updates']} "
        f"updates, {total['episodes']} demonstrations, {len(total['shards'])} store shards over "
        f"{len(total['runs'])} run(s)" + ("" if total["complete"] else " (earlier runs unrecorded)"))
  return 0


if __name__ == "__main__":
  sys.exit(main())
