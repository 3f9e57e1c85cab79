#!/usr/bin/env bash
# Trains the transfer experiment's runs (issue 32): TD3 Base, 2 seeds, on tapjax's own port of
# each task and on Playground's port of it, then scores every policy in tapjax and in
# dm_control (dmc_eval.py). Usage: experiments/suite_transfer/run.sh [playground|tapjax|eval]...
# (default: all three, in that order; TASKS="t1 t2" for some of the tasks). Runs that exist are kept (tapjax train refuses to
# overwrite them), so a stopped script continues with the next run.
set -euo pipefail
cd "$(dirname "$0")/../.."
HERE=experiments/suite_transfer
# Steps per task (both suites alike): 10% of the paper's 1e6 for cartpole_swingup, 5% of
# finger's 1e6 and 2.5% of walker's 2e6 (tapjax's choice; the paper gives walker no budget):
# enough to see learning, short enough for a 2-core machine.
declare -A STEPS=([cartpole_swingup]=100000 [finger_spin]=50000 [walker_walk]=50000)
TASKS=(${TASKS:-cartpole_swingup finger_spin walker_walk})
train() {  # suite task
  local name=$1-$2 task=$2
  [ "$1" = playground ] && task=playground/$2
  if [ -f "$HERE/runs/$name/summary.json" ]; then echo "kept $HERE/runs/$name"; return; fi
  local steps=${STEPS[$2]}
  /usr/bin/time -f "$name: %e s wall" .venv/bin/tapjax train --task "$task" --shaping base \
    --seeds 2 --steps "$steps" --eval-every 10000 --potential-every "$steps" --no-tensorboard \
    --no-progress --out "$HERE/runs/$name" 2>&1 | tee "$HERE/runs/$name.log"
}
for stage in "${@:-playground tapjax eval}"; do
  for s in $stage; do
    case $s in
      playground|tapjax) mkdir -p "$HERE/runs"; for t in "${TASKS[@]}"; do train "$s" "$t"; done ;;
      eval) PYTHONPATH=. .venv/bin/python "$HERE/dmc_eval.py" "$HERE"/runs/*/ --episodes 20 \
              --out "$HERE/transfer.csv" --episodes-out "$HERE/episodes.csv" | tee "$HERE/eval.log" ;;
      *) echo "unknown stage $s; valid: playground tapjax eval" >&2; exit 2 ;;
    esac
  done
done
