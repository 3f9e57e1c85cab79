#!/usr/bin/env bash
# Claim C6 of experiments/claims/claims.toml: Meta-World reach-v3 (tapjax's MJX port,
# metaworld_reach), TD3, Base vs TAP-Self, seeds 0-9, the paper's 0.5M steps (Fig. 7; it used 2
# seeds), Meta-World's 500-step episodes, evaluation every 1e4 (5 episodes).
#
#   experiments/metaworld_reach/run.sh start    # start both arms, or continue them (--resume)
#   experiments/metaworld_reach/run.sh stop     # SIGTERM: each saves a checkpoint and exits
#   experiments/metaworld_reach/run.sh status   # evaluated steps (CSVs), saved checkpoints, running or not
#
# Layout as experiments/c1_humanoid_walk (experiments/arms.sh): Base on core 0, TAP-Self on
# core 1, single-threaded, niced; checkpoints git-ignored, the last 2 kept.
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=experiments/metaworld_reach
STEPS=500000
ARMS=(base tap-self)
declare -A CORE=([base]=0 [tap-self]=1)
FLAGS=(--task metaworld_reach --algo td3 --seeds 10 --steps "$STEPS" --episode-length 500
  --eval-every 10000 --eval-episodes 5 --chunk-steps 250 --checkpoint-every 10000
  --keep-checkpoints 2 --matmul-dtype float32 --no-tensorboard --no-progress)
source experiments/arms.sh "$@"
