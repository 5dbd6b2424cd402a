"""LIBERO / robomimic HDF5 demonstrations as :class:`~ucag_jax.data.schema.Episode`.

The format (robomimic's, which LIBERO shares)::

  data/                       attrs: env_args (JSON: env_name, env_kwargs{robots,
                              control_freq, controller_configs{type, ...}}),
                              LIBERO also problem_info (JSON: language_instruction)
    demo_0/                   attrs: num_samples
      actions  (T, A)         controller inputs (OSC_POSE deltas + gripper, usually)
      obs/<camera>_image (T, H, W, 3) uint8   (LIBERO: <camera>_rgb)
      obs/robot0_joint_pos     (T, n)          (LIBERO: joint_states)
      obs/robot0_eef_pos       (T, 3)  world   (LIBERO: ee_pos)
      obs/robot0_eef_quat      (T, 4)  xyzw (robosuite's order)
      obs/robot0_gripper_qpos  (T, 2)          (LIBERO: gripper_states)
  mask/<filter key>           demo names (train / valid splits)

Mapping: joint positions go to the single-arm slots ``0..n-1`` of the 80-d
layout and the first finger joint to slot 20 (``family_command_mask
("single_arm")``); p1 is the end-effector (grip) site ``robot0_eef_pos``, p0
sits ``p0_offset_m`` (default 0.1034 m, the Panda flange-to-fingertip-centre
distance) behind it along the gripper's approach axis (z of ``eef_quat``); R
is the end-effector frame; γ is the finger opening over ``gripper_open_m``.
Commands exist only when the actions are joint-space (controller
``JOINT_POSITION``: absolute targets, or deltas scaled as robosuite does and
added to the current joint positions; the gripper action in [-1, 1], -1 =
open, gives slot 20); otherwise ``command_mask`` is all False and the report
notes why. ``J`` is computed only when ``kinematics=`` names a registered
embodiment whose model matches the robot (FK Jacobian at each frame);
otherwise ``J_valid`` is False. Camera geometry comes from the user's
:class:`~ucag_jax.data.adapters.Calibration`; a camera without images in a
demo gets ``view_valid`` False and zero images. Depth is not stored (robosuite
depth is normalised, not metric). A raw robosuite ``demo.hdf5`` (simulator
``states`` but no ``obs/``) is skipped with the hint to render it with
robomimic's ``dataset_states_to_obs`` first.
"""

from __future__ import annotations

import json
import re
from typing import Iterator, Optional, Sequence

import h5py
import numpy as np

from ucag_jax import layout
from ucag_jax.data import schema
from ucag_jax.data.adapters import _common as C

OBS_KEYS = {
    "joint_pos": ("robot0_joint_pos", "joint_states"),
    "eef_pos": ("robot0_eef_pos", "ee_pos"),
    "eef_quat": ("robot0_eef_quat",),
    "gripper_qpos": ("robot0_gripper_qpos", "gripper_states"),
}
IMAGE_SUFFIXES = ("_image", "_rgb")
ACTION_SPACES = ("auto", "joint_delta", "joint_absolute", "eef")
HAND_SLOT = layout.CMD_BLOCKS["left_hand"].start


def _attr_json(attrs, key) -> dict:
  if key not in attrs:
    return {}
  v = attrs[key]
  v = v.decode() if isinstance(v, bytes) else str(v)
  try:
    d = json.loads(v)
  except json.JSONDecodeError:
    return {}
  return d if isinstance(d, dict) else {}


def controller_config(env_args: dict) -> dict:
  """The arm controller config of robosuite ``env_args`` (1.4 flat, or 1.5 composite ``body_parts``)."""
  cc = env_args.get("env_kwargs", {}).get("controller_configs", {}) or {}
  parts = cc.get("body_parts") or cc.get("body_parts_controller_configs")
  if isinstance(parts, dict):
    for k in ("right", "left", "arms"):
      if isinstance(parts.get(k), dict):
        sub = parts[k]
        return sub.get("right", sub) if k == "arms" and isinstance(sub.get("right"), dict) else sub
  return cc


def _find(group, names) -> Optional[str]:
  for n in names:
    if n in group:
      return n
  return None


RAW_ROBOSUITE_HINT = (
    "a raw robosuite demo file: its demos hold simulator 'states' and 'actions' but no 'obs/' group. "
    "Render the observations first with robomimic's dataset_states_to_obs, e.g. `python "
    "robomimic/scripts/dataset_states_to_obs.py --dataset demo.hdf5 --output_name image.hdf5 --done_mode 2 "
    "--camera_names agentview robot0_eye_in_hand --camera_height 84 --camera_width 84`, and read image.hdf5")


def _demo_order(name: str):
  m = re.search(r"(\d+)$", name)
  return (int(m.group(1)) if m else 1 << 30, name)


def discover_cameras(path) -> list[str]:
  """Camera names with images in the first demo of a robomimic file (``agentview``, ...)."""
  with h5py.File(path, "r") as f:
    demos = sorted(f["data"].keys(), key=_demo_order)
    obs = f["data"][demos[0]]["obs"]
    out = []
    for k in obs.keys():
      for s in IMAGE_SUFFIXES:
        if k.endswith(s) and obs[k].ndim == 4:
          out.append(k[: -len(s)])
    return sorted(out)


def _scale_delta(a: np.ndarray, cfg: dict) -> np.ndarray:
  """robosuite's linear input->output scaling of controller deltas (defaults of JOINT_POSITION)."""
  def arr(key, default):
    v = cfg.get(key, default)
    return np.asarray(v, np.float64)
  in_max, in_min = arr("input_max", 1.0), arr("input_min", -1.0)
  out_max, out_min = arr("output_max", 0.05), arr("output_min", -0.05)
  a = np.clip(a, in_min, in_max)
  scale = (out_max - out_min) / np.maximum(in_max - in_min, 1e-12)
  return (a - (in_max + in_min) / 2) * scale + (out_max + out_min) / 2


def iter_episodes(path, calibration: Optional[C.Calibration] = None, *,
                  cameras: Optional[Sequence[str]] = None, embodiment: Optional[str] = None,
                  kinematics: Optional[str] = None, image_size: int = 64, fit: str = "crop",
                  action_space: str = "auto", task: Optional[str] = None,
                  instruction: Optional[str] = None, p0_offset_m: float = 0.1034,
                  gripper_open_m: float = 0.08, filter_key: Optional[str] = None,
                  max_demos: Optional[int] = None) -> C.EpisodeStream:
  """Episodes of one robomimic / LIBERO HDF5 file or of every ``*.hdf5`` below a folder.

  Args:
    path: a file, or a folder searched recursively for ``.hdf5`` / ``.h5``.
    calibration: camera intrinsics and poses; None uses an identity-pose
      placeholder for the cameras found (``base_valid`` False; noted).
    cameras: camera names to keep, in view order (default: the calibration's,
      or all with images).
    embodiment: name recorded in the episodes (default: ``env_kwargs.robots[0]``
      lower-cased, e.g. ``"panda"``).
    kinematics: a registered embodiment whose model matches the robot: ``J``
      is then its FK Jacobian (``J_valid`` True).
    image_size: stored side S; fit: ``"crop"`` or ``"squash"``.
    action_space: ``"auto"`` (from the controller type), ``"joint_delta"``,
      ``"joint_absolute"``, or ``"eef"`` (no commands).
    task, instruction: override the names taken from the file.
    p0_offset_m: distance of p0 behind p1 along the approach axis.
    gripper_open_m: finger opening at γ = 1.
    filter_key: keep only the demos listed in ``mask/<filter_key>``.
    max_demos: at most this many demos per file.

  Returns:
    an :class:`~ucag_jax.data.adapters.EpisodeStream`; iterate it for the
    episodes, then read ``.skipped`` for what was skipped or masked.
  """
  if action_space not in ACTION_SPACES:
    raise ValueError(f"action_space must be one of {ACTION_SPACES}, got {action_space!r}")
  C._check_mode(fit)
  if kinematics is not None and not C.registered(kinematics):
    raise ValueError(f"kinematics={kinematics!r} is not a registered embodiment; register its "
                     "model with ucag_jax.embodiments.register(...) or leave J unavailable")
  if calibration is not None:
    missing = [n for n in (cameras or []) if calibration.get(n) is None]
    if missing:
      raise ValueError(f"cameras {missing} have no calibration (calibrated: {sorted(calibration.cameras)})")
  files = C.find_files(path, (".hdf5", ".h5"))

  def run(report: C.AdapterReport) -> Iterator[schema.Episode]:
    for fpath in files:
      report.n_files += 1
      try:
        f = h5py.File(fpath, "r")
      except Exception as e:
        report.skip("file", str(fpath), f"not a readable HDF5 file ({type(e).__name__}: {e})")
        continue
      with f:
        try:
          if "data" not in f or not isinstance(f["data"], h5py.Group):
            report.skip("file", str(fpath), "no 'data' group (not a robomimic / LIBERO file)")
            continue
          data = f["data"]
          env_args = _attr_json(data.attrs, "env_args")
          demos = sorted((k for k in data.keys() if isinstance(data[k], h5py.Group)), key=_demo_order)
          if filter_key is not None:
            if f"mask/{filter_key}" not in f:
              report.skip("file", str(fpath), f"no mask/{filter_key} (filter keys: "
                          f"{sorted(f['mask'].keys()) if 'mask' in f else []})")
              continue
            keep = {x.decode() if isinstance(x, bytes) else str(x) for x in f[f"mask/{filter_key}"][()]}
            demos = [d for d in demos if d in keep]
          if max_demos is not None:
            demos = demos[:max_demos]
          if demos and not any("obs" in data[d] for d in demos):
            raw = any("states" in data[d] for d in demos)
            report.skip("file", str(fpath), (RAW_ROBOSUITE_HINT if raw else "its demos have no 'obs' group"))
            continue
          ctx = _file_context(fpath, data, env_args, calibration, cameras, embodiment, task,
                              instruction, action_space, report)
        except Exception as e:  # damaged metadata
          report.skip("file", str(fpath), f"unreadable ({type(e).__name__}: {e})")
          continue
        if ctx is None:
          continue
        for demo in demos:
          name = f"{fpath.name}:{demo}"
          try:
            ep = _demo_episode(data[demo], name, ctx, kinematics, image_size, fit, p0_offset_m,
                               gripper_open_m, report)
          except Exception as e:
            report.skip("demo", name, f"{type(e).__name__}: {e}")
            continue
          yield ep

  return C.EpisodeStream("robomimic", run)


def _file_context(fpath, data, env_args, calibration, cameras, embodiment, task, instruction,
                  action_space, report) -> Optional[dict]:
  env_kwargs = env_args.get("env_kwargs", {}) or {}
  robots = env_kwargs.get("robots", ["Panda"])
  robots = [robots] if isinstance(robots, str) else list(robots)
  if len(robots) != 1:
    report.skip("file", str(fpath), f"{len(robots)} robots {robots}: only single-arm robosuite "
                "environments are supported")
    return None
  emb = embodiment or str(robots[0]).lower()
  if C.registered(emb):
    from ucag_jax import embodiments
    family = embodiments.get(emb).family
    if family != "single_arm":
      report.skip("file", str(fpath), f"embodiment {emb!r} is {family}, robomimic demos are single-arm")
      return None
  problem = _attr_json(data.attrs, "problem_info")
  env_name = str(env_args.get("env_name", "")) or fpath.stem
  stem_words = re.sub(r"_demo$", "", fpath.stem).replace("_", " ").strip()
  ctx_task = task or str(problem.get("problem_name") or env_name or fpath.stem)
  ctx_instr = instruction or str(problem.get("language_instruction") or
                                 (stem_words if problem else env_name) or ctx_task)
  fps = float(env_kwargs.get("control_freq", 20.0) or 20.0)
  cfg = controller_config(env_args)
  ctype = str(cfg.get("type", "")).upper()
  space = action_space
  if space == "auto":
    if ctype == "JOINT_POSITION":
      space = "joint_absolute" if str(cfg.get("input_type", "delta")).lower() == "absolute" else "joint_delta"
    else:
      space = "eef"
  if space == "eef":
    report.note(f"{fpath.name}: actions are {ctype or 'unknown-controller'} (not joint-space): "
                "commands are masked (command_mask all False)")
  if calibration is None:
    found = discover_cameras(fpath)
    names = list(cameras) if cameras is not None else found
    wh = {}
    first = sorted(data.keys(), key=_demo_order)[0]
    for n in names:
      k = _find(data[first]["obs"], [n + s for s in IMAGE_SUFFIXES])
      if k is not None:
        wh[n] = (data[first]["obs"][k].shape[2], data[first]["obs"][k].shape[1])
    w, h = next(iter(wh.values()), (128, 128))
    calib = C.placeholder_calibration(names, w, h)
    report.note(f"{fpath.name}: no calibration given: identity camera poses and a 45° placeholder "
                "K; base_valid False")
  else:
    calib = calibration
    names = list(cameras) if cameras is not None else list(calib.cameras)
  return dict(calib=calib, names=names, embodiment=emb, task=ctx_task, instruction=ctx_instr,
              fps=fps, space=space, cfg=cfg)


def _demo_episode(g: h5py.Group, name: str, ctx: dict, kinematics, S: int, fit: str,
                  p0_offset_m: float, gripper_open_m: float, report: C.AdapterReport) -> schema.Episode:
  if "actions" not in g or "obs" not in g:
    raise KeyError("demo lacks 'actions' or 'obs'")
  obs = g["obs"]
  actions = np.asarray(g["actions"][()], np.float64)
  if actions.ndim != 2:
    raise ValueError(f"actions must be (T, A), got {actions.shape}")
  T = actions.shape[0]
  if T < 1:
    raise ValueError("demo has no frames")
  ns = g.attrs.get("num_samples")
  if ns is not None and int(ns) != T:
    report.note(f"{name}: num_samples={int(ns)} but actions has {T} rows; using {T}")

  def get(kind, width=None):
    k = _find(obs, OBS_KEYS[kind])
    if k is None:
      return None
    a = np.asarray(obs[k][()], np.float64)
    if a.ndim == 1:
      a = a[:, None]
    if a.shape[0] != T:
      raise ValueError(f"obs/{k} has {a.shape[0]} frames, actions {T}")
    if width is not None and a.shape[1] != width:
      raise ValueError(f"obs/{k} has shape {a.shape}, expected (T, {width})")
    return a

  q = get("joint_pos")
  eef_p, eef_q, grip = get("eef_pos", 3), get("eef_quat", 4), get("gripper_qpos")
  f32 = np.float32
  proprio = np.zeros((T, 80))
  pmask = np.zeros(80, bool)
  n = 0
  if q is not None:
    n = q.shape[1]
    if n > layout.BLOCK:
      raise ValueError(f"{n} arm joints do not fit the 10 arm slots")
    proprio[:, :n] = q
    pmask[:n] = True
  if grip is not None:
    proprio[:, HAND_SLOT] = grip[:, 0]
    pmask[HAND_SLOT] = True
  if kinematics is not None:
    km = layout.command_mask(kinematics)
    if (pmask & km).sum() != km.sum():
      raise ValueError(f"kinematics {kinematics!r} needs slots {np.flatnonzero(km).tolist()}, the demo "
                       f"provides {np.flatnonzero(pmask).tolist()}")

  # Commands.
  command = np.zeros((T, 80))
  cmask = np.zeros(80, bool)
  space = ctx["space"]
  if space in ("joint_delta", "joint_absolute"):
    if q is None or actions.shape[1] < n:
      report.note(f"{name}: joint-space actions but no joint positions / too few action dims: "
                  "commands masked")
    else:
      a = actions[:, :n]
      command[:, :n] = a if space == "joint_absolute" else q + _scale_delta(a, ctx["cfg"])
      cmask[:n] = True
      if actions.shape[1] > n:
        g_act = np.clip(actions[:, n], -1.0, 1.0)
        command[:, HAND_SLOT] = 0.5 * gripper_open_m * (1.0 - g_act) / 2.0
        cmask[HAND_SLOT] = True

  # Anchors.
  arm_valid = np.array([True, False])
  ch = np.zeros((T, 2, 3), bool)
  R = np.broadcast_to(np.eye(3), (T, 2, 3, 3)).copy()
  p0 = np.zeros((T, 2, 3))
  p1 = np.zeros((T, 2, 3))
  gamma = np.zeros((T, 2))
  J = np.zeros((T, 2, 9, 80), f32)
  J_valid = False
  fk = C.robot_fk(kinematics, proprio) if kinematics is not None else None
  if fk is not None:
    J, J_valid = fk["J"], True
  Twb = ctx["calib"].T_world_base
  if eef_p is not None:
    p1[:, 0] = eef_p
    if eef_q is not None:
      R[:, 0] = C.quat_wxyz_to_matrix(eef_q[:, [3, 0, 1, 2]])  # robosuite xyzw -> wxyz
      p0[:, 0] = eef_p - p0_offset_m * R[:, 0, :, 2]
      ch[:, 0, 1] = True
    else:
      p0[:, 0] = eef_p
      report.note(f"{name}: no end-effector orientation: p0 = p1 and the rotation channel is masked")
    ch[:, 0, 0] = True
  elif fk is not None:
    w = lambda p: np.einsum("ij,taj->tai", Twb[:3, :3], p) + Twb[:3, 3]
    p0, p1 = w(fk["p0"]), w(fk["p1"])
    R = np.einsum("ij,tajk->taik", Twb[:3, :3], fk["R"])
    ch[:, 0, :2] = True
  else:
    raise KeyError(f"no end-effector position ({'/'.join(OBS_KEYS['eef_pos'])}) and no kinematics "
                   "model to compute the anchors")
  if grip is not None:
    width = grip[:, 0] - grip[:, 1] if grip.shape[1] >= 2 else 2.0 * grip[:, 0]
    gamma[:, 0] = np.clip(width / gripper_open_m, 0.0, 1.0)
    ch[:, 0, 2] = True
  p0[:, 1], p1[:, 1], R[:, 1], gamma[:, 1] = p0[:, 0], p1[:, 0], R[:, 0], gamma[:, 0]

  # Views.
  names = ctx["names"]
  calib = ctx["calib"]
  K = len(names)
  rgb = np.zeros((T, K, S, S, 3), np.uint8)
  view_valid = np.zeros((T, K), bool)
  wh = {}
  for k, cam in enumerate(names):
    key = _find(obs, [cam + s for s in IMAGE_SUFFIXES])
    if key is None:
      report.mask(name, cam, "no images in this demo")
      continue
    imgs = obs[key]
    if imgs.ndim != 4 or imgs.shape[0] != T or imgs.shape[-1] != 3:
      report.mask(name, cam, f"images {key} have shape {imgs.shape}, expected ({T}, H, W, 3)")
      continue
    data_k = C.orient(np.asarray(imgs[()], np.uint8), calib.get(cam))
    wh[cam] = (data_k.shape[2], data_k.shape[1])
    for t in range(T):
      rgb[t, k] = C.fit_square(data_k[t], S, fit)
    view_valid[:, k] = True
  T_world_eef = C.poses(R, p1)
  T_wc, T_bc, Ks = C.camera_geometry(calib, names, T, S, wh, fit, T_world_eef=T_world_eef)

  frame_valid = C.finite_frames(proprio, p0, p1, R, gamma, T_wc)
  proprio, command = np.nan_to_num(proprio), np.nan_to_num(command)
  ch &= frame_valid[:, None, None]
  moves = any(calib.get(c).moves for c in names)
  emb = ctx["embodiment"]
  if C.registered(emb):
    from ucag_jax import embodiments
    domain = schema.FAMILY_DOMAIN[embodiments.get(emb).family]
  else:
    domain = "single_arm"
  meta = schema.EpisodeMeta(
      embodiment=emb, domain=domain, task=ctx["task"], instruction=ctx["instruction"],
      source="robomimic", fps=ctx["fps"], camera_names=tuple(names), camera_moves=bool(moves),
      success=True, seed=-1, image_size=S)
  ep = schema.Episode(
      meta=meta, proprio=proprio.astype(f32), proprio_mask=pmask, command=command.astype(f32),
      command_mask=cmask, p0_world=np.nan_to_num(p0).astype(f32), p1_world=np.nan_to_num(p1).astype(f32),
      R_world=np.nan_to_num(R).astype(f32), gripper=np.nan_to_num(gamma).astype(f32),
      arm_valid=arm_valid, channel_valid=ch, T_world_cam=T_wc, T_base_cam=T_bc,
      base_valid=np.array(not calib.placeholder), K=Ks, view_valid=view_valid,
      J=np.asarray(J, f32), J_valid=np.array(bool(J_valid)), frame_valid=frame_valid,
      rgb=rgb if K else None)
  return schema.validate_episode(ep, where=name)
