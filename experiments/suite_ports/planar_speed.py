"""Env-steps/s of tapjax's hopper_hop and walker_walk ports against Playground's.

The trainer's step, ``jit(vmap(make_env(task).step))`` over 10 envs, in a ``lax.scan`` of 200
uniform random actions; each task compiled once, then timed 3 times, interleaved, median
reported. Run from the repo root:
``nice .venv/bin/python experiments/suite_ports/planar_speed.py [TASK ...]``.
"""

import sys
import time

import jax
import numpy as np

from tapjax.envs import make_env

N_ENVS = 10
STEPS = 200
REPEATS = 3
TASKS = ("hopper_hop", "playground/hopper_hop", "walker_walk", "playground/walker_walk")


def rollout_fn(task: str):
  env = make_env(task)
  step = jax.vmap(env.step)

  @jax.jit
  def rollout(state, key):
    def body(state, k):
      actions = jax.random.uniform(k, (N_ENVS, env.action_dim), minval=-1, maxval=1)
      state, transition, _ = step(state, actions)
      return state, transition.r_t

    return jax.lax.scan(body, state, jax.random.split(key, STEPS))

  state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), N_ENVS))
  return rollout, state


def main() -> None:
  tasks = sys.argv[1:] or TASKS
  fns = {}
  for task in tasks:
    t0 = time.time()
    rollout, state = rollout_fn(task)
    jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
    print(f"{task}: compile + first rollout {time.time() - t0:.0f} s", flush=True)
    fns[task] = rollout, state
  times = {task: [] for task in tasks}
  for rep in range(REPEATS):
    for task, (rollout, state) in fns.items():
      t0 = time.time()
      jax.block_until_ready(rollout(state, jax.random.PRNGKey(2 + rep)))
      times[task].append(time.time() - t0)
  for task, ts in times.items():
    rate = N_ENVS * STEPS / np.median(ts)
    print(f"{task:24s} {rate:8.0f} env-steps/s  (runs: {', '.join(f'{t:.2f}' for t in ts)} s)")


if __name__ == "__main__":
  main()
