"""The built-in expert plans, one module per embodiment family.

* :mod:`~ucag_jax.experts.plans.single_arm` — the panda (family ``single_arm``);
* :mod:`~ucag_jax.experts.plans.human_hand` — the human hand, same tasks;
* :mod:`~ucag_jax.experts.plans.bimanual` — aloha and arx;
* :mod:`~ucag_jax.experts.plans.humanoid` — gr1's one-hand tasks;
* :mod:`~ucag_jax.experts.plans.handover` — gr1's handover (re-planned, with a second attempt).

Importing a module registers its plans (:func:`ucag_jax.experts.registry.register`);
the registry imports them all on its first lookup. Success rates:
``experiments/results/expert_success_*.md``; the sweeps behind the tuned
constants: ``experiments/results/expert_tuning_log.md``.
"""
