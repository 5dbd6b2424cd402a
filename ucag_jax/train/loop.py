"""The training loop: one pure jitted step, and a host loop that logs, saves and resumes.

:func:`make_train_step` turns any ``loss_fn(params, batch, key) -> (loss,
metrics)`` and an optax transformation into ``train_step(state, batch) ->
(state, metrics)``: jitted, the state donated, the batch split over the
mesh's ``"data"`` axis and params replicated. The step key is
``fold_in(state.key, state.step)``, and the batch of step ``i`` is
``loader.batch(i)``, so a run is a pure function of (params₀, seed, key) and
resuming from a checkpoint reproduces the uninterrupted run exactly.

NaN/inf guard: when the loss or the (trainable) gradient norm is not finite
the update is skipped (params and optimiser state kept, the step counter
still advances so the next batch is the next one), ``metrics["skipped"]`` is
1, and :func:`fit` stops with :class:`DivergenceError` after
``max_bad_steps`` consecutive skips. (A skipped step does not advance the
optimiser's own count, so the learning-rate schedule lags by the number of
skips; the logged ``lr_*`` is the schedule at the loop's step.)

:func:`fit` writes ``<run_dir>/log.csv`` (one row per ``log_every`` steps:
window means of the metrics), TensorBoard events under ``<run_dir>/tb``
(tensorboardX, which brax installs; skipped with a message if missing),
checkpoints ``<run_dir>/step_*.npz`` every ``ckpt_every`` steps and at the
end (atomic, last ``keep``), and shows a tqdm progress bar with ETA. Only
process 0 writes. Each checkpoint holds the loader's statistics as they are
when it is written (a growing store's history with them, so a resumed loader
replays it) and the cumulative record of what its parameters have seen across
runs (``extra["cumulative"]``, :func:`checkpoint.accumulate`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import sys
import time
from typing import Any, Callable, Mapping, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ucag_jax import _pytree
from ucag_jax.train import checkpoint as ckpt_lib
from ucag_jax.train import sharding as shard_lib

LossFn = Callable[[Any, Any, jax.Array], tuple[jax.Array, Mapping[str, jax.Array]]]


class TimeLimitReached(RuntimeError):
  """A stage stopped at ``time_limit_s`` before a later stage could start (resume by rerunning)."""


class DivergenceError(RuntimeError):
  """Training stopped: loss or gradients were non-finite for too many consecutive steps."""


@_pytree.dataclass
class TrainState:
  """What a training step carries from one step to the next.

  Attributes:
    params: the parameter pytree.
    opt_state: the optax state of ``params``.
    step: ``()`` int32, the step about to run (= number of steps taken).
    key: ``(2,)`` uint32 base PRNG key of the run; step ``i`` uses
      ``fold_in(key, i)``.
  """

  params: Any
  opt_state: Any
  step: jax.Array
  key: jax.Array


def init_state(params: Any, optimizer: optax.GradientTransformation, key: jax.Array,
               step: int = 0) -> TrainState:
  """A fresh :class:`TrainState` (optimiser initialised on ``params``)."""
  key = jnp.asarray(key)
  if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
    key = jax.random.key_data(key)
  if key.shape != (2,) or key.dtype != jnp.uint32:
    raise ValueError(f"key must be a raw (2,) uint32 PRNG key (jax.random.PRNGKey), got {key.shape} "
                     f"{key.dtype}")
  return TrainState(params=params, opt_state=optimizer.init(params),
                    step=jnp.asarray(step, jnp.int32), key=key)


def flat_norm(tree: Any) -> jax.Array:
  """``()`` float32 global L2 norm of every leaf of ``tree``.

  Through one concatenated vector: XLA:CPU compiles a per-leaf norm whose
  result feeds every leaf extremely slowly (~100 s for ~120 leaves).
  """
  leaves = [jnp.ravel(x).astype(jnp.float32) for x in jax.tree_util.tree_leaves(tree)]
  if not leaves:
    return jnp.zeros((), jnp.float32)
  return jnp.sqrt(jnp.sum(jnp.square(jnp.concatenate(leaves))))


def make_train_step(loss_fn: LossFn, optimizer: optax.GradientTransformation, *,
                    trainable: Any = None, lr_schedules: Optional[Mapping[str, optax.Schedule]] = None,
                    mesh: Optional[jax.sharding.Mesh] = None, donate: bool = True,
                    ) -> Callable[[TrainState, Any], tuple[TrainState, dict]]:
  """Build the jitted ``train_step(state, batch) -> (state, metrics)``.

  Args:
    loss_fn: ``(params, batch, key) -> (loss (), metrics {name: ()})``.
    optimizer: e.g. ``OptimConfig.create(params, trainable_groups)``.
    trainable: pytree of Python bools with the structure of params (see
      ``optim.trainable_mask``); gradients of False leaves are replaced by
      zeros before the norm and the finiteness check (and XLA then never
      computes them). None: everything trains.
    lr_schedules: ``{group: schedule}`` logged as ``lr_<group>`` at the step.
    mesh: data-parallel mesh (:func:`sharding.make_mesh`); None: default device.
    donate: donate the input state's buffers (do not reuse it after the call).

  Returns:
    ``train_step``; metrics hold ``loss``, the loss_fn's metrics,
    ``grad_norm`` (trainable, before clipping), ``skipped`` (0/1) and ``lr_*``.
  """
  lr_schedules = dict(lr_schedules or {})

  def step_fn(state: TrainState, batch) -> tuple[TrainState, dict]:
    key = jax.random.fold_in(state.key, state.step)
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params, batch, key)
    if trainable is not None:
      grads = jax.tree_util.tree_map(lambda g, t: g if t else jnp.zeros_like(g), grads, trainable)
    grad_norm = flat_norm(grads)
    ok = jnp.isfinite(loss) & jnp.isfinite(grad_norm)

    def apply(_):
      updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
      return optax.apply_updates(state.params, updates), opt_state

    # One scalar branch, not a select per leaf: a bad step keeps params and moments as they were.
    params, opt_state = jax.lax.cond(ok, apply, lambda _: (state.params, state.opt_state), None)
    new_state = state.replace(params=params, opt_state=opt_state, step=state.step + 1)
    metrics = {"loss": loss, **dict(aux), "grad_norm": grad_norm,
               "skipped": 1 - ok.astype(jnp.int32)}
    for g, sched in lr_schedules.items():
      metrics[f"lr_{g}"] = jnp.asarray(sched(state.step), jnp.float32)
    return new_state, metrics

  kw: dict[str, Any] = {"donate_argnums": (0,) if donate else ()}
  if mesh is not None:
    rep, data = shard_lib.replicated(mesh), shard_lib.batch_sharding(mesh)
    kw.update(in_shardings=(rep, data), out_shardings=(rep, rep))
  return jax.jit(step_fn, **kw)


# ----------------------------------------------------------------------------- host loop


@dataclasses.dataclass(frozen=True)
class FitConfig:
  """How :func:`fit` runs (host-side; nothing here enters a traced function).

  Attributes:
    name: run name; outputs go to ``<run_root>/<name>/``.
    steps: train until the state's step reaches this.
    run_root: parent of run directories.
    log_every: steps per CSV / TensorBoard row (window means).
    ckpt_every: steps between checkpoints (0: only at the end).
    keep: checkpoints kept (newest).
    max_bad_steps: consecutive skipped (non-finite) steps before stopping.
    resume: continue from the newest checkpoint in the run directory.
    progress: show a progress bar.
    tensorboard: write TensorBoard events (if tensorboardX is installed).
    time_limit_s: after this many seconds of this call, write a checkpoint and
      return early (``FitResult.stopped_early``); 0: no limit. Calling again
      resumes exactly.
  """

  name: str = "run"
  steps: int = 100
  run_root: str = "runs/train"
  log_every: int = 10
  ckpt_every: int = 500
  keep: int = 3
  max_bad_steps: int = 5
  resume: bool = True
  progress: bool = True
  tensorboard: bool = True
  time_limit_s: float = 0.0
  eval_every: int = 0

  def __post_init__(self):
    if self.eval_every < 0:
      raise ValueError(f"FitConfig: eval_every must be >= 0 (0: never), got {self.eval_every}")
    if self.time_limit_s < 0:
      raise ValueError(f"FitConfig: time_limit_s must be >= 0 (0: no limit), got {self.time_limit_s}")
    if self.steps < 0 or self.log_every < 1 or self.ckpt_every < 0 or self.keep < 1 or self.max_bad_steps < 1:
      raise ValueError(f"FitConfig: need steps >= 0, log_every >= 1, ckpt_every >= 0, keep >= 1, "
                       f"max_bad_steps >= 1; got {self}")

  @property
  def run_dir(self) -> str:
    return os.path.join(self.run_root, self.name)


@dataclasses.dataclass
class FitResult:
  """What :func:`fit` returns.

  Attributes:
    state: the final :class:`TrainState` (on the devices).
    history: ``{metric: [value per step run in this call]}`` plus ``"step"``.
    checkpoint: path of the last checkpoint written (or restored, if nothing ran).
    run_dir: where the logs are.
    skipped_total: non-finite steps skipped over the whole run (resumes included).
    stopped_early: the time limit ended this call before ``steps``.
  """

  state: TrainState
  history: dict[str, list]
  checkpoint: Optional[str]
  run_dir: str
  skipped_total: int
  stopped_early: bool = False

  @property
  def step(self) -> int:
    """The state's step (steps done over the whole run)."""
    return int(shard_lib.to_host(self.state.step))


class _Progress:
  """A tqdm progress bar with ETA on stderr (tqdm is a pinned dependency); nothing when disabled."""

  def __init__(self, start: int, total: int, enabled: bool, desc: str):
    self.bar = None
    if enabled:
      import tqdm  # noqa: PLC0415
      self.bar = tqdm.tqdm(total=total, initial=start, desc=desc, dynamic_ncols=True, file=sys.stderr)

  def update(self, step: int, loss: float):
    if self.bar is not None:
      self.bar.update(step - self.bar.n)
      self.bar.set_postfix(loss=f"{loss:.4g}", refresh=False)

  def close(self):
    if self.bar is not None:
      self.bar.close()


def _column_order(row: Mapping[str, Any]) -> list[str]:
  """step, loss, loss terms, per-group terms (``a/b``), counts, then optimiser/throughput columns."""
  tail = ("lr_", "grad_norm", "skipped", "samples_per_s")
  def rank(k):
    if k == "step":
      return (0, k)
    if k == "loss":
      return (1, k)
    if k.startswith(tail):
      return (5, k)
    if k.startswith("count_"):
      return (4, k)
    return (3 if "/" in k else 2, k)
  return sorted(row, key=rank)


class _Logger:
  """CSV rows plus TensorBoard scalars (process 0 only)."""

  def __init__(self, run_dir: str, start_step: int, tensorboard: bool):
    self.path = os.path.join(run_dir, "log.csv")
    self.active = jax.process_index() == 0
    self.fields: Optional[list[str]] = None
    self.tb = None
    if not self.active:
      return
    os.makedirs(run_dir, exist_ok=True)
    if os.path.exists(self.path):  # keep rows before the resumed step (drop a crashed tail)
      with open(self.path, newline="") as f:
        rows = list(csv.DictReader(f))
      if rows:
        self.fields = list(rows[0].keys())
        with open(self.path, "w", newline="") as f:
          w = csv.DictWriter(f, self.fields)
          w.writeheader()
          w.writerows(r for r in rows if r.get("step", "").isdigit() and int(r["step"]) <= start_step)
    if tensorboard:
      try:
        from tensorboardX import SummaryWriter  # noqa: PLC0415
        self.tb = SummaryWriter(logdir=os.path.join(run_dir, "tb"), purge_step=start_step + 1)
      except ImportError:
        print("[train] tensorboardX is not installed: logging to CSV only", file=sys.stderr)

  def write(self, step: int, row: Mapping[str, float]):
    if not self.active:
      return
    row = {"step": step, **row}
    new = self.fields is None or not os.path.exists(self.path)
    if self.fields is None:
      self.fields = _column_order(row)
    with open(self.path, "a", newline="") as f:
      w = csv.DictWriter(f, self.fields, extrasaction="ignore", restval="")
      if new:
        w.writeheader()
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    if self.tb is not None:
      for k, v in row.items():
        if k != "step" and math.isfinite(v):  # NaN: a per-domain loss with no samples in the window
          self.tb.add_scalar(f"train/{k}", v, step)
      self.tb.flush()

  def close(self):
    if self.tb is not None:
      self.tb.close()


class _HeldoutLog:
  """``<run_dir>/heldout.csv``: one row per evaluation (columns fixed by the first row; a resumed
  run keeps the rows up to its start step)."""

  def __init__(self, run_dir: str, start_step: int):
    self.path = os.path.join(run_dir, "heldout.csv")
    self.active = jax.process_index() == 0
    self.fields = None
    if self.active and os.path.exists(self.path):
      with open(self.path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("step", "").isdigit() and int(r["step"]) <= start_step]
      if rows:
        self.fields = list(rows[0].keys())
        with open(self.path, "w", newline="") as f:
          w = csv.DictWriter(f, self.fields)
          w.writeheader()
          w.writerows(rows)
      else:
        os.remove(self.path)

  def write(self, step: int, row: Mapping[str, float]):
    if not self.active:
      return
    row = {"step": step, **row}
    new = not os.path.exists(self.path)
    if self.fields is None or new:
      self.fields = list(row)
    os.makedirs(os.path.dirname(self.path), exist_ok=True)
    with open(self.path, "a", newline="") as f:
      w = csv.DictWriter(f, self.fields, extrasaction="ignore", restval="")
      if new:
        w.writeheader()
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def _window_means(window: list[dict[str, float]]) -> dict[str, float]:
  """Mean of each metric over the logging window; a metric ``m`` with a ``count_m`` is weighted by it
  (per-domain losses of batches without that domain do not dilute the mean; no samples → NaN)."""
  row = {}
  for k in window[-1]:
    vals = np.array([w[k] for w in window if k in w])
    cnt = np.array([w.get(f"count_{k}", 1.0) for w in window if k in w])
    if f"count_{k}" in window[-1]:
      row[k] = float((vals * cnt).sum() / cnt.sum()) if cnt.sum() > 0 else math.nan
    else:
      row[k] = float(vals.mean())
  return row


def _scalar_metrics(m: Mapping[str, Any]) -> dict[str, float]:
  return {k: float(v) for k, v in m.items() if np.ndim(v) == 0}


def fit(loss_fn: LossFn, params: Any, optimizer: optax.GradientTransformation, loader: Any,
        cfg: FitConfig, *, key: jax.Array, trainable: Any = None,
        lr_schedules: Optional[Mapping[str, optax.Schedule]] = None,
        mesh: Optional[jax.sharding.Mesh] = None, config: Any = None,
        eval_fn: Optional[Callable[[Any], Mapping[str, float]]] = None,
        lineage: Optional[Mapping] = None) -> FitResult:
  """Train ``params`` on ``loader.batch(step)`` until step ``cfg.steps``; resume if a checkpoint exists.

  With ``eval_fn`` (``params -> {name: float}``, e.g. held-out metrics) and
  ``cfg.eval_every``, it runs every that many steps and at the end; its rows
  go to ``<run_dir>/heldout.csv`` (and TensorBoard under ``heldout/``).

  Args:
    loss_fn: ``(params, batch, key) -> (loss, metrics)``.
    params: initial parameters (ignored when resuming: the checkpoint's are used).
    optimizer: the optax transformation.
    loader: an object with ``batch(step) -> Batch`` (pure in ``step``) and,
      optionally, ``stats`` (read at each save and saved with the checkpoint).
    cfg: :class:`FitConfig`.
    key: the run's base PRNG key (raw ``(2,)`` uint32).
    trainable: see :func:`make_train_step`.
    lr_schedules: ``{group: schedule}`` to log.
    mesh: data-parallel mesh; default :func:`sharding.make_mesh` over all devices.
    config: JSON-able run config saved with checkpoints.
    lineage: the cumulative record (:func:`checkpoint.cumulative`) of the
      checkpoint whose params start this run (None: a fresh init); each
      checkpoint records it plus this run. A resumed run keeps the one its
      checkpoint recorded.

  Returns:
    A :class:`FitResult`.

  Raises:
    DivergenceError: ``cfg.max_bad_steps`` consecutive non-finite steps.
  """
  mesh = mesh or shard_lib.make_mesh()
  run_dir = cfg.run_dir
  state = init_state(params, optimizer, key)
  skipped_total = 0
  last_ckpt = None
  if cfg.resume and ckpt_lib.latest(run_dir):
    ck = ckpt_lib.restore(run_dir, target_like=state)
    if ck.opt_state is None:
      raise ckpt_lib.CheckpointError(f"{ck.path} holds params only; it cannot resume a run (start a fresh "
                                     "run, or move it out of the run directory)")
    state = TrainState(params=ck.params, opt_state=ck.opt_state, step=jnp.asarray(ck.step, jnp.int32),
                       key=jnp.asarray(ck.key))
    skipped_total = int(ck.extra.get("skipped_total", 0))
    if "parent_cumulative" in ck.extra:
      lineage = ck.extra["parent_cumulative"]
    last_ckpt = ck.path
    print(f"[train] {cfg.name}: resuming from {ck.path} (step {ck.step})", file=sys.stderr)
  state = shard_lib.replicate(state, mesh)
  start = int(shard_lib.to_host(state.step))
  if start >= cfg.steps:
    print(f"[train] {cfg.name}: already at step {start} >= {cfg.steps}; nothing to do", file=sys.stderr)
    return FitResult(state, {"step": []}, last_ckpt, run_dir, skipped_total)

  step_fn = make_train_step(loss_fn, optimizer, trainable=trainable, lr_schedules=lr_schedules, mesh=mesh)

  batch_size = 0  # of this run's batches (fixed-shape): the cumulative record's samples

  def save(st: TrainState) -> str:
    step = int(shard_lib.to_host(st.step))
    stats = getattr(loader, "stats", None)  # now: a growing store's history grows during the run
    run = ckpt_lib.run_record(name=cfg.name, run_dir=run_dir, updates=step, batch_size=batch_size,
                              data_stats=stats, parent=lineage)
    extra = {"skipped_total": skipped_total, "name": cfg.name, "parent_cumulative": lineage,
             "cumulative": ckpt_lib.accumulate(lineage, run)}
    return ckpt_lib.save(run_dir, st.params, step=step, opt_state=st.opt_state, key=st.key, config=config,
                         data_stats=stats, extra=extra, keep=cfg.keep)

  logger = _Logger(run_dir, start, cfg.tensorboard)
  progress = _Progress(start, cfg.steps, cfg.progress and jax.process_index() == 0, cfg.name)
  history: dict[str, list] = {"step": []}
  window: list[dict[str, float]] = []
  consecutive = 0
  t_window, n_window = time.time(), 0
  pending: Optional[tuple[int, Any, int]] = None  # (step, device metrics, batch size)

  def consume(step: int, metrics_dev: Any, bsize: int):
    """Host side of one finished step: history, guard, logging, checkpointing."""
    nonlocal consecutive, skipped_total, t_window, n_window, last_ckpt
    m = _scalar_metrics(shard_lib.to_host(metrics_dev))
    history["step"].append(step)
    for k, v in m.items():
      history.setdefault(k, []).append(v)
    bad = int(m.get("skipped", 0)) > 0
    skipped_total += int(bad)
    consecutive = consecutive + 1 if bad else 0
    window.append(m)
    n_window += bsize
    done = step + 1
    progress.update(done, m["loss"])
    if consecutive >= cfg.max_bad_steps:
      raise DivergenceError(
          f"{cfg.name}: loss or gradients were non-finite for {consecutive} consecutive steps "
          f"(steps {step - consecutive + 1}..{step}, last loss {m['loss']}); the updates were skipped, "
          f"so the last good params are those of step {step - consecutive + 1}"
          + (f" (last checkpoint {last_ckpt})" if last_ckpt else "")
          + ". Lower the learning rates, check the data (batch of step i = loader.batch(i)), "
          "or raise max_bad_steps.")
    if done % cfg.log_every == 0 or done == cfg.steps:
      dt = max(time.time() - t_window, 1e-9)
      row = _window_means(window)
      row["skipped"] = float(sum(w.get("skipped", 0) for w in window))
      row["skipped_total"] = skipped_total
      row["samples_per_s"] = n_window / dt
      logger.write(done, row)
      window.clear()
      t_window, n_window = time.time(), 0

  heldout = _HeldoutLog(run_dir, start) if eval_fn is not None and cfg.eval_every else None

  def evaluate(st: TrainState, done: int):
    if heldout is None:
      return
    m = {k: float(v) for k, v in eval_fn(shard_lib.to_host(st.params)).items()}
    heldout.write(done, m)
    print(f"[train] {cfg.name} step {done} held-out: "
          + ", ".join(f"{k} {v:.4g}" for k, v in m.items()), file=sys.stderr, flush=True)

  t_start = time.time()
  stopped_early = False
  try:
    for i in range(start, cfg.steps):
      batch = loader.batch(i)
      bsize = int(np.shape(jax.tree_util.tree_leaves(batch)[0])[0])
      batch_size = batch_size or bsize
      state, metrics = step_fn(state, shard_lib.shard_batch(batch, mesh))
      if pending is not None:  # read step i-1's metrics while step i runs
        consume(*pending)
      pending = (i, metrics, bsize)
      done = i + 1
      if heldout is not None and done % cfg.eval_every == 0 and done != cfg.steps:
        evaluate(state, done)
      if cfg.ckpt_every and done % cfg.ckpt_every == 0 and done != cfg.steps:
        consume(*pending)
        pending = None
        last_ckpt = save(state)
      if cfg.time_limit_s and done < cfg.steps and time.time() - t_start >= cfg.time_limit_s:
        stopped_early = True
        print(f"[train] {cfg.name}: time limit {cfg.time_limit_s:g} s reached after step {done} of "
              f"{cfg.steps}; saving a checkpoint to resume from", file=sys.stderr)
        break
    if pending is not None:
      consume(*pending)
      pending = None
    last_ckpt = save(state)
    if not stopped_early:
      evaluate(state, int(shard_lib.to_host(state.step)))
  finally:
    progress.close()
    logger.close()
  return FitResult(state, history, last_ckpt, run_dir, skipped_total, stopped_early)


def read_log(run_dir: str) -> dict[str, np.ndarray]:
  """``{column: values}`` of ``<run_dir>/log.csv`` (empty cells are NaN)."""
  path = os.path.join(run_dir, "log.csv")
  if not os.path.exists(path):
    raise FileNotFoundError(f"no training log at {path}")
  with open(path, newline="") as f:
    rows = list(csv.DictReader(f))
  if not rows:
    return {}
  def num(s):
    try:
      return float(s)
    except (TypeError, ValueError):
      return math.nan
  return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}
