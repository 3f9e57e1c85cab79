#!/usr/bin/env bash
# The README's `make train` figures: the Makefile's default job (its TRAIN_ARGS) with the
# output here instead of runs/train, a cold XLA compilation cache (a fresh HOME, as on a new
# machine) and no progress bar, timed. Run from the repository root after `make venv`.
set -euo pipefail
cd "$(dirname "$0")/../.."
args=$(make -s -p -n train 2>/dev/null | sed -n 's/^TRAIN_ARGS = //p')
args=${args/--out runs\/train/--out experiments/make_train/run}
HOME=$(mktemp -d) /usr/bin/time -v .venv/bin/tapjax train $args --no-progress 2>&1 |
  grep -v -E "^\s+(Average|Major|Minor|Voluntary|Involuntary|Swaps|File system|Socket|Signals|Page size)" |
  tee experiments/make_train/run.log
rm -rf experiments/make_train/run/checkpoints experiments/make_train/run/potentials  # not needed
