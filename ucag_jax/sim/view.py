"""Watch a scripted rollout: an mp4 of the rendered views with p0/p1 drawn, and a brax HTML page.

::

  python -m ucag_jax.sim.view --embodiment panda --steps 80 --out runs/view/panda.mp4 \\
      [--html runs/view/panda.html] [--size 128] [--all-views] [--still PATH] [--seed 0]

Runs the demo motion (:mod:`ucag_jax.experts.demo`) of the embodiment on the C
backend, renders every control step with the library renderer
(:mod:`ucag_jax.sim.render`, through ``Env.observe``), projects p0 and p1 of
each manipulator into each view with that view's intrinsics ``K`` and
``T_world_cam`` (``uv = project(K, T_cam_world p_world)``), draws them (p0
orange, p1 magenta, a line between them, a legend), and writes:

* ``--out``: an mp4 (``cv2.VideoWriter``, fourcc ``mp4v``) at the control rate
  (20 fps), one frame per control step after the reset frame;
* ``--html``: a brax viewer page (``brax.io.html.render``) of the same rollout,
  body poses from C MuJoCo ``xpos`` / ``xquat`` (wxyz). The page loads
  three.js and brax's viewer.js from public CDNs, so it needs a network to
  display. brax colours geoms by ``geom_rgba`` only; the scenes colour by
  material, so a copy of the model with each material's rgba baked into its
  geoms is what brax loads;
* for the human hand, p0 = kp00 and p1 = (kp04 + kp08) / 2 by FK of the hand
  model (``Env.observe``'s anchors of the hand stay at its home pose: it has
  no command slots);
* ``--still``: one PNG, the frame in which an object is farthest from where it
  started (the last frame if nothing moved).

Frames are ``S * scale`` pixels per view (``--scale``, default: the smallest
integer making a view at least 256 px), nearest-neighbour upscaled so the
overlay stays legible at small render sizes.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import pathlib
import sys
import time
import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry
from ucag_jax.experts import demo
from ucag_jax.sim import envs
from ucag_jax.sim import scenes as scenes_lib

P0_BGR = (0, 140, 255)  # orange
P1_BGR = (255, 0, 255)  # magenta
_MIN_VIEW_PX = 256


# ---- task ---------------------------------------------------------------------------------------


@_pytree.dataclass
class HomeParams:
  """Objects at their home placement: ``object_qpos (O, 7)``."""

  object_qpos: jax.Array


class HomeTask:
  """Objects exactly at the scene's home placement; never succeeds (viewing only)."""

  name = "home"

  def sample(self, key, scene):
    del key
    q = np.asarray(scene.home_qpos)
    return HomeParams(object_qpos=jnp.asarray(np.stack([q[scene.object_qpos_adr(n):scene.object_qpos_adr(n) + 7]
                                                     for n in scene.objects])))

  def success(self, static, params, qpos):
    return jnp.zeros((), bool)

  def instruction(self, params, paraphrase=0, heldout=False):
    return ""


# ---- projection and drawing ---------------------------------------------------------------------


def project_anchors(K: jax.Array, T_world_cam: jax.Array, p_world: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Pixel coordinates of world points in one view.

  Args:
    K: ``(3, 3)`` intrinsics; T_world_cam: ``(4, 4)`` OpenCV camera pose.
    p_world: ``(*, 3)`` points (m).

  Returns:
    ``uv (*, 2)`` (x right, y down, pixel centres at +0.5) and ``in_front (*,)``.
  """
  T_cam_world = geometry.se3_inverse(T_world_cam)
  flat = jnp.reshape(p_world, (-1, 3))
  uv, front = jax.vmap(lambda p: geometry.project(K, geometry.se3_apply(T_cam_world, p)))(flat)
  return uv.reshape(p_world.shape[:-1] + (2,)), front.reshape(p_world.shape[:-1])


_project_views = jax.jit(jax.vmap(project_anchors, in_axes=(0, 0, None)))  # over views


def _draw_view(rgb: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, ok0: np.ndarray, ok1: np.ndarray,
               arm_valid: np.ndarray, scale: int, caption: str) -> np.ndarray:
  """One view as BGR uint8 ``(S*scale, S*scale, 3)`` with the anchors drawn (host side)."""
  import cv2
  img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
  if scale > 1:
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
  side = img.shape[0]
  r = max(3, side // 64)
  for m in np.flatnonzero(arm_valid):
    a, b = uv0[m] * scale, uv1[m] * scale
    pa, pb = tuple(int(round(v)) for v in a), tuple(int(round(v)) for v in b)
    if ok0[m] and ok1[m]:
      cv2.line(img, pa, pb, (255, 255, 255), 1, cv2.LINE_AA)
    if ok0[m]:
      cv2.circle(img, pa, r, P0_BGR, -1, cv2.LINE_AA)
      cv2.circle(img, pa, r, (0, 0, 0), 1, cv2.LINE_AA)
    if ok1[m]:
      cv2.circle(img, pb, r, P1_BGR, 2, cv2.LINE_AA)
    if arm_valid.sum() > 1 and ok1[m]:
      cv2.putText(img, "LR"[m], (pb[0] + r + 1, pb[1] + r), cv2.FONT_HERSHEY_SIMPLEX, 0.35 * side / 256,
                  (255, 255, 255), 1, cv2.LINE_AA)
  # Legend (top left) and caption (bottom left).
  fs = 0.38 * side / 256
  lh = int(14 * side / 256)
  cv2.rectangle(img, (2, 2), (int(2 + 118 * side / 256), 2 + 2 * lh + 4), (0, 0, 0), -1)
  for i, (col, text) in enumerate(((P0_BGR, "p0 (wrist)"), (P1_BGR, "p1 (grasp point)"))):
    y = 2 + lh * (i + 1) - lh // 4
    cv2.circle(img, (10, y - lh // 4), r, col, -1 if i == 0 else 2, cv2.LINE_AA)
    cv2.putText(img, text, (10 + 2 * r, y), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
  cv2.putText(img, caption, (4, side - 5), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
  return img


def compose_frame(obs, p0_world, p1_world, b: int, views, arm_valid, scale: int, captions) -> np.ndarray:
  """Environment ``b``'s views side by side with anchors drawn: BGR ``(S*scale, n*S*scale, 3)``.

  ``p0_world, p1_world (B, 2, 3)`` are the anchors to draw (``Controller.anchors``).
  """
  tiles = []
  p = jnp.stack([p0_world[b], p1_world[b]])  # (2 anchors, 2 arms, 3)
  ks = np.asarray(views)
  uv_all, ok_all = _project_views(jnp.asarray(obs.K[b])[ks], jnp.asarray(obs.T_world_cam[b])[ks], p)
  uv_all, ok_all = np.asarray(uv_all), np.asarray(ok_all)  # (V, 2 anchors, 2 arms, 2), (V, 2, 2)
  for i, (k, cap) in enumerate(zip(views, captions)):
    uv, ok = uv_all[i], ok_all[i]
    tiles.append(_draw_view(np.asarray(obs.rgb[b, k]), uv[0], uv[1], ok[0], ok[1], arm_valid, scale, cap))
  return np.concatenate(tiles, axis=1)


# ---- brax viewer ----------------------------------------------------------------------------------


def body_poses(env: envs.Env, state) -> tuple[np.ndarray, np.ndarray]:
  """C backend: ``xpos (B, nbody, 3)`` and ``xquat (B, nbody, 4)`` (wxyz) of every body."""
  m, d = env.model, mujoco.MjData(env.model)
  B = np.shape(state.qpos)[0]
  xpos, xquat = np.zeros((B, m.nbody, 3)), np.zeros((B, m.nbody, 4))
  for b in range(B):
    mujoco.mj_setState(m, d, np.asarray(state.physics[b]), mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_kinematics(m, d)
    xpos[b], xquat[b] = d.xpos, d.xquat
  return xpos, xquat


def brax_model(model: mujoco.MjModel) -> mujoco.MjModel:
  """A copy of ``model`` with each geom's material rgba baked into ``geom_rgba`` (brax reads only that)."""
  m = copy.copy(model)
  has = m.geom_matid >= 0
  m.geom_rgba[has] = m.mat_rgba[m.geom_matid[has]]
  return m


def brax_html(model: mujoco.MjModel, xpos_T: np.ndarray, xquat_T: np.ndarray, height: int = 480) -> str:
  """brax viewer HTML of a trajectory: ``xpos_T (T, nbody, 3)``, ``xquat_T (T, nbody, 4)`` wxyz."""
  from brax import base
  from brax.io import html
  from brax.io import mjcf
  with warnings.catch_warnings():
    warnings.simplefilter("ignore", UserWarning)  # brax's "not actively maintained" notice
    sys_ = mjcf.load_model(brax_model(model))
  n = model.nbody - 1  # brax links are the bodies after the world body
  states = []
  for pos, quat in zip(xpos_T, xquat_T):
    x = base.Transform(pos=jnp.asarray(pos[1:], jnp.float32), rot=jnp.asarray(quat[1:], jnp.float32))
    zeros = jnp.zeros((n, 3))
    states.append(base.State(q=jnp.zeros(model.nq), qd=jnp.zeros(model.nv), x=x,
                             xd=base.Motion(ang=zeros, vel=zeros), contact=None))
  return html.render(sys_, states, height=height, colab=False)


# ---- rollout ----------------------------------------------------------------------------------------


@dataclasses.dataclass
class Rollout:
  """What :func:`run` recorded (environment 0).

  Attributes:
    frames: ``(T + 1, H, W, 3)`` BGR uint8, the reset frame first.
    xpos, xquat: ``(T + 1, nbody, 3 / 4)`` body poses (world, quat wxyz).
    obj_disp_m: ``(T + 1, O)`` each object's distance from its start (m).
    p1_world: ``(T + 1, 2, 3)``.
    objects: object names.
    seconds: wall time of the loop.
  """

  frames: np.ndarray
  xpos: np.ndarray
  xquat: np.ndarray
  obj_disp_m: np.ndarray
  p1_world: np.ndarray
  objects: tuple[str, ...]
  seconds: float


def _task_for(embodiment: str, task: str | None):
  if task in (None, "home"):
    return HomeTask()
  from ucag_jax.sim import tasks  # a named task needs the tasks module
  for t in tasks.tasks_for(embodiment):
    if getattr(t, "name", None) == task:
      return t
  raise KeyError(f"no task {task!r} for {embodiment!r}; have {[t.name for t in tasks.tasks_for(embodiment)]}")


def run(embodiment: str, steps: int | None = None, size: int = 128, all_views: bool = False,
        scale: int | None = None, seed: int = 0, task: str | None = None) -> Rollout:
  """The scripted motion of one environment on the C backend, rendered every control step."""
  env = envs.Env(embodiment, _task_for(embodiment, task), backend="c", image_size=size)
  ctl = demo.DemoMotion(env)
  steps = ctl.n_steps if steps is None else int(steps)
  scale = scale or max(1, -(-_MIN_VIEW_PX // size))
  views = list(range(len(env.scene.cameras))) if all_views else [0]
  arm_valid = np.asarray(env.robot.arm_valid)
  static = env.static

  state = env.reset_batch(jax.random.PRNGKey(seed)[None])
  obs = env.observe(state)
  scripts = ctl.scripts(state, obs)
  obj0 = np.asarray(static.object_poses(state.qpos[0]))[:, :3]
  frames, xs, qs, disp, p1s = [], [], [], [], []

  def record(t, state, obs):
    caps = [f"{embodiment} {env.scene.cameras[k]} t={t}" for k in views]
    p0, p1 = ctl.anchors(state, obs)
    frames.append(compose_frame(obs, p0, p1, 0, views, arm_valid, scale, caps))
    x, q = body_poses(env, state)
    xs.append(x[0])
    qs.append(q[0])
    disp.append(np.linalg.norm(np.asarray(static.object_poses(state.qpos[0]))[:, :3] - obj0, axis=-1))
    p1s.append(np.asarray(p1[0]))

  t0 = time.perf_counter()
  record(0, state, obs)
  for t in range(steps):
    state = ctl.step(scripts, state, obs, t)
    obs = env.observe(state)
    record(t + 1, state, obs)
  return Rollout(frames=np.stack(frames), xpos=np.stack(xs),
                 xquat=np.stack(qs), obj_disp_m=np.stack(disp), p1_world=np.stack(p1s), objects=env.scene.objects,
                 seconds=time.perf_counter() - t0)


def write_mp4(path: str | pathlib.Path, frames: np.ndarray, fps: float = envs.CONTROL_HZ) -> None:
  """``frames (T, H, W, 3)`` BGR uint8 → mp4 (fourcc mp4v)."""
  import cv2
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  h, w = frames.shape[1:3]
  vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
  if not vw.isOpened():
    raise RuntimeError(f"cv2.VideoWriter could not open {path} (mp4v)")
  for f in frames:
    vw.write(np.ascontiguousarray(f))
  vw.release()


def still_index(obj_disp_m: np.ndarray) -> int:
  """The frame where some object is farthest from its start (the last frame if none moved)."""
  moved = obj_disp_m.max(axis=-1)
  return int(np.argmax(moved)) if moved.max() > 1e-3 else len(moved) - 1


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m ucag_jax.sim.view", description=__doc__.split("\n")[0])
  ap.add_argument("--embodiment", default="panda", choices=scenes_lib.names())
  ap.add_argument("--steps", type=int, default=None, help="control steps (default: the script's length)")
  ap.add_argument("--out", default=None, help="mp4 path (default runs/view/<embodiment>.mp4)")
  ap.add_argument("--html", default=None, help="brax HTML viewer page to write")
  ap.add_argument("--size", type=int, default=128, help="render side S (px)")
  ap.add_argument("--scale", type=int, default=None, help="integer upscale of each view")
  ap.add_argument("--all-views", action="store_true", help="all K views side by side (default: main only)")
  ap.add_argument("--still", default=None, help="write the frame where an object moved most as PNG")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--task", default=None, help="task name from ucag_jax.sim.tasks (default: home layout)")
  args = ap.parse_args(argv)
  import cv2

  out = pathlib.Path(args.out or f"runs/view/{args.embodiment}.mp4")
  ro = run(args.embodiment, args.steps, args.size, args.all_views, args.scale, args.seed, args.task)
  write_mp4(out, ro.frames)
  h, w = ro.frames.shape[1:3]
  print(f"wrote {out}: {len(ro.frames)} frames {w}x{h} at {envs.CONTROL_HZ:g} fps "
        f"({out.stat().st_size / 1e3:.0f} kB; rollout+render {ro.seconds:.1f} s)")
  final = ro.obj_disp_m[-1]
  peak = ro.obj_disp_m.max(axis=0)
  moved = [f"{n} {100 * peak[i]:.1f} cm (final {100 * final[i]:.1f})" for i, n in enumerate(ro.objects)
           if peak[i] > 0.005]
  print("objects moved: " + (", ".join(moved) if moved else "none > 0.5 cm"))
  if args.html:
    html_path = pathlib.Path(args.html)
    html_path.parent.mkdir(parents=True, exist_ok=True)
    env_model = scenes_lib.get_scene(args.embodiment).model
    html_path.write_text(brax_html(env_model, ro.xpos, ro.xquat))
    print(f"wrote {html_path}: brax viewer, {len(ro.xpos)} states ({html_path.stat().st_size / 1e3:.0f} kB)")
  if args.still:
    i = still_index(ro.obj_disp_m)
    still = pathlib.Path(args.still)
    still.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(still), ro.frames[i], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {still}: frame {i} ({still.stat().st_size / 1e3:.0f} kB)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
