"""Largest |port - dm_control| per observation part and reward over a 1000-step rollout.

    .venv/bin/python experiments/quadruped_port/deviation.py

One random-action episode of dm_control's quadruped walk (1000 control steps, actions uniform
in [-1, 1] mapped onto the ctrlrange as the port maps them), in two modes:

* ``resynced``: before every step the port is set to dm_control's exact state (qpos, qvel, act,
  qacc_warmstart), so each row is the error of one control step (4 substeps);
* ``free``: the port starts from dm_control's initial state and then runs on its own, same
  actions; differences grow (float32 vs float64 and contacts that make or break a step apart).

Writes ``deviation_steps.csv`` (every step's largest |difference| per part, both modes) and
``deviation.csv`` (per mode and part: the largest, its step, and the first step above the
re-synced tolerance of tests/test_ports.py). ``reward_run`` is quadruped_run's reward (5 m/s)
on the same states: run and walk share the physics and differ in the reward's speed.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from dm_control.suite import quadruped as dm_quadruped  # noqa: E402

from tapjax.envs import load_task  # noqa: E402

sys.path.insert(0, str(Path(__file__).parents[2] / "tests"))
from test_ports import RESYNC_TOL, split_parts  # noqa: E402

OUT = Path(__file__).parent
STEPS = 1000
SEED = 0


def main() -> None:
  walk, run = load_task("quadruped_walk"), load_task("quadruped_run")
  run_task = dm_quadruped.Move(desired_speed=dm_quadruped._RUN_SPEED)
  low, high = walk.mj_model.actuator_ctrlrange.T

  def step_from(state, qpos, qvel, act, warm, action):
    data = state.data.replace(qpos=qpos, qvel=qvel, act=act, qacc_warmstart=warm)
    return walk.step(state.replace(data=data), action)

  step = jax.jit(step_from)
  template = jax.jit(walk.reset)(jax.random.PRNGKey(0))
  f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
  parts = [*RESYNC_TOL, "reward_run"]
  rows, summary = [], []
  for mode in ("resynced", "free"):
    dm = suite.load("quadruped", "walk", task_kwargs={"random": SEED})
    dm.reset()
    physics = dm.physics
    rng = np.random.RandomState(SEED)
    source = physics.data  # the state the port steps from: dm_control's, then (free) its own
    worst = {p: (0.0, -1) for p in parts}
    first_over = dict.fromkeys(parts, "")
    t0 = time.perf_counter()
    for t in range(STEPS):
      action = rng.uniform(-1, 1, 12)
      state = step(
        template,
        f32(source.qpos),
        f32(source.qvel),
        f32(source.act),
        f32(source.qacc_warmstart),
        f32(action),
      )
      ts = dm.step(low + (action + 1) / 2 * (high - low))
      dm_obs = np.concatenate([np.ravel(v) for v in ts.observation.values()])
      ours, theirs = split_parts(state.obs), split_parts(dm_obs)
      dev = {p: float(np.abs(ours[p] - theirs[p]).max()) for p in ours}
      dev["reward"] = abs(float(state.reward) - ts.reward)
      up, move = run.reward_terms(state.data)
      dev["reward_run"] = abs(float(up * move) - run_task.get_reward(physics))
      for p in parts:
        if dev[p] > worst[p][0]:
          worst[p] = (dev[p], t + 1)
        tol = RESYNC_TOL.get(p, RESYNC_TOL["reward"])
        if first_over[p] == "" and dev[p] > tol:
          first_over[p] = t + 1
      rows.append({"step": t + 1, "mode": mode, **dev})
      if mode == "free":
        source = jax.tree.map(np.asarray, state.data)
      else:
        source = physics.data
    print(f"{mode}: {STEPS} steps in {time.perf_counter() - t0:.0f} s (first includes compile)")
    for p in parts:
      tol = RESYNC_TOL.get(p, RESYNC_TOL["reward"])
      summary.append(
        {
          "mode": mode,
          "part": p,
          "max_abs": f"{worst[p][0]:.3g}",
          "at_step": worst[p][1],
          "test_tolerance": tol,
          "first_step_above_tolerance": first_over[p],
        }
      )
  with open(OUT / "deviation_steps.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, ["step", "mode", *parts])
    writer.writeheader()
    for row in rows:
      writer.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()})
  with open(OUT / "deviation.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, list(summary[0]))
    writer.writeheader()
    writer.writerows(summary)
  print("| mode | part | largest abs | at step | test tol. | first step above |")
  print("|---|---|---|---|---|---|")
  for s in summary:
    print("| " + " | ".join(str(v) for v in s.values()) + " |")


if __name__ == "__main__":
  main()
