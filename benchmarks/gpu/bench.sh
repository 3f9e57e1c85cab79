#!/usr/bin/env bash
# One prepared GPU benchmark run (for a machine lent for minutes): checks that JAX sees the
# GPU(s), then runs `tapjax bench` at humanoid sizes with the scaling rows sharded over every
# local GPU, and writes benchmarks/gpu/<gpu name>/humanoid_walk.{json,md}.
#
#   pip install -e .[cuda]          # once, where the package index is reachable (CUDA 12)
#   benchmarks/gpu/bench.sh [TIMEOUT_S] [extra tapjax bench flags]
#
# Default budget 540 s: the float32 and bf16 update-only and end-to-end rows of TD3 Base and
# TAP-Self with 10 seeds, and the scaling rows (2 seeds, a 2x2 grid of them, that grid over
# all GPUs). GPU compile of the humanoid chunk is the largest single cost.
set -euo pipefail
cd "$(dirname "$0")/../.."
budget=${1:-540}
shift || true
py=${PYTHON:-.venv/bin/python}
[ -x "$py" ] || py=python3
"$py" - <<'PY'
import jax, sys
gpus = [d for d in jax.devices() if d.platform == "gpu"]
if not gpus:
    sys.exit(f"no GPU visible to JAX (devices: {jax.devices()}); install with: pip install -e .[cuda]")
print(f"{len(gpus)} GPU(s): {gpus[0].device_kind}; jax {jax.__version__}", flush=True)
PY
name=$("$py" -c "import jax; print(jax.devices()[0].device_kind.replace(' ', '_'))")
ngpu=$("$py" -c "import jax; print(jax.local_device_count())")
out=benchmarks/gpu/$name
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$out/nvidia-smi.csv" || true
timeout "$budget" "$py" -m tapjax.cli bench --task humanoid_walk --seeds 10 --algos td3 \
  --e2e td3:base:10 td3:tap-self:10 --scaling-devices "$ngpu" --out "$out" "$@" \
  2>&1 | tee "$out/bench.log"
