"""Simulation: scenes, the ray-cast renderer, environments and tasks.

Submodules are imported explicitly (``from ucag_jax.sim import render``); this
package imports nothing heavy on its own.
"""
