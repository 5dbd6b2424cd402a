"""MuJoCo XLA physics behind the backend interface of :class:`~ucag_jax.sim.envs.Env` (the engine on a GPU).

Same functions as :mod:`ucag_jax.sim.physics_c`: ``load(model) -> sys``;
``init(sys, qpos, ctrl, mocap_pos, mocap_quat) -> physics``; ``step(sys,
physics, ctrl, mocap_pos, mocap_quat, n_substeps) -> physics``; ``qpos(sys,
physics)``; ``poses(sys, physics, mocap_pos, mocap_quat)``. Here they are pure
functions of ONE environment (jit, vmap, ``lax.scan`` them; ``Env`` vmaps them
at its edge), and ``physics`` is an ``mjx.Data`` (which carries its mocap poses).

Shapes: nq/nu model sizes, M mocap bodies, G geoms, C cameras.
"""

from __future__ import annotations

import jax
import mujoco
from mujoco import mjx

NAME = "mjx"


def load(model: mujoco.MjModel, nthread: int | None = None) -> mjx.Model:
  """The model on the device (``nthread`` is the C engine's; ignored)."""
  del nthread
  return mjx.put_model(model)


def make_data(sys: mjx.Model) -> mjx.Data:
  """Fresh data of the model (its dtypes and default mocap poses)."""
  return mjx.make_data(sys)


def init(sys: mjx.Model, qpos: jax.Array, ctrl: jax.Array, mocap_pos: jax.Array,
         mocap_quat: jax.Array) -> mjx.Data:
  """One environment at ``qpos (nq,)`` holding ``ctrl (nu,)``, mocap bodies at ``(M, 3)`` / ``(M, 4)``.

  Poses only (geoms, cameras) are computed: :func:`step` runs the full forward
  pass itself, and compiling collision twice would double the start-up time.
  """
  d = mjx.make_data(sys)
  d = d.replace(qpos=qpos.astype(d.qpos.dtype), ctrl=ctrl.astype(d.ctrl.dtype), mocap_pos=mocap_pos,
                mocap_quat=mocap_quat)
  return mjx.camlight(sys, mjx.com_pos(sys, mjx.kinematics(sys, d)))


def step(sys: mjx.Model, physics: mjx.Data, ctrl: jax.Array, mocap_pos: jax.Array, mocap_quat: jax.Array,
         n_substeps: int) -> mjx.Data:
  """``n_substeps`` physics steps of one environment holding ``ctrl (nu,)`` and the mocap poses."""
  d = physics.replace(ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
  return jax.lax.fori_loop(0, n_substeps, lambda _, x: mjx.step(sys, x), d)


def qpos(sys: mjx.Model, physics: mjx.Data) -> jax.Array:
  """``(nq,)`` joint positions."""
  del sys
  return physics.qpos


def poses(sys: mjx.Model, physics: mjx.Data, mocap_pos=None, mocap_quat=None):
  """Geom and camera poses ``(G, 3), (G, 3, 3), (C, 3), (C, 3, 3)`` (the data already holds them;
  works batched too)."""
  del sys, mocap_pos, mocap_quat
  d = physics
  return d.geom_xpos, d.geom_xmat, d.cam_xpos, d.cam_xmat
