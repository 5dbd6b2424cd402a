"""A process that starts a ParallelLoader, writes its workers' pids and waits to be killed
(``test_loader.test_a_loader_worker_exits_when_its_parent_is_killed``)."""

import time


def start(root: str, pids_path: str, image_size: int) -> None:
  from ucag_jax.data import loader, prefetch
  cfg = loader.LoaderConfig(batch_size=2, n_views=2, image_size=image_size, colour_jitter=0.0,
                            paraphrase_prob=0.0, view_aug_prob=0.0, shift_px=0)
  par = prefetch.ParallelLoader(root, cfg, seed=0, workers=2, ahead=2)
  par.batch(0)
  pids = sorted(par._pool._processes)
  with open(pids_path, "w") as f:
    f.write(" ".join(map(str, pids)) + "\n")
  time.sleep(600)
