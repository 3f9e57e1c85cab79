"""10-env steps/s of the quadruped ports beside humanoid_walk and walker_walk, one process.

    .venv/bin/python experiments/quadruped_port/bench.py

``tapjax.bench.physics``: 10 envs stepped 100 times under one jit with zero actions, median of
3 calls after a warm-up call; ``tapjax_env`` is tapjax's env (which also draws a fresh reset
state every step), ``playground_step`` the task's bare ``step`` (quadruped_walk only). The
sibling rows are measured in the same run because this machine's speed drifts 25-40%; the
tasks are interleaved over two rounds for the same reason. Writes ``bench.csv`` (with the
1-minute load average after each row; ``bench_loaded.csv`` is an earlier run under load 4-6).
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from tapjax.bench import physics  # noqa: E402

OUT = Path(__file__).parent
TASKS = ("quadruped_walk", "quadruped_run", "humanoid_walk", "walker_walk")


def main() -> None:
  rows = []
  for round_ in (1, 2):
    for task in TASKS:
      t0 = time.perf_counter()
      bare = task == "quadruped_walk" and round_ == 1
      result = physics(task, num_envs=10, steps=100, reps=3, bare=bare, actions="zero")
      rates = {k: f"{v:.0f}" for k, v in result.items()}
      row = {"round": round_, "task": task, "envs": 10, **rates}
      row["wall_s"] = f"{time.perf_counter() - t0:.0f}"
      row["load_1min"] = f"{os.getloadavg()[0]:.1f}"  # other jobs on this shared machine
      rows.append(row)
      print(row, flush=True)
  fields = ["round", "task", "envs", "tapjax_env", "playground_step", "wall_s", "load_1min"]
  with open(OUT / "bench.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, fields)
    writer.writeheader()
    writer.writerows(rows)


if __name__ == "__main__":
  main()
