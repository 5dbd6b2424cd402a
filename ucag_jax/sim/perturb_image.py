"""Image-space perturbations (pure JAX, one image): the background pattern and sensor noise.

The post-render halves of the ``background`` and ``noise`` families of
:mod:`ucag_jax.sim.perturb` (which re-exports every name here); magnitudes at
severity ``s = 1`` are the module constants (see that module's docstring).

Shapes: S image side (px), Gb background geoms.
"""

from __future__ import annotations

import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

BACKGROUND_PATTERN_CONTRAST = 0.5
BACKGROUND_PERIOD_FRAC = (1.0 / 16.0, 1.0 / 4.0)  # pattern period, fraction of the image side
NOISE_STD = 0.08  # fraction of full scale (255)
BLUR_SIGMA_PX = 1.5
JPEG_QUALITY_MIN = 10.0
NOISE_KINDS = ("blur", "gaussian", "jpeg")  # applied in this order


def to_float(rgb_uint8: jax.Array) -> jax.Array:
  """uint8 pixels as float32 levels (0..255)."""
  return rgb_uint8.astype(jnp.float32)


def to_uint8(x: jax.Array) -> jax.Array:
  """Float levels rounded and clipped to uint8."""
  return jnp.clip(jnp.round(x), 0.0, 255.0).astype(jnp.uint8)


def pattern_background(key: jax.Array, rgb: jax.Array, geom_id_img: jax.Array, background_geom_ids: jax.Array,
                       severity: float | jax.Array) -> jax.Array:
  """Checker or stripe pattern on background pixels, in image space (no textures needed).

  Args:
    key: PRNG key (pattern kind, period S/16..S/4 px, angle, phase).
    rgb: ``(S, S, 3)`` uint8.
    geom_id_img: ``(S, S)`` int32 geom ids from the renderer.
    background_geom_ids: ``(Gb,)`` ids whose pixels get the pattern.
    severity: ``()``; alternate cells are darkened by ``0.5 s``.

  Returns:
    ``(S, S, 3)`` uint8; pixels of other geoms are unchanged.
  """
  H, W = geom_id_img.shape
  k_kind, k_period, k_angle, k_phase = jax.random.split(key, 4)
  period_px = H * jax.random.uniform(k_period, (), jnp.float32, *BACKGROUND_PERIOD_FRAC)
  theta = jax.random.uniform(k_angle, (), jnp.float32, 0.0, jnp.pi)
  phase_2 = jax.random.uniform(k_phase, (2,), jnp.float32, 0.0, 2.0) * period_px
  i, j = jnp.meshgrid(jnp.arange(H, dtype=jnp.float32) + 0.5, jnp.arange(W, dtype=jnp.float32) + 0.5, indexing="ij")
  u = (jnp.cos(theta) * j + jnp.sin(theta) * i + phase_2[0]) / period_px
  v = (-jnp.sin(theta) * j + jnp.cos(theta) * i + phase_2[1]) / period_px
  stripes = jnp.floor(u) % 2
  checker = (jnp.floor(u) + jnp.floor(v)) % 2
  cell_HxW = jnp.where(jax.random.bernoulli(k_kind), checker, stripes)
  gain_HxW = 1.0 - jnp.asarray(severity, jnp.float32) * BACKGROUND_PATTERN_CONTRAST * cell_HxW
  is_bg_HxW = jnp.isin(geom_id_img, jnp.asarray(background_geom_ids, geom_id_img.dtype))
  out = to_uint8(to_float(rgb) * gain_HxW[..., None])
  return jnp.where(is_bg_HxW[..., None], out, rgb)


# ---- sensor noise ------------------------------------------------------------------------
def gaussian_noise(key: jax.Array, rgb: jax.Array, std: float | jax.Array) -> jax.Array:
  """Add ``N(0, (255 std)^2)`` per pixel and channel. ``(S, S, 3)`` uint8 -> same."""
  return to_uint8(to_float(rgb) + 255.0 * std * jax.random.normal(key, rgb.shape, jnp.float32))


def gaussian_blur(rgb: jax.Array, sigma_px: float | jax.Array, radius_px: int = math.ceil(3 * BLUR_SIGMA_PX)
                  ) -> jax.Array:
  """Separable Gaussian blur, edge-replicated borders. ``(H, W, C)`` uint8 or float -> same dtype.

  The kernel has ``2 radius_px + 1`` taps (static); ``sigma_px`` may be traced.
  ``sigma_px = 0`` is the identity (the kernel is a unit impulse: the guarded
  sigma makes the off-centre weights underflow to exactly 0).
  """
  sigma = jnp.maximum(jnp.asarray(sigma_px, jnp.float32), 1e-3)
  x = jnp.arange(-radius_px, radius_px + 1, dtype=jnp.float32)
  w = jnp.exp(-0.5 * (x / sigma) ** 2)
  w = w / jnp.sum(w)
  img = rgb.astype(jnp.float32)
  for axis in (0, 1):
    pad = [(0, 0)] * img.ndim
    pad[axis] = (radius_px, radius_px)
    padded = jnp.pad(img, pad, mode="edge")
    n = img.shape[axis]
    img = sum(w[t] * jax.lax.slice_in_dim(padded, t, t + n, axis=axis) for t in range(2 * radius_px + 1))
  return to_uint8(img) if rgb.dtype == jnp.uint8 else img.astype(rgb.dtype)


# libjpeg's base quantisation tables (ITU-T T.81 Annex K), row-major.
_JPEG_LUMA = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99], np.float32).reshape(8, 8)
_JPEG_CHROMA = np.array([
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99,
    47, 66, 99, 99, 99, 99, 99, 99] + [99] * 32, np.float32).reshape(8, 8)
_DCT8 = np.array([[math.sqrt((1 if k == 0 else 2) / 8) * math.cos((2 * n + 1) * k * math.pi / 16) for n in range(8)]
                  for k in range(8)], np.float32)  # orthonormal DCT-II, rows = frequencies
_RGB_TO_YCC = np.array([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]],
                       np.float32)
_YCC_OFFSET_1x1x3 = np.array([0.0, 128.0, 128.0], np.float32).reshape(1, 1, 3)
_YCC_TO_RGB = np.array([[1.0, 0.0, 1.402], [1.0, -0.344136, -0.714136], [1.0, 1.772, 0.0]], np.float32)


def jpeg_tables(quality: float | jax.Array) -> jax.Array:
  """libjpeg quality scaling of the Annex K tables. ``() -> (3, 8, 8)`` (Y, Cb, Cr)."""
  q = jnp.clip(jnp.asarray(quality, jnp.float32), 1.0, 100.0)
  scale = jnp.where(q < 50.0, 5000.0 / q, 200.0 - 2.0 * q)
  tab = lambda base: jnp.clip(jnp.floor((base * scale + 50.0) / 100.0), 1.0, 255.0)
  return jnp.stack([tab(_JPEG_LUMA), tab(_JPEG_CHROMA), tab(_JPEG_CHROMA)])


def jpeg_compress(rgb: jax.Array, quality: float | jax.Array) -> jax.Array:
  """JPEG-like round trip: YCbCr, 8x8 block DCT, quantise at ``quality`` (1..100), back.

  4:4:4 (no chroma subsampling), float DCT. ``(H, W, 3)`` uint8 -> same; H and
  W are padded (edge) to multiples of 8 and cropped back.
  """
  H, W, _ = rgb.shape
  Hp, Wp = -(-H // 8) * 8, -(-W // 8) * 8
  x = jnp.pad(to_float(rgb), ((0, Hp - H), (0, Wp - W), (0, 0)), mode="edge")
  ycc = x @ _RGB_TO_YCC.T + _YCC_OFFSET_1x1x3 - 128.0
  blocks = ycc.reshape(Hp // 8, 8, Wp // 8, 8, 3).transpose(0, 2, 4, 1, 3)  # (h, w, c, 8, 8)
  coef = jnp.einsum("kn,hwcnm,lm->hwckl", _DCT8, blocks, _DCT8)
  tab_3x8x8 = jpeg_tables(quality)
  tab = tab_3x8x8[None, None]
  coef = jnp.round(coef / tab) * tab
  blocks = jnp.einsum("kn,hwckl,lm->hwcnm", _DCT8, coef, _DCT8)
  ycc = blocks.transpose(0, 3, 1, 4, 2).reshape(Hp, Wp, 3) + 128.0 - _YCC_OFFSET_1x1x3
  return to_uint8((ycc @ _YCC_TO_RGB.T)[:H, :W])


def perturb_image(key: jax.Array, rgb: jax.Array, severity: float | jax.Array,
                  kinds: Sequence[str] = NOISE_KINDS) -> jax.Array:
  """Sensor noise at one severity: blur, Gaussian noise, JPEG (the chosen ``kinds``, in that order).

  ``rgb (S, S, 3)`` uint8 -> ``(S, S, 3)`` uint8; ``kinds`` is static. Blur
  sigma ``1.5 s`` px, noise std ``0.08 s`` of full scale, JPEG quality
  ``100 - 90 s`` (skipped at ``s = 0``, so the identity is exact).
  """
  unknown = set(kinds) - set(NOISE_KINDS)
  if unknown:
    raise ValueError(f"unknown noise kinds {sorted(unknown)}; expected some of {NOISE_KINDS}")
  s = jnp.asarray(severity, jnp.float32)
  out = rgb
  if "blur" in kinds:
    out = gaussian_blur(out, s * BLUR_SIGMA_PX)
  if "gaussian" in kinds:
    out = gaussian_noise(key, out, s * NOISE_STD)
  if "jpeg" in kinds:
    out = jnp.where(s > 0, jpeg_compress(out, 100.0 - (100.0 - JPEG_QUALITY_MIN) * s), out)
  return out
