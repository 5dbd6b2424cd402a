"""Forward kinematics and site Jacobians of any MuJoCo model, as data.

A :class:`Chain` is a kinematic tree flattened into padded arrays: one *node*
per joint (a body with two joints gives two nodes, the second with an identity
offset) or per fixed body, in topological order, each with a parent index, a
fixed offset, and a joint type/axis/anchor. Because a chain is only arrays,
chains of different robots pad to common sizes and stack (:func:`stack`), and
``jax.vmap(fk)(stacked, qs)`` evaluates several embodiments in one call.

The semantics are MuJoCo's ``mj_kinematics`` for hinge and slide joints
(``q - qpos0`` about the axis through the joint anchor, in the body frame) and
``mj_jacSite`` for the Jacobian, which is computed analytically in the same
pass (no ``jacfwd``): for a hinge, ``[axis × (p - anchor); axis]``; for a slide,
``[axis; 0]``. All poses are in the model's world frame.

Shapes: N nodes, S sites, J chain joints (``nq``). ``q`` is the chain's own
joint vector ``(J,)``, in ``chain.joint_names`` order; ``chain.qpos_adr`` maps
it to the model's ``qpos``.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ucag_jax import _pytree
from ucag_jax import geometry

FIXED, HINGE, SLIDE = 0, 1, 2
_JOINT_NAMES = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
_MJ_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_MJ_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


@_pytree.dataclass
class Chain:
  """A kinematic chain as padded arrays (all leaves; names are static).

  Attributes:
    parent: ``(N,)`` int32 parent node; node 0 is the world (its own parent).
    local_pos: ``(N, 3)`` offset of the node in its parent (m).
    local_R: ``(N, 3, 3)`` rotation of the node in its parent.
    jnt_type: ``(N,)`` int32, FIXED / HINGE / SLIDE.
    jnt_axis: ``(N, 3)`` joint axis in the node frame (unit).
    jnt_anchor: ``(N, 3)`` joint anchor in the node frame (m).
    jnt_qidx: ``(N,)`` int32 index into ``q`` (0 for fixed nodes).
    qpos0: ``(N,)`` reference position of the joint (``model.qpos0``).
    site_node: ``(S,)`` int32 node each site is attached to.
    site_pos: ``(S, 3)``, site_R: ``(S, 3, 3)`` site offset in its node.
    site_valid: ``(S,)`` bool, False for padding.
    ancestor: ``(S, N)`` float, 1 where node n moves site s.
    q_onehot: ``(N, J)`` float, 1 at ``(n, jnt_qidx[n])`` for joint nodes.
    q_valid: ``(J,)`` bool, False for padding.
    q_lo, q_hi: ``(J,)`` joint limits (-inf/inf when unlimited).
    qpos_adr: ``(J,)`` int32 model qpos address of each chain joint.
    dof_adr: ``(J,)`` int32 model dof address of each chain joint.
    site_names, joint_names: static tuples (empty after :func:`stack`).
  """

  parent: jax.Array
  local_pos: jax.Array
  local_R: jax.Array
  jnt_type: jax.Array
  jnt_axis: jax.Array
  jnt_anchor: jax.Array
  jnt_qidx: jax.Array
  qpos0: jax.Array
  site_node: jax.Array
  site_pos: jax.Array
  site_R: jax.Array
  site_valid: jax.Array
  ancestor: jax.Array
  q_onehot: jax.Array
  q_valid: jax.Array
  q_lo: jax.Array
  q_hi: jax.Array
  qpos_adr: jax.Array
  dof_adr: jax.Array
  site_names: tuple = _pytree.static_field(default=())
  joint_names: tuple = _pytree.static_field(default=())

  @property
  def num_nodes(self) -> int:
    return self.parent.shape[-1]

  @property
  def num_sites(self) -> int:
    return self.site_node.shape[-1]

  @property
  def nq(self) -> int:
    return self.q_valid.shape[-1]

  def site_index(self, name: str) -> int:
    """Index of a named site in this chain's site order."""
    try:
      return self.site_names.index(name)
    except ValueError:
      raise KeyError(f"site {name!r} is not in this chain; chain sites: "
                     f"{list(self.site_names)}") from None


def _quat_to_R_np(q: np.ndarray) -> np.ndarray:
  R = np.zeros(9)
  mujoco.mju_quat2Mat(R, np.asarray(q, np.float64))
  return R.reshape(3, 3)


def chain_from_model(model: mujoco.MjModel, site_names: Sequence[str]) -> Chain:
  """Build the chain that moves the given sites of a MuJoCo model.

  Only the bodies on the paths from the world to the sites' bodies are kept,
  so an arm inside a scene with free objects builds fine. Joints on those
  bodies must be hinge or slide; a ball or free joint is refused.

  Args:
    model: a compiled ``mujoco.MjModel``.
    site_names: sites whose poses ``fk`` returns, in this order.

  Returns:
    A :class:`Chain` with S = ``len(site_names)``; joints ordered by model
    qpos address.

  Raises:
    KeyError: a site name the model does not have (the message lists them).
    ValueError: a ball/free joint moves one of the sites.
  """
  site_names = tuple(site_names)
  if not site_names:
    raise ValueError("chain_from_model needs at least one site name")
  site_ids = []
  for name in site_names:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
      have = [model.site(i).name for i in range(model.nsite)]
      raise KeyError(f"model has no site {name!r}; its sites are {have}")
    site_ids.append(sid)

  # Bodies on the paths world -> site bodies; MuJoCo orders parents first.
  bodies = set()
  for sid in site_ids:
    b = int(model.site_bodyid[sid])
    while b != 0:
      bodies.add(b)
      b = int(model.body_parentid[b])
  bodies = sorted(bodies)

  parent, lpos, lR, jtype, jaxis, janchor, jq, qpos0 = [0], [np.zeros(3)], [np.eye(3)], [FIXED], \
      [np.array([0.0, 0.0, 1.0])], [np.zeros(3)], [0], [0.0]
  last_node = {0: 0}
  joint_ids: list[int] = []
  for b in bodies:
    jnts = list(range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]))
    pnode = last_node[int(model.body_parentid[b])]
    first = True
    for j in jnts or [None]:
      if j is not None and int(model.jnt_type[j]) not in (_MJ_HINGE, _MJ_SLIDE):
        raise ValueError(
            f"joint {model.joint(j).name!r} on body {model.body(b).name!r} is a "
            f"{_JOINT_NAMES[int(model.jnt_type[j])]} joint; chains support hinge and slide "
            "joints only. Build the chain from sites whose bodies it does not move, or "
            "replace it with hinge/slide joints.")
      parent.append(pnode)
      lpos.append(np.array(model.body_pos[b]) if first else np.zeros(3))
      lR.append(_quat_to_R_np(model.body_quat[b]) if first else np.eye(3))
      if j is None:
        jtype.append(FIXED); jaxis.append(np.array([0.0, 0.0, 1.0])); janchor.append(np.zeros(3))
        jq.append(0); qpos0.append(0.0)
      else:
        jtype.append(HINGE if int(model.jnt_type[j]) == _MJ_HINGE else SLIDE)
        jaxis.append(np.array(model.jnt_axis[j]))
        janchor.append(np.array(model.jnt_pos[j]))
        jq.append(len(joint_ids))
        qpos0.append(float(model.qpos0[model.jnt_qposadr[j]]))
        joint_ids.append(j)
      pnode = len(parent) - 1
      first = False
    last_node[b] = pnode

  n_nodes, nq = len(parent), len(joint_ids)
  site_node = np.array([last_node[int(model.site_bodyid[s])] for s in site_ids], np.int32)
  parent = np.array(parent, np.int32)
  ancestor = np.zeros((len(site_ids), n_nodes))
  for s, node in enumerate(site_node):
    n = int(node)
    while n != 0:
      ancestor[s, n] = 1.0
      n = int(parent[n])
  jtype = np.array(jtype, np.int32)
  q_onehot = np.zeros((n_nodes, nq))
  for n in range(n_nodes):
    if jtype[n] != FIXED:
      q_onehot[n, jq[n]] = 1.0
  lo = np.array([model.jnt_range[j][0] if model.jnt_limited[j] else -np.inf for j in joint_ids])
  hi = np.array([model.jnt_range[j][1] if model.jnt_limited[j] else np.inf for j in joint_ids])
  return Chain(
      parent=parent,
      local_pos=np.array(lpos),
      local_R=np.array(lR),
      jnt_type=jtype,
      jnt_axis=np.array(jaxis),
      jnt_anchor=np.array(janchor),
      jnt_qidx=np.array(jq, np.int32),
      qpos0=np.array(qpos0),
      site_node=site_node,
      site_pos=np.array([model.site_pos[s] for s in site_ids]),
      site_R=np.array([_quat_to_R_np(model.site_quat[s]) for s in site_ids]),
      site_valid=np.ones(len(site_ids), bool),
      ancestor=ancestor,
      q_onehot=q_onehot,
      q_valid=np.ones(nq, bool),
      q_lo=lo.reshape(nq),
      q_hi=hi.reshape(nq),
      qpos_adr=np.array([model.jnt_qposadr[j] for j in joint_ids], np.int32).reshape(nq),
      dof_adr=np.array([model.jnt_dofadr[j] for j in joint_ids], np.int32).reshape(nq),
      site_names=site_names,
      joint_names=tuple(model.joint(j).name for j in joint_ids),
  )


def _node_transforms(chain: Chain, q: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Local transform of every node (offset, then joint), vectorised over N."""
  dtype = jnp.result_type(q.dtype, jnp.asarray(chain.local_pos).dtype)
  qn = jnp.asarray(q, dtype)[chain.jnt_qidx] - chain.qpos0  # (N,)
  is_hinge = chain.jnt_type == HINGE
  is_slide = chain.jnt_type == SLIDE
  angle = jnp.where(is_hinge, qn, 0.0)
  Rj = jax.vmap(lambda a, t: geometry.so3_exp(a * t))(chain.jnt_axis.astype(dtype), angle)  # (N, 3, 3)
  # Hinge about the axis through the anchor c: p_j = c - Rj c; slide: p_j = axis * q.
  c = chain.jnt_anchor.astype(dtype)
  pj = jnp.where(is_hinge[:, None], c - jnp.einsum("nij,nj->ni", Rj, c), 0.0)
  pj = pj + jnp.where(is_slide[:, None], chain.jnt_axis * qn[:, None], 0.0)
  R = jnp.einsum("nij,njk->nik", chain.local_R.astype(dtype), Rj)
  p = chain.local_pos + jnp.einsum("nij,nj->ni", chain.local_R.astype(dtype), pj)
  return R, p


def node_poses(chain: Chain, q: jax.Array) -> tuple[jax.Array, jax.Array]:
  """World rotation ``(N, 3, 3)`` and position ``(N, 3)`` of every node."""
  if q.ndim != 1 or q.shape[0] != chain.nq:
    raise ValueError(f"q must have shape ({chain.nq},) for this chain, got {tuple(q.shape)}; "
                     "vmap over batch/embodiment axes")
  # A chain held as numpy (closed over, not traced) has a static topology: the
  # tree walk then unrolls with constant parent indices and XLA fuses it into
  # one kernel. A traced chain (stacked and vmapped) takes the fori_loop below.
  static_parent = chain.parent if isinstance(chain.parent, np.ndarray) else None
  chain = jax.tree_util.tree_map(jnp.asarray, chain)
  R_loc, p_loc = _node_transforms(chain, q)
  n = chain.num_nodes
  if static_parent is not None:
    Rs, ps = [jnp.eye(3, dtype=R_loc.dtype)], [jnp.zeros(3, R_loc.dtype)]
    for i in range(1, n):
      par = int(static_parent[i])
      Rs.append(Rs[par] @ R_loc[i])
      ps.append(Rs[par] @ p_loc[i] + ps[par])
    return jnp.stack(Rs), jnp.stack(ps)

  def body(i, carry):
    R_w, p_w = carry
    par = chain.parent[i]
    R_i = R_w[par] @ R_loc[i]
    p_i = R_w[par] @ p_loc[i] + p_w[par]
    return R_w.at[i].set(R_i), p_w.at[i].set(p_i)

  R0 = jnp.broadcast_to(jnp.eye(3, dtype=R_loc.dtype), (n, 3, 3))
  p0 = jnp.zeros((n, 3), R_loc.dtype)
  # Node 0 is the world; nodes are in topological order (parent < child).
  return jax.lax.fori_loop(1, n, body, (R0, p0))


def _site_poses(chain: Chain, R_w: jax.Array, p_w: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Site positions ``(S, 3)`` and rotations ``(S, 3, 3)`` from node poses."""
  Rn, pn = R_w[chain.site_node], p_w[chain.site_node]
  return pn + jnp.einsum("sij,sj->si", Rn, chain.site_pos), jnp.einsum("sij,sjk->sik", Rn, chain.site_R)


def fk(chain: Chain, q: jax.Array) -> tuple[jax.Array, jax.Array]:
  """World poses of the chain's sites.

  Args:
    chain: a :class:`Chain` (one embodiment; vmap for stacked chains).
    q: ``(J,)`` joint positions (rad for hinges, m for slides).

  Returns:
    ``pos (S, 3)`` (m) and ``R (S, 3, 3)`` = MuJoCo's ``site_xpos`` /
    ``site_xmat``; padded sites sit at the world origin.
  """
  return _site_poses(chain, *node_poses(chain, q))


def fk_and_jacobian(chain: Chain, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
  """Site poses and Jacobians in one pass.

  Returns:
    ``pos (S, 3)``, ``R (S, 3, 3)`` and ``jac (S, 6, J)``: rows 0–2 the
    linear Jacobian (m per unit q), rows 3–5 the angular one, both in the
    world frame, as ``mj_jacSite``.
  """
  R_w, p_w = node_poses(chain, q)
  pos, R = _site_poses(chain, R_w, p_w)
  # A joint's own motion leaves its axis and anchor fixed, so the node frame
  # (after the joint) gives both in world coordinates.
  axis_w = jnp.einsum("nij,nj->ni", R_w, chain.jnt_axis)  # (N, 3)
  anchor_w = p_w + jnp.einsum("nij,nj->ni", R_w, chain.jnt_anchor)  # (N, 3)
  hinge = (chain.jnt_type == HINGE)[None, :, None]
  slide = (chain.jnt_type == SLIDE)[None, :, None]
  lever = pos[:, None, :] - anchor_w[None, :, :]  # (S, N, 3)
  lin = jnp.where(hinge, jnp.cross(axis_w[None], lever), 0.0) + jnp.where(slide, axis_w[None], 0.0)
  ang = jnp.where(hinge, jnp.broadcast_to(axis_w[None], lever.shape), 0.0)
  jac_nodes = jnp.concatenate([lin, ang], axis=-1) * chain.ancestor[..., None]  # (S, N, 6)
  jac = jnp.einsum("snk,nj->skj", jac_nodes, chain.q_onehot)
  return pos, R, jac


def site_jacobian(chain: Chain, q: jax.Array) -> jax.Array:
  """``(S, 6, J)`` site Jacobians (linear rows 0–2, angular 3–5, world frame)."""
  return fk_and_jacobian(chain, q)[2]


def q_from_qpos(chain: Chain, qpos: jax.Array) -> jax.Array:
  """The chain's joint vector ``(J,)`` from a model's full ``qpos (nq_model,)``."""
  return jnp.asarray(qpos)[chain.qpos_adr]


# ---- stacking -----------------------------------------------------------------------------
def pad(chain: Chain, num_nodes: int, num_sites: int, nq: int) -> Chain:
  """Pad a chain to larger sizes with inert nodes, sites and joints.

  Padding nodes are fixed identity children of the world, padding sites sit
  on the world node with ``site_valid = False``, padding joints have
  ``q_valid = False`` and zero Jacobian columns.
  """
  c = jax.tree_util.tree_map(np.asarray, chain)
  dn, ds, dq = num_nodes - c.num_nodes, num_sites - c.num_sites, nq - c.nq
  if min(dn, ds, dq) < 0:
    raise ValueError(f"cannot pad a chain of sizes (N={c.num_nodes}, S={c.num_sites}, J={c.nq}) "
                     f"down to (N={num_nodes}, S={num_sites}, J={nq})")

  def grow(x, axis, n, value=0):
    widths = [(0, 0)] * x.ndim
    widths[axis] = (0, n)
    return np.pad(x, widths, constant_values=value)

  eye_n = np.broadcast_to(np.eye(3), (dn, 3, 3))
  eye_s = np.broadcast_to(np.eye(3), (ds, 3, 3))
  zaxis = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (dn, 3))
  return Chain(
      parent=grow(c.parent, 0, dn), local_pos=grow(c.local_pos, 0, dn),
      local_R=np.concatenate([c.local_R, eye_n]), jnt_type=grow(c.jnt_type, 0, dn),
      jnt_axis=np.concatenate([c.jnt_axis, zaxis]), jnt_anchor=grow(c.jnt_anchor, 0, dn),
      jnt_qidx=grow(c.jnt_qidx, 0, dn), qpos0=grow(c.qpos0, 0, dn),
      site_node=grow(c.site_node, 0, ds), site_pos=grow(c.site_pos, 0, ds),
      site_R=np.concatenate([c.site_R, eye_s]), site_valid=grow(c.site_valid, 0, ds, False),
      ancestor=grow(grow(c.ancestor, 0, ds), 1, dn),
      q_onehot=grow(grow(c.q_onehot, 0, dn), 1, dq), q_valid=grow(c.q_valid, 0, dq, False),
      q_lo=grow(c.q_lo, 0, dq, -np.inf), q_hi=grow(c.q_hi, 0, dq, np.inf),
      qpos_adr=grow(c.qpos_adr, 0, dq), dof_adr=grow(c.dof_adr, 0, dq),
      site_names=c.site_names, joint_names=c.joint_names,
  )


def stack(chains: Sequence[Chain]) -> Chain:
  """Pad chains of different robots to common sizes and stack them on axis 0.

  ``jax.vmap(fk)(stack(chains), qs)`` then runs all of them in one call, with
  ``qs (E, J_max)``: each row holds that robot's joints first, then padding.
  Names are dropped (they differ per robot); keep the input chains for them.
  """
  if not chains:
    raise ValueError("stack needs at least one chain")
  sizes = [(c.num_nodes, c.num_sites, c.nq) for c in chains]
  n, s, j = (max(x) for x in zip(*sizes))
  padded = [pad(c, n, s, j).replace(site_names=(), joint_names=()) for c in chains]
  return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *padded)


def pad_q(chain: Chain, q: jax.Array, nq: int) -> jax.Array:
  """Zero-pad a chain's ``q (J,)`` to ``(nq,)`` for a stacked chain."""
  return jnp.pad(jnp.asarray(q), (0, nq - chain.nq))
