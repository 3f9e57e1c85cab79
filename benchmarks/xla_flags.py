"""XLA:CPU flags A/B on the update-only benchmark, each flag set in its own process.

    PYTHONPATH=. .venv/bin/python benchmarks/xla_flags.py [--task humanoid_walk] [--out DIR]

For each flag set (XLA_FLAGS), a fresh process times ``tapjax.bench.updates`` for TD3 Base,
10 seeds, in float32 and bfloat16, and trains a 1-seed tiny cartpole run for 3 chunks
(``tests/conftest.py``'s config), printing a SHA-256 of its final train state: equal digests
mean the flag leaves a seed-alone run's results unchanged bit for bit. The baseline (no flags)
runs first and last, so the table shows the machine's drift across the sweep. Writes
``xla_flags.json`` and ``xla_flags.md`` to --out (default benchmarks/).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CANDIDATES = [
  "",
  "--xla_cpu_experimental_xnn_graph_fusion_mode=XNN_GRAPH_FUSION_MODE_GREEDY",
  "--xla_cpu_prefer_vector_width=512",
  "--xla_cpu_multi_thread_eigen=false",
  "--xla_cpu_use_onednn=true",
  "--xla_cpu_enable_fast_math=true",
  "--xla_cpu_no_such_flag=true",  # how an unknown flag is treated
  "",
]

CHILD = """
import hashlib, json, sys
import jax, numpy as np
from tapjax import bench
from tapjax.config import TrainConfig, resolve
from tapjax.train import advance, compile_trainer, make_trainer
task = sys.argv[1]
out = {}
for dt in ("float32", "bfloat16"):
  c = TrainConfig(task=task, shaping="base", matmul_dtype=dt, progress=False)
  out[dt] = bench.updates(c, 10, n=20, reps=3)["updates_per_s"]
tiny = resolve(TrainConfig(task="cartpole_balance", seeds=1, steps=80, start_steps=20,
  chunk_steps=20, eval_every=40, eval_episodes=2, episode_length=30, batch_size=16,
  buffer_size=1000, hidden=(32, 32), progress=False))
compiled = compile_trainer(make_trainer(tiny))
states = compiled.init(np.zeros(1, np.int32))
for k in range(3):
  states, _ = advance(compiled, tiny, states, k * tiny.chunk_steps)
digest = hashlib.sha256()
for leaf in jax.tree.leaves(states):
  digest.update(np.asarray(leaf).tobytes())
out["state_sha256"] = digest.hexdigest()[:16]
print(json.dumps(out))
"""


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument("--out", default="benchmarks")
  args = parser.parse_args()
  rows = []
  for flags in CANDIDATES:
    env = {**os.environ, "XLA_FLAGS": flags}
    t0 = time.perf_counter()
    proc = subprocess.run(
      [sys.executable, "-c", CHILD, args.task], env=env, capture_output=True, text=True
    )
    row = {"flags": flags or "(none)", "wall_s": round(time.perf_counter() - t0, 1)}
    if proc.returncode:
      row["error"] = (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1][:160]
    else:
      row |= json.loads(proc.stdout.strip().splitlines()[-1])
    rows.append(row)
    print(json.dumps(row), flush=True)

  base = [r for r in rows if r["flags"] == "(none)" and "error" not in r]
  ref = {dt: sum(r[dt] for r in base) / len(base) for dt in ("float32", "bfloat16")}
  lines = [
    f"# XLA:CPU flags, update-only TD3 Base, 10 seeds, {args.task}",
    "",
    f"Command: `PYTHONPATH=. .venv/bin/python benchmarks/xla_flags.py --task {args.task}`; "
    f"date {time.strftime('%Y-%m-%d')}. Ratios are to the mean of the two no-flag rows (first "
    "and last). `state` is a digest of a 1-seed tiny run's final train state: the no-flag "
    "value means bit-identical results.",
    "",
    "| XLA_FLAGS | float32 updates/s | ratio | bfloat16 updates/s | ratio | state |",
    "|---|---:|---:|---:|---:|---|",
  ]
  for r in rows:
    if "error" in r:
      lines.append(f"| `{r['flags']}` | error: {r['error']} | | | | |")
      continue
    lines.append(
      f"| `{r['flags']}` | {r['float32']:.1f} | {r['float32'] / ref['float32']:.2f} | "
      f"{r['bfloat16']:.1f} | {r['bfloat16'] / ref['bfloat16']:.2f} | {r['state_sha256']} |"
    )
  out = Path(args.out)
  (out / "xla_flags.json").write_text(json.dumps(rows, indent=2) + "\n")
  (out / "xla_flags.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))


if __name__ == "__main__":
  main()
