"""How far tapjax's MJX cartpole is from dm_control's, over long random-action episodes.

Writes experiments/suite_ports/cartpole_deviation.csv: one row per (episode, mode, step; of the
free and Euler runs every 10th step), 3 significant digits, with the |difference| of every
observation coordinate and of the reward, and dm_control's state (cart position, hinge angle,
cart and pole velocity, whether the slider limit is active).
Episodes: dm_control ``balance`` and ``swingup`` starts, seeds 0 and 1 each, 1000 steps of
uniform random actions in [-1, 1] (the last ones carry the cart into its slider limits), in
three modes: ``resynced`` (before every step the port is set to dm_control's exact qpos, qvel
and qacc_warmstart, so a row is one control step's error), ``free`` (from dm_control's initial
state, never re-synced) and ``resynced_euler`` (as resynced, but MJX integrating with Euler,
as Playground's port does: what the checks would see if the integrator were wrong). Also
``resynced_impact`` episodes: 40 re-synced steps from a swingup reset with the cart moved
0.3 m before a slider limit and driven into it at 1 to 6 m/s (random actions never hit it at
more than 1.4 m/s; a trained policy may). Prints the largest deviation per part and mode, and
per impact speed. Run from the repo root (2-5 min on a loaded 2-core machine):
``nice .venv/bin/python experiments/suite_ports/cartpole_deviation.py``.
"""

import csv
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from mujoco import mjx  # noqa: E402

from tapjax.ports import cartpole  # noqa: E402

OUT = Path(__file__).with_name("cartpole_deviation.csv")
STEPS = 1000
IMPACT_SPEEDS = (1.0, 2.0, 3.0, 4.0, 6.0)  # m/s, cart velocity 0.3 m before a slider limit
IMPACT_REPEATS = 4
PARTS = ("x", "cos", "sin", "cart_vel", "pole_vel")


def main() -> None:
  port = cartpole.balance()  # the smooth reward: balance's and swingup's are the same function
  euler = cartpole.balance()
  euler._mjx_model = euler.mjx_model.replace(
    opt=euler.mjx_model.opt.replace(integrator=mjx.IntegratorType.EULER)
  )
  state0 = jax.jit(port.reset)(jax.random.PRNGKey(0))
  steps = {"rk4": jax.jit(port.step), "euler": jax.jit(euler.step)}

  def synced(physics):
    d = physics.data
    data = state0.pipeline_state.replace(
      qpos=jnp.asarray(d.qpos, jnp.float32),
      qvel=jnp.asarray(d.qvel, jnp.float32),
      qacc_warmstart=jnp.asarray(d.qacc_warmstart, jnp.float32),
    )
    return state0.replace(pipeline_state=data)

  episodes = [  # (task, seed, mode, start (x, cart velocity) or None, steps)
    (task, seed, mode, None, STEPS)
    for task in ("balance", "swingup")
    for seed in (0, 1)
    for mode in ("resynced", "free", "resynced_euler")
  ]
  for i, (speed, sign) in enumerate((s, g) for s in IMPACT_SPEEDS for g in (1, -1)):
    for k in range(IMPACT_REPEATS):
      start = (sign * 1.5, sign * speed)
      episodes.append(("swingup", 1000 + i * IMPACT_REPEATS + k, "resynced_impact", start, 40))
  rows, worst = [], {}
  for task, seed, mode, start, n_steps in episodes:
    env = suite.load("cartpole", task, task_kwargs={"random": seed})
    env.reset()
    if start is not None:
      with env.physics.reset_context():
        env.physics.data.qpos[0], env.physics.data.qvel[0] = start
    rng = np.random.RandomState(100 + seed)
    step = steps["euler" if mode.endswith("euler") else "rk4"]
    state = synced(env.physics)
    for t in range(n_steps):
      if mode != "free":
        state = synced(env.physics)
      action = rng.uniform(-1, 1, 1)
      limit_before = env.physics.data.nefc > 0  # mj_step1 made the rows of this state
      state = step(state, jnp.asarray(action, jnp.float32))
      ts = env.step(action)
      dm_obs = np.concatenate([np.ravel(v) for v in ts.observation.values()])
      dev = np.abs(np.asarray(state.obs, np.float64) - dm_obs)
      dev_r = abs(float(state.reward) - ts.reward)
      d = env.physics.data
      row = {"task": task, "seed": seed, "mode": mode, "step": t}
      row["impact_speed"] = 0.0 if start is None else abs(start[1])
      row |= {f"dev_{k}": float(v) for k, v in zip(PARTS, dev, strict=True)}
      row |= {
        "dev_reward": dev_r,
        "dm_x": float(d.qpos[0]),
        "dm_hinge": float(d.qpos[1]),
        "dm_cart_vel": float(d.qvel[0]),
        "dm_pole_vel": float(d.qvel[1]),
        "dm_limit_active": int(limit_before or d.nefc > 0),
      }
      rows.append(row)
      for k in (*PARTS, "reward"):
        key = (mode, k)
        worst[key] = max(worst.get(key, (0.0, None)), (row[f"dev_{k}"], (task, seed, t)))
  with OUT.open("w", newline="") as f:  # the free and Euler runs: every 10th step
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    for row in rows:
      if row["mode"] in ("resynced", "resynced_impact") or row["step"] % 10 == 9:
        writer.writerow({k: f"{v:.3g}" if isinstance(v, float) else v for k, v in row.items()})
  print(f"wrote {OUT}")
  for (mode, k), (v, where) in sorted(worst.items()):
    print(f"{mode:15s} {k:9s} {v:.3e} at {where}")
  for speed in IMPACT_SPEEDS:
    sel = [r for r in rows if r["mode"] == "resynced_impact" and r["impact_speed"] == speed]
    print(
      f"impact at {speed} m/s:",
      {k: f"{max(r[f'dev_{k}'] for r in sel):.2e}" for k in (*PARTS, "reward")},
    )
  for mode in ("resynced", "resynced_impact", "resynced_euler"):
    limit = [r for r in rows if r["mode"] == mode and r["dm_limit_active"]]
    free = [r for r in rows if r["mode"] == mode and not r["dm_limit_active"]]
    for name, sel in (("limit active", limit), ("limit inactive", free)):
      if sel:
        print(
          mode,
          name,
          len(sel),
          "steps, worst",
          {k: f"{max(r[f'dev_{k}'] for r in sel):.2e}" for k in (*PARTS, "reward")},
        )
  calm = [r for r in rows if r["mode"] == "resynced" and not r["dm_limit_active"]]
  for lo, hi in ((0, 8), (8, 16), (16, 32), (32, np.inf)):
    sel = [r for r in calm if lo <= abs(r["dm_hinge"]) < hi]
    if sel:
      worst_trig = max(max(r["dev_cos"], r["dev_sin"]) for r in sel)
      where = f"resynced, limit inactive, {lo} <= |hinge| < {hi}: {len(sel)} steps"
      print(f"{where}, cos/sin {worst_trig:.2e}")
  free_rows = [r for r in rows if r["mode"] == "free"]
  for level in (1e-5, 1e-4, 1e-3, 1e-2):
    for task in ("balance", "swingup"):
      for seed in (0, 1):
        sel = [r for r in free_rows if r["task"] == task and r["seed"] == seed]
        first = next((r["step"] for r in sel if max(r[f"dev_{k}"] for k in PARTS) > level), STEPS)
        print(f"free {task} seed {seed}: first step with an obs deviation > {level:g}: {first}")


if __name__ == "__main__":
  main()
