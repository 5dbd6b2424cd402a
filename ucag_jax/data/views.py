"""Views of stored simulated episodes: re-rendering from physics state, and view augmentation.

Simulated episodes keep the state of every frame (``qpos`` plus the mocap
poses of a moving camera), so any camera can be rendered afterwards with the
same ray-cast renderer the environments use (:mod:`ucag_jax.sim.render`).
Image augmentation: :func:`colour_jitter`, and :func:`randomise_background` (the table and
floor recoloured and patterned, from the geom ids rendered at the frame's state). View augmentation re-samples the pose of a camera, renders the new view and
recomputes every camera-frame label for it: since the labels are computed
from world-frame anchors and ``T_world_cam`` (:func:`ucag_jax.anchors.motion_chunk`),
replacing ``T_world_cam`` by the perturbed pose and ``T_base_cam`` by
``T_base_world @ T_world_cam'`` is all it takes.

Shapes: N frames to render, S image side, G geoms, M mocap bodies.
"""

from __future__ import annotations

import functools

import cv2
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax.sim import perturb_image
from ucag_jax.sim import render as render_lib


def perturb_T_world_cam(rng: np.random.Generator, T_world_cam: np.ndarray, shift_m: float,
                        rot_rad: float) -> np.ndarray:
  """A re-sampled camera pose near ``T_world_cam``.

  The camera moves by a uniform offset of up to ``shift_m`` per axis and turns
  by a rotation vector of up to ``rot_rad`` per axis, both in its own frame.

  Args:
    T_world_cam: ``(4, 4)`` OpenCV camera pose.

  Returns:
    ``T_cam_newcam (4, 4)``: apply as ``T_world_cam @ T_cam_newcam`` to every
    frame of a window (a moving camera keeps its motion).
  """
  del T_world_cam  # the delta lives in the camera frame
  w = rng.uniform(-rot_rad, rot_rad, 3)
  t = rng.uniform(-shift_m, shift_m, 3)
  R, _ = cv2.Rodrigues(w)
  T = np.eye(4)
  T[:3, :3], T[:3, 3] = R, t
  return T


class SceneRenderer:
  """Renders stored states of one embodiment's scene (host side, jitted core).

  Args:
    embodiment: registry name (its scene from :func:`ucag_jax.sim.scenes.get_scene`).
    image_size: S.
  """

  def __init__(self, embodiment: str, image_size: int):
    from ucag_jax.sim import scenes
    self.scene = scenes.get_scene(embodiment)
    self.model = self.scene.model
    self.data = mujoco.MjData(self.model)
    self.render_model = render_lib.RenderModel.from_mujoco(self.model)
    self.config = render_lib.RenderConfig(size=int(image_size))
    rm, cfg = self.render_model, self.config
    self._render = jax.jit(jax.vmap(lambda gx, gm, T, K: render_lib.render(rm, cfg, gx, gm, T, K)))
    self._ids = jax.jit(jax.vmap(lambda gx, gm, T, K: render_lib.render_geom_ids(rm, cfg, gx, gm, T, K)))

  def geom_poses(self, qpos: np.ndarray, mocap_pos: np.ndarray | None = None,
                 mocap_quat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``geom_xpos (N, G, 3)``, ``geom_xmat (N, G, 3, 3)`` float32 for ``qpos (N, nq)``."""
    m, d = self.model, self.data
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != m.nq:
      raise ValueError(f"qpos must have shape (N, {m.nq}) for scene {self.scene.name!r}, got {qpos.shape}")
    N = qpos.shape[0]
    gx = np.zeros((N, m.ngeom, 3), np.float32)
    gm = np.zeros((N, m.ngeom, 3, 3), np.float32)
    for i in range(N):
      d.qpos[:] = qpos[i]
      if m.nmocap and mocap_pos is not None:
        d.mocap_pos[:], d.mocap_quat[:] = mocap_pos[i], mocap_quat[i]
      mujoco.mj_kinematics(m, d)
      gx[i], gm[i] = d.geom_xpos, d.geom_xmat.reshape(-1, 3, 3)
    return gx, gm

  def render(self, qpos: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray,
             mocap_pos: np.ndarray | None = None, mocap_quat: np.ndarray | None = None,
             ) -> tuple[np.ndarray, np.ndarray]:
    """Render N states from N cameras.

    Args:
      qpos: ``(N, nq)``; mocap_pos ``(N, M, 3)``, mocap_quat ``(N, M, 4)`` if the scene has mocap bodies.
      T_world_cam: ``(N, 4, 4)``; K: ``(N, 3, 3)`` intrinsics for an S x S image.

    Returns:
      ``rgb (N, S, S, 3)`` uint8 and ``depth_m (N, S, S)`` float32.
    """
    gx, gm = self.geom_poses(qpos, mocap_pos, mocap_quat)
    f = self._render(jnp.asarray(gx), jnp.asarray(gm), jnp.asarray(T_world_cam, jnp.float32),
                     jnp.asarray(K, jnp.float32))
    return np.asarray(f.rgb), np.asarray(f.depth_m)

  @functools.cached_property
  def geom_rgb(self) -> np.ndarray:
    """``(G, 3)`` float32 material colours of the render model (host copy, made once)."""
    return np.asarray(self.render_model.geom_rgba, np.float32)[:, :3]

  @functools.cached_property
  def background_geom_ids(self) -> tuple[int, ...]:
    """Ids of the floor and table geoms, plus -1 (pixels that hit nothing): what the suite's
    background perturbation changes (:func:`ucag_jax.sim.perturb.geom_ids_by_prefix`)."""
    from ucag_jax.sim import perturb  # noqa: PLC0415
    return perturb.geom_ids_by_prefix(self.model, ("floor", "table")) + (-1,)

  def geom_ids(self, qpos: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray,
               mocap_pos: np.ndarray | None = None, mocap_quat: np.ndarray | None = None) -> np.ndarray:
    """Geom-id images ``(N, S, S)`` int32 (-1 on a miss) for the same inputs as :meth:`render`."""
    gx, gm = self.geom_poses(qpos, mocap_pos, mocap_quat)
    ids = self._ids(jnp.asarray(gx), jnp.asarray(gm), jnp.asarray(T_world_cam, jnp.float32),
                                jnp.asarray(K, jnp.float32))
    return np.asarray(ids)


@functools.lru_cache(maxsize=8)
def scene_renderer(embodiment: str, image_size: int) -> SceneRenderer:
  """A cached :class:`SceneRenderer` per (embodiment, size)."""
  return SceneRenderer(embodiment, image_size)


def colour_jitter(rng: np.random.Generator, rgb_KxSxSx3: np.ndarray, amount: float) -> np.ndarray:
  """Brightness, contrast and saturation jitter, one draw per sample (all its views).

  Args:
    rgb_KxSxSx3: uint8 views.
    amount: each factor is drawn from ``[1 - amount, 1 + amount]``.

  Returns:
    uint8 of the same shape.
  """
  if amount <= 0:
    return rgb_KxSxSx3
  b, c, s = rng.uniform(1 - amount, 1 + amount, 3)
  x = rgb_KxSxSx3.astype(np.float32) / 255.0
  grey = x.mean(-1, keepdims=True)
  x = grey + s * (x - grey)  # saturation
  x = x.mean((-3, -2, -1), keepdims=True) + c * (x - x.mean((-3, -2, -1), keepdims=True))  # contrast
  x = b * x  # brightness
  return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)


def randomise_background(rng: np.random.Generator, rgb_SxSx3: np.ndarray, geom_id_SxS: np.ndarray,
                         geom_rgb_Gx3: np.ndarray, background_ids: tuple[int, ...], severity: float) -> np.ndarray:
  """The suite's background family, in image space, for training: new table and floor colours and a pattern.

  Each background geom ``g`` gets a colour ``c_g ~ U[0, 1]^3`` blended in with weight ``severity``
  as :func:`ucag_jax.sim.perturb.perturb_background` blends it into the material: a pixel's shading
  (its colour over the geom's material colour) is kept, so ``pixel <- pixel * ((1 - s) + s c_g / rgb_g)``.
  Then :func:`ucag_jax.sim.perturb_image.pattern_background` lays a checker or stripes over every
  background pixel (``-1``, nothing hit, included). Other pixels are unchanged.

  Args:
    rng: numpy generator (colours and the pattern's key).
    rgb_SxSx3: uint8 view. geom_id_SxS: int32 geom ids of the same view (-1: no hit).
    geom_rgb_Gx3: the renderer's material colours. background_ids: geoms (and -1) to change.
    severity: in [0, 1].

  Returns:
    uint8 ``(S, S, 3)``.
  """
  G = geom_rgb_Gx3.shape[0]
  ids = [g for g in background_ids if g >= 0]
  gain_Gx3 = np.ones((G + 1, 3), np.float32)  # row G: pixels that hit nothing (pattern only)
  c = rng.uniform(0.0, 1.0, (len(ids), 3)).astype(np.float32)
  base = np.maximum(np.asarray(geom_rgb_Gx3, np.float32)[ids], 0.05)
  gain_Gx3[ids] = (1.0 - severity) + severity * c / base
  rows = np.where(geom_id_SxS >= 0, geom_id_SxS, G)
  x = np.asarray(rgb_SxSx3, np.float32) * gain_Gx3[rows]
  out = np.clip(np.round(x), 0, 255).astype(np.uint8)
  key = jax.random.PRNGKey(int(rng.integers(0, 2**31 - 1)))
  return np.asarray(_pattern(key, out, np.asarray(geom_id_SxS, np.int32), np.asarray(background_ids, np.int32),
                             np.float32(severity)))


_pattern = jax.jit(perturb_image.pattern_background)
