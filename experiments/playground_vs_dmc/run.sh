#!/usr/bin/env bash
# Regenerates this directory's outputs; run from the repository root (CPU only; about 15 min on 2 busy cores).
set -euo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=disable JAX_PLATFORMS=cpu
.venv/bin/python experiments/playground_vs_dmc/compare.py 2>&1 | tee experiments/playground_vs_dmc/compare.log
.venv/bin/python experiments/playground_vs_dmc/unavailable.py 2>&1 | tee experiments/playground_vs_dmc/unavailable.txt
