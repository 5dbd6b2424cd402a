"""The UCAG-P policy in plain JAX: backbone, motion head, aux pixel head, learned translator.

* ``policy.config`` — ``PolicyConfig``, ``get_config("tiny" | "base", **overrides)``.
* ``policy.nn`` — dense, norms, MLPs, masked attention, encoder, embeddings.
* ``policy.backbone`` — ``Backbone`` interface, the ViT backbone, the aux head.
* ``policy.heads`` — motion head, action head (translator), analytic prior.
* ``policy.model`` — ``init_policy``, ``policy_apply``, ``predict``,
  ``count_params``, ``flops_per_sample``.
"""

from ucag_jax.policy import nn
from ucag_jax.policy import config
from ucag_jax.policy import backbone
from ucag_jax.policy import heads
from ucag_jax.policy import model
from ucag_jax.policy.config import PolicyConfig, get_config
from ucag_jax.policy.model import init_policy, policy_apply, predict, count_params, flops_per_sample

__all__ = ["PolicyConfig", "backbone", "config", "count_params", "flops_per_sample", "get_config", "heads",
           "init_policy", "model", "nn", "policy_apply", "predict"]
