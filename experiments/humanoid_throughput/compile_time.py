"""Ahead-of-time compile time of the 10-seed humanoid_walk train chunk for the current tree.

    PYTHONPATH=. .venv/bin/python experiments/humanoid_throughput/compile_time.py td3 base

Prints one JSON line: seconds for tracing the state (eval_shape), lowering and compiling
``train_chunk``, compiling ``init``, and the peak RSS. Run it in two checkouts (e.g. a
``git worktree`` of an older commit) to compare compile times under the same load.
"""

import json
import resource
import sys
import time

import jax
import numpy as np

from tapjax import sweep
from tapjax.config import TrainConfig, resolve
from tapjax.train import compile_trainer, make_trainer

if __name__ == "__main__":
  algo, shaping = sys.argv[1], sys.argv[2]
  config = TrainConfig(
    task="humanoid_walk",
    algo=algo,
    shaping=shaping,
    seeds=10,
    steps=10_000,
    start_steps=0,
    chunk_steps=100,
    buffer_size=10_000,
    progress=False,
  )
  compiled = compile_trainer(make_trainer(resolve(config)))
  seeds = np.arange(10, dtype=np.int32)
  t = time.perf_counter()
  abstract = jax.eval_shape(compiled.init, seeds)
  t_shape = time.perf_counter() - t
  t = time.perf_counter()
  lowered = compiled.train_chunk.lower(abstract, sweep.hparams(config, len(seeds)))
  t_lower = time.perf_counter() - t
  t = time.perf_counter()
  lowered.compile()
  t_compile = time.perf_counter() - t
  t = time.perf_counter()
  compiled.init.lower(seeds).compile()
  t_init = time.perf_counter() - t
  rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
  print(
    json.dumps(
      dict(
        algo=algo,
        shaping=shaping,
        eval_shape_s=round(t_shape, 1),
        lower_s=round(t_lower, 1),
        compile_s=round(t_compile, 1),
        init_compile_s=round(t_init, 1),
        peak_rss_gib=round(rss, 2),
      )
    )
  )
