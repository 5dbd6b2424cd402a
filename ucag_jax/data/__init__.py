"""Demonstrations and the data pipeline: schema, experts, store, generation, loader, adapters."""
