#!/usr/bin/env bash
# SAC Base vs SAC TAP-Self on cartpole_balance (tapjax's own port), seeds 0-9, 100k steps (10%
# of Appendix B's 1e6 for cartpole), evaluation every 1e4 (5 episodes); registered in README.md
# before its runs (issue 34: TAP on a base method the paper did not use).
#
#   experiments/sac_cartpole/run.sh start    # start both arms, or continue them (--resume)
#   experiments/sac_cartpole/run.sh stop     # SIGTERM: each saves a checkpoint and exits
#   experiments/sac_cartpole/run.sh status   # evaluated steps (CSVs), saved checkpoints, running or not
#
# Layout (experiments/layout_2core, experiments/arms.sh): two single-threaded processes, one
# per core: Base on core 0, TAP-Self on core 1, at nice 5 (ahead of C1's nice-19 arms, behind
# interactive work).
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=experiments/sac_cartpole
STEPS=100000
ARMS=(base tap-self)
declare -A CORE=([base]=0 [tap-self]=1)
NICE=5
FLAGS=(--task cartpole_balance --algo sac --seeds 10 --steps "$STEPS" --eval-every 10000
  --eval-episodes 5 --checkpoint-every 20000 --keep-checkpoints 2 --matmul-dtype float32
  --no-tensorboard --no-progress)

source experiments/arms.sh "$@"
