# Shared start|stop|status of a long two-arm experiment (sourced by experiments/*/run.sh, which
# set HERE, ARMS, CORE, FLAGS and STEPS, and cd to the repository root first).
#
# Layout (experiments/layout_2core): one single-threaded process per arm, each pinned to its
# core and niced (NICE, default 19) so that other work on the machine goes first. Each arm's
# run directory is $HERE/runs/<arm>; its checkpoints (git-ignored) let `start` continue it in a later session
# (--resume); its CSVs are committed at the end of every stage.
# The command lines of an arm's process (started with --out, continued with --resume).
arm_process() { echo "(--out|--resume) $HERE/runs/$1( |$)"; }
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
      if pgrep -f -- "$(arm_process "$arm")" >/dev/null; then
        echo "$arm: already running"; continue
      fi
      if [ -f "$HERE/runs/$arm/config.json" ]; then
        if ! ls -d "$HERE/runs/$arm"/checkpoints/[0-9]* >/dev/null 2>&1; then
          # A new machine keeps the committed CSVs but not the git-ignored checkpoints.
          echo "$arm: its checkpoints are gone (new machine?): move $HERE/runs/$arm aside" \
            "(git mv it to an attempt folder, say so in $HERE/README.md) and start again" >&2
          continue
        fi
        args=(--resume "$HERE/runs/$arm")
      else
        args=("${FLAGS[@]}" --shaping "$arm" --out "$HERE/runs/$arm")
      fi
      echo "$(date -u +%FT%TZ) start: tapjax train ${args[*]}" >> "$HERE/runs/$arm.log"
      XLA_FLAGS="--xla_cpu_multi_thread_eigen=false" nohup nice -n "${NICE:-19}" taskset -c "${CORE[$arm]}" \
        .venv/bin/tapjax train "${args[@]}" >> "$HERE/runs/$arm.log" 2>&1 &
      echo "$arm: started on core ${CORE[$arm]} (log $HERE/runs/$arm.log)"
    done ;;
  stop)
    for arm in "${ARMS[@]}"; do
      pkill -TERM -f -- "$(arm_process "$arm")" && echo "$arm: SIGTERM sent" ||
        echo "$arm: not running"
    done
    echo "each saves a checkpoint at its next chunk boundary (under a minute) and exits" ;;
  status)
    for arm in "${ARMS[@]}"; do
      f=$HERE/runs/$arm/evals.csv
      if [ -f "$f" ]; then
        line="$arm: evaluated up to step $(tail -n +2 "$f" | cut -d, -f1 | sort -n | tail -1) of $STEPS"
      else
        line="$arm: no evaluations yet"
      fi
      # Where `start` would continue from (git-ignored, this machine only), and whether it runs.
      saved=$(ls "$HERE/runs/$arm/checkpoints" 2>/dev/null | grep -E '^[0-9]+$' | sort -n |
        paste -sd ' ' || true)
      running=$(pgrep -f -- "$(arm_process "$arm")" >/dev/null && echo running ||
        echo "not running")
      echo "$line; checkpoints: ${saved:-none}; $running"
    done ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
