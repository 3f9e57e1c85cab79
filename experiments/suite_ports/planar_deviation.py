"""Deviation of tapjax's hopper or walker port from dm_control over long random-action rollouts.

Writes experiments/suite_ports/{hopper,walker}_deviation.csv with, per control step, the largest
|port - dm_control| per observation part and per task reward, in two modes: ``resynced`` (the
port set to dm_control's exact state before every step, so a row is one control step's error;
2 episodes of ``--steps`` steps, one per env) and ``free`` (both from one identical state, never
re-synced). It uses the test modules' rig (the trainer's ``make_env(task).step`` under
jit(vmap) over 2 envs) and their starts, so it measures what the tests assert. Run from the repo
root: ``nice .venv/bin/python experiments/suite_ports/planar_deviation.py hopper [--steps 1000]``.
"""

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parents[2]
sys.path.insert(0, str(ROOT))

import tapjax  # noqa: E402, F401  (sets MUJOCO_GL before dm_control is imported)
from tests import test_port_hopper, test_port_walker  # noqa: E402
from tests.port_checks import N_ENVS, Rig, dm_flat  # noqa: E402


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("env", choices=["hopper", "walker"])
  parser.add_argument("--steps", type=int, default=1000)
  parser.add_argument("--free-steps", type=int, default=300)
  args = parser.parse_args()
  tm = test_port_hopper if args.env == "hopper" else test_port_walker
  t0 = time.time()
  rig = Rig(f"{args.env}_{tm.RIG_TASK}")
  rig.resets(2)  # compiles
  print(f"compile + first call: {time.time() - t0:.0f} s", flush=True)
  rewards = tm._rewards()
  rows = []
  rng = np.random.RandomState(1)
  envs = tm.resync_envs()
  t0 = time.time()
  per_step, nonzero = test_port_walker.resynced_all_tasks(
    rig, envs, tm.split_parts, args.steps, rng, rewards, tm.RESTART
  )
  rows += [("resynced", t, k, float(v[t])) for k, v in per_step.items() for t in range(len(v))]
  print("env-steps with a nonzero dm_control reward:", nonzero)
  print(f"{args.steps} re-synced steps: {time.time() - t0:.0f} s", flush=True)
  envs = tm.free_envs()
  state = rig.set_physics(rig.state, [e.physics for e in envs])
  for step in range(args.free_steps):
    actions = rng.uniform(-1, 1, (N_ENVS, rig.env.action_dim))
    state, transition, _ = rig(state, actions)
    timesteps = [e.step(c) for e, c in zip(envs, rig.dm_command(actions), strict=True)]
    dm_obs = np.stack([dm_flat(ts.observation) for ts in timesteps])
    ours, theirs = tm.split_parts(transition.obs_t), tm.split_parts(dm_obs)
    rows += [("free", step, k, float(np.abs(ours[k] - theirs[k]).max())) for k in ours]
  out = Path(__file__).parent / f"{args.env}_deviation.csv"
  with out.open("w", newline="") as f:
    writer = csv.writer(f)
    writer.writerow(["mode", "step", "part", "deviation"])
    writer.writerows(rows)
  for mode in ("resynced", "free"):
    parts = sorted({r[2] for r in rows if r[0] == mode})
    for part in parts:
      vals = np.array([r[3] for r in rows if r[0] == mode and r[2] == part])
      p50, p90, p99 = np.percentile(vals, [50, 90, 99])
      print(
        f"{mode:9s} {part:14s} max {vals.max():.2g} (step {vals.argmax()}) "
        f"p50 {p50:.2g} p90 {p90:.2g} p99 {p99:.2g}"
      )
  print(f"wrote {out}")


if __name__ == "__main__":
  main()
