"""Moved to :mod:`ucag_jax.experts` (issue 20). Kept only for ``eval/rollout.py``, which another
branch owns; remove once it imports ``ucag_jax.experts.targets_80``."""

from ucag_jax.experts.controller import targets_80  # noqa: F401
