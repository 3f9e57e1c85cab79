#!/usr/bin/env bash
# Claim C1 of experiments/claims/claims.toml: humanoid_walk (tapjax's own port), TD3, Base vs
# TAP-Self, seeds 0-9, 1e6 steps (20% of Appendix B's 5e6), evaluation every 2e4 (5 episodes).
#
#   experiments/c1_humanoid_walk/run.sh start    # start both arms, or continue them (--resume)
#   experiments/c1_humanoid_walk/run.sh stop     # SIGTERM: each saves a checkpoint and exits
#   experiments/c1_humanoid_walk/run.sh status   # steps reached, from the CSVs
#
# Layout (experiments/layout_2core): two single-threaded processes, one per core, niced so
# that other work on the machine goes first: Base (10 members) on core 0, TAP-Self (10
# members) on core 1. Each arm's run directory is runs/<arm>; its checkpoints (git-ignored,
# ~3.6 GB each, the last 2 kept) let `start` continue it in a later session; its CSVs are
# committed at the end of every stage.
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=experiments/c1_humanoid_walk
ARMS=(base tap-self)
declare -A CORE=([base]=0 [tap-self]=1)
FLAGS=(--task humanoid_walk --algo td3 --seeds 10 --steps 1000000 --eval-every 20000
  --eval-episodes 5 --chunk-steps 200 --checkpoint-every 20000 --keep-checkpoints 2
  --matmul-dtype float32 --no-tensorboard --no-progress)

case ${1:-} in
  start)
    # Linux autogroups give every session an equal share whatever its processes' nice
    # values, so a niced run in one session still takes half the CPU from another's work.
    if [ "$(cat /proc/sys/kernel/sched_autogroup_enabled 2>/dev/null || echo 0)" = 1 ]; then
      echo "note: sched_autogroup is on, so nice does not yield to other sessions' work" \
        "(echo 0 > /proc/sys/kernel/sched_autogroup_enabled turns it off)" >&2
    fi
    mkdir -p "$HERE/runs"
    for arm in "${ARMS[@]}"; do
      if pgrep -f -- "--out $HERE/runs/$arm( |$)" >/dev/null ||
        pgrep -f -- "--resume $HERE/runs/$arm( |$)" >/dev/null; then
        echo "$arm: already running"; continue
      fi
      if [ -f "$HERE/runs/$arm/config.json" ]; then
        args=(--resume "$HERE/runs/$arm")
      else
        args=("${FLAGS[@]}" --shaping "$arm" --out "$HERE/runs/$arm")
      fi
      echo "$(date -u +%FT%TZ) start: tapjax train ${args[*]}" >> "$HERE/runs/$arm.log"
      XLA_FLAGS="--xla_cpu_multi_thread_eigen=false" nohup nice -n 19 taskset -c "${CORE[$arm]}" \
        .venv/bin/tapjax train "${args[@]}" >> "$HERE/runs/$arm.log" 2>&1 &
      echo "$arm: started on core ${CORE[$arm]} (log $HERE/runs/$arm.log)"
    done ;;
  stop)
    for arm in "${ARMS[@]}"; do
      pkill -TERM -f -- "(--out|--resume) $HERE/runs/$arm( |$)" && echo "$arm: SIGTERM sent" ||
        echo "$arm: not running"
    done
    echo "each saves a checkpoint at its next chunk boundary (under a minute) and exits" ;;
  status)
    for arm in "${ARMS[@]}"; do
      f=$HERE/runs/$arm/evals.csv
      if [ -f "$f" ]; then
        echo "$arm: evaluated up to step $(tail -n +2 "$f" | cut -d, -f1 | sort -n | tail -1) of 1000000"
      else
        echo "$arm: no evaluations yet"
      fi
    done ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
