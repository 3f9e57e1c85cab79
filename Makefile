# tapjax: `make train` and `make test` create .venv on first use.
# Another interpreter (3.11-3.13): `make clean venv PYTHON=/path/to/python3.12`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.tapjax-installed

TRAIN_ARGS ?= --task cartpole_balance --shaping tap-self --seeds 2 --steps 30000 \
              --eval-every 5000 --out runs/train --overwrite

TASK ?= humanoid_walk
BENCH_ARGS ?=
# `make notebook NOTEBOOK_ARGS="--no-browser --port 8899"` on a remote machine.
NOTEBOOK_ARGS ?=
# pytest-xdist workers: XLA compiles on one core, and compiles dominate the suite.
TEST_WORKERS ?= 2

.PHONY: venv metaworld-venv train test test-fast bench notebook notebooks lint format clean clean-runs

venv: $(STAMP)

# --no-deps: the lock is complete, and this keeps out warp-lang (392 MB), which Playground
# requires but tapjax never uses (MJX runs with impl="jax").
$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q --no-deps -r requirements.lock
	$(PY) -m pip install -q --no-deps -e .
	touch $(STAMP)

# Meta-World's own reach-v3, the ground truth of tests/test_port_metaworld.py: a venv of its own,
# since metaworld 3.1.1 pins mujoco==3.3.0 (tapjax's is 4). Installed from the package index.
METAWORLD_VENV := .venv-metaworld
METAWORLD_STAMP := $(METAWORLD_VENV)/.metaworld-installed

metaworld-venv: $(METAWORLD_STAMP)

$(METAWORLD_STAMP): tests/metaworld-requirements.txt
	test -x $(METAWORLD_VENV)/bin/python || $(PYTHON) -m venv $(METAWORLD_VENV)
	$(METAWORLD_VENV)/bin/python -m pip install -q --upgrade pip
	$(METAWORLD_VENV)/bin/python -m pip install -q -r tests/metaworld-requirements.txt
	touch $(METAWORLD_STAMP)

train: $(STAMP)
	$(VENV)/bin/tapjax train $(TRAIN_ARGS)

test: $(STAMP) $(METAWORLD_STAMP)
	$(PY) -m pytest tests -n $(TEST_WORKERS) --dist loadgroup --durations=15

# The quick loop: every test not marked slow (a test is marked slow where it compiles a trainer
# of its own, runs a subprocess or a ground-truth simulator; `make test` runs them all).
test-fast: $(STAMP)
	$(PY) -m pytest tests -n $(TEST_WORKERS) --dist loadgroup -m "not slow" --durations=10

bench: $(STAMP)
	$(VENV)/bin/tapjax bench --task $(TASK) $(BENCH_ARGS)

notebook: $(STAMP)
	$(VENV)/bin/jupyter lab $(NOTEBOOK_ARGS) notebooks/

notebooks: $(STAMP)
	$(PY) notebooks/execute.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# Build and cache artifacts only: runs/ (every run made without --out, the newest bench) stays.
clean:
	rm -rf $(VENV) $(METAWORLD_VENV) .jax_cache .pytest_cache .ruff_cache *.egg-info

# Deletes every run under runs/ (not the committed experiments/), listing what it removes.
clean-runs:
	@if [ -d runs ]; then find runs -mindepth 1 -maxdepth 1 -print; rm -rf runs; else echo "no runs/"; fi
