"""Measures the port's re-synced deviation from Meta-World's own reach-v3 and its env-steps/s.

From the repo root (needs the metaworld venv: ``make metaworld-venv``):
``nice -n 19 .venv/bin/python experiments/metaworld_reach/deviation.py [--episodes 20]
[--steps 100] [--speed] [--out DIR] [--overwrite]``

Runs Meta-World (tests/scripts/metaworld_reach_reference.py) for ``--episodes`` episodes (half
random actions, half Meta-World's scripted policy with noise), re-syncs the port to every
pre-step state and steps it once with the same action (tests/test_port_metaworld.py's Stepper:
the trainer's wrapped step, jit(vmap)), and writes deviation.csv here: per observation part and
the reward, the largest and the 99th-percentile absolute deviation. With ``--speed``, also 10 envs
x 200 steps of tapjax's env (fresh reset draws included), interleaved with cartpole_balance,
medians of 3 (``tapjax.bench._physics_call``), to speed.csv; a third row runs the port with the
gripper mesh's full collision hull (``GRIPPER_HULL_VERTICES`` lifted: the port before the coarser
hull), so the two speeds come from one run. ``--out`` (default: this folder) must not hold the
CSVs already unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).parents[2]
sys.path.insert(0, str(ROOT))
# The compiled step is the test's (the same function and batch): reuse pytest's cache entry.
jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache" / "main"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from tests.test_port_metaworld import Stepper, deviations, run_reference  # noqa: E402

HERE = Path(__file__).parent


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("--episodes", type=int, default=20)
  parser.add_argument("--steps", type=int, default=100)
  parser.add_argument("--speed", action="store_true")
  parser.add_argument("--out", type=Path, default=HERE)
  parser.add_argument("--overwrite", action="store_true")
  args = parser.parse_args()
  outputs = [args.out / "deviation.csv"] + ([args.out / "speed.csv"] if args.speed else [])
  existing = [str(p) for p in outputs if p.exists()]
  if existing and not args.overwrite:
    parser.error(f"{', '.join(existing)} exist: pass --overwrite to replace them, or --out DIR")
  args.out.mkdir(parents=True, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    ref = run_reference(Path(tmp) / "ref.npz", args.episodes, args.steps, resets=10)
  ours = Stepper().resynced(ref)
  dev = deviations(ref, ours)
  differ = int((ours["success"] != ref["success"]).sum())
  rows = [
    {"part": k, "max": f"{v.max():.3g}", "p99": f"{np.percentile(v, 99):.3g}", "steps": len(v)}
    for k, v in dev.items()
  ]
  rows.append({"part": "success_differs", "max": differ, "p99": "", "steps": len(ref["success"])})
  with open(args.out / "deviation.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  for r in rows:
    print(r)
  if args.speed:
    from tapjax.bench import _physics_call
    from tapjax.envs import load_task
    from tapjax.ports import metaworld_reach

    # Zero actions, as speed.csv was measured (2026-12-24) before bench's physics rows moved to
    # random ones (experiments/physics_state_cost): a zero action moves the mocap nowhere.
    calls = {
      t: _physics_call(t, 10, 200, actions="zero") for t in ("metaworld_reach", "cartpole_balance")
    }
    coarse = metaworld_reach.GRIPPER_HULL_VERTICES
    metaworld_reach.GRIPPER_HULL_VERTICES = -1  # MuJoCo's default: no limit
    load_task.cache_clear()
    try:
      calls["metaworld_reach (full gripper hull)"] = _physics_call(
        "metaworld_reach", 10, 200, actions="zero"
      )
    finally:
      metaworld_reach.GRIPPER_HULL_VERTICES = coarse
      load_task.cache_clear()
    rates: dict[str, list[float]] = {t: [] for t in calls}
    for _ in range(3):
      for t, call in calls.items():
        t0 = time.perf_counter()
        call()
        rates[t].append(10 * 200 / (time.perf_counter() - t0))
    with open(args.out / "speed.csv", "w", newline="") as f:
      writer = csv.writer(f)
      writer.writerow(["task", "median env-steps/s", "min", "max"])
      for t, r in rates.items():
        writer.writerow([t, f"{np.median(r):.0f}", f"{min(r):.0f}", f"{max(r):.0f}"])
        print(t, np.median(r), min(r), max(r))


if __name__ == "__main__":
  main()
