"""A run directory's layout, in one place: the names on disk, and the CSV reader and writer.

    RUN_DIR/
      config.json          the run's TrainConfig (``tapjax.config.read_config`` reads it)
      evals.csv            step, seed, return (success, for tasks with one), wall_time
      metrics.csv          step, seed and every metric of the chunk that ended at step
      summary.json         steps, seeds, wall time, final evaluation mean (prior, sweep point)
      learning_curve.png
      checkpoints/STEP/    the full train state of every member (``tapjax.checkpoint``)
      potentials/STEP/     the target networks, a prior for later runs (``tapjax.shaping.priors``)
      tensorboard/         event files (``tapjax.board``)
      NAME=V,.../          a sweep's grid points, each a run directory of its own, without
                           checkpoints (the sweep's, of all members, are at its top)

Plain data: imports nothing of tapjax.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

CONFIG = "config.json"
EVALS = "evals.csv"
METRICS = "metrics.csv"
SUMMARY = "summary.json"
CURVE = "learning_curve.png"
CHECKPOINTS = "checkpoints"
POTENTIALS = "potentials"
TENSORBOARD = "tensorboard"

_INT_COLUMNS = ("step", "seed")


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
  """Writes ``rows`` (dicts with the same keys) to ``path`` atomically (a temporary file
  renamed over it); nothing for no rows."""
  if not rows:
    return
  tmp = path.with_suffix(".tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  os.replace(tmp, path)


def read_csv(path: Path) -> list[dict[str, Any]]:
  """The rows of an evals.csv or metrics.csv (``step`` and ``seed`` as int, the rest as float,
  empty as NaN); [] if there is no such file."""
  if not path.exists():
    return []
  with path.open() as f:
    rows = list(csv.DictReader(f))

  def number(key: str, value: str) -> float | int:
    if key in _INT_COLUMNS:
      return int(value)
    return float(value) if value not in ("", "nan") else float("nan")

  return [{k: number(k, v) for k, v in r.items()} for r in rows]
