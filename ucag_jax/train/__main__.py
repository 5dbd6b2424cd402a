"""``python -m ucag_jax.train --stage N --config tiny|base [--fresh] [key=value ...]``.

Trains stage N of the three-stage recipe (and, first, any earlier stage whose
finished checkpoint is missing; the default data is generated if missing).
Overrides: ``steps=50 lr_action=1e-3 batch_size=8`` (train), ``width=64`` or
``policy.width=64`` (PolicyConfig), ``data.colour_jitter=0`` (LoaderConfig).
They apply to every stage this command trains. See ``ucag_jax.train.stages``.
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.train", description=__doc__.split("\n\n")[1])
  ap.add_argument("--stage", type=int, default=1, choices=(0, 1, 2, 3),
                  help="stage to train (default 1; 0 = grounding pre-training on reset-only renders)")
  ap.add_argument("--config", default="tiny", help="policy preset: tiny (CPU) or base (GPU)")
  ap.add_argument("--fresh", action="store_true", help="retrain this stage (moves its old run to <dir>.prev)")
  ap.add_argument("--no-progress", action="store_true", help="no progress bar")
  ap.add_argument("--no-tensorboard", action="store_true", help="CSV log only")
  ap.add_argument("overrides", nargs="*", metavar="key=value")
  args = ap.parse_intermixed_args(argv)

  from ucag_jax.train import sharding  # noqa: PLC0415
  sharding.maybe_init_distributed()  # before anything else touches JAX
  from ucag_jax import _jaxcache  # noqa: PLC0415
  _jaxcache.configure()  # $JAX_COMPILATION_CACHE_DIR, small programs too
  from ucag_jax.train import checkpoint, loop, stages  # noqa: PLC0415

  try:  # configuration mistakes: one line, no traceback
    cfg = stages.parse_overrides(stages.TrainConfig(stage=args.stage, config=args.config), args.overrides)
    cfg.resolved().optim_config()
    cfg.loader_config()
  except ValueError as e:
    print(f"[train] error: {e}", file=sys.stderr)
    return 2
  try:
    path = stages.run_stage(cfg, fresh=args.fresh, progress=not args.no_progress,
                            tensorboard=not args.no_tensorboard)
  except loop.TimeLimitReached as e:
    print(f"[train] {e}", file=sys.stderr)
    return 3
  except (FileNotFoundError, checkpoint.CheckpointError, loop.DivergenceError) as e:
    print(f"[train] error: {e}", file=sys.stderr)
    return 1
  print(path)
  return 0


if __name__ == "__main__":
  sys.exit(main())
