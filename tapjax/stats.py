"""Statistics of runs over seeds, for ``tapjax report`` and the experiment scripts.

Interval estimates and the probability of improvement are rliable's (stratified percentile
bootstrap over seeds, and over tasks as strata; Agarwal et al. 2021). Hand-written here is what
rliable lacks: the per-seed metrics of a learning curve (area under it, steps to a threshold
with a hold rule and censoring), paired comparisons of runs whose seeds share initial networks
and evaluation states (bootstrap of the per-seed differences and the Wilcoxon signed-rank test),
the unpaired analogue (Mann-Whitney U), and Holm's correction; scipy supplies the two tests.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections import defaultdict
from collections.abc import Callable

import numpy as np
from scipy import stats

RESAMPLES = 10_000  # the experiment scripts' paired bootstraps
REPS = 2000  # ``tapjax report``'s rliable bootstraps (--reps)


def common_steps(rows: list[dict]) -> list[int]:
  """The evaluation steps at which every seed of an evals.csv's rows was evaluated."""
  by_seed = defaultdict(set)
  for r in rows:
    by_seed[int(r["seed"])].add(int(r["step"]))
  return sorted(set.intersection(*by_seed.values()))


def seeds_of(rows: list[dict]) -> list[int]:
  """The seed ids of an evals.csv's rows, sorted."""
  return sorted({int(r["seed"]) for r in rows})


def per_seed(rows: list[dict], steps: list[int], seeds: list[int]) -> np.ndarray:
  """Returns [len(seeds), len(steps)] of an evals.csv's rows."""
  table = {(int(r["step"]), int(r["seed"])): r["return"] for r in rows}
  return np.array([[table[(s, seed)] for s in steps] for seed in seeds])


def auc(x: np.ndarray, steps: list[int]) -> np.ndarray:
  """Per-seed trapezoid mean of [seeds, len(steps)] returns over steps[0]..steps[-1]."""
  return np.trapezoid(x, steps, axis=1) / (steps[-1] - steps[0])


def steps_to_threshold(
  x: np.ndarray, steps: list[int], threshold: float
) -> tuple[np.ndarray, np.ndarray]:
  """Per seed of [seeds, len(steps)] returns: the step where the return first reaches
  ``threshold`` and still holds it at the next evaluation, linearly interpolated between that
  evaluation and the one before (so not quantised to the evaluation grid); and whether it was
  reached. A seed that never reaches it so (the last evaluation has no next one to confirm it)
  is censored at one evaluation interval past the last step, a lower bound on its true value."""
  steps = np.asarray(steps, float)
  censored_at = steps[-1] + (steps[-1] - steps[-2])
  out, reached = np.full(len(x), censored_at), np.zeros(len(x), bool)
  for i, r in enumerate(x):
    held = np.flatnonzero((r[:-1] >= threshold) & (r[1:] >= threshold))
    if not len(held):
      continue
    j, reached[i] = held[0], True
    if j == 0:
      out[i] = steps[0]
    else:  # r[j - 1] < threshold <= r[j]: where the segment between them crosses it
      frac = (threshold - r[j - 1]) / (r[j] - r[j - 1])
      out[i] = steps[j - 1] + frac * (steps[j] - steps[j - 1])
  return out, reached


@contextlib.contextmanager
def seeded(seed: int):
  """numpy's global generator seeded, and restored afterwards: rliable 1.2's StratifiedBootstrap
  (and its performance profiles) draw from it whatever ``random_state`` says."""
  state = np.random.get_state()
  np.random.seed(seed)
  try:
    with warnings.catch_warnings():  # arch's notice that rliable's RandomState is deprecated
      warnings.simplefilter("ignore", FutureWarning)
      yield
  finally:
    np.random.set_state(state)


def interval_estimates(scores: dict, func: Callable, reps: int, seed: int):
  """rliable's ``get_interval_estimates`` (point estimates and 95% stratified-bootstrap
  intervals of ``func`` over ``scores``), reproducible (``seeded``)."""
  from rliable import library

  with seeded(seed):
    return library.get_interval_estimates(
      scores, func, reps=reps, random_state=np.random.RandomState(seed)
    )


def mean_iqm(x: np.ndarray, reps: int = REPS, seed: int = 0) -> dict[str, float]:
  """Mean and interquartile mean of [seeds] or [seeds, tasks] scores, each with its 95%
  stratified-bootstrap interval (rliable)."""
  from rliable import metrics

  x = np.asarray(x, float).reshape(len(x), -1)
  point, interval = interval_estimates(
    {"x": x}, lambda s: np.array([metrics.aggregate_mean(s), metrics.aggregate_iqm(s)]), reps, seed
  )
  (mean, iqm), ((mean_lo, iqm_lo), (mean_hi, iqm_hi)) = point["x"], interval["x"]
  return {
    "mean": float(mean),
    "mean_lo": float(mean_lo),
    "mean_hi": float(mean_hi),
    "iqm": float(iqm),
    "iqm_lo": float(iqm_lo),
    "iqm_hi": float(iqm_hi),
  }


def improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0) -> dict:
  """P(X > Y): the probability that a run of X scores above a run of Y (ties count half),
  averaged over tasks, with its 95% stratified-bootstrap interval (rliable; X and Y resampled
  independently). x, y: [seeds] or [seeds, tasks]."""
  from rliable import metrics

  x = np.asarray(x, float).reshape(len(x), -1)
  y = np.asarray(y, float).reshape(len(y), -1)
  point, interval = interval_estimates(
    {"p": (x, y)}, metrics.probability_of_improvement, reps, seed
  )
  lo, hi = np.ravel(interval["p"])
  return {"p": float(point["p"]), "lo": float(lo), "hi": float(hi)}


def paired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict[str, float]:
  """Difference b - a of paired per-seed values: mean, percentile-bootstrap 95% CI over the
  seeds (``RESAMPLES`` resamples), two-sided Wilcoxon signed-rank p (1 if all equal)."""
  d = b - a
  idx = rng.integers(0, len(d), (RESAMPLES, len(d)))
  lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
  p = stats.wilcoxon(b, a).pvalue if np.any(d != 0) else 1.0
  return {"diff": float(d.mean()), "lo": float(lo), "hi": float(hi), "p": float(p)}


def unpaired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict[str, float]:
  """Difference of means b - a of independent samples: percentile-bootstrap 95% CI (each
  resampled on its own, ``RESAMPLES`` times), two-sided Mann-Whitney U p (1 if all equal)."""
  ia = rng.integers(0, len(a), (RESAMPLES, len(a)))
  ib = rng.integers(0, len(b), (RESAMPLES, len(b)))
  lo, hi = np.percentile(b[ib].mean(1) - a[ia].mean(1), [2.5, 97.5])
  same = np.array_equal(np.sort(a), np.sort(b)) or np.ptp(np.concatenate([a, b])) == 0
  p = 1.0 if same else stats.mannwhitneyu(b, a, alternative="two-sided").pvalue
  return {"diff": float(b.mean() - a.mean()), "lo": float(lo), "hi": float(hi), "p": float(p)}


def smallest_p(n: int, m: int | None = None) -> float:
  """The smallest two-sided p the exact test can give: Wilcoxon signed-rank on n pairs (all
  differences of one sign), or Mann-Whitney U on samples of n and m (complete separation).
  Above 0.05, no outcome of so few seeds can be significant."""
  return 2.0 / 2**n if m is None else 2.0 / math.comb(n + m, n)


def holm(ps: list[float]) -> list[float]:
  """Holm-Bonferroni adjusted p-values, in the input order."""
  order = np.argsort(ps)
  adjusted, running = np.empty(len(ps)), 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
    adjusted[i] = running
  return adjusted.tolist()
