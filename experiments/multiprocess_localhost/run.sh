#!/usr/bin/env bash
# Two tapjax processes on localhost joined by JAX's distributed runtime (loopback only), each
# training its half of 4 seeds into RUN_DIR/process-I. Then, in single processes: the same two
# halves (seeds 0-1 and 2-3, the batch each process ran) and all 4 seeds in one batch.
# Usage (from the repo root): experiments/multiprocess_localhost/run.sh [OUT_DIR]
set -euo pipefail
out=${1:-/tmp/tapjax-multiprocess}
tapjax=${TAPJAX:-.venv/bin/tapjax}
flags=(--task cartpole_balance --shaping tap-self --steps 2000 --start-steps 1000
       --chunk-steps 500 --eval-every 1000 --eval-episodes 2 --hidden 64 64 --no-progress)
rm -rf "$out" && mkdir -p "$out"
port=$((20000 + RANDOM % 20000))
start=$(date +%s)
for i in 0 1; do
  "$tapjax" train "${flags[@]}" --seeds 4 --out "$out/two" --coordinator "localhost:$port" \
    --num-processes 2 --process-id "$i" > "$out/process-$i.log" 2>&1 &
done
wait
echo "two processes (2 cores): $(( $(date +%s) - start )) s wall"
for i in 0 1; do echo "process $i: $(tail -1 "$out/process-$i.log")"; done
"$tapjax" train "${flags[@]}" --seed 0 --seeds 2 --out "$out/seeds-0-1" | tail -1
"$tapjax" train "${flags[@]}" --seed 2 --seeds 2 --out "$out/seeds-2-3" | tail -1
"$tapjax" train "${flags[@]}" --seeds 4 --out "$out/seeds-0-3" | tail -1
.venv/bin/python - "$out" <<'PY'
import csv, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = lambda p: {(int(r["step"]), int(r["seed"])): float(r["return"]) for r in csv.DictReader((out / p / "evals.csv").open())}
for p, alone in ((0, "seeds-0-1"), (1, "seeds-2-3")):
  a, b = rows(f"two/process-{p}"), rows(alone)
  assert a.keys() == b.keys()
  worst = max(abs(a[k] - b[k]) for k in a)
  print(f"process-{p} (seeds {sorted({s for _, s in a})}) vs {alone} in one process: "
        f"{len(a)} evaluations, largest |difference| {worst:g}")
one = rows("seeds-0-3")
both = rows("two/process-0") | rows("two/process-1")
for step in sorted({s for s, _ in one}):
  d = max(abs(one[k] - both[k]) for k in one if k[0] == step)
  print(f"step {step}: largest |difference| vs the 4-seed batch {d:.3g}")
PY
