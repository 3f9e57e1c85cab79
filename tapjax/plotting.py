"""Learning curves: mean over seeds with a 95% confidence band (Student t)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def mean_ci(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
  """Mean and half-width of the t-based confidence interval of the mean over seeds."""
  from scipy import stats

  values = np.asarray(values, float)
  n = len(values)
  if n < 2:
    return float(values.mean()), 0.0
  half = stats.t.ppf(0.5 + confidence / 2, n - 1) * values.std(ddof=1) / np.sqrt(n)
  return float(values.mean()), float(half)


def curve(rows: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(steps, mean, ci half-width) from eval rows with keys step, seed, return."""
  by_step = defaultdict(list)
  for r in rows:
    by_step[int(r["step"])].append(float(r["return"]))
  steps = np.array(sorted(by_step))
  stats = np.array([mean_ci(np.array(by_step[s])) for s in steps])
  return steps, stats[:, 0], stats[:, 1]


def learning_curve(runs: dict[str, list[dict[str, Any]]], path: Path, title: str = "") -> None:
  """Writes a PNG with one mean curve and 95% band per run label. Uses a bare
  ``matplotlib.figure.Figure``, not pyplot: the caller's backend and open figures (a notebook's
  inline plots) are left as they were."""
  from matplotlib.figure import Figure

  fig = Figure(figsize=(6, 4))
  ax = fig.subplots()
  for label, rows in runs.items():
    steps, mean, half = curve(rows)
    ax.plot(steps, mean, label=label)
    ax.fill_between(steps, mean - half, mean + half, alpha=0.25)
  ax.set_xlabel("environment steps")
  ax.set_ylabel("evaluation return")
  ax.set_title(title)
  ax.grid(alpha=0.3)
  ax.legend()
  fig.tight_layout()
  fig.savefig(path, dpi=120)


def per_seed(rows: list[dict[str, Any]]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
  """{seed: (steps, returns)} sorted by step."""
  by_seed = defaultdict(list)
  for r in rows:
    by_seed[int(r["seed"])].append((int(r["step"]), float(r["return"])))
  return {s: tuple(np.array(x) for x in zip(*sorted(v), strict=True)) for s, v in by_seed.items()}


def summary(rows: list[dict[str, Any]], threshold: float) -> dict[str, Any]:
  """Per-seed area under the curve (the trapezoid mean return over the evaluated steps) and
  steps to the first evaluation at or above ``threshold``, each as mean and 95% t half-width
  over seeds. ``steps_to_threshold_*`` leaves out the seeds that never reach it (counted in
  ``seeds_not_reaching``), which flatters a method whose slow seeds fail; the ``_censored``
  pair counts such a seed at its last evaluated step instead, a lower bound on its true steps,
  so the censored mean is a lower bound on the mean over all seeds."""
  seeds = per_seed(rows)
  auc = [np.trapezoid(r, s) / (s[-1] - s[0]) for s, r in seeds.values()]
  first = {
    k: int(s[np.argmax(r >= threshold)]) for k, (s, r) in seeds.items() if (r >= threshold).any()
  }
  reach = list(first.values())
  censored = [first.get(k, int(s[-1])) for k, (s, _) in seeds.items()]
  auc_mean, auc_half = mean_ci(np.array(auc))
  steps_mean, steps_half = mean_ci(np.array(reach)) if reach else (float("nan"), float("nan"))
  cens_mean, cens_half = mean_ci(np.array(censored))
  return {
    "seeds": len(seeds),
    "auc_mean": auc_mean,
    "auc_ci": auc_half,
    "threshold": threshold,
    "steps_to_threshold_mean": steps_mean,
    "steps_to_threshold_ci": steps_half,
    "steps_to_threshold_censored_mean": cens_mean,
    "steps_to_threshold_censored_ci": cens_half,
    "seeds_not_reaching": len(seeds) - len(reach),
  }
