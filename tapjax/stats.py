"""Small statistics of runs compared seed by seed (seeds that share initial networks and
evaluation states across runs are paired). Hand-written: rliable (not a dependency yet) has
no paired test; scipy supplies the Wilcoxon test."""

from __future__ import annotations

import numpy as np
from scipy import stats

RESAMPLES = 10_000


def per_seed(rows: list[dict], steps: list[int], seeds: list[int]) -> np.ndarray:
  """Returns [len(seeds), len(steps)] of an evals.csv's rows."""
  table = {(int(r["step"]), int(r["seed"])): r["return"] for r in rows}
  return np.array([[table[(s, seed)] for s in steps] for seed in seeds])


def auc(x: np.ndarray, steps: list[int]) -> np.ndarray:
  """Per-seed trapezoid mean of [seeds, len(steps)] returns over steps[0]..steps[-1]."""
  return np.trapezoid(x, steps, axis=1) / (steps[-1] - steps[0])


def paired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict[str, float]:
  """Difference b - a of paired per-seed values: mean, percentile-bootstrap 95% CI over the
  seeds (``RESAMPLES`` resamples), two-sided Wilcoxon signed-rank p (1 if all equal)."""
  d = b - a
  idx = rng.integers(0, len(d), (RESAMPLES, len(d)))
  lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
  p = stats.wilcoxon(b, a).pvalue if np.any(d != 0) else 1.0
  return {"diff": float(d.mean()), "lo": float(lo), "hi": float(hi), "p": float(p)}


def holm(ps: list[float]) -> list[float]:
  """Holm-Bonferroni adjusted p-values, in the input order."""
  order = np.argsort(ps)
  adjusted, running = np.empty(len(ps)), 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
    adjusted[i] = running
  return adjusted.tolist()
