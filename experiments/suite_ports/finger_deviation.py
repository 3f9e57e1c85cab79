"""Deviation of tapjax's finger port from dm_control, over longer rollouts than the test.

Re-synced: before every step the port (``make_env("finger_turn_easy").step``, jit(vmap) over
2 envs, as tests/port_checks.py's Rig) is set to dm_control's exact state (qpos, qvel,
qacc_warmstart, the episode's target), so each row is one control step's error; free: both run
from one identical state and are never re-synced. Actions uniform in [-1, 1]. Writes
finger_deviation.csv (one row per step and mode: the largest |difference| per observation part
and of the reward, and dm_control's largest |touch sensor| and |velocity| for scale). Run from the
repo root (about 5 min): ``.venv/bin/python experiments/suite_ports/finger_deviation.py [STEPS]``.
"""

import csv
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parents[2]))  # the repo root: tests.port_checks

import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

from tests.port_checks import N_ENVS, Rig, dm_flat  # noqa: E402
from tests.test_port_finger import split_parts, target_info  # noqa: E402

OUT = Path(__file__).with_name("finger_deviation.csv")


def main(steps: int) -> None:
  t0 = time.time()
  rig = Rig("finger_turn_easy")
  rows = []
  for mode in ("resynced", "free"):
    envs = [suite.load("finger", "turn_easy", task_kwargs={"random": 100 + i}) for i in range(2)]
    for e in envs:
      e.reset()
    rng = np.random.RandomState(0)
    state = rig.set_physics(rig.state, [e.physics for e in envs], target_info(envs))
    for t in range(steps):
      if mode == "resynced":
        state = rig.set_physics(state, [e.physics for e in envs], target_info(envs))
      actions = rng.uniform(-1, 1, (N_ENVS, 2))
      state, tr, _ = rig(state, actions)
      ts = [e.step(c) for e, c in zip(envs, rig.dm_command(actions), strict=True)]
      dm = np.stack([dm_flat(x.observation) for x in ts])
      ours, theirs = split_parts(np.asarray(tr.obs_t)), split_parts(dm)
      row = {"mode": mode, "step": t}
      row |= {k: float(np.abs(ours[k] - theirs[k]).max()) for k in ours}
      row["reward"] = float(np.abs(np.asarray(tr.r_t) - [x.reward for x in ts]).max())
      touch = [e.physics.named.data.sensordata[["touchtop", "touchbottom"]] for e in envs]
      row["dm_touch_max"] = float(np.abs(touch).max())
      row["dm_vel_max"] = float(np.abs(theirs["velocity"]).max())
      row["dm_reward_sum"] = float(sum(x.reward for x in ts))
      rows.append(row)
  with OUT.open("w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
  for mode in ("resynced", "free"):
    sub = [r for r in rows if r["mode"] == mode]
    print(mode, {k: max(r[k] for r in sub) for k in sub[0] if k not in ("mode", "step")})
  print(f"wrote {OUT} in {time.time() - t0:.0f} s")


if __name__ == "__main__":
  main(int(sys.argv[1]) if len(sys.argv) > 1 else 500)
