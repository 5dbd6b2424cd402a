# ucag-jax: every target uses the project's own virtual environment (.venv).
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# XLA's CPU fusion emitters blow up compile/run time of deep kinematic trees
# (MJX, FK); harmless on GPU. See docs/cpu.md.
export XLA_FLAGS := $(strip $(XLA_FLAGS) --xla_cpu_use_fusion_emitters=false)
# XLA's persistent compilation cache for the long-running targets: a second run loads the programs
# the first one compiled (JAX keys each entry by program, backend and version). JAX_CACHE= turns it off.
JAX_CACHE ?= runs/jax_cache
data train eval-mjx bench: export JAX_COMPILATION_CACHE_DIR := $(if $(JAX_CACHE),$(abspath $(JAX_CACHE)))

.PHONY: setup test test-slow bench data clean

$(STAMP): pyproject.toml
	$(PY_BOOT) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

## setup: create .venv and install the package (editable) with its dev extra
setup: $(STAMP)

# Test processes (pytest-xdist): one per core, at most 8; each test file stays in one process (its
# module fixtures are built once). Most of a test's time is one XLA compile, single-threaded, so two
# processes on the 2-core CI machine take 11 min where one took 18 (TEST_WORKERS=0: one process).
TEST_WORKERS ?= auto
PYTEST := JAX_PLATFORMS=cpu $(PY) -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --maxprocesses 8 --dist loadfile)

## test: the unit suite (sets up first if needed; slow checks excluded)
test: $(STAMP)
	$(PYTEST)

## test-slow: only the checks marked slow
test-slow: $(STAMP)
	$(PYTEST) -m slow

## data: generate the default demonstration mixture under runs/data/default (resumable; ARGS="--scale 20" etc.)
data: $(STAMP)
	$(PY) -m ucag_jax.data.generate $(ARGS)

## train: stage STAGE (0-3) of the recipe with policy preset CONFIG (tiny|base); earlier stages (0: grounding
## pre-training on reset-only renders) and the default data first if missing; ARGS="steps=200 lr_action=1e-3 --fresh" etc. (python -m ucag_jax.train -h)
STAGE  ?= 1
CONFIG ?= tiny
.PHONY: train
train: $(STAMP)
	$(PY) -m ucag_jax.train --stage $(STAGE) --config $(CONFIG) $(ARGS)

## eval-mjx: closed-loop evaluation on the suites (quick by default: 1 episode per item; FULL=1: 50 episodes)
## CKPT= (default assets/checkpoints/reference.npz, else runs/train/stage3) SUITE=all|NAME BACKEND=c|mjx MODE=learned|analytic|oracle
## (MODE default: what the checkpoint records, else learned); each robot's items run as one batch (one compile);
## PER_ITEM=1: one item at a time
SUITE   ?= all
BACKEND ?=
MODE    ?=
.PHONY: eval-mjx
eval-mjx: $(STAMP)
	$(PY) -m ucag_jax.eval --suite $(SUITE) $(if $(MODE),--mode $(MODE)) $(if $(CKPT),--ckpt $(CKPT)) $(if $(BACKEND),--backend $(BACKEND)) $(if $(FULL),--full) $(if $(PER_ITEM),--per-item) $(ARGS)

## bench: the benchmarks under experiments/ (each prints a table)
bench: $(STAMP)
	$(PY) experiments/bench_geometry.py --max-batch 65536
	$(PY) experiments/bench_render.py
	$(PY) experiments/bench_sim.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
