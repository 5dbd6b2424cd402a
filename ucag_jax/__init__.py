"""ucag-jax: one camera-centric policy, many robot bodies (UCAG-P in JAX).

Public API (everything else is private and may change):

* ``ucag_jax.translate`` — camera-frame anchor motion → joint commands.
* ``ucag_jax.layout`` — the 30-d motion / 80-d command layouts and masks.
* ``ucag_jax.geometry`` — quaternions, 6-D rotations, SE(3), pinhole cameras.
* ``ucag_jax.kinematics`` — ``chain_from_model``, ``fk``, ``site_jacobian``,
  ``fk_and_jacobian``, ``stack``.
* ``ucag_jax.anchors`` — ``robot_geometry``, ``robot_anchors``,
  ``human_anchors``, ``motion_chunk``.
* ``ucag_jax.translation`` — ``translate``, ``anchor_jacobian``.
* ``ucag_jax.embodiments`` — ``get``, ``names``, ``register``.

Subpackages (imported on demand; each lists its own public surface):

* ``ucag_jax.sim`` — scenes, renderer, tasks, ``Env`` (MJX / C MuJoCo), perturbations.
* ``ucag_jax.experts`` — scripted experts: the plan registry (``register``,
  ``get``), ``Expert``, ``run``, ``to_episodes``, ``success_rate``.
* ``ucag_jax.data`` — ``schema`` (``Episode``, ``Batch``), ``store``,
  ``generate``, ``loader``, ``adapters``, ``inspect``.
* ``ucag_jax.policy`` — ``get_config``, ``init_policy``, ``policy_apply``, ``predict``.
* ``ucag_jax.train`` — ``losses``, ``optim``, ``checkpoint``, ``loop``, ``stages``
  (``python -m ucag_jax.train``).
* ``ucag_jax.eval`` — ``suites``, ``rollout``, ``batch`` (a suite as one batch per
  embodiment), ``policies``, ``report``
  (``python -m ucag_jax.eval``).

Shape legend: B batch, E embodiment, H horizon, K views, J joints, S sites,
T time.
"""

from ucag_jax import layout
from ucag_jax import geometry
from ucag_jax import kinematics
from ucag_jax import embodiments
from ucag_jax import anchors
from ucag_jax import translation
from ucag_jax.translation import translate, anchor_jacobian

__all__ = [
    "anchor_jacobian",
    "anchors",
    "embodiments",
    "geometry",
    "kinematics",
    "layout",
    "translate",
    "translation",
]
__version__ = "0.1.0"
