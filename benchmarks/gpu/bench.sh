#!/usr/bin/env bash
# One prepared GPU benchmark run, for a machine lent for minutes with no network (README.md
# beside this file): installs the carried wheels (fetch_wheels.sh, run beforehand where PyPI
# is reachable) through with_wheels.sh, checks that every package of tapjax's import path
# imports and that JAX sees the GPU(s), then runs `tapjax bench` at humanoid sizes.
#
#   benchmarks/gpu/bench.sh [TIMEOUT_S] [extra tapjax bench flags, which override its own]
#
# Writes <task>.json, <task>.md, bench.log, versions.txt and nvidia-smi.csv into $BENCH_OUT,
# else $OUT/<gpu name> where the device tool sets OUT (what comes back from it), else
# benchmarks/gpu/<gpu name>.
#
# Environment: PYTHON, the interpreter (default python3, the image's); GPU_REHEARSAL_CPU=1
# skips the GPU check and runs on JAX's CPU backend (the rehearsal of README.md).
# With network instead of wheels: `pip install -e .[cuda]` (CUDA 12; .[cuda13] for CUDA 13)
# into a venv, no benchmarks/gpu/wheels/, and PYTHON=that venv's python.
#
# Default budget 420 s for the bench itself (the whole script about 7 minutes on one GPU, a
# guess: no GPU run of it yet): bench's default rows at humanoid_walk (physics with 10 envs;
# TD3 Base and TAP-Self with 10 seeds, float32 and bf16, update-only and end to end; the memory
# and compile row of TD3 TAP-Self at 1e6 buffers), their programs compiled 4 at a time
# (--compile-threads 4: the machine has 16 cores, and compiling humanoid's train chunk is the
# largest cost of the run; the memory row's compiles still run alone). The scaling rows (2
# seeds, a 2x2 grid of them, that grid sharded over every GPU) only with more than one GPU: on
# one they add three compiles and say nothing of sharding (`--scaling-seeds 2` adds them).
# Each section prints its rows when it finishes, so a run stopped at the budget still leaves
# the finished sections in bench.log.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHON=${PYTHON:-python3}
if [ -z "${TAPJAX_GPU_WHEELS_ON:-}" ]; then  # once: run this script again under with_wheels.sh
  export TAPJAX_GPU_WHEELS_ON=1
  exec benchmarks/gpu/with_wheels.sh bash benchmarks/gpu/bench.sh "$@"
fi
budget=420  # TIMEOUT_S, when the first argument is a number
if [[ ${1:-} =~ ^[0-9]+$ ]]; then
  budget=$1
  shift
fi
py=$PYTHON
if [ "${GPU_REHEARSAL_CPU:-}" = 1 ]; then
  export JAX_PLATFORMS=cpu
fi
# bench runs its end-to-end and memory rows in child processes while its own process still
# holds the GPU: with JAX's default preallocation (75% of GPU memory) a child would not fit.
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-.45}

# Imports everything the bench and train need first, so a missing wheel fails here in seconds;
# prints the versions it runs on, then "device NAME COUNT" last.
info=$("$py" - <<'PY'
import importlib.metadata as md
import os
import sys

import brax.envs.base  # noqa: F401
import chex  # noqa: F401
import flax  # noqa: F401
import jax
import mujoco.mjx  # noqa: F401
import optax  # noqa: F401
import orbax.checkpoint  # noqa: F401
import tensorboardX  # noqa: F401
import tqdm  # noqa: F401
import tyro  # noqa: F401

import tapjax.bench  # noqa: F401
import tapjax.cli  # noqa: F401
import tapjax.train  # noqa: F401

print(f"python {sys.version.split()[0]}")
for name in ("jax", "jaxlib", "jax-cuda13-plugin", "jax-cuda12-plugin", "flax", "optax", "chex",
             "orbax-checkpoint", "tensorstore", "numpy", "scipy", "mujoco", "mujoco-core",
             "mujoco-mjx", "brax", "playground", "tyro", "tqdm", "tensorboardX"):
  try:
    print(f"{name} {md.version(name)}")
  except md.PackageNotFoundError:
    pass
if os.environ.get("GPU_REHEARSAL_CPU") == "1":
  print(f"device cpu-rehearsal 1 ({jax.devices()})")
else:
  gpus = [d for d in jax.devices() if d.platform == "gpu"]
  if not gpus:
    sys.exit(f"no GPU visible to JAX (devices: {jax.devices()})")
  print(f"device {gpus[0].device_kind.replace(' ', '_')} {len(gpus)}")
PY
)
info=$(grep -v '^Failed to import \(warp\|mujoco_warp\)' <<<"$info")  # MJX's note: no warp-lang
echo "$info"
read -r _ name ngpu _ <<<"$(tail -n 1 <<<"$info")"
out=${BENCH_OUT:-${OUT:+$OUT/$name}}
out=${out:-benchmarks/gpu/$name}
mkdir -p "$out"
echo "$info" >"$out/versions.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$out/nvidia-smi.csv" \
  2>/dev/null || rm -f "$out/nvidia-smi.csv"  # none on a CPU rehearsal
if [ "$ngpu" -gt 1 ]; then
  scaling=(--scaling-seeds 2 --scaling-devices "$ngpu")
else
  scaling=(--scaling-seeds 0)
fi
echo "bench: budget ${budget} s, results in $out"
rc=0
timeout "$budget" "$py" -m tapjax.cli bench --task humanoid_walk --compile-threads 4 \
  "${scaling[@]}" --out "$out" --overwrite "$@" 2>&1 | tee "$out/bench.log" || rc=$?
if [ "$rc" = 124 ]; then
  echo "bench stopped at its ${budget} s budget: the rows it finished are in $out/bench.log" >&2
fi
exit "$rc"
