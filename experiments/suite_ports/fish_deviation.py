"""The fish port's deviation from dm_control over long random-action episodes (CSV).

For each task, one dm_control episode (seed 0, 1000 control steps = 40 s, actions uniform in
[-1, 1]) stepped twice by the port: *re-synced* (before every step the port is set to
dm_control's exact qpos/qvel and target, so a row is one control step's error) and *free* (from
dm_control's initial state, never re-synced). Writes experiments/suite_ports/fish_deviation.csv:
one row per task, mode and step, the largest |port - dm_control| per observation part and of
the reward, and prints each column's maximum. tests/test_port_fish.py's tolerances come from it.

Run from the repo root: ``nice .venv/bin/python experiments/suite_ports/fish_deviation.py``
(two compilations of the port's step, about 1.5 min, then ~1 min of stepping, idle 2 cores).
"""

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

from tapjax.ports import fish  # noqa: E402

OUT = Path(__file__).with_name("fish_deviation.csv")
STEPS = int(sys.argv[1]) if len(sys.argv) > 1 else 1000


def parts(obs: np.ndarray, swim: bool) -> dict[str, np.ndarray]:
  """Observation parts: dm_control's, its velocity split into root linear / root angular /
  joint velocities (their scales differ)."""
  out = {"joint_angles": obs[..., :7], "upright": obs[..., 7:8]}
  rest = obs[..., 8:]
  if swim:
    out["target"], rest = rest[..., :3], rest[..., 3:]
  out |= {"root_linvel": rest[..., :3], "root_angvel": rest[..., 3:6], "joint_vel": rest[..., 6:]}
  return out


def dm_obs(ts) -> np.ndarray:
  return np.concatenate([np.ravel(v) for v in ts.observation.values()])


def synced(state, physics):
  data = state.pipeline_state.replace(
    qpos=jnp.asarray(physics.data.qpos, jnp.float32),
    qvel=jnp.asarray(physics.data.qvel, jnp.float32),
  )
  target = jnp.asarray(physics.named.model.geom_pos["target"], jnp.float32)
  return state.replace(pipeline_state=data, info={"target": target})


def main() -> None:
  rows = []
  for task in ("swim", "upright"):
    port = getattr(fish, task)()
    step = jax.jit(port.step)
    t0 = time.perf_counter()
    template = jax.jit(port.reset)(jax.random.PRNGKey(0))
    jax.block_until_ready(step(template, jnp.zeros(5)))
    print(f"{task}: compiled in {time.perf_counter() - t0:.0f} s")
    for mode in ("resynced", "free"):
      env = suite.load("fish", task, task_kwargs={"random": 0})
      env.reset()
      rng = np.random.RandomState(0)
      state = synced(template, env.physics)
      for t in range(STEPS):
        action = rng.uniform(-1, 1, 5)
        if mode == "resynced":
          state = synced(state, env.physics)
        state = step(state, jnp.asarray(action, jnp.float32))
        ts = env.step(action)
        ours, theirs = parts(np.asarray(state.obs), port.swim), parts(dm_obs(ts), port.swim)
        row = {"task": task, "mode": mode, "step": t}
        row |= {k: float(np.abs(ours[k] - theirs[k]).max()) for k in ours}
        row["reward"] = abs(float(state.reward) - ts.reward)
        row["max_abs_qvel"] = float(np.abs(env.physics.data.qvel).max())
        rows.append(row)
  fields = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k))
  with OUT.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
  print(f"wrote {OUT}")
  for task in ("swim", "upright"):
    for mode in ("resynced", "free"):
      sel = [r for r in rows if r["task"] == task and r["mode"] == mode]
      worst = {
        k: f"{max(r[k] for r in sel):.1e}@{max(sel, key=lambda r, k=k: r[k])['step']}"
        for k in sel[0]
        if k not in ("task", "mode", "step") and k in sel[0]
      }
      print(task, mode, worst)


if __name__ == "__main__":
  main()
