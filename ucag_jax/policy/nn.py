"""Neural-network building blocks as plain parameter trees (no module library).

Every block is a pair ``init_x(key, ...) -> params`` / ``x_apply(params, x,
...)``: params are nested dicts of float32 ``jnp`` arrays; static sizes (head
counts, rates) are arguments, never leaves. Each ``init_x`` materialises a
static ``x_spec(...)`` tree of :class:`Init` leaves (shape, std) from ONE
random draw (:func:`materialize`): XLA on a CPU takes ~0.5 s to compile each
separate threefry draw, so a per-leaf ``jax.random.normal`` made the policy's
init take ~1 min under ``jit``. ``dtype`` (the compute dtype,
``jnp.bfloat16`` on a GPU) casts activations and weights at each matmul;
norms and softmax run in float32, and the models keep their residual
streams in float32 (a residual add returns the stream's dtype).

Shape legend: B batch, L query tokens, M key tokens, D width, F hidden
width, N heads (``n_heads``), C channels.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

#: Logit of a masked key. Finite (so ``0 * masked`` is never NaN) and far below
#: any real logit in float32 (the softmax runs in float32).
_MASKED_LOGIT = -1e9


def _cast(x, dtype):
  return x if dtype is None else x.astype(dtype)


# ---- parameter specs -------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Init:
  """One parameter leaf to create: ``std > 0`` draws truncated-normal (±2σ) × std, else ``value``."""

  shape: tuple
  std: float = 0.0
  value: float = 0.0


def _is_init(x):
  return isinstance(x, Init)


@functools.lru_cache(maxsize=None)
def _materializer(leaves: tuple, treedef):
  sizes = [int(np.prod(l.shape)) for l in leaves]
  n = sum(sz for l, sz in zip(leaves, sizes) if l.std > 0)

  def build(key):
    z = jax.random.truncated_normal(key, -2.0, 2.0, (max(n, 1),), jnp.float32)
    out, o = [], 0
    for l, sz in zip(leaves, sizes):
      if l.std > 0:
        out.append(z[o:o + sz].reshape(l.shape) * jnp.float32(l.std))
        o += sz
      else:
        out.append(jnp.full(l.shape, l.value, jnp.float32))
    return jax.tree.unflatten(treedef, out)

  return jax.jit(build)


def materialize(spec, key) -> dict:
  """Arrays for a tree of :class:`Init` leaves, all random leaves from one draw of ``key``."""
  leaves, treedef = jax.tree.flatten(spec, is_leaf=_is_init)
  return _materializer(tuple(leaves), treedef)(key)


def spec_size(spec) -> int:
  """Number of scalars a spec creates."""
  return int(sum(np.prod(l.shape) for l in jax.tree.leaves(spec, is_leaf=_is_init)))


# ---- dense ----------------------------------------------------------------------
def dense_spec(d_in: int, d_out: int, *, bias: bool = True, scale: float = 1.0) -> dict:
  """Dense layer: ``w (d_in, d_out)`` truncated-normal with std ``scale / sqrt(d_in)``, ``b (d_out,)`` 0."""
  p = {"w": Init((d_in, d_out), std=scale / math.sqrt(d_in))}
  if bias:
    p["b"] = Init((d_out,))
  return p


def dense_apply(p: dict, x: jax.Array, dtype=None) -> jax.Array:
  """``x (*, d_in) -> (*, d_out)``; weights cast to ``dtype`` (default: x's dtype)."""
  dtype = x.dtype if dtype is None else dtype
  y = jnp.matmul(x.astype(dtype), p["w"].astype(dtype))
  if "b" in p:
    y = y + p["b"].astype(dtype)
  return y


# ---- norms ----------------------------------------------------------------------
def layernorm_spec(d: int) -> dict:
  """LayerNorm params: ``scale (d,)`` ones, ``bias (d,)`` zeros."""
  return {"scale": Init((d,), value=1.0), "bias": Init((d,))}


def layernorm_apply(p: dict, x: jax.Array, eps: float = 1e-6) -> jax.Array:
  """``(*, D) -> (*, D)`` in x's dtype; statistics in float32 (eps keeps a constant row finite)."""
  x32 = x.astype(jnp.float32)
  mu = x32.mean(-1, keepdims=True)
  var = jnp.square(x32 - mu).mean(-1, keepdims=True)
  y = (x32 - mu) * jax.lax.rsqrt(var + eps) * p["scale"] + p["bias"]
  return y.astype(x.dtype)


def rmsnorm_spec(d: int) -> dict:
  """RMSNorm params: ``scale (d,)`` ones."""
  return {"scale": Init((d,), value=1.0)}


def rmsnorm_apply(p: dict, x: jax.Array, eps: float = 1e-6) -> jax.Array:
  """``(*, D) -> (*, D)``: ``x / rms(x) * scale`` in float32, returned in x's dtype."""
  x32 = x.astype(jnp.float32)
  y = x32 * jax.lax.rsqrt(jnp.square(x32).mean(-1, keepdims=True) + eps) * p["scale"]
  return y.astype(x.dtype)


# ---- MLPs -----------------------------------------------------------------------
def mlp_spec(d_in: int, d_hidden: int, d_out: int, *, out_scale: float = 1.0) -> dict:
  """Two dense layers with a GELU between: ``fc1 (d_in, d_hidden)``, ``fc2 (d_hidden, d_out)``."""
  return {"fc1": dense_spec(d_in, d_hidden), "fc2": dense_spec(d_hidden, d_out, scale=out_scale)}


def mlp_apply(p: dict, x: jax.Array, dtype=None) -> jax.Array:
  """``(*, d_in) -> (*, d_out)``."""
  return dense_apply(p["fc2"], jax.nn.gelu(dense_apply(p["fc1"], x, dtype)), dtype)


def residual_block_spec(d: int, d_hidden: int) -> dict:
  """Pre-norm residual MLP block ``x + mlp(ln(x))``: ``norm``, ``mlp (d -> d_hidden -> d)``."""
  return {"norm": layernorm_spec(d), "mlp": mlp_spec(d, d_hidden, d)}


def residual_block_apply(p: dict, x: jax.Array, dtype=None) -> jax.Array:
  """``(*, D) -> (*, D)``."""
  return x + mlp_apply(p["mlp"], layernorm_apply(p["norm"], x), dtype).astype(x.dtype)


# ---- attention ------------------------------------------------------------------
def attention_spec(d: int, d_kv: Optional[int] = None) -> dict:
  """Multi-head attention projections ``q, k, v, o``; keys/values come from width ``d_kv`` (default d).

  The head count is an argument of :func:`attention_apply` (it must divide d).
  """
  d_kv = d if d_kv is None else d_kv
  return {"q": dense_spec(d, d), "k": dense_spec(d_kv, d), "v": dense_spec(d_kv, d), "o": dense_spec(d, d)}


#: Attention implementations: our einsum + masked softmax (float32 logits), or
#: ``jax.nn.dot_product_attention`` with XLA's or cuDNN's (fused, GPU) kernel.
ATTENTION_IMPLS = ("einsum", "xla", "cudnn")


def attention_apply(p: dict, x_BxLxD: jax.Array, kv_BxMxC: jax.Array, mask_BxM: Optional[jax.Array],
                    *, n_heads: int, dtype=None, impl: str = "einsum") -> jax.Array:
  """Cross-attention of queries ``x`` over keys/values ``kv`` with a boolean key mask.

  Args:
    p: :func:`attention_spec` params (materialised).
    x_BxLxD: ``(B, L, D)`` queries.
    kv_BxMxC: ``(B, M, C)`` keys/values (``C = d_kv``).
    mask_BxM: ``(B, M)`` bool, True where a key may be attended; None = all.
    n_heads: N, divides D.
    dtype: compute dtype (default x's).
    impl: one of :data:`ATTENTION_IMPLS` ("cudnn" needs a GPU and bf16/f16).

  Returns:
    ``(B, L, D)``. A query row with no valid key gets exactly zero (the
    softmax there is over finite equal logits, so no NaN in value or grad).
  """
  dtype = x_BxLxD.dtype if dtype is None else dtype
  B, L, D = x_BxLxD.shape
  M = kv_BxMxC.shape[1]
  if D % n_heads:
    raise ValueError(f"width {D} is not divisible by n_heads={n_heads}")
  Dh = D // n_heads
  q_BxLxNxH = dense_apply(p["q"], x_BxLxD, dtype).reshape(B, L, n_heads, Dh)
  k_BxMxNxH = dense_apply(p["k"], kv_BxMxC, dtype).reshape(B, M, n_heads, Dh)
  v_BxMxNxH = dense_apply(p["v"], kv_BxMxC, dtype).reshape(B, M, n_heads, Dh)
  logits_BxNxLxM = jnp.einsum("blnh,bmnh->bnlm", q_BxLxNxH, k_BxMxNxH,
                              preferred_element_type=jnp.float32) / math.sqrt(Dh)
  if mask_BxM is None:
    mask_BxM = jnp.ones((B, M), bool)
  mask_BxM = jnp.asarray(mask_BxM, bool)
  if impl != "einsum":
    if impl not in ATTENTION_IMPLS:
      raise ValueError(f"unknown attention impl {impl!r}; expected one of {ATTENTION_IMPLS}")
    any_valid_B = jnp.any(mask_BxM, axis=-1)
    # A fused kernel may give NaN for a row without keys: let such rows see key 0, then zero them.
    safe_BxM = mask_BxM.at[:, 0].set(mask_BxM[:, 0] | ~any_valid_B)
    out_BxLxNxH = jax.nn.dot_product_attention(q_BxLxNxH, k_BxMxNxH, v_BxMxNxH, mask=safe_BxM[:, None, None, :],
                                               implementation=impl)
    out_BxLxNxH = jnp.where(any_valid_B[:, None, None, None], out_BxLxNxH, 0.0).astype(dtype)
    return dense_apply(p["o"], out_BxLxNxH.reshape(B, L, D), dtype)
  mask_Bx1x1xM = mask_BxM[:, None, None, :]
  logits_BxNxLxM = jnp.where(mask_Bx1x1xM, logits_BxNxLxM, _MASKED_LOGIT)
  att_BxNxLxM = jax.nn.softmax(logits_BxNxLxM, axis=-1)
  # Rows without any valid key: the softmax is uniform over masked keys; zero them.
  any_valid_Bx1x1x1 = jnp.any(mask_Bx1x1xM, axis=-1, keepdims=True)
  att_BxNxLxM = jnp.where(any_valid_Bx1x1x1, att_BxNxLxM, 0.0).astype(dtype)
  out_BxLxNxH = jnp.einsum("bnlm,bmnh->blnh", att_BxNxLxM, v_BxMxNxH)
  return dense_apply(p["o"], out_BxLxNxH.reshape(B, L, D), dtype)


def self_attention_apply(p: dict, x_BxLxD: jax.Array, mask_BxL: Optional[jax.Array], *, n_heads: int,
                         dtype=None, impl: str = "einsum") -> jax.Array:
  """Self-attention ``(B, L, D) -> (B, L, D)``; ``mask_BxL`` marks valid keys."""
  return attention_apply(p, x_BxLxD, x_BxLxD, mask_BxL, n_heads=n_heads, dtype=dtype, impl=impl)


# ---- Transformer encoder ----------------------------------------------------------
def encoder_layer_spec(d: int, d_mlp: int) -> dict:
  """Pre-norm layer: ``ln1, attn, ln2, mlp (d -> d_mlp -> d)``."""
  return {"ln1": layernorm_spec(d), "attn": attention_spec(d), "ln2": layernorm_spec(d),
          "mlp": mlp_spec(d, d_mlp, d)}


def _dropout(x, rate, key):
  if key is None or rate <= 0.0:
    return x
  keep = jax.random.bernoulli(key, 1.0 - rate, x.shape)
  return jnp.where(keep, x / (1.0 - rate), 0.0).astype(x.dtype)


def encoder_layer_apply(p: dict, x_BxLxD: jax.Array, mask_BxL: Optional[jax.Array], *, n_heads: int,
                        dtype=None, dropout: float = 0.0, key=None, impl: str = "einsum") -> jax.Array:
  """``x + attn(ln1(x)); x + mlp(ln2(x))``: ``(B, L, D) -> (B, L, D)`` (dropout on both branches when keyed)."""
  k1, k2 = (None, None) if key is None else jax.random.split(key)
  h = self_attention_apply(p["attn"], layernorm_apply(p["ln1"], x_BxLxD), mask_BxL, n_heads=n_heads,
                           dtype=dtype, impl=impl)
  x_BxLxD = x_BxLxD + _dropout(h, dropout, k1).astype(x_BxLxD.dtype)
  h = mlp_apply(p["mlp"], layernorm_apply(p["ln2"], x_BxLxD), dtype)
  return x_BxLxD + _dropout(h, dropout, k2).astype(x_BxLxD.dtype)


def encoder_spec(n_layers: int, d: int, d_mlp: int) -> dict:
  """A stack of pre-norm layers plus a final LayerNorm.

  Returns:
    ``{"layers": tree with a leading (n_layers,) axis on every leaf, "norm"}``
    (stacked so :func:`encoder_apply` scans instead of unrolling).
  """
  layer = encoder_layer_spec(d, d_mlp)
  stacked = jax.tree.map(lambda l: dataclasses.replace(l, shape=(n_layers,) + tuple(l.shape)), layer,
                         is_leaf=_is_init)
  return {"layers": stacked, "norm": layernorm_spec(d)}


def scan_layers(layer_fn, x, stacked, *, scan: bool = True, extra=None):
  """``x ← layer_fn(layer_i, x, extra_i)`` for every layer i of ``stacked`` (leading axis on every leaf).

  ``scan=True`` traces ``layer_fn`` once (``lax.scan``): XLA compiles one body for all
  layers instead of one copy per layer. ``scan=False`` unrolls the same loop in Python
  (the reference the scan is tested against). ``extra`` (or None) is sliced like ``stacked``.
  """
  if scan:
    x, _ = jax.lax.scan(lambda c, le: (layer_fn(le[0], c, le[1]), None), x, (stacked, extra))
    return x
  n = jax.tree.leaves(stacked)[0].shape[0]
  for i in range(n):
    take = functools.partial(jax.tree.map, lambda a: a[i])
    x = layer_fn(take(stacked), x, None if extra is None else take(extra))
  return x


def stack_layers(layers: list) -> dict:
  """A list of identically shaped param trees as one tree with a leading ``(len(layers),)`` axis.

  Lets a model keep per-layer params (the checkpoint format) and still scan them: the
  stack happens inside the traced function, its gradient is the per-layer slices.
  """
  return jax.tree.map(lambda *xs: jnp.stack(xs), *layers)


def encoder_apply(p: dict, x_BxLxD: jax.Array, mask_BxL: Optional[jax.Array], *, n_heads: int,
                  dtype=None, dropout: float = 0.0, key=None, impl: str = "einsum",
                  scan: bool = True) -> jax.Array:
  """Run every layer (``lax.scan``, or unrolled with ``scan=False``) then the final norm:
  ``(B, L, D) -> (B, L, D)``."""
  n_layers = jax.tree.leaves(p["layers"])[0].shape[0]
  keys = None if key is None else jax.random.split(key, n_layers)

  def layer_fn(layer, x, k):
    return encoder_layer_apply(layer, x, mask_BxL, n_heads=n_heads, dtype=dtype, dropout=dropout, key=k,
                               impl=impl)

  x_BxLxD = scan_layers(layer_fn, x_BxLxD, p["layers"], scan=scan, extra=keys)
  return layernorm_apply(p["norm"], x_BxLxD)


# ---- embeddings ------------------------------------------------------------------
def patch_embed_spec(patch: int, d: int, channels: int = 3) -> dict:
  """Patch embedding as one dense over flattened ``patch × patch × C`` pixels."""
  return {"proj": dense_spec(patch * patch * channels, d)}


def patchify(img_xSxSxC: jax.Array, patch: int) -> jax.Array:
  """``(*, S, S, C) -> (*, (S/p)², p·p·C)``: non-overlapping patches, row-major over the grid."""
  *lead, S, S2, C = img_xSxSxC.shape
  if S != S2 or S % patch:
    raise ValueError(f"image must be square with a side divisible by patch={patch}, got {S}×{S2}")
  g = S // patch
  x = img_xSxSxC.reshape(*lead, g, patch, g, patch, C)
  nd = len(lead)
  x = jnp.moveaxis(x, nd + 2, nd + 1)  # (*, g, g, p, p, C)
  return x.reshape(*lead, g * g, patch * patch * C)


def patch_embed_apply(p: dict, img_xSxSxC: jax.Array, patch: int, dtype=None) -> jax.Array:
  """Conv with stride = kernel = p as reshape + dense: ``(*, S, S, C) float -> (*, (S/p)², D)``."""
  return dense_apply(p["proj"], patchify(img_xSxSxC, patch), dtype)


def embedding_spec(n: int, d: int, std: float = 0.02) -> dict:
  """A lookup table ``table (n, d)`` (e.g. 256 bytes, learned positions, query tokens)."""
  return {"table": Init((n, d), std=std)}


def embedding_apply(p: dict, ids: jax.Array, dtype=None) -> jax.Array:
  """``ids (*,) int -> (*, D)``."""
  return _cast(jnp.take(p["table"], jnp.asarray(ids, jnp.int32), axis=0), dtype)


def byte_embed_spec(d: int) -> dict:
  """Byte embedding: one row per byte value (256)."""
  return embedding_spec(256, d)


def sincos_1d(n: int, d: int) -> np.ndarray:
  """Fixed sinusoidal position embedding ``(n, d)`` float32 (Vaswani et al.); d even."""
  if d % 2:
    raise ValueError(f"sinusoidal embedding needs an even width, got {d}")
  pos = np.arange(n, dtype=np.float64)[:, None]
  freq = 1.0 / (10000.0 ** (np.arange(d // 2, dtype=np.float64) / (d // 2)))
  ang = pos * freq[None]
  return np.concatenate([np.sin(ang), np.cos(ang)], axis=1).astype(np.float32)


def sincos_2d(grid: int, d: int) -> np.ndarray:
  """Fixed 2-D sinusoidal embedding ``(grid², d)`` (rows then columns, d/2 each); d divisible by 4."""
  if d % 4:
    raise ValueError(f"2-D sinusoidal embedding needs a width divisible by 4, got {d}")
  e = sincos_1d(grid, d // 2)  # (g, d/2)
  rows = np.repeat(e, grid, axis=0)
  cols = np.tile(e, (grid, 1))
  return np.concatenate([rows, cols], axis=1)


def position_spec(n: int, d: int, kind: str = "learned") -> dict:
  """Position embedding params: ``{"table": (n, d)}`` for "learned", ``{}`` for "sincos" (fixed)."""
  if kind == "learned":
    return embedding_spec(n, d)
  if kind == "sincos":
    return {}
  raise ValueError(f"unknown position embedding {kind!r}; expected 'learned' or 'sincos'")


def position_apply(p: dict, n: int, d: int, dtype=None, grid2d: bool = False) -> jax.Array:
  """The ``(n, d)`` position embedding (learned table, else fixed sincos; 2-D when ``grid2d``)."""
  if "table" in p:
    return _cast(p["table"], dtype)
  e = sincos_2d(int(round(math.sqrt(n))), d) if grid2d else sincos_1d(n, d)
  return _cast(jnp.asarray(e), dtype)


# ---- convolutions (NHWC) ----------------------------------------------------------
def conv_spec(c_in: int, c_out: int, k: int = 3, *, bias: bool = True, scale: float = 1.0) -> dict:
  """2-D convolution ``w (k, k, c_in, c_out)`` (He-style std ``scale·sqrt(2 / (k²·c_in))``), ``b (c_out,)``."""
  p = {"w": Init((k, k, c_in, c_out), std=scale * math.sqrt(2.0 / (k * k * c_in)))}
  if bias:
    p["b"] = Init((c_out,))
  return p


def conv_apply(p: dict, x_BxHxWxC: jax.Array, *, stride: int = 1, dtype=None) -> jax.Array:
  """``(B, H, W, C_in) -> (B, H/stride, W/stride, C_out)``, SAME padding."""
  dtype = x_BxHxWxC.dtype if dtype is None else dtype
  y = jax.lax.conv_general_dilated(x_BxHxWxC.astype(dtype), p["w"].astype(dtype), (stride, stride), "SAME",
                                   dimension_numbers=("NHWC", "HWIO", "NHWC"))
  if "b" in p:
    y = y + p["b"].astype(dtype)
  return y


def groupnorm_spec(c: int) -> dict:
  """GroupNorm params: ``scale (c,)`` ones, ``bias (c,)`` zeros (the group count is an argument)."""
  return {"scale": Init((c,), value=1.0), "bias": Init((c,))}


def groupnorm_apply(p: dict, x_BxHxWxC: jax.Array, groups: int, eps: float = 1e-5) -> jax.Array:
  """GroupNorm over ``(H, W, C/groups)`` per sample and group; float32 statistics, x's dtype out."""
  B, H, W, C = x_BxHxWxC.shape
  if C % groups:
    raise ValueError(f"groupnorm: {C} channels are not divisible into {groups} groups")
  x = x_BxHxWxC.astype(jnp.float32).reshape(B, H, W, groups, C // groups)
  mu = x.mean((1, 2, 4), keepdims=True)
  var = jnp.square(x - mu).mean((1, 2, 4), keepdims=True)
  y = ((x - mu) * jax.lax.rsqrt(var + eps)).reshape(B, H, W, C) * p["scale"] + p["bias"]
  return y.astype(x_BxHxWxC.dtype)


def spatial_softmax(feat_BxHxWxC: jax.Array, log_temp_C: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Expected image position of each channel's softmax over pixels (Levine et al. 2016).

  Args:
    feat_BxHxWxC: feature maps.
    log_temp_C: ``(C,)`` log inverse temperatures (learned).

  Returns:
    ``xy_BxCx2`` in [-1, 1] (x right, y down; pixel centres), float32, and the
    attention maps ``(B, H, W, C)``.
  """
  B, H, W, C = feat_BxHxWxC.shape
  logits = feat_BxHxWxC.astype(jnp.float32) * jnp.exp(log_temp_C.astype(jnp.float32))
  att = jax.nn.softmax(logits.reshape(B, H * W, C), axis=1).reshape(B, H, W, C)
  xs = (jnp.arange(W, dtype=jnp.float32) + 0.5) / W * 2.0 - 1.0
  ys = (jnp.arange(H, dtype=jnp.float32) + 0.5) / H * 2.0 - 1.0
  ex = jnp.einsum("bhwc,w->bc", att, xs)
  ey = jnp.einsum("bhwc,h->bc", att, ys)
  return jnp.stack([ex, ey], -1), att


def conv1d_same(x_BxLxD: jax.Array, p: dict, width: int, dtype=None) -> jax.Array:
  """1-D convolution over the sequence axis (zero padded, SAME): ``(B, L, D) -> (B, L, D_out)``.

  ``p`` is a :func:`dense_spec` of ``(width·D, D_out)``: the ``width`` shifted
  copies are concatenated and projected (cheap for small widths).
  """
  B, L, D = x_BxLxD.shape
  lo = (width - 1) // 2
  xp = jnp.pad(x_BxLxD, ((0, 0), (lo, width - 1 - lo), (0, 0)))
  stacked = jnp.concatenate([xp[:, i:i + L] for i in range(width)], axis=-1)
  return dense_apply(p, stacked, dtype)
