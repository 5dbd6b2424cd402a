"""Training: the paper's masked objectives per stage (``losses``), optimiser, checkpoints, sharding, loop."""
