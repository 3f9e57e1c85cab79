#!/usr/bin/env bash
# Claim C1 of experiments/claims/claims.toml: humanoid_walk (tapjax's own port), TD3, Base vs
# TAP-Self, seeds 0-9, 1e6 steps (20% of Appendix B's 5e6), evaluation every 2e4 (5 episodes).
#
#   experiments/c1_humanoid_walk/run.sh start    # start both arms, or continue them (--resume)
#   experiments/c1_humanoid_walk/run.sh stop     # SIGTERM: each saves a checkpoint and exits
#   experiments/c1_humanoid_walk/run.sh status   # evaluated steps (CSVs), saved checkpoints, running or not
#
# Layout (experiments/layout_2core, experiments/arms.sh): two single-threaded processes, one
# per core, niced: Base (10 members) on core 0, TAP-Self (10 members) on core 1. Each arm's
# checkpoints (git-ignored, ~3.6 GB each, the last 2 kept) let `start` continue it.
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=experiments/c1_humanoid_walk
STEPS=1000000
ARMS=(base tap-self)
declare -A CORE=([base]=0 [tap-self]=1)
FLAGS=(--task humanoid_walk --algo td3 --seeds 10 --steps "$STEPS" --eval-every 20000
  --eval-episodes 5 --chunk-steps 200 --checkpoint-every 20000 --keep-checkpoints 2
  --matmul-dtype float32 --no-tensorboard --no-progress)

source experiments/arms.sh "$@"
