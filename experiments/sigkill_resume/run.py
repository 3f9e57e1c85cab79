"""A run killed with SIGKILL mid-run, resumed, and compared with the same run uninterrupted.

    python experiments/sigkill_resume/run.py [--kill-after 1500]

Starts `tapjax train` twice with the same flags (cartpole_balance, 2 seeds, small nets), kills
the second with SIGKILL once its metrics pass --kill-after steps (between checkpoints), resumes
it with `tapjax train --resume`, and compares every evaluation row and every leaf of the final
checkpoints. Writes results.json next to this file.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
FLAGS = [
  "--task", "cartpole_balance", "--shaping", "tap-self", "--seeds", "2", "--steps", "4000",
  "--start-steps", "500", "--chunk-steps", "100", "--eval-every", "500", "--eval-episodes", "2",
  "--episode-length", "200", "--batch-size", "64", "--hidden", "64", "64",
  "--checkpoint-every", "1000", "--keep-checkpoints", "2", "--no-progress",
]  # fmt: skip


def tapjax(*args: str, **kwargs) -> subprocess.Popen:
  return subprocess.Popen([sys.executable, "-m", "tapjax.cli", *args], **kwargs)


def rows(path: Path) -> list[tuple[str, str, str]]:
  with path.open() as f:
    return [(r["step"], r["seed"], r["return"]) for r in csv.DictReader(f)]


def last_metrics_step(run: Path) -> int:
  path = run / "metrics.csv"
  if not path.exists():
    return 0
  lines = path.read_text().strip().splitlines()
  return int(lines[-1].split(",")[0]) if len(lines) > 1 else 0


if __name__ == "__main__":
  parser = argparse.ArgumentParser()
  parser.add_argument("--kill-after", type=int, default=1500)
  parser.add_argument("--work", default="/tmp/tapjax_sigkill")
  args = parser.parse_args()
  work = Path(args.work)
  full, cut = work / "full", work / "cut"
  t0 = time.time()
  assert tapjax("train", *FLAGS, "--out", str(full), "--overwrite").wait() == 0
  t_full = time.time() - t0

  proc = tapjax("train", *FLAGS, "--out", str(cut), "--overwrite")
  while last_metrics_step(cut) < args.kill_after:  # metrics.csv is written at each eval
    time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
  os.kill(proc.pid, signal.SIGKILL)
  proc.wait()
  killed_at = last_metrics_step(cut)
  saved = sorted(int(p.name) for p in (cut / "checkpoints").iterdir() if p.name.isdigit())
  assert tapjax("train", "--resume", str(cut), "--no-progress").wait() == 0

  import jax
  import numpy as np

  from tapjax import checkpoint
  from tapjax.config import TrainConfig, resolve
  from tapjax.train import compile_trainer, make_trainer

  config = TrainConfig.from_dict(json.loads((full / "config.json").read_text()))
  like = compile_trainer(make_trainer(resolve(config))).init(np.arange(2, dtype=np.int32))
  a, step_a = checkpoint.restore_latest(full / "checkpoints", like)
  b, step_b = checkpoint.restore_latest(cut / "checkpoints", like)
  leaves = list(zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))
  result = {
    "command": "python experiments/sigkill_resume/run.py " + " ".join(sys.argv[1:]),
    "flags": " ".join(FLAGS),
    "uninterrupted_wall_s": round(t_full, 1),
    "killed_after_metrics_step": killed_at,
    "checkpoints_when_killed": saved,
    "eval_rows_identical": rows(full / "evals.csv") == rows(cut / "evals.csv"),
    "eval_rows": len(rows(full / "evals.csv")),
    "final_steps": [step_a, step_b],
    "final_state_leaves_identical": all(np.array_equal(x, y) for x, y in leaves),
    "leaves_compared": len(leaves),
  }
  print(json.dumps(result, indent=2))
  (HERE / "results.json").write_text(json.dumps(result, indent=2) + "\n")
