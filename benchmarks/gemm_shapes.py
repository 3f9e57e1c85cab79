"""Matmul rate at the update's own shapes vs the large-GEMM rate: why the TD3 update reaches
about 0.4 of the 2048^3 rate on this CPU.

    PYTHONPATH=. .venv/bin/python benchmarks/gemm_shapes.py

Every matmul of a humanoid-size TD3 update is one of a few shapes (batch 256 rows, hidden 256,
obs 67, action 21, critic input 88), batched over 10 seeds by vmap. This times each shape as a
10-seed batched dot (forward shape; the backward pass has the transposed ones) and prints
GFLOP/s; the update cannot beat the rate of the shapes it is made of.
"""

import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def rate(m, k, n, seeds=10, reps=20):
  a = jax.random.normal(jax.random.PRNGKey(0), (seeds, m, k), jnp.float32)
  b = jax.random.normal(jax.random.PRNGKey(1), (seeds, k, n), jnp.float32)
  f = jax.jit(jnp.matmul)
  f(a, b).block_until_ready()
  times = []
  for _ in range(reps):
    t = time.perf_counter()
    f(a, b).block_until_ready()
    times.append(time.perf_counter() - t)
  return 2.0 * seeds * m * k * n / float(np.median(times)) / 1e9


if __name__ == "__main__":
  shapes = {
    "large 2048x2048x2048 (1 matrix)": (2048, 2048, 2048, 1),
    "hidden 256x256x256": (256, 256, 256, 10),
    "hidden, TAP-Self fused rows 768x256x256": (768, 256, 256, 10),
    "critic in 256x88x256": (256, 88, 256, 10),
    "critic in, both twins 256x88x512 (what vmap emits)": (256, 88, 512, 10),
    "actor in 256x67x256": (256, 67, 256, 10),
    "actor out 256x256x21": (256, 256, 21, 10),
    "critic out 256x256x1": (256, 256, 1, 10),
  }
  out = {name: round(rate(m, k, n, s), 1) for name, (m, k, n, s) in shapes.items()}
  print(json.dumps(out, indent=2))
