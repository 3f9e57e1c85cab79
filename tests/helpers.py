"""Helpers shared by several test modules (each imports what it uses from here)."""

import json

import jax
import jax.numpy as jnp
import numpy as np

from tapjax.envs import Transition

from .conftest import TINY


def member(states, i):
  """Member ``i``'s slice of a vmapped train state."""
  return jax.tree.map(lambda x: x[i], states)


def max_abs_diff(a, b):
  """The largest absolute difference between two pytrees' leaves (float32)."""
  diffs = jax.tree.map(
    lambda x, y: (
      jnp.max(jnp.abs(x.astype(jnp.float32) - y.astype(jnp.float32)))
      if x.size
      else jnp.float32(0.0)
    ),
    a,
    b,
  )
  return float(max(jax.tree.leaves(diffs)))


def batch_1d(key, b=8, obs_dim=5):
  """A random batch of ``b`` transitions with 1-D actions; discount 0.99 (gamma d, d = 1)."""
  k = jax.random.split(key, 3)
  return Transition(
    obs_tm1=jax.random.normal(k[0], (b, obs_dim)),
    a_tm1=jax.random.uniform(k[1], (b, 1), minval=-1, maxval=1),
    r_t=jnp.linspace(0, 1, b),
    discount_t=jnp.full(b, 0.99),  # a sampled batch's discount: gamma d
    obs_t=jax.random.normal(k[2], (b, obs_dim)),
  )


_TINY_FLAG_FIELDS = (
  "task", "shaping", "seeds", "steps", "start_steps", "chunk_steps", "eval_every",
  "eval_episodes", "episode_length", "batch_size", "buffer_size",
)  # fmt: skip


def tiny_flags(**overrides) -> list[str]:
  """``tapjax train`` flags for conftest's tiny config (with ``overrides``), --no-progress."""
  flags = []
  for name in _TINY_FLAG_FIELDS:
    flags += [f"--{name.replace('_', '-')}", str(overrides.get(name, getattr(TINY, name)))]
  return [*flags, "--hidden", *map(str, overrides.get("hidden", TINY.hidden)), "--no-progress"]


def eval_rows(run_dir):
  """(step, seed, return) of each row of a run's evals.csv, as the text holds them."""
  import csv

  with (run_dir / "evals.csv").open() as f:
    return [(r["step"], r["seed"], r["return"]) for r in csv.DictReader(f)]


STEPS = [0, 10_000, 20_000, 30_000, 40_000]


def write_run(path, returns, task="cartpole_balance", seed=0, steps=STEPS, **config):
  """A run directory as tapjax train writes one: config.json and evals.csv of [seeds, steps]."""
  path.mkdir(parents=True)
  cfg = {"task": task, "algo": "td3", "seed": seed, "hidden": [256, 256], "start_steps": 8000}
  cfg |= {"eval_episodes": 5, "episode_length": 1000, "v_min": -100.0, "v_max": 100.0} | config
  (path / "config.json").write_text(json.dumps(cfg))
  lines = ["step,seed,return,wall_time"]
  for i, row in enumerate(np.asarray(returns)):
    lines += [f"{s},{seed + i},{r},1.0" for s, r in zip(steps, row, strict=True)]
  (path / "evals.csv").write_text("\n".join(lines) + "\n")
  return path
