"""Policy configuration: one frozen dataclass and the named sizes.

``get_config("tiny")`` is the CPU default (trains in minutes on two cores);
``get_config("base")`` is the GPU size. Overrides are checked by name:
``get_config("tiny", width=64, prior="analytic")``.

A config is static (hashable): pass it to ``jit`` as a static argument or
close over it.
"""

from __future__ import annotations

import ast
import dataclasses

import jax.numpy as jnp

from ucag_jax import layout
from ucag_jax.data import schema

PRIORS = ("none", "analytic")
COMPUTE_DTYPES = ("float32", "bfloat16")
POS_EMBS = ("learned", "sincos")
ATTENTIONS = ("einsum", "xla", "cudnn")


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
  """Sizes and options of the UCAG-P policy (backbone, motion head, aux head, translator).

  Attributes:
    name: the preset this came from.
    backbone: key of the backbone implementation (``policy.backbone.BACKBONES``):
      ``"conv"`` (default) or ``"vit"``.
    width: backbone width d.
    conv_channels: conv backbone: channels per stage (the first after a
      stride-2 stem, each later one after a stride-2 conv).
    n_keypoints: conv backbone: spatial-softmax keypoints per view.
    gn_groups: conv backbone: GroupNorm groups (divides every stage's channels).
    text_width: conv backbone: width of the byte n-gram instruction encoder.
    depth: main encoder layers.
    n_heads: backbone attention heads (divides ``width``).
    mlp_ratio: encoder MLP hidden width / width.
    text_layers: layers of the byte-level text encoder before its tokens join
      the main sequence (0: bytes join directly).
    patch_size: p; ``image_size`` must be divisible by it.
    image_size: S of the ``(B, K, S, S, 3)`` view slots.
    n_views: K view slots.
    text_len: L instruction bytes (``schema.TEXT_BYTES``).
    horizon: H action queries / chunk length (``layout.HORIZON``).
    use_proprio: feed proprioception (80 values + 80 mask bits) to the backbone,
      hence the motion head (ViT: one token; conv: into the query MLP). Off by
      default: the translator gets the state, the motion head must look.
    proprio_dropout: with ``use_proprio``, the share of training samples whose
      proprio is dropped (zero and masked).
    proprio_blocks: with ``use_proprio``, the command blocks (``layout.CMD_BLOCKS``
      names) whose proprio the backbone sees; the other slots are masked out.
      ``()``: every block. ``("left_hand", "right_hand")`` gives only the
      gripper/hand state: what the image shows least reliably (is the grasp
      closed yet?) without the arm joints that invite copying the state.
    pos_emb: "learned" or "sincos" position embeddings (patches and bytes).
    dropout: residual dropout in the encoders when ``train`` with a key.
    motion_mult: motion head hidden width / width (paper: 2560 → 5120, so 2).
    action_width: translator width d_a.
    action_layers: translator encoder layers (paper: 2).
    action_heads: translator heads (paper: 8; divides ``action_width``).
    n_pool_queries: learnable queries pooling the backbone's last hidden states (paper: 8).
    prior: "none" (the translator predicts commands as state + Δ) or
      "analytic" (``ucag_jax.translate`` is an extra input and the output is
      a residual on it).
    prior_hands: the analytic prior maps γ to the hand joints with each
      sample's ``hand_open`` / ``hand_closed`` (the learned translator then
      starts from the analytic one's grasp); False: the prior holds the hands
      at their state and the residual must learn the map (checkpoints made
      before this field load with False).
    vlm_features: feed the pooled backbone features to the translator in stage 3.
    stage3_stop_grad: stop the gradient of L_cmd into the motion head's g in
      stage 3. Default False: the paper optimises both jointly, with the
      translator consuming the prediction (§3.4 Stage 3).
    aux_heads: attention heads of the auxiliary pixel head (divides ``width``).
    goal_head: a second grounding head (``params["goal_head"]``, the same MLP on
      the view vectors) localises the instruction's second named object, where
      the first one goes (``Batch.goal_*``: the plate, the lower cube); an
      auxiliary loss of stages 1 and 3 (``TrainConfig.goal_weight``) that makes
      the view features encode the goal, not only the object to grasp.
    compute_dtype: "float32" or "bfloat16" (activations and weights at use;
      params stay float32).
    attention: "einsum" (masked softmax over float32 logits, any backend),
      "xla" or "cudnn" (``jax.nn.dot_product_attention``; cudnn: GPU, bf16).
    scan_layers: run identical repeated layers (the encoders' layers, the motion
      head's residual blocks) under ``lax.scan``: one compiled body instead of
      one per layer (shorter compiles, ``experiments/bench_compile.py``). False
      unrolls them; same parameters, same outputs (``tests/test_scan_layers.py``).
      An execution choice, not part of the model.
  """

  name: str = "tiny"
  backbone: str = "conv"
  width: int = 128
  conv_channels: tuple = (16, 32)
  n_keypoints: int = 32
  gn_groups: int = 8
  text_width: int = 64
  depth: int = 3
  n_heads: int = 4
  mlp_ratio: int = 4
  text_layers: int = 1
  patch_size: int = 8
  image_size: int = 64
  n_views: int = 2
  text_len: int = schema.TEXT_BYTES
  horizon: int = layout.HORIZON
  use_proprio: bool = False
  proprio_dropout: float = 0.0
  proprio_blocks: tuple = ()
  pos_emb: str = "learned"
  dropout: float = 0.0
  motion_mult: int = 2
  action_width: int = 128
  action_layers: int = 2
  action_heads: int = 8
  n_pool_queries: int = 8
  prior: str = "none"
  prior_hands: bool = True
  vlm_features: bool = True
  stage3_stop_grad: bool = False
  aux_heads: int = 4
  goal_head: bool = False
  compute_dtype: str = "float32"
  attention: str = "einsum"
  scan_layers: bool = True

  def __post_init__(self):
    # A list (e.g. read back from a checkpoint's JSON) becomes a tuple: the config stays hashable.
    object.__setattr__(self, "conv_channels", tuple(int(c) for c in self.conv_channels))
    object.__setattr__(self, "proprio_blocks", tuple(str(b) for b in self.proprio_blocks))

    def need(ok, msg):
      if not ok:
        raise ValueError(f"PolicyConfig({self.name!r}): {msg}")
    need(self.prior in PRIORS, f"prior must be one of {PRIORS}, got {self.prior!r}")
    need(self.compute_dtype in COMPUTE_DTYPES,
         f"compute_dtype must be one of {COMPUTE_DTYPES}, got {self.compute_dtype!r}")
    need(self.pos_emb in POS_EMBS, f"pos_emb must be one of {POS_EMBS}, got {self.pos_emb!r}")
    need(self.attention in ATTENTIONS, f"attention must be one of {ATTENTIONS}, got {self.attention!r}")
    need(self.attention != "cudnn" or self.compute_dtype == "bfloat16",
         "attention='cudnn' needs compute_dtype='bfloat16'")
    need(self.image_size % self.patch_size == 0,
         f"image_size {self.image_size} is not divisible by patch_size {self.patch_size}")
    need(self.width % self.n_heads == 0, f"width {self.width} is not divisible by n_heads {self.n_heads}")
    need(self.width % self.aux_heads == 0, f"width {self.width} is not divisible by aux_heads {self.aux_heads}")
    need(self.action_width % self.action_heads == 0,
         f"action_width {self.action_width} is not divisible by action_heads {self.action_heads}")
    for f in ("width", "depth", "n_heads", "mlp_ratio", "patch_size", "image_size", "n_views", "text_len",
              "horizon", "motion_mult", "action_width", "action_layers", "action_heads", "n_pool_queries"):
      need(int(getattr(self, f)) >= 1, f"{f} must be >= 1, got {getattr(self, f)}")
    need(self.text_layers >= 0, f"text_layers must be >= 0, got {self.text_layers}")
    need(0.0 <= self.dropout < 1.0, f"dropout must be in [0, 1), got {self.dropout}")
    need(0.0 <= self.proprio_dropout <= 1.0, f"proprio_dropout must be in [0, 1], got {self.proprio_dropout}")
    unknown = [b for b in self.proprio_blocks if b not in layout.CMD_BLOCKS]
    need(not unknown, f"proprio_blocks: unknown command block(s) {unknown}; known: {list(layout.CMD_BLOCKS)}")
    need(not self.proprio_blocks or self.use_proprio, "proprio_blocks needs use_proprio=True")
    chans = tuple(self.conv_channels)
    need(len(chans) >= 1 and all(int(c) >= 1 for c in chans), f"conv_channels must be positive, got {chans}")
    need(all(int(c) % self.gn_groups == 0 for c in chans),
         f"gn_groups {self.gn_groups} must divide every conv_channels entry {chans}")
    need(self.image_size % (2 ** len(chans)) == 0,
         f"image_size {self.image_size} must be divisible by 2**len(conv_channels) = {2 ** len(chans)}")
    need(self.n_keypoints >= 1 and self.text_width >= 1, "n_keypoints and text_width must be >= 1")
    if self.pos_emb == "sincos":
      need(self.width % 4 == 0, f"sincos position embeddings need width divisible by 4, got {self.width}")

  @property
  def dtype(self):
    """The compute dtype as a jnp dtype."""
    return jnp.dtype(self.compute_dtype)

  @property
  def patches_per_view(self) -> int:
    """P = (S / p)² tokens per view."""
    return (self.image_size // self.patch_size) ** 2

  @property
  def seq_len(self) -> int:
    """N tokens of the backbone's hidden sequence: K·P patches + L bytes (+ 1 proprio) + H queries."""
    return self.n_views * self.patches_per_view + self.text_len + int(self.use_proprio) + self.horizon

  def replace(self, **changes) -> "PolicyConfig":
    return _replace_checked(self, changes)


CONFIGS: dict[str, PolicyConfig] = {
    # CPU default: the conv backbone (16/32 channels, 32 keypoints a view, 64×64 views) and the
    # analytic prior under the learned translator (it needs few stage-2 updates to be usable).
    "tiny": PolicyConfig(name="tiny", prior="analytic"),
    # GPU: 7.8 M parameters (15.5 MB as bfloat16, one shippable file), 64×64 views like the
    # default data, 8×8 patches, a 5-layer 256-wide ViT and a 192-wide translator; bf16 compute.
    "base": PolicyConfig(name="base", width=256, conv_channels=(64, 128), n_keypoints=64, text_width=128,
                         depth=5, n_heads=4, text_layers=1, patch_size=8, image_size=64, n_views=2, action_width=192, action_heads=8, aux_heads=4,
                         compute_dtype="bfloat16"),
}


def _replace_checked(cfg: PolicyConfig, overrides: dict) -> PolicyConfig:
  fields = {f.name for f in dataclasses.fields(PolicyConfig)}
  unknown = sorted(set(overrides) - fields)
  if unknown:
    raise ValueError(f"unknown PolicyConfig field(s) {unknown}; known fields: {sorted(fields)}")
  return dataclasses.replace(cfg, **overrides)


def parse_value(text: str):
  """A command-line value: a Python literal (``64``, ``0.1``, ``(1, 2)``), ``true``/``false``/``none``
  in any case, else the string itself."""
  try:
    return ast.literal_eval(text)
  except (ValueError, SyntaxError):
    return {"true": True, "false": False, "none": None}.get(text.lower(), text)


def parse_overrides(items) -> dict:
  """``["width=64", "prior=analytic"]`` → ``{"width": 64, "prior": "analytic"}`` (values by
  :func:`parse_value`), for command lines; :func:`get_config` checks the keys.

  Raises:
    ValueError: an item that is not ``key=value``.
  """
  out = {}
  for item in items:
    k, sep, v = str(item).partition("=")
    if not sep or not k.strip():
      raise ValueError(f"PolicyConfig override {item!r} is not key=value (e.g. width=64, prior=analytic)")
    out[k.strip()] = parse_value(v.strip())
  return out


def get_config(name: str = "tiny", **overrides) -> PolicyConfig:
  """The named preset with ``overrides`` applied.

  Raises:
    ValueError: unknown preset name or field, or an inconsistent combination.
  """
  if name not in CONFIGS:
    raise ValueError(f"unknown policy config {name!r}; expected one of {sorted(CONFIGS)}")
  return _replace_checked(CONFIGS[name], overrides)
