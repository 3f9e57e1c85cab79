"""End-to-end throughput and compile time: humanoid_walk, 10 seeds, TD3 + TAP-Self, one process.

    python experiments/humanoid_throughput/run.py [--seeds 10] [--shaping tap-self] [--chunks 3]

Measures the learning phase (one env step + one critic update per seed-step, actor every 2),
with 1e6-transition replay buffers per seed, as the paper's settings. Compile time is the
first call's time minus one steady-state call. Writes results.json next to this file.
(The proper benchmark with physics-only and update-only figures is `make bench`, issue 6.)
"""

import argparse
import json
import resource
import time
from pathlib import Path

import jax
import numpy as np

from tapjax import sweep
from tapjax.config import TrainConfig, resolve
from tapjax.train import compile_trainer, make_trainer

HERE = Path(__file__).parent

if __name__ == "__main__":
  parser = argparse.ArgumentParser()
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument("--seeds", type=int, default=10)
  parser.add_argument("--shaping", default="tap-self")
  parser.add_argument("--chunk-steps", type=int, default=100)
  parser.add_argument("--chunks", type=int, default=3)
  parser.add_argument("--buffer-size", type=int, default=1_000_000)
  parser.add_argument("--out", default=None, help="result JSON (default: next to this file)")
  args = parser.parse_args()
  config = TrainConfig(
    task=args.task,
    shaping=args.shaping,
    seeds=args.seeds,
    steps=args.buffer_size,
    start_steps=0,
    chunk_steps=args.chunk_steps,
    buffer_size=args.buffer_size,
    progress=False,
  )
  t0 = time.perf_counter()
  compiled = compile_trainer(make_trainer(resolve(config)))
  states = compiled.init(np.arange(args.seeds, dtype=np.int32))
  hp = sweep.hparams(config, args.seeds)
  jax.block_until_ready(states)
  t_init = time.perf_counter() - t0
  t0 = time.perf_counter()
  states, _ = compiled.train_chunk(states, hp)
  jax.block_until_ready(states)
  t_first = time.perf_counter() - t0
  times = []
  for _ in range(args.chunks):
    t0 = time.perf_counter()
    states, m = compiled.train_chunk(states, hp)
    jax.block_until_ready(states)
    times.append(time.perf_counter() - t0)
  steady = float(np.median(times))
  result = {
    "task": args.task,
    "algo": "td3",
    "shaping": args.shaping,
    "seeds": args.seeds,
    "chunk_steps": args.chunk_steps,
    "buffer_size": args.buffer_size,
    "init_s": round(t_init, 1),
    "compile_s": round(t_first - steady, 1),
    "chunk_s": [round(t, 2) for t in times],
    "seed_steps_per_s": round(args.seeds * args.chunk_steps / steady, 1),
    "peak_rss_gib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2),
    "critic_loss_finite": bool(np.isfinite(np.asarray(m["critic_loss"])).all()),
    "devices": str(jax.devices()),
  }
  print(json.dumps(result, indent=2))
  out = Path(args.out or HERE / f"results_{args.task}_{args.shaping}_{args.seeds}seeds.json")
  out.write_text(json.dumps(result, indent=2) + "\n")
