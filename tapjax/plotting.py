"""Learning curves: the mean over seeds with a 95% bootstrap band (rliable's percentile
bootstrap over seeds), clipped to the return's range; with fewer than ``SEED_LINES`` seeds, each
seed's own curve too (a band from two or three seeds says little)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tapjax import stats
from tapjax.tasks import return_range

SEED_LINES = 5


def per_seed(rows: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
  """(steps, returns [seeds, steps]) of eval rows with keys step, seed, return, over the steps
  every seed was evaluated at (``stats.common_steps``)."""
  steps = stats.common_steps(rows)
  return np.array(steps), stats.per_seed(rows, steps, stats.seeds_of(rows)).astype(float)


def curve(
  rows: list[dict[str, Any]],
  return_range: tuple[float, float] | None = None,
  reps: int = stats.REPS,
  seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
  """(steps, mean, lo, hi): the mean return over seeds per evaluation step and its 95%
  percentile-bootstrap interval, clipped to ``return_range`` (lo, hi) if given."""
  steps, x = per_seed(rows)
  point, interval = stats.interval_estimates(
    {"c": x[:, None, :]}, lambda s: s.mean(axis=0)[0], reps, seed
  )  # [seeds, 1 task, steps]: one interval per step
  lo, hi = interval["c"]
  if return_range is not None:
    lo, hi = np.clip(lo, *return_range), np.clip(hi, *return_range)
  return steps, point["c"], lo, hi


def learning_curve(
  runs: dict[str, list[dict[str, Any]]],
  path: Path,
  title: str = "",
  return_range: tuple[float, float] | None = None,
  reps: int = stats.REPS,
  bands: dict[str, tuple[np.ndarray, ...]] | None = None,
) -> None:
  """Writes a PNG with one mean curve and 95% bootstrap band per run label (thin per-seed lines
  under ``SEED_LINES`` seeds; ``bands``: each label's ``curve``, if already computed). Uses a
  bare ``matplotlib.figure.Figure``, not pyplot: the caller's backend and open figures (a
  notebook's inline plots) are left as they were."""
  from matplotlib.figure import Figure

  fig = Figure(figsize=(6, 4))
  ax = fig.subplots()
  for label, rows in runs.items():
    _, x = per_seed(rows)
    steps, mean, lo, hi = bands[label] if bands else curve(rows, return_range, reps)
    (line,) = ax.plot(steps, mean, label=f"{label} ({len(x)} seeds)")
    ax.fill_between(steps, lo, hi, alpha=0.25, color=line.get_color())
    if len(x) < SEED_LINES:
      for r in x:
        ax.plot(steps, r, color=line.get_color(), lw=0.7, alpha=0.6)
  ax.set_xlabel("environment steps")
  ax.set_ylabel("evaluation return")
  ax.set_title(title)
  if return_range is not None:
    ax.set_ylim(return_range[0], return_range[1] * 1.02)
  ax.grid(alpha=0.3)
  ax.legend()
  fig.tight_layout()
  fig.savefig(path, dpi=120)


def run_plot(
  runs: dict[str, list[dict[str, Any]]], path: Path, algo: str, task: str, episode_length: int
) -> None:
  """A run directory's ``learning_curve.png`` (tapjax train's, and experiments/results.py's
  redrawing of committed runs), over the task's return range (``tasks.return_range``)."""
  learning_curve(
    runs,
    path,
    title=f"{algo} {task}: mean, 95% bootstrap CI",
    return_range=return_range(task, episode_length),
  )
