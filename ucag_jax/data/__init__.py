"""Demonstrations and the data pipeline: schema, store, generation, loader, adapters (the experts: ``ucag_jax.experts``)."""
