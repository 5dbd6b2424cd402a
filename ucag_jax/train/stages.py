"""The recipe (paper §3.4, Appendix A.1, plus our grounding stage 0) as runnable stages.

=====  ==========================================  ==========================================
stage  trains (``losses.STAGE_TRAINS``)             starts from
=====  ==========================================  ==========================================
0      backbone, grounding head, on reset-only      fresh ``init_policy``
       renders (:mod:`ucag_jax.data.grounding`)
1      backbone, motion, aux and grounding heads    stage 0's checkpoint (fresh init with
                                                    ``grounding=False``)
2      action head (translator, ground-truth g)    stage 1's checkpoint
3      all jointly (translator on predicted g)     stage 2's checkpoint
=====  ==========================================  ==========================================

Stage 0 renders ``ground_layouts`` fresh layouts of every demonstration task
of each of ``ground_embodiments`` (reset only, no physics rollout; cached
under ``runs/grounding/``) and trains image + instruction → the named
object's pixel and camera-frame position: perception gets thousands of
layouts, which the demonstrations alone cannot give it on a CPU.

Each stage writes to ``<run_root>/stage<N>/`` (default ``runs/train/stage<N>/``):
checkpoints ``step_*.npz``, ``log.csv``, TensorBoard events and ``loss.png``.
Stage N needs stage N−1's *finished* checkpoint; if it is missing or
unfinished, stage N−1 is trained (or resumed) first, saying so, recursively.
The default data mixture is generated first if it is missing
(``ucag_jax.data.generate.ensure_default``). A stage whose own checkpoint is
finished is not retrained (pass ``fresh=True`` / ``--fresh``); an unfinished one
resumes exactly, if the settings match.

The paper's rates (1e-5 backbone, 1e-4 action) are for fine-tuning a
pre-trained VLM; our backbones train from scratch, so the defaults below are
higher. Warmup is the paper's 1,000 steps scaled down to a tenth of short
runs. Optimiser state starts fresh in every stage (only params carry over).

Training that accumulates: ``init_from=CKPT`` starts a stage from another
checkpoint's parameters (e.g. the shipped one) with a fresh optimiser and its
own warm-up, on any store (e.g. demonstrations from new seeds). Every
checkpoint records the cumulative updates, demonstrations, store shards and
seed ranges its parameters have seen over every run they came through
(``extra["cumulative"]``, :mod:`ucag_jax.train.checkpoint`): the starting
checkpoint's record plus this run's. ``docs/training.md`` has the recipe.

A growing store: ``data.reindex_every=N`` re-reads ``data_root`` every N
steps, so shards generators finish while the stage trains join its mixture
(:mod:`ucag_jax.data.growing`); the store history goes into every checkpoint
and a resumed run replays it, so resume stays exact. The default mixture is
then not generated first if the store already has an index (someone is
filling it).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import shutil
import sys
from typing import Any, Optional, Sequence

import jax
import numpy as np

from ucag_jax.train import checkpoint as ckpt_lib
from ucag_jax.train import loop
from ucag_jax.train import optim

STAGES = (0, 1, 2, 3)
DEFAULT_DATA_ROOT = "runs/data/default"  # = ucag_jax.data.generate.DEFAULT_ROOT


@dataclasses.dataclass(frozen=True)
class StageDefaults:
  """Per (stage, policy preset) defaults."""

  steps: int
  lr_backbone: float
  lr_action: float
  batch_size: int
  #: The loader's ``domain_weights`` unless ``data.domain_weights=`` is given (empty: LoaderConfig's).
  domain_weights: tuple = ()


#: ``{(stage, preset): StageDefaults}``. tiny: minutes on 2 CPU cores; base: one GPU.
#: tiny's stages 1-3 draw 80 % of their samples from the single-arm domain: on a CPU the recipe is sized
#: for the single-arm suite (experiments/results/train_stage3_fresh_clone_cpu.md: the default mixture at
#: half single-arm and 1,000 updates gave 2 / 20 on pick_cube); base keeps the loader's mixture.
TINY_DOMAINS = (("single_arm", 0.8), ("bimanual", 0.05), ("humanoid", 0.05), ("human", 0.1))
DEFAULTS = {
    (0, "tiny"): StageDefaults(steps=1000, lr_backbone=2e-3, lr_action=1e-3, batch_size=32),
    (0, "base"): StageDefaults(steps=10_000, lr_backbone=1e-3, lr_action=5e-4, batch_size=256),
    (1, "tiny"): StageDefaults(steps=2000, lr_backbone=1e-3, lr_action=1e-3, batch_size=32,
                               domain_weights=TINY_DOMAINS),
    (2, "tiny"): StageDefaults(steps=300, lr_backbone=3e-4, lr_action=1e-3, batch_size=32,
                               domain_weights=TINY_DOMAINS),
    (3, "tiny"): StageDefaults(steps=300, lr_backbone=1e-4, lr_action=3e-4, batch_size=16,
                               domain_weights=TINY_DOMAINS),
    (1, "base"): StageDefaults(steps=20_000, lr_backbone=2e-4, lr_action=5e-4, batch_size=128),
    (2, "base"): StageDefaults(steps=5_000, lr_backbone=2e-4, lr_action=5e-4, batch_size=256),
    (3, "base"): StageDefaults(steps=5_000, lr_backbone=5e-5, lr_action=1e-4, batch_size=128),
}


_DEFAULTED = ("steps", "lr_backbone", "lr_action", "batch_size")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """Everything one stage run depends on (saved with its checkpoints).

  None fields take the stage/preset default (:data:`DEFAULTS`, warmup =
  min(1000, steps // 10)).

  Attributes:
    stage: 1, 2 or 3.
    config: policy preset (``"tiny"`` / ``"base"``).
    steps, lr_backbone, lr_action, warmup_steps, batch_size: see :data:`DEFAULTS`.
    weight_decay, end_lr, clip: optimiser (paper: end 5e-7, clip 1.0).
    lambda_cmd, aux_weight, ground_weight, goal_weight: loss weights (``losses.stage_loss``;
      goal_weight acts on a policy with ``goal_head``).
    grounding: stage 1 starts from stage 0 (grounding pre-training); False:
      from a fresh init (the ablation).
    ground_embodiments, ground_layouts: stage 0's renders: embodiments, and
      fresh layouts per task of each.
    eval_every: held-out evaluation every this many steps and at the end
      (0: none), written to ``<run_dir>/heldout.csv``: the grounding head on
      ``heldout_renders`` fresh layouts per task of each of
      ``ground_embodiments``; from stage 1 on also the motion head at t = 0 on
      ``heldout_episodes`` expert episodes of ``heldout_task`` (``EMB:TASK``;
      :mod:`ucag_jax.eval.probe`). Seeds no training data uses.
    init_from: a checkpoint (file or stage directory) whose parameters start
      this stage instead of the previous stage's: every leaf with the same path
      and shape is copied, the rest keep the fresh init (both counted in the
      log). E.g. continue the shipped checkpoint, or start a variant from
      another variant's stage 0.
    seed: data order and init.
    log_every, ckpt_every, keep: logging / checkpointing (``loop.FitConfig``).
    data_workers: loader processes building batches ahead
      (:class:`ucag_jax.data.prefetch.ParallelLoader`; 0: in-process; -1,
      the default: one per core but one, at most 4). Same batches either
      way, so it is not part of the run's identity.
    time_limit_s: stop after this many seconds of training with a checkpoint
      (0: no limit); the same command resumes the run exactly.
    run_root: stage directories go under it.
    data_root: episode store (the default one is generated if missing).
    policy: PolicyConfig overrides, ``((field, value), ...)``.
    data: LoaderConfig overrides, ``((field, value), ...)``.
  """

  stage: int = 1
  config: str = "tiny"
  steps: Optional[int] = None
  lr_backbone: Optional[float] = None
  lr_action: Optional[float] = None
  warmup_steps: Optional[int] = None
  batch_size: Optional[int] = None
  weight_decay: float = 1e-4
  end_lr: float = 5e-7
  clip: float = 1.0
  lambda_cmd: float = 1.0
  aux_weight: float = 0.1
  ground_weight: float = 0.5
  goal_weight: float = 0.5
  grounding: bool = True
  ground_embodiments: tuple = ("panda", "aloha", "gr1")
  ground_layouts: int = 600
  init_from: str = ""
  eval_every: int = 500
  heldout_renders: int = 20
  heldout_task: str = "panda:pick_cube"
  heldout_episodes: int = 8
  seed: int = 0
  log_every: int = 10
  ckpt_every: int = 200
  keep: int = 3
  data_workers: int = -1
  time_limit_s: float = 0.0
  run_root: str = "runs/train"
  data_root: str = DEFAULT_DATA_ROOT
  policy: tuple = ()
  data: tuple = ()

  def resolved(self) -> "TrainConfig":
    """A copy with every None field filled from :data:`DEFAULTS`."""
    if self.stage not in STAGES:
      raise ValueError(f"stage must be one of {STAGES}, got {self.stage!r}")
    d = DEFAULTS.get((self.stage, self.config))
    need = [f for f in _DEFAULTED if getattr(self, f) is None]
    if need and d is None:
      known = sorted({c for _, c in DEFAULTS})
      raise ValueError(f"no stage defaults for policy config {self.config!r} (known: {known}); pass "
                       f"{', '.join(f + '=' for f in need)} explicitly")
    fill = {f: getattr(d, f) for f in need}
    out = dataclasses.replace(self, **fill)
    if out.warmup_steps is None:
      out = dataclasses.replace(out, warmup_steps=min(1000, out.steps // 10))
    return out

  def workers(self) -> int:
    """Loader processes: ``data_workers``, or for -1 one per core but one (at most 4)."""
    if self.data_workers >= 0:
      return self.data_workers
    return max(0, min(4, (os.cpu_count() or 1) - 1))

  @property
  def run_dir(self) -> str:
    return os.path.join(self.run_root, f"stage{self.stage}")

  def for_stage(self, stage: int) -> "TrainConfig":
    """The same overrides for another stage (its own defaults where not overridden: call on
    the unresolved config)."""
    return dataclasses.replace(self, stage=stage)

  def optim_config(self) -> optim.OptimConfig:
    c = self.resolved()
    return optim.OptimConfig(lr_backbone=c.lr_backbone, lr_action=c.lr_action, warmup_steps=c.warmup_steps,
                             total_steps=c.steps, end_lr=c.end_lr, weight_decay=c.weight_decay, clip=c.clip)

  def policy_config(self):
    from ucag_jax.policy import config as pconfig  # noqa: PLC0415
    return pconfig.get_config(self.config, **dict(self.policy))

  def loader_config(self):
    from ucag_jax.data import loader as loader_lib  # noqa: PLC0415
    p = self.policy_config()
    c = self.resolved()
    base = dict(batch_size=c.batch_size, n_views=p.n_views, image_size=p.image_size, horizon=p.horizon,
                text_len=p.text_len)
    over = dict(self.data)
    d = DEFAULTS.get((self.stage, self.config))
    if d is not None and d.domain_weights and "domain_weights" not in over:
      over["domain_weights"] = tuple(d.domain_weights)
    clash = sorted(set(over) & set(base))
    if clash:
      raise ValueError(f"data.{clash[0]} is set by the policy config / batch_size; override "
                       f"{'batch_size' if clash[0] == 'batch_size' else clash[0]}= instead")
    return loader_lib.LoaderConfig(**base, **over)


# ----------------------------------------------------------------------------- overrides

_RESERVED = {"stage", "config", "policy", "data"}


def parse_overrides(base: TrainConfig, items: Sequence[str]) -> TrainConfig:
  """Apply ``key=value`` overrides.

  Keys: :class:`TrainConfig` fields (``steps=50``), ``policy.<field>`` or a
  bare PolicyConfig field (``width=64``), ``data.<field>`` for LoaderConfig
  (``data.colour_jitter=0``). Values are Python literals, else strings.
  """
  from ucag_jax.policy import config as pconfig  # noqa: PLC0415
  train_fields = {f.name for f in dataclasses.fields(TrainConfig)} - _RESERVED
  policy_fields = {f.name for f in dataclasses.fields(pconfig.PolicyConfig)} - {"name"}
  top, pol, dat = {}, dict(base.policy), dict(base.data)
  for item in items:
    if "=" not in item:
      raise ValueError(f"override {item!r} is not key=value (e.g. steps=100, width=64, data.colour_jitter=0)")
    k, v = item.split("=", 1)
    k, val = k.strip(), pconfig.parse_value(v.strip())
    if k.startswith("data."):
      dat[k[5:]] = val
    elif k.startswith("policy.") or (k in policy_fields and k not in train_fields):
      pol[k.split(".", 1)[-1]] = val
    elif k in train_fields:
      top[k] = val
    else:
      raise ValueError(f"unknown override {k!r}; train keys: {sorted(train_fields)}; policy keys: "
                       f"{sorted(policy_fields)}; loader keys as data.<field>")
  return dataclasses.replace(base, **top, policy=tuple(sorted(pol.items())), data=tuple(sorted(dat.items())))


# ----------------------------------------------------------------------------- stage state

#: Fields that must match to resume an unfinished run (the rest may change).
_RESUME_KEYS = ("stage", "config", "steps", "lr_backbone", "lr_action", "warmup_steps", "batch_size",
                "weight_decay", "end_lr", "clip", "lambda_cmd", "aux_weight", "ground_weight", "goal_weight",
                "grounding", "ground_embodiments", "ground_layouts", "init_from", "seed", "policy", "data",
                "data_root")


#: Each setting's default: what a checkpoint written before the setting existed was trained with.
_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.default is not dataclasses.MISSING}


def _say(msg: str) -> None:
  if jax.process_index() == 0:
    print(f"[train] {msg}", file=sys.stderr, flush=True)


def _saved(path: str) -> dict:
  return ckpt_lib.read_meta(path).get("config", {}).get("train", {})


#: Loader settings that change memory and speed, never the batches: a run resumes across them.
_DATA_FREE = ("cache_episodes", "cache_mb")


def _data_batches_depend_on(data: Any) -> Any:
  """``data`` overrides (``[[field, value], ...]``, as saved) without :data:`_DATA_FREE`."""
  return None if data is None else [kv for kv in data if kv[0] not in _DATA_FREE]


def _settings_diff(path: str, cfg: TrainConfig) -> str:
  """``"steps: 4 -> 6, ..."`` for the resume-relevant settings that differ from ``path``'s ('' if none;
  the loader's cache sizes, :data:`_DATA_FREE`, may differ)."""
  saved, now = _saved(path), _norm(dataclasses.asdict(cfg))
  saved = {**_norm(_FIELD_DEFAULTS), **saved}  # a setting added after the checkpoint was written: its default
  saved, now = ({**d, "data": _data_batches_depend_on(d.get("data"))} for d in (saved, now))
  return ", ".join(f"{k}: {saved.get(k)!r} -> {now.get(k)!r}" for k in _RESUME_KEYS if saved.get(k) != now.get(k))


def _norm(cfg_json: Any) -> Any:
  """JSON round trip (tuples → lists) so saved and current configs compare."""
  import json  # noqa: PLC0415
  return json.loads(json.dumps(cfg_json))


def finished(cfg: TrainConfig) -> Optional[str]:
  """The stage's newest checkpoint if it completed its own step count, else None."""
  path = ckpt_lib.latest(cfg.run_dir)
  if path is None:
    return None
  meta = ckpt_lib.read_meta(path)
  want = meta.get("config", {}).get("train", {}).get("steps")
  return path if want is not None and meta["step"] >= int(want) else None


def _check_policy_matches(path: str, cfg: TrainConfig, stage: int) -> None:
  saved = ckpt_lib.read_meta(path).get("config", {}).get("policy")
  now = _norm(dataclasses.asdict(cfg.policy_config()))
  # A field the checkpoint predates (absent from its saved config) does not count as a difference.
  diff = sorted(k for k in set(saved or {}) & set(now) if saved.get(k) != now.get(k))
  if diff:
    raise ckpt_lib.CheckpointError(
        f"{path} was trained with another policy config (differs in {diff}: saved "
        f"{ {k: saved.get(k) for k in diff} }, now { {k: now.get(k) for k in diff} }); retrain stage "
        f"{stage} with `--fresh` or use another run_root=")


# ----------------------------------------------------------------------------- data


#: Background generators of the default mixture, by absolute store root: ``(process, log, n_parts)``.
_BACKGROUND: dict[str, tuple[Any, str, int]] = {}


def start_background_data(cfg: TrainConfig) -> bool:
  """Start making the default mixture in a background process if it is missing (True if started).

  Called before the stages that do not read it (stage 0's renders and
  training, which keep about one core busy on a CPU) so that generation runs
  beside them: the process is part ``0/N`` of :func:`generate.default_workers`
  parts; :func:`ensure_data` later makes the other parts in the foreground,
  waits for it, and completes whatever is still missing. It is stopped (its
  finished shards kept) if this process exits first.
  """
  root = os.path.abspath(cfg.data_root)
  if root != os.path.abspath(DEFAULT_DATA_ROOT) or root in _BACKGROUND or jax.process_index() != 0:
    return False
  from ucag_jax.data import generate as gen  # noqa: PLC0415
  if gen.is_complete(root):
    return False
  n = max(2, gen.default_workers())
  proc, log = gen.start_part(root, 0, n, ["--out", root])
  _BACKGROUND[root] = (proc, str(log), n)
  import atexit  # noqa: PLC0415
  atexit.register(lambda: proc.poll() is None and proc.terminate())
  _say(f"the default mixture under {cfg.data_root} is missing: generating it in the background while the "
       f"earlier stages run (part 0/{n}, log {log})")
  return True


def _join_background(root: str) -> None:
  """Make the other parts of a background generation of ``root`` here, then wait for it."""
  proc, log, n = _BACKGROUND.pop(os.path.abspath(root))
  from ucag_jax.data import generate as gen  # noqa: PLC0415
  if proc.poll() is None:
    _say(f"joining the background generator of {root} (parts 1..{n - 1} of {n} here)")
    gen.generate_parallel(root, n, ["--out", root], own_part=1)
  try:
    gen.wait_parts([(proc, log)])
  except RuntimeError as e:  # what it left is made below
    _say(f"the background generator failed ({e}); completing the store here")


def _growing(cfg: TrainConfig) -> int:
  """``data.reindex_every`` of ``cfg`` (0: the store is read once)."""
  return int(dict(cfg.data).get("reindex_every", 0) or 0)


def ensure_data(cfg: TrainConfig) -> str:
  """The store root; the default mixture is generated first if it is missing (joining a background
  generator started by :func:`start_background_data`), unless the store grows and already has an
  index: generators are filling it (a background one keeps running), training reads what they finish."""
  root = cfg.data_root
  from ucag_jax.data import store  # noqa: PLC0415
  if _growing(cfg) and os.path.exists(os.path.join(root, store.INDEX_FILE)):
    _say(f"growing store {root}: training on the shards it holds now; new ones join every "
         f"{_growing(cfg)} steps")
    return root
  if os.path.abspath(root) == os.path.abspath(DEFAULT_DATA_ROOT):
    if os.path.abspath(root) in _BACKGROUND:
      _join_background(root)
    try:
      gen = importlib.import_module("ucag_jax.data.generate")
    except ImportError as e:
      gen, err = None, e
    ensure = getattr(gen, "ensure_default", None)
    if ensure is not None:
      ensure(root)
    elif not os.path.isdir(root):
      raise FileNotFoundError(f"no data under {root} and ucag_jax.data.generate.ensure_default is not "
                              f"available ({err if gen is None else 'missing function'}); run `make data`")
  elif not os.path.isdir(root):
    raise FileNotFoundError(f"data_root {root} does not exist (only the default {DEFAULT_DATA_ROOT} is "
                            "generated automatically; `python -m ucag_jax.data.generate --out ...`)")
  return root


# ----------------------------------------------------------------------------- running


def _loss_fn(cfg: TrainConfig, pcfg):
  from ucag_jax.train import losses  # noqa: PLC0415
  c = cfg.resolved()

  def loss_fn(params, batch, key):
    return losses.stage_loss(params, batch, pcfg, c.stage, lambda_cmd=c.lambda_cmd,
                             aux_weight=c.aux_weight, ground_weight=c.ground_weight,
                             goal_weight=c.goal_weight, key=key)

  return loss_fn


def _initial_params(cfg: TrainConfig, pcfg, **fit_kw):
  """``(params, path they came from or None)``: fresh params (stage 0, or 1 without grounding), the
  ``init_from`` checkpoint's, or stage N−1's, training it first if needed; ``cfg`` unresolved.

  ``fit_kw``: :func:`run_stage`'s ``progress`` / ``tensorboard``, for the stages trained first."""
  from ucag_jax.policy import model as model_lib  # noqa: PLC0415
  params = model_lib.init_policy(jax.random.PRNGKey(cfg.seed), pcfg)
  if cfg.init_from:
    return graft(params, cfg.init_from), cfg.init_from
  if cfg.stage == 0 or (cfg.stage == 1 and not cfg.grounding):
    return params, None
  prev = cfg.for_stage(cfg.stage - 1)  # the user's overrides, stage N−1's own defaults
  path = finished(prev)
  if path is None:
    why = ("none under " + prev.run_dir) if ckpt_lib.latest(prev.run_dir) is None else (
        f"the one under {prev.run_dir} is unfinished")
    _say(f"stage {cfg.stage} starts from stage {prev.stage}'s checkpoint; {why}, so training stage "
         f"{prev.stage} first")
    path = run_stage(prev, as_dependency=True, **fit_kw)  # raises loop.TimeLimitReached if it stops early
  _check_policy_matches(path, cfg, prev.stage)
  ck = ckpt_lib.restore(path, target_like={"params": params},
                        hint=f"run `make train STAGE={prev.stage}` first")
  _say(f"stage {cfg.stage} starts from {path} (step {ck.step})")
  return ck.params, path


def graft(params, path: str):
  """``params`` with every leaf that ``path``'s checkpoint has at the same path and shape copied in."""
  src = ckpt_lib.restore(path, hint="init_from= names a checkpoint file or a stage directory").params
  flat_src = {jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_flatten_with_path(src)[0]}
  leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
  out, copied, kept = [], 0, []
  for k, v in leaves:
    name = jax.tree_util.keystr(k)
    s = flat_src.get(name)
    if s is not None and tuple(np.shape(s)) == tuple(np.shape(v)):
      out.append(jax.numpy.asarray(s, v.dtype))
      copied += 1
    else:
      out.append(v)
      kept.append(name)
  _say(f"init_from {path}: {copied} of {len(leaves)} parameter arrays copied; fresh: "
       + (", ".join(kept[:8]) + (f" and {len(kept) - 8} more" if len(kept) > 8 else "") if kept else "none"))
  return jax.tree_util.tree_unflatten(treedef, out)


def run_stage(cfg: TrainConfig, *, fresh: bool = False, progress: bool = True, tensorboard: bool = True,
              as_dependency: bool = False) -> str:
  """Train one stage (its predecessors first if needed); return its final checkpoint path.

  Args:
    cfg: the stage's config (None fields from :data:`DEFAULTS`).
    fresh: move an existing run of this stage to ``<run_dir>.prev`` and retrain.
    progress, tensorboard: see ``loop.FitConfig``.
    as_dependency: called for a later stage: a finished checkpoint is used even if
      it was trained with other settings (same policy config); otherwise that is
      an error asking for ``--fresh``.
  """
  c = cfg.resolved()
  run_dir = c.run_dir
  done = finished(c)
  if done is None and not as_dependency and c.stage >= 1:
    start_background_data(c)
  if fresh and os.path.isdir(run_dir) and jax.process_index() == 0:
    old = run_dir.rstrip("/") + ".prev"
    shutil.rmtree(old, ignore_errors=True)
    os.replace(run_dir, old)
    _say(f"--fresh: moved the old {run_dir} to {old}")
    done = None
  if done is not None:
    _check_policy_matches(done, c, c.stage)
    diff = _settings_diff(done, c)
    if diff and not as_dependency:
      raise ckpt_lib.CheckpointError(f"stage {c.stage} is already trained with other settings ({diff}): "
                                     f"{done}; pass --fresh to retrain it with the new ones")
    _say(f"stage {c.stage} is already trained: {done}" + (f" (with {diff})" if diff else "")
         + ("" if as_dependency else " (pass --fresh to retrain)"))
    return done
  partial = ckpt_lib.latest(run_dir)
  if partial is not None:
    diff = _settings_diff(partial, c)
    if diff:
      raise ckpt_lib.CheckpointError(
          f"{run_dir} holds an unfinished stage {c.stage} run with other settings ({diff}); resume with "
          "the same settings, or pass --fresh to start over")

  pcfg = c.policy_config()
  history = None  # a growing store's history to replay (resume)
  if partial is not None:  # fit resumes it; fresh params are only the template
    from ucag_jax.policy import model as model_lib  # noqa: PLC0415
    params = model_lib.init_policy(jax.random.PRNGKey(c.seed), pcfg)
    meta = ckpt_lib.read_meta(partial)
    parent = meta.get("config", {}).get("parent")
    history = (meta.get("data_stats") or {}).get("store") if _growing(c) else None
  else:
    params, parent = _initial_params(cfg, pcfg, progress=progress, tensorboard=tensorboard)
  # What the starting params have seen (fit keeps the record a resumed checkpoint holds instead).
  lineage = ckpt_lib.cumulative(parent) if parent and os.path.exists(parent) else None
  if lineage is not None and partial is None:
    _say(f"stage {c.stage} continues {parent}: {lineage['updates']} updates, {lineage['episodes']} "
         f"demonstrations, {len(lineage['shards'])} store shards and {len(lineage['runs'])} run(s) so far"
         + ("" if lineage["complete"] else " (it predates cumulative records: its own run only)"))
  from ucag_jax.data import loader as loader_lib  # noqa: PLC0415
  from ucag_jax.train import losses  # noqa: PLC0415
  if c.stage == 0:
    root = "reset-only renders"
    loader = grounding_loader(c, pcfg)
  elif c.workers() > 0:
    root = ensure_data(c)
    from ucag_jax.data import prefetch  # noqa: PLC0415
    loader = prefetch.ParallelLoader(root, c.loader_config(), seed=c.seed, workers=c.workers(),
                                     history=history)
  else:
    root = ensure_data(c)
    loader = loader_lib.Loader(root, c.loader_config(), seed=c.seed, history=history)
  if lineage is not None and c.init_from and partial is None and c.stage != 0:  # (a stage chain reuses its data)
    _warn_seen(lineage, loader.stats)
  groups = losses.trained_groups(c.stage, params)
  ocfg = c.optim_config()
  fcfg = loop.FitConfig(name=f"stage{c.stage}", steps=c.steps, run_root=c.run_root, log_every=c.log_every,
                        ckpt_every=c.ckpt_every, keep=c.keep, progress=progress, tensorboard=tensorboard,
                        time_limit_s=c.time_limit_s, eval_every=c.eval_every)
  eval_fn = heldout_eval(c, pcfg, loader) if c.eval_every and c.stage != 2 else None
  n_dev = jax.device_count()
  _say(f"stage {c.stage} ({c.config}): trains {', '.join(groups)} for {c.steps} steps, batch "
       f"{c.batch_size} over {n_dev} device(s), lr backbone {c.lr_backbone:g} / action {c.lr_action:g}, "
       f"warmup {c.warmup_steps}; "
       + (f"{loader.n_samples} grounding renders" if c.stage == 0 else f"{loader.n_episodes} episodes from {root}"))
  config = {"train": dataclasses.asdict(c), "policy": dataclasses.asdict(pcfg), "parent": parent}
  try:
    res = loop.fit(_loss_fn(c, pcfg), params, ocfg.create(params, groups), loader, fcfg,
                   key=jax.random.PRNGKey(c.seed + 1), trainable=optim.trainable_mask(params, groups),
                   lr_schedules=ocfg.schedules(), config=config, eval_fn=eval_fn, lineage=lineage)
  finally:
    if hasattr(loader, "close"):
      loader.close()
  if res.stopped_early:
    raise loop.TimeLimitReached(f"stage {c.stage}: time limit of {c.time_limit_s:g} s reached at step "
                                f"{res.step} of {c.steps}; checkpoint {res.checkpoint}. Run the same "
                                "command again to resume it.")
  total = ckpt_lib.cumulative(res.checkpoint) if res.checkpoint else None
  if total is not None:
    _say(f"stage {c.stage}: its params have now seen {total['updates']} updates, {total['episodes']} "
         f"demonstrations and {len(total['shards'])} store shards over {len(total['runs'])} run(s)")
  plot = plot_loss(run_dir)
  last = res.history.get("loss", [float("nan")])
  _say(f"stage {c.stage} done: checkpoint {res.checkpoint} (last loss {last[-1] if last else float('nan'):.4g}, "
       f"{res.skipped_total} skipped updates); log {os.path.join(run_dir, 'log.csv')}"
       + (f"; plot {plot}" if plot else "") + f"; `tensorboard --logdir {c.run_root}`")
  return res.checkpoint


def _warn_seen(lineage: dict, stats: dict) -> None:
  """Say when this run's data repeats what the starting params have already seen (same shards by
  SHA-256, or seed ranges that overlap for the same embodiment and task)."""
  seen = {str(r[2]) for r in lineage.get("shards", [])}
  again = [r for r in stats.get("shards", []) if str(r[2]) in seen]
  overlap = []
  for task, ranges in stats.get("seeds", {}).items():
    old = lineage.get("seeds", {}).get(task, [])
    if any(lo <= b and a <= hi for a, b in ranges for lo, hi in old):
      overlap.append(task)
  if again:
    _say(f"note: {len(again)} of this run's {len(stats.get('shards', []))} store shards were already seen by "
         f"the starting checkpoint (e.g. {again[0][1]}); they add updates, not new demonstrations")
  if overlap:
    _say(f"note: seeds of {', '.join(overlap[:5])} overlap the seed ranges the starting checkpoint has seen; "
         "demonstrations from new seeds need new shard names (ucag_jax.data.generate seeds by shard name)")


def grounding_loader(c: TrainConfig, pcfg):
  """Stage 0's :class:`ucag_jax.data.grounding.GroundLoader` (renders, or loads the cached sets)."""
  from ucag_jax.data import grounding  # noqa: PLC0415
  sets = []
  for emb in c.ground_embodiments:
    _say(f"stage 0: {c.ground_layouts} reset-only layouts per task of {emb} (cached under {grounding.CACHE_DIR})")
    sets.append(grounding.render_set(emb, int(c.ground_layouts), image_size=pcfg.image_size))
  d = dict(c.data)
  return grounding.GroundLoader(sets, c.batch_size, n_views=pcfg.n_views, seed=c.seed,
                                colour_jitter=float(d.get("colour_jitter", 0.1)),
                                shift_px=int(d.get("shift_px", 3)), text_len=pcfg.text_len)


def heldout_eval(c: TrainConfig, pcfg, loader):
  """``params -> {metric: value}``: the held-out probes of :attr:`TrainConfig.eval_every`."""
  from ucag_jax.eval import probe  # noqa: PLC0415
  embs = tuple(c.ground_embodiments)
  eps, train = [], []
  if c.stage in (1, 3) and c.heldout_task and c.heldout_episodes >= 2:
    emb, task = c.heldout_task.split(":")
    _say(f"held-out probe: {c.heldout_episodes} expert episodes of {emb} {task} (seeds from "
         f"{probe.HELDOUT_EPISODE_SEED}) and {c.heldout_renders} renders per task of {', '.join(embs)}")
    eps = probe.heldout_episodes(emb, task, c.heldout_episodes, image_size=pcfg.image_size)
    index = getattr(loader, "index", None)
    if index is not None:
      mine = [e for e in index.entries if e.embodiment == emb and e.task == task][:64]
      train = [e.read() for e in mine]

  def fn(params):
    out = {}
    for emb, rep in probe.grounding_report(params, pcfg, embs, n_per_task=c.heldout_renders).items():
      out[f"ground_err_cm/{emb}"] = 100 * rep["all"]["err_m_mean"]
      out[f"ground_within_2cm/{emb}"] = rep["all"]["within_2cm"]
      out[f"ground_right_object/{emb}"] = rep["all"]["right_object"]
    if len(eps) >= 2:
      m = probe.motion_report(params, pcfg, eps, train, t=0)
      out.update({"t0_err_cm": 100 * m["err_m"], "t0_mean_baseline_cm": 100 * m["err_mean_baseline_m"],
                  "t0_nn_baseline_cm": 100 * m["err_nn_baseline_m"], "named_rate": m["named_rate"],
                  "move_image_cm": 100 * m["move_image_m"], "move_text_cm": 100 * m["move_text_m"],
                  "move_proprio_cm": 100 * m["move_proprio_m"]})
    return out

  return fn


def plot_loss(run_dir: str) -> Optional[str]:
  """Save ``<run_dir>/loss.png`` (loss and per-domain losses over steps); None if matplotlib is missing."""
  if jax.process_index() != 0:
    return None
  try:
    import matplotlib  # noqa: PLC0415
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
  except ImportError:
    _say("matplotlib is not installed: skipping the loss plot (the curve is in log.csv / TensorBoard)")
    return None
  log = loop.read_log(run_dir)
  if "loss" not in log:
    return None
  skip = ("step", "count_", "lr_", "grad_norm", "skipped", "samples_per_s")
  terms = [k for k in sorted(log) if not k.startswith(skip) and "/" not in k]
  domains = [k for k in sorted(log) if not k.startswith(skip) and "_domain/" in k]
  fig, axes = plt.subplots(1, 2 if domains else 1, figsize=(11 if domains else 6, 4), squeeze=False)
  for ax, keys, title in zip(axes[0], (terms, domains), ("loss terms", "per domain")):
    for k in keys:
      if np.isfinite(log[k]).any():  # a domain absent from the data has no curve
        ax.plot(log["step"], log[k], label=k, lw=2 if k == "loss" else 1)
    ax.set_xlabel("step")
    ax.set_yscale("log")
    ax.set_title(f"{os.path.basename(os.path.normpath(run_dir))}: {title}")
    ax.legend(fontsize=7)
  path = os.path.join(run_dir, "loss.png")
  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)
  _plot_heldout(run_dir, plt)
  return path


def _plot_heldout(run_dir: str, plt) -> Optional[str]:
  """``<run_dir>/heldout.png`` from ``heldout.csv``: errors (cm) and rates against steps."""
  import csv  # noqa: PLC0415
  src = os.path.join(run_dir, "heldout.csv")
  if not os.path.exists(src):
    return None
  with open(src, newline="") as f:
    rows = list(csv.DictReader(f))
  if not rows:
    return None
  step = np.array([float(r["step"]) for r in rows])
  cols = [k for k in rows[0] if k != "step"]
  num = lambda k: np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])  # noqa: E731
  fig, axes = plt.subplots(1, 2, figsize=(11, 4))
  for k in cols:
    ax = axes[0] if ("_cm" in k) else axes[1]
    ax.plot(step, num(k), marker="o", label=k)
  axes[0].set_title("held-out errors (cm)")
  axes[1].set_title("held-out rates")
  for ax in axes:
    ax.set_xlabel("step")
    ax.legend(fontsize=7)
  path = os.path.join(run_dir, "heldout.png")
  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)
  return path
