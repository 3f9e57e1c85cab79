#!/usr/bin/env bash
# Fresh-clone checks of `make venv` on several Pythons, one after another (see README.md here).
#
#   experiments/python_versions/run.sh [PYTHON ...]
#
# Default PYTHONs: pyenv's 3.11, 3.12 and 3.13. For each: clone this repo's HEAD into
# $WORK/pyX.Y, `make venv PYTHON=...` (timed), venv size, `tapjax tasks`, a short cartpole
# train (cold XLA cache: HOME is the clone's own) and the fast tests. Then one more clone on
# $RANGES_PY (default: the last PYTHON; empty skips it) installed from pyproject's ranges
# (`pip install -e .[dev]`) instead of the lock, with the versions pip chose written to
# ranges-vs-lock.txt. Logs go to $WORK/logs; the clones are deleted unless KEEP=1.
set -euo pipefail

REPO=${REPO:-$(git -C "$(dirname "$0")" rev-parse --show-toplevel)}
WORK=${WORK:-/tmp/tapjax_pyver}
if [ $# -eq 0 ]; then
  set -- /root/.pyenv/versions/3.11.*/bin/python /root/.pyenv/versions/3.12.*/bin/python \
    /root/.pyenv/versions/3.13.*/bin/python
fi
RANGES_PY=${RANGES_PY-${!#}}
LOGS=$WORK/logs
mkdir -p "$LOGS"
echo "repo $REPO at $(git -C "$REPO" rev-parse --short HEAD); $(date -u '+%F %T UTC'); $(nproc) cores"

TRAIN=(train --task cartpole_balance --seeds 2 --steps 6000 --start-steps 2000 --eval-every 2000
  --chunk-steps 1000 --no-progress)
TESTS=(tests/test_replay.py tests/test_theory.py tests/test_shaping_pbrs.py tests/test_packaging.py
  -n 2)  # pyproject addopts has -q already

check() {  # name python mode (lock | ranges)
  local name=$1 py=$2 mode=$3 dir=$WORK/$1 log=$LOGS/$1
  rm -rf "$dir"
  git clone -q "$REPO" "$dir"
  cd "$dir"
  if [ "$mode" = lock ]; then
    /usr/bin/time -f '%e' -o "$log.install-s" make venv PYTHON="$py" >"$log.install.log" 2>&1
  else
    /usr/bin/time -f '%e' -o "$log.install-s" sh -c "'$py' -m venv .venv &&
      .venv/bin/pip install -q --upgrade pip && .venv/bin/pip install -q -e '.[dev]'" \
      >"$log.install.log" 2>&1
  fi
  local commit version size warp tasks imports
  commit=$(git rev-parse --short HEAD)
  version=$(.venv/bin/python -c 'import platform; print(platform.python_version())')
  size=$(du -sh .venv | cut -f1)
  warp=$(.venv/bin/python -c 'import importlib.util as u; print(u.find_spec("warp") is not None)')
  tasks=$(.venv/bin/tapjax tasks | grep -c -E "^[a-z0-9_]+ +[0-9]+ +[0-9]+ ")
  .venv/bin/tapjax --version >"$log.version.txt" 2>&1 || true
  # What tests import but the fast tests do not cover (dm_control without labmaze, on 3.13).
  imports=ok
  .venv/bin/python -c "from dm_control import suite
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
import imageio_ffmpeg, jupyterlab, rlax" >"$log.imports.log" 2>&1 || imports=FAILED
  mkdir -p home
  local returns="train failed, see $log.train.log"
  if HOME=$dir/home /usr/bin/time -f '%e' -o "$log.train-s" \
    .venv/bin/tapjax "${TRAIN[@]}" --out "$dir/run" >"$log.train.log" 2>&1; then
    returns=$(.venv/bin/python - "$dir/run/evals.csv" <<'PY'
import csv, collections, sys
by_step = collections.defaultdict(list)
for row in csv.DictReader(open(sys.argv[1])):
  by_step[int(row["step"])].append(float(row["return"]))
print(" ".join(f"{s}:" + "/".join(f"{r:.1f}" for r in rs) for s, rs in sorted(by_step.items())))
PY
)
  fi
  local quiet="no"  # did MJX's "Failed to import warp" reach the train output?
  grep -q "Failed to import" "$log.train.log" || quiet="yes"
  [ "$warp" = False ] || quiet="n/a"
  local tests
  tests=$({ .venv/bin/python -m pytest "${TESTS[@]}" 2>&1 || true; } | tee "$log.tests.log" \
    | tail -n 1)
  if [ "$mode" = ranges ]; then
    .venv/bin/pip freeze --exclude-editable | grep -v '^#' \
      | diff <(grep -v '^#' requirements.lock) - >"$LOGS/ranges-vs-lock.txt" || true
  fi
  echo "$name | $mode | $commit | Python $version | install $(cat "$log.install-s") s | .venv $size |" \
    "warp $warp | warp lines hidden $quiet | imports $imports | $tasks tasks | train $(cat "$log.train-s") s | returns $returns | $tests" \
    | tee -a "$LOGS/summary.txt"
  cd "$WORK"
  [ "${KEEP:-0}" = 1 ] || rm -rf "$dir"
}

run_check() {  # a failed step ends that check only; its logs say why
  set +e
  (set -e; check "$@")
  local rc=$?
  set -e
  [ $rc -eq 0 ] || echo "$1 | $3 | FAILED (exit $rc), see $LOGS/$1.*" | tee -a "$LOGS/summary.txt"
}

minor() { "$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])'; }
for py in "$@"; do
  run_check "py$(minor "$py")" "$py" lock
done
if [ -n "$RANGES_PY" ]; then
  run_check "ranges-py$(minor "$RANGES_PY")" "$RANGES_PY" ranges
fi
