"""One process of a layout in experiments/layout_2core/run.py: builds TD3 TAP-Self's train
chunk for ``--members`` members, compiles it, prints ``ready``, then runs chunks forever,
printing one ``chunk <seconds>`` line per chunk (the controller pauses and resumes it with
SIGSTOP/SIGCONT, so a chunk that spans a pause is longer; the controller drops it)."""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import jax
import numpy as np

from tapjax import sweep
from tapjax.config import TrainConfig, resolve
from tapjax.train import compile_trainer, make_trainer


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument("--members", type=int, required=True)
  parser.add_argument("--first-seed", type=int, default=0)
  parser.add_argument("--matmul-dtype", default="float32")
  parser.add_argument("--chunk-steps", type=int, default=20)
  parser.add_argument("--buffer-size", type=int, default=200_000)
  args = parser.parse_args()
  config = TrainConfig(
    task=args.task,
    shaping="tap-self",
    seeds=args.members,
    steps=args.buffer_size,
    start_steps=0,
    chunk_steps=args.chunk_steps,
    buffer_size=args.buffer_size,
    matmul_dtype=args.matmul_dtype,
    progress=False,
  )
  # tapjax train's persistent compilation cache: a layout's second run compiles from it
  jax.config.update("jax_compilation_cache_dir", str(Path.home() / ".cache" / "tapjax" / "jax"))
  t0 = time.perf_counter()
  compiled = compile_trainer(make_trainer(resolve(config)))
  seeds = np.arange(args.first_seed, args.first_seed + args.members, dtype=np.int32)
  states = compiled.init(seeds)
  hp = sweep.hparams(config, args.members)
  states, _ = compiled.train_chunk(states, hp)
  jax.block_until_ready(states)
  rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
  print(f"ready {time.perf_counter() - t0:.1f} {rss:.2f}", flush=True)
  while True:
    t0 = time.perf_counter()
    states, _ = compiled.train_chunk(states, hp)
    jax.block_until_ready(states)
    print(f"chunk {time.perf_counter() - t0:.4f}", flush=True)


if __name__ == "__main__":
  sys.exit(main())
