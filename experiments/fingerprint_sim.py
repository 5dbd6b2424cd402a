"""A byte-level fingerprint of the simulator, to check that a restructure changed no number.

For every (embodiment, task) of the evaluation suites, plus the human hand, on the C
backend: sha256 of the initial ``EnvState`` of a few seeds (``Env.reset_batch``, also with a
random start pose), of a few control steps holding the home targets, and of the first
observation (one task per embodiment: rendering compiles per env); for the perturbation
suite, of ``rollout.start`` (state and per-episode setup); and the success of a short
expert rollout on a few tasks. Prints one line per entry; diff the output of two commits.

  PYTHONPATH=. XLA_FLAGS=--xla_cpu_use_fusion_emitters=false JAX_PLATFORMS=cpu \\
      python experiments/fingerprint_sim.py > /tmp/fp.txt
"""

from __future__ import annotations

import argparse
import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from ucag_jax import layout
from ucag_jax.eval import rollout, suites
from ucag_jax.sim import envs, tasks

SEEDS = (0, 1, 2)


def _keys(seeds):
  return np.asarray(jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.asarray(seeds, np.int64), jnp.uint32)))


def _digest(tree) -> str:
  h = hashlib.sha256()
  for leaf in jax.tree_util.tree_leaves(tree):
    a = np.ascontiguousarray(np.asarray(leaf))
    h.update(str(a.dtype).encode() + str(a.shape).encode())
    h.update(a.tobytes())
  return h.hexdigest()[:16]


def _state_tree(s):
  return (s.physics, s.qpos, s.ctrl, s.task, s.cam_path, s.step, s.success, s.ever_success)


def _experts():
  try:
    from ucag_jax import experts  # noqa: PLC0415  (after issue 20)
  except ImportError:  # before issue 20 (the commit the fingerprint was first taken at)
    from ucag_jax.data import experts  # noqa: PLC0415
  return experts


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__)
  ap.add_argument("--no-expert", action="store_true")
  a = ap.parse_args(argv)
  pairs, perturbed = [], []
  for suite in suites.SUITES.values():
    for item in suite.items:
      if item.perturbation is None:
        if (item.embodiment, item.task) not in pairs:
          pairs.append((item.embodiment, item.task))
      else:
        perturbed.append(item)
  pairs.append(("human_hand", "pick_cube"))
  seen_obs = set()
  envs_by_pair = {}
  for emb, task in pairs:
    env = envs.Env(emb, tasks.get_task(task), backend="c", image_size=32, nthread=1)
    envs_by_pair[(emb, task)] = env
    keys = _keys(SEEDS)
    s = env.reset_batch(keys)
    print(f"reset {emb}/{task} {_digest(_state_tree(s))}")
    s2 = env.reset_batch(keys, start_noise_rad=0.2)
    print(f"reset_noise {emb}/{task} {_digest(_state_tree(s2))}")
    mask = np.broadcast_to(layout.command_mask(emb), (len(SEEDS), 80))
    cmd = np.asarray(jax.vmap(lambda c: _targets_80(env, c))(jnp.asarray(s2.ctrl)), np.float64) + 0.05
    t = s2
    for _ in range(3):
      t = env.step_batch(t, cmd, mask)
    print(f"step {emb}/{task} {_digest(_state_tree(t))}")
    if emb not in seen_obs:
      seen_obs.add(emb)
      print(f"observe {emb}/{task} {_digest(env.observe(t))}")
  for item in perturbed:
    env = envs_by_pair.get((item.embodiment, item.task))
    if env is None:
      env = envs_by_pair[(item.embodiment, item.task)] = envs.Env(item.embodiment, tasks.get_task(item.task),
                                                                backend="c", image_size=32, nthread=1)
    state, setup, texts = rollout.start(env, item.seeds(2), item.perturbation)
    print(f"start {item.name} {_digest((_state_tree(state), setup))} {_digest(np.frombuffer(''.join(texts).encode(), np.uint8))}")
  if not a.no_expert:
    experts = _experts()
    for emb, task, seeds in (("panda", "pick_cube", (0, 1, 2, 3)), ("aloha", "handover_block", (0, 1))):
      env = envs.Env(emb, tasks.get_task(task), backend="c", image_size=16, nthread=1)
      run = experts.run(env, experts.seed_keys(seeds), record=False)
      print(f"expert {emb}/{task} success={np.asarray(run.success).astype(int).tolist()}")


def _targets_80(env, ctrl):
  """The actuator targets in the 80-d layout (0 where a slot has no actuator)."""
  return jnp.where(jnp.asarray(env.slot_has_act), jnp.asarray(ctrl)[jnp.asarray(env.slot_act)], 0.0)


if __name__ == "__main__":
  main()
