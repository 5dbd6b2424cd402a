"""Grounding data: reset-only renders labelled with where the instruction's named object is.

Perception needs thousands of layouts, and a physics rollout per layout is
what makes demonstrations expensive. A reset costs a layout sample and one
render, so stage 0 of the recipe (``python -m ucag_jax.train --stage 0``)
trains the backbone on these: image + instruction → the named object's pixel
position and camera-frame position in every view.

:func:`render_set` resets ``n`` environments of each task of an embodiment
(the C backend; no ``mj_step``), renders every view and labels the first of
``Task.named_objects`` (the object acted on). It also keeps the camera-frame
positions of every scene object, so a prediction can be scored as "nearer
the named object than any other" (:func:`score`). Sets are cached as
``.npz`` under ``runs/grounding/`` (a later run loads them; delete to
re-render). :class:`GroundLoader` samples batches from sets with paraphrase
sampling, colour jitter and random shifts; ``batch(step)`` is a pure
function of ``(seed, step)``, like :class:`ucag_jax.data.loader.Loader`.

Seeds: training renders use seeds ``TRAIN_SEED_BASE + i``, held-out
evaluation renders ``HELDOUT_SEED_BASE + i``; neither range overlaps the
demonstration generator's or the evaluation suites' seeds.

Shapes: N samples, B batch, K views, S image side, L bytes, O scene objects.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
import time
from typing import Sequence

import numpy as np

from ucag_jax import _pytree
from ucag_jax import layout
from ucag_jax.data import schema

TRAIN_SEED_BASE = 50_000_000
HELDOUT_SEED_BASE = 90_000_000
CACHE_DIR = "runs/grounding"
#: Fields of a set (arrays over N samples).
_SET_FIELDS = ("rgb", "view_mask", "target_px", "target_cam", "target_mask", "objects_cam", "named_index",
               "task_index", "seed")


@dataclasses.dataclass
class GroundSet:
  """Reset-only renders of one embodiment's tasks (host-side numpy).

  Attributes:
    embodiment: registry name.
    tasks: ``(T,)`` task names; ``task_index (N,)`` int32 into it.
    instructions: ``(N,)`` tuples of the sample's training paraphrases.
    rgb: ``(N, K, S, S, 3)`` uint8 (K = 1: the front view); view_mask ``(N, K)`` bool.
    target_px: ``(N, K, 2)`` float32 (u, v) / S of the named object's centre;
      target_cam ``(N, K, 3)`` float32 its camera-frame position (m);
      target_mask ``(N, K)`` bool (in front of the camera and inside the image).
    objects_cam: ``(N, O, 3)`` float32 every scene object's centre in view 0's
      camera frame; named_index ``(N,)`` int32 the named object's row.
    seed: ``(N,)`` int64 reset seeds.
  """

  embodiment: str
  tasks: tuple[str, ...]
  instructions: list
  rgb: np.ndarray
  view_mask: np.ndarray
  target_px: np.ndarray
  target_cam: np.ndarray
  target_mask: np.ndarray
  objects_cam: np.ndarray
  named_index: np.ndarray
  task_index: np.ndarray
  seed: np.ndarray

  def __len__(self) -> int:
    return int(self.rgb.shape[0])


@_pytree.dataclass
class GroundBatch:
  """A stage-0 batch: the :class:`~ucag_jax.policy.backbone.Observation` fields plus targets.

  Attributes:
    rgb ``(B, K, S, S, 3)`` uint8, view_mask ``(B, K)``, text ``(B, L)`` uint8,
    text_mask ``(B, L)``, proprio ``(B, 80)`` (zeros), proprio_mask ``(B, 80)``
    (False), target_px ``(B, K, 2)``, target_cam ``(B, K, 3)``, target_mask
    ``(B, K)``, sample_valid ``(B,)``.
  """

  rgb: np.ndarray
  view_mask: np.ndarray
  text: np.ndarray
  text_mask: np.ndarray
  proprio: np.ndarray
  proprio_mask: np.ndarray
  target_px: np.ndarray
  target_cam: np.ndarray
  target_mask: np.ndarray
  sample_valid: np.ndarray


def project(T_world_cam_Kx4x4: np.ndarray, K_Kx3x3: np.ndarray, p_world_x3: np.ndarray, image_size: int):
  """Camera-frame positions, normalised pixels and visibility of world points in K cameras.

  Args:
    T_world_cam_Kx4x4: camera poses; K_Kx3x3: intrinsics for ``image_size``.
    p_world_x3: ``(P, 3)`` points.

  Returns:
    ``p_cam (K, P, 3)``, ``uv (K, P, 2)`` in units of the image side, and
    ``visible (K, P)`` (in front and inside the image).
  """
  T_cw = np.linalg.inv(np.asarray(T_world_cam_Kx4x4, np.float64))
  p = np.asarray(p_world_x3, np.float64)
  p_cam = np.einsum("kij,pj->kpi", T_cw[:, :3, :3], p) + T_cw[:, None, :3, 3]
  z = p_cam[..., 2]
  zs = np.where(z > 1e-3, z, 1.0)
  Kf = np.asarray(K_Kx3x3, np.float64)
  u = (Kf[:, None, 0, 0] * p_cam[..., 0] / zs + Kf[:, None, 0, 2]) / image_size
  v = (Kf[:, None, 1, 1] * p_cam[..., 1] / zs + Kf[:, None, 1, 2]) / image_size
  uv = np.stack([u, v], -1)
  visible = (z > 1e-3) & (uv >= 0).all(-1) & (uv <= 1).all(-1)
  return p_cam, np.where(visible[..., None], uv, 0.0), visible


@dataclasses.dataclass
class _FrontObs:
  T_world_cam: np.ndarray  # (B, 1, 4, 4)
  K: np.ndarray  # (B, 1, 3, 3)
  view_mask: np.ndarray  # (B, 1)


def _label(env, state, obs, task, image_size: int):
  """Per-environment labels of one reset batch (host side)."""
  scene = env.scene
  qpos = np.asarray(state.qpos, np.float64)
  T_wc = np.asarray(obs.T_world_cam, np.float64)
  Ks = np.asarray(obs.K, np.float64)
  adr = scene.static.object_qpos_adr
  B = qpos.shape[0]
  out = {k: [] for k in ("target_px", "target_cam", "target_mask", "objects_cam", "named_index", "instructions")}
  import jax  # noqa: PLC0415
  for b in range(B):
    params = jax.tree_util.tree_map(lambda x: np.asarray(x)[b], state.task)
    named = task.named_objects(np.asarray(params.choice))
    if not named:
      raise ValueError(f"task {task.name!r} names no object (Task.named_objects); it cannot be grounded")
    obj_w = np.stack([qpos[b, a:a + 3] for a in adr])  # (O, 3)
    i = scene.objects.index(named[0])
    p_cam, uv, vis = project(T_wc[b], Ks[b], obj_w, image_size)
    out["target_px"].append(uv[:, i])
    out["target_cam"].append(p_cam[:, i])
    out["target_mask"].append(vis[:, i] & np.asarray(obs.view_mask[b], bool))
    out["objects_cam"].append(p_cam[0])
    out["named_index"].append(i)
    out["instructions"].append(task.instructions(params))
  return out


def _front_renderer(env):
  """``(geom_xpos, geom_xmat, cam_xpos, cam_xmat)`` batches → view 0's ``rgb (B, S, S, 3)``,
  ``T_world_cam (B, 4, 4)`` and ``K (B, 3, 3)`` (jitted; only the front view is rendered)."""
  import jax  # noqa: PLC0415
  from ucag_jax.sim import render  # noqa: PLC0415
  cam0 = int(env.camera_ids[0])
  rm, rcfg, S = env.render_model, env.render_config, env.image_size

  def one(gx, gm, cx, cm):
    T = render.camera_pose(cx[cam0], cm[cam0])
    K = render.camera_intrinsics(rm, cam0, S)
    return render.render(rm, rcfg, gx, gm, T, K).rgb, T, K

  return jax.jit(jax.vmap(one))


def render_set(embodiment: str, n_per_task: int, *, seed_base: int = TRAIN_SEED_BASE, image_size: int = 64,
               tasks: Sequence[str] | None = None, batch: int = 64, cache_dir: str | None = CACHE_DIR,
               start_noise_rad: float = 0.3, verbose: bool = True) -> GroundSet:
  """Reset-only renders of the front view (view 0) of ``n_per_task`` layouts of each task of ``embodiment``.

  The arm starts at a random pose near home (``start_noise_rad``, as the
  demonstrations do), so it is not always in the same place in the image.

  Args:
    embodiment: registry name.
    n_per_task: layouts per task.
    seed_base: sample i of task j uses seed ``seed_base + 1_000_000·j + i``.
    image_size: S.
    tasks: task names (default: the embodiment's demonstration tasks,
      :func:`ucag_jax.sim.tasks.demo_tasks_for`).
    batch: environments reset and rendered at once.
    cache_dir: load/save the set there (None: no cache).
    verbose: print progress to stderr.

  Returns:
    A :class:`GroundSet` with ``n_per_task · len(tasks)`` samples.
  """
  from ucag_jax import experts  # noqa: PLC0415
  from ucag_jax.sim import envs  # noqa: PLC0415
  from ucag_jax.sim import tasks as tasks_lib  # noqa: PLC0415
  task_objs = (tasks_lib.demo_tasks_for(embodiment) if tasks is None
               else tuple(tasks_lib.get_task(t) for t in tasks))
  names = tuple(t.name for t in task_objs)
  path = None
  if cache_dir:
    tag = hashlib.sha1(repr((embodiment, names, n_per_task, seed_base, image_size, float(start_noise_rad),
                             2)).encode()).hexdigest()[:10]
    path = os.path.join(cache_dir, f"{embodiment}_{n_per_task}_{tag}.npz")
    if os.path.exists(path):
      try:
        return load_set(path)
      except (OSError, ValueError, KeyError) as e:
        print(f"[grounding] {path} is unreadable ({e}); rendering it again", file=sys.stderr)
  t0 = time.time()
  parts: dict[str, list] = {k: [] for k in _SET_FIELDS + ("instructions",)}
  for j, task in enumerate(task_objs):
    env = envs.Env(embodiment, task, backend="c", image_size=image_size)
    if j == 0:
      front = _front_renderer(env)  # one compile per embodiment: the scene, not the task, fixes it
    for lo in range(0, n_per_task, batch):
      seeds = seed_base + 1_000_000 * j + np.arange(lo, min(lo + batch, n_per_task))
      noise = start_noise_rad if env.scene.family != "human_hand" else 0.0
      state = env.reset_batch(experts.seed_keys(seeds), start_noise_rad=noise)
      rgb, T_wc, Ks = (np.asarray(x) for x in front(*env.poses(state)))
      obs = _FrontObs(T_world_cam=T_wc[:, None], K=Ks[:, None], view_mask=np.ones((len(seeds), 1), bool))
      lab = _label(env, state, obs, task, image_size)
      parts["rgb"].append(rgb[:, None].astype(np.uint8))
      parts["view_mask"].append(obs.view_mask)
      for k in ("target_px", "target_cam", "objects_cam"):
        parts[k].append(np.asarray(lab[k], np.float32))
      parts["target_mask"].append(np.asarray(lab["target_mask"], bool))
      parts["named_index"].append(np.asarray(lab["named_index"], np.int32))
      parts["task_index"].append(np.full(len(seeds), j, np.int32))
      parts["seed"].append(seeds.astype(np.int64))
      parts["instructions"].extend(lab["instructions"])
    if verbose:
      print(f"[grounding] {embodiment}/{task.name}: {n_per_task} layouts rendered "
            f"({time.time() - t0:.0f} s so far)", file=sys.stderr, flush=True)
  gs = GroundSet(embodiment=embodiment, tasks=names, instructions=parts.pop("instructions"),
                 **{k: np.concatenate(v) for k, v in parts.items()})
  if path:
    save_set(path, gs)
  return gs


def save_set(path: str, gs: GroundSet) -> None:
  """Write a set as ``.npz`` (atomically: a temporary file, then a rename)."""
  os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
  sep = "\x1f"
  tmp = f"{path}.tmp.{os.getpid()}.npz"
  np.savez(tmp, embodiment=np.array(gs.embodiment), tasks=np.array(sep.join(gs.tasks)),
           instructions=np.array(["\x1e".join(x) for x in gs.instructions]),
           **{k: getattr(gs, k) for k in _SET_FIELDS})
  os.replace(tmp, path)


def load_set(path: str) -> GroundSet:
  """Read a set written by :func:`save_set` (no pickle)."""
  with np.load(path, allow_pickle=False) as z:
    arrays = {k: z[k] for k in _SET_FIELDS}
    instr = [tuple(str(s).split("\x1e")) for s in z["instructions"]]
    return GroundSet(embodiment=str(z["embodiment"]), tasks=tuple(str(z["tasks"]).split("\x1f")),
                     instructions=instr, **arrays)


def _empty(B: int, K: int, S: int, L: int) -> dict:
  """The fields of a :class:`GroundBatch` of these sizes, zero and masked (every sample valid)."""
  return dict(rgb=np.zeros((B, K, S, S, 3), np.uint8), view_mask=np.zeros((B, K), bool),
              text=np.zeros((B, L), np.uint8), text_mask=np.zeros((B, L), bool),
              proprio=np.zeros((B, layout.COMMAND_DIM), np.float32),
              proprio_mask=np.zeros((B, layout.COMMAND_DIM), bool),
              target_px=np.zeros((B, K, 2), np.float32), target_cam=np.zeros((B, K, 3), np.float32),
              target_mask=np.zeros((B, K), bool), sample_valid=np.ones(B, bool))


def _shift(rng: np.random.Generator, rgb_KxSxSx3: np.ndarray, max_px: int) -> tuple[np.ndarray, np.ndarray]:
  """Random-shift augmentation (DrQ): pad by edge replication, crop back; returns the shift (dx, dy) px."""
  if max_px <= 0:
    return rgb_KxSxSx3, np.zeros(2)
  dx, dy = rng.integers(-max_px, max_px + 1, 2)
  S = rgb_KxSxSx3.shape[1]
  p = np.pad(rgb_KxSxSx3, ((0, 0), (max_px, max_px), (max_px, max_px), (0, 0)), mode="edge")
  y0, x0 = max_px - dy, max_px - dx
  return p[:, y0:y0 + S, x0:x0 + S], np.array([dx, dy], np.float64)


class GroundLoader:
  """Batches of :class:`GroundBatch` from one or more :class:`GroundSet` (equal weight per set).

  Args:
    sets: the sets.
    batch_size: B.
    n_views: K slots (a set with fewer views leaves the rest masked).
    seed: ``batch(step)`` depends only on ``(seed, step)``.
    colour_jitter: see :func:`ucag_jax.data.views.colour_jitter`.
    shift_px: random-shift bound in pixels (labels shift with the image).
    text_len: instruction bytes.
  """

  def __init__(self, sets: Sequence[GroundSet], batch_size: int, n_views: int = 2, seed: int = 0,
               colour_jitter: float = 0.1, shift_px: int = 3, text_len: int = schema.TEXT_BYTES):
    self.sets = [s for s in sets if len(s)]
    if not self.sets:
      raise ValueError("GroundLoader: no grounding samples (render_set gave empty sets)")
    self.batch_size, self.n_views, self.seed = int(batch_size), int(n_views), int(seed)
    self.colour_jitter, self.shift_px, self.text_len = float(colour_jitter), int(shift_px), int(text_len)

  @property
  def n_samples(self) -> int:
    return sum(len(s) for s in self.sets)

  @property
  def stats(self) -> dict:
    return {"grounding": {s.embodiment: {"samples": len(s), "tasks": list(s.tasks)} for s in self.sets},
            "seed": self.seed}

  def batch(self, step: int) -> GroundBatch:
    from ucag_jax.data import views as views_lib  # noqa: PLC0415
    rng = np.random.default_rng([self.seed, int(step), 7])
    B, K = self.batch_size, self.n_views
    S = self.sets[0].rgb.shape[2]
    out = _empty(B, K, S, self.text_len)
    which = rng.integers(0, len(self.sets), B)
    for b in range(B):
      gs = self.sets[int(which[b])]
      i = int(rng.integers(len(gs)))
      k = min(K, gs.rgb.shape[1])
      rgb, (dx, dy) = _shift(rng, gs.rgb[i, :k], self.shift_px)
      out["rgb"][b, :k] = views_lib.colour_jitter(rng, rgb, self.colour_jitter)
      out["view_mask"][b, :k] = gs.view_mask[i, :k]
      phrases = gs.instructions[i]
      out["text"][b], out["text_mask"][b] = schema.text_bytes(phrases[int(rng.integers(len(phrases)))],
                                                              self.text_len)
      px = gs.target_px[i, :k] + np.array([dx, dy]) / S
      inside = (px >= 0).all(-1) & (px <= 1).all(-1)
      out["target_px"][b, :k] = np.where(inside[:, None], px, 0.0)
      out["target_cam"][b, :k] = gs.target_cam[i, :k]
      out["target_mask"][b, :k] = gs.target_mask[i, :k] & inside
    return GroundBatch(**out)


def eval_batches(gs: GroundSet, batch_size: int, n_views: int = 2, text_len: int = schema.TEXT_BYTES):
  """Unaugmented batches over a whole set in order, with each sample's first paraphrase.

  Yields:
    ``(GroundBatch, idx)`` with ``idx (n,)`` the set rows of the batch's first n samples.
  """
  N = len(gs)
  K = n_views
  S = gs.rgb.shape[2]
  for lo in range(0, N, batch_size):
    idx = np.arange(lo, min(lo + batch_size, N))
    n = len(idx)
    B = batch_size
    k = min(K, gs.rgb.shape[1])
    out = _empty(B, K, S, text_len)
    out["sample_valid"] = np.arange(B) < n
    out["rgb"][:n, :k] = gs.rgb[idx, :k]
    out["view_mask"][:n, :k] = gs.view_mask[idx, :k]
    for j, i in enumerate(idx):
      out["text"][j], out["text_mask"][j] = schema.text_bytes(gs.instructions[i][0], text_len)
    out["target_px"][:n, :k] = gs.target_px[idx, :k]
    out["target_cam"][:n, :k] = gs.target_cam[idx, :k]
    out["target_mask"][:n, :k] = gs.target_mask[idx, :k]
    yield GroundBatch(**out), idx


def score(pred_cam_Nx3: np.ndarray, gs: GroundSet, idx: np.ndarray | None = None) -> dict:
  """Grounding quality in view 0: error to the named object and how often it is the nearest object.

  Args:
    pred_cam_Nx3: predicted camera-frame positions (view 0) of samples ``idx`` of ``gs``.

  Returns:
    ``{"n", "err_m_mean", "err_m_median", "within_2cm", "right_object"}``
    (fractions in [0, 1]).
  """
  idx = np.arange(len(gs)) if idx is None else np.asarray(idx)
  objs = gs.objects_cam[idx]  # (N, O, 3)
  named = gs.named_index[idx]
  d = np.linalg.norm(objs - pred_cam_Nx3[:, None, :], axis=-1)  # (N, O)
  err = d[np.arange(len(idx)), named]
  right = np.argmin(d, axis=1) == named
  return {"n": int(len(idx)), "err_m_mean": float(err.mean()), "err_m_median": float(np.median(err)),
          "within_2cm": float((err <= 0.02).mean()), "right_object": float(right.mean())}
