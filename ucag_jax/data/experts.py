"""Moved to :mod:`ucag_jax.experts` (issue 20). Kept only for ``eval/rollout.py``, which another
branch owns; remove once it imports ``ucag_jax.experts.seed_keys``."""

from ucag_jax.experts.rollout import seed_keys  # noqa: F401
