"""Re-synced and free-running deviation of tapjax's humanoid_walk port from dm_control.

The same compiled function as tests/test_port_humanoid.py (``tests.port_checks.Rig``: the
wrapper's step, jit + vmap over 2 envs). Re-synced: before every step the port is set to
dm_control's exact state (qpos, qvel, warm start), so each row is one control step's error.
Free: both start from one identical state and run on their own. Writes
``humanoid_deviation.csv`` (one row per step and env: mode, step, env, dm_control's ncon, the
largest |difference| per observation part and of the reward). Run from the repo root:
``.venv/bin/python experiments/suite_ports/humanoid_deviation.py [STEPS [FREE_STEPS]]``
(defaults 1000 and 200; one dm_control episode is 1000 steps).
"""

import csv
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).parents[2]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache" / "humanoid_dev"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

from tests.port_checks import N_ENVS, Rig, dm_flat  # noqa: E402
from tests.test_port_humanoid import split_parts  # noqa: E402

OUT = Path(__file__).with_name("humanoid_deviation.csv")
PARTS = ("joint_angles", "head_height", "extremities", "torso_vertical", "com_velocity", "velocity")
SENSOR_TYPES = {  # the post-step state's sensors, none observed but subtreelinvel
  "s_subtreelinvel": mujoco.mjtSensor.mjSENS_SUBTREELINVEL,
  "s_accelerometer": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
  "s_velocimeter": mujoco.mjtSensor.mjSENS_VELOCIMETER,
  "s_gyro": mujoco.mjtSensor.mjSENS_GYRO,
  "s_force": mujoco.mjtSensor.mjSENS_FORCE,
  "s_torque": mujoco.mjtSensor.mjSENS_TORQUE,
  "s_touch": mujoco.mjtSensor.mjSENS_TOUCH,
}


def sensor_columns(m):
  """{name: sensordata columns} of each of SENSOR_TYPES."""
  out = {}
  for name, t in SENSOR_TYPES.items():
    ids = np.flatnonzero(m.sensor_type == t)
    out[name] = np.concatenate([m.sensor_adr[i] + np.arange(m.sensor_dim[i]) for i in ids])
  return out


def deviations(obs, reward, timesteps, sensordata=None, envs=None, columns=None):
  """Per env: {part: largest |difference|, reward: |difference|}, and if given the largest
  |difference| of each sensor type's readings (the port's ``sensordata`` against the dm_control
  physics' after the same step)."""
  ours = split_parts(np.asarray(obs))
  theirs = split_parts(np.stack([dm_flat(ts.observation) for ts in timesteps]))
  rows = []
  for i, ts in enumerate(timesteps):
    row = {k: float(np.abs(ours[k][i] - theirs[k][i]).max()) for k in PARTS}
    row["reward"] = abs(float(np.asarray(reward)[i]) - ts.reward)
    if sensordata is not None:
      theirs_s = envs[i].physics.data.sensordata
      for name, cols in columns.items():
        row[name] = float(np.abs(np.asarray(sensordata)[i, cols] - theirs_s[cols]).max())
        row[name + "_scale"] = float(np.abs(theirs_s[cols]).max())
    rows.append(row)
  return rows


def main(steps: int, free_steps: int) -> None:
  rig = Rig("humanoid_walk")
  rng = np.random.RandomState(0)
  envs = [suite.load("humanoid", "walk", task_kwargs={"random": s}) for s in (100, 101)]
  for env in envs:
    env.reset()
  rows = []
  state = rig.state
  columns = sensor_columns(rig.port.mj_model)
  for t in range(steps):  # re-synced
    actions = rng.uniform(-1, 1, (N_ENVS, 21))
    synced = rig.set_physics(state, [e.physics for e in envs])
    state, transition, _ = rig(synced, actions)
    timesteps = [e.step(c) for e, c in zip(envs, rig.dm_command(actions), strict=True)]
    sensordata = state.pipeline.pipeline_state.sensordata
    devs = deviations(transition.obs_t, transition.r_t, timesteps, sensordata, envs, columns)
    for i, dev in enumerate(devs):
      rows.append(
        {"mode": "resynced", "step": t, "env": i, "ncon": envs[i].physics.data.ncon, **dev}
      )
  for env in envs:
    env.reset()
  state = rig.set_physics(state, [e.physics for e in envs])
  for t in range(free_steps):  # free
    actions = rng.uniform(-1, 1, (N_ENVS, 21))
    state, transition, _ = rig(state, actions)
    timesteps = [e.step(c) for e, c in zip(envs, rig.dm_command(actions), strict=True)]
    for i, dev in enumerate(deviations(transition.obs_t, transition.r_t, timesteps)):
      rows.append({"mode": "free", "step": t, "env": i, "ncon": envs[i].physics.data.ncon, **dev})
  with OUT.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]), restval="")
    writer.writeheader()
    writer.writerows(rows)
  print(f"wrote {OUT}")
  for mode in ("resynced", "free"):
    sel = [r for r in rows if r["mode"] == mode]
    for k in (*PARTS, "reward", *(SENSOR_TYPES if mode == "resynced" else ())):
      worst = max(sel, key=lambda r, k=k: r[k])
      print(f"{mode:9s} {k:15s} largest {worst[k]:.2e} (step {worst['step']}, env {worst['env']})")


if __name__ == "__main__":
  main(
    int(sys.argv[1]) if len(sys.argv) > 1 else 1000, int(sys.argv[2]) if len(sys.argv) > 2 else 200
  )
