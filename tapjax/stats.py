"""Statistics of runs over seeds, for ``tapjax report``, the claims ledger and the experiment
scripts.

Interval estimates are rliable's (Agarwal et al. 2021): the stratified percentile bootstrap over
seeds (tasks as strata), computed here draw for draw as rliable's ``get_interval_estimates``
computes it (the same draws from numpy's global generator, the same percentiles; tested equal),
but on all resamples at once, which makes rliable's default of 50,000 resamples cheap. The
probability of improvement is rliable's (unpaired: a random run of X against a random run of Y)
or, where seeds are paired, the fraction of pairs in which X's seed beats Y's, bootstrapped over
the pairs. Hand-written here is what rliable lacks: the per-seed metrics of a learning curve
(area under it, steps to a threshold with a hold rule and censoring), paired comparisons of runs
whose seeds share initial networks and evaluation states (the bootstrap of the per-seed
differences and the Wilcoxon signed-rank test), the unpaired analogue (Mann-Whitney U), the exact
McNemar test of a count of seeds, and Holm's correction (weighted or not); scipy supplies the
tests.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections import defaultdict
from collections.abc import Callable

import numpy as np
from scipy import stats

RESAMPLES = 10_000  # the experiment scripts' own paired bootstraps (bf16_learning, sweep_demo)
REPS = 50_000  # bootstrap resamples of ``tapjax report`` (--reps) and the ledger: rliable's default
CONFIDENCE = 0.95
BLOCK = 5000  # resamples drawn and evaluated at a time (memory: BLOCK x the scores' size)
ALTERNATIVES = ("two-sided", "greater")  # "greater": the second sample (the variant) is larger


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
  is censored: it counts as one evaluation interval past the last step, a lower bound on its
  true value, so every statistic of these values is one of steps capped there (see
  ``CENSORING``)."""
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


CENSORING = (
  "a seed that never reaches T (and holds it at the next evaluation) within the range is "
  "censored: it counts as one evaluation interval past the range's last step, a lower bound on "
  "its true steps, so means, IQMs and differences of steps are of steps capped there. The tests "
  "compare the capped values: a pair in which both seeds are censored is a tie (Wilcoxon drops "
  "it); under the null hypothesis the two seeds of a pair are exchangeable whatever the cap, so "
  "the test stays valid and the cap only sets how far a censored seed's pair weighs"
)


@contextlib.contextmanager
def seeded(seed: int):
  """numpy's global generator seeded, and restored afterwards: rliable 1.2's StratifiedBootstrap
  (and its performance profiles) draw from it whatever ``random_state`` says, and so does
  ``interval_estimates``, to draw what rliable draws."""
  state = np.random.get_state()
  np.random.seed(seed)
  try:
    with warnings.catch_warnings():  # arch's notice that rliable's RandomState is deprecated
      warnings.simplefilter("ignore", FutureWarning)
      yield
  finally:
    np.random.set_state(state)


def _resamples(arrays: tuple[np.ndarray, ...], reps: int) -> list[np.ndarray]:
  """Each array resampled ``reps`` times along its first axis, independently in every other
  position (rliable's strata: a task, or an evaluation step), [reps, *shape] each: per
  replicate, for each array in turn, ``np.random.choice(len(array), array.shape)``, the draws
  rliable's bootstraps make (StratifiedBootstrap for one array, StratifiedIndependentBootstrap
  for several), in the same order from numpy's global generator."""
  if len({a.shape for a in arrays}) == 1:  # one bound for every draw: all of them in one call
    idx = np.random.randint(0, len(arrays[0]), (reps, len(arrays), *arrays[0].shape))
    idx = [idx[:, k] for k in range(len(arrays))]
  else:
    draws = [[np.random.randint(0, len(a), a.shape) for a in arrays] for _ in range(reps)]
    idx = [np.stack([d[k] for d in draws]) for k in range(len(arrays))]
  return [
    np.take_along_axis(np.broadcast_to(a, (reps, *a.shape)), i, axis=1)
    for a, i in zip(arrays, idx, strict=True)
  ]


def interval_estimates(
  scores: dict, func: Callable, reps: int = REPS, seed: int = 0, batched: bool = False
) -> tuple[dict, dict]:
  """rliable's ``get_interval_estimates`` (percentile method, 95%): for each key, the point
  estimate ``func(*scores)`` and the [2, k] interval of ``func`` over ``reps`` stratified
  bootstrap resamples, from the same draws rliable makes after ``np.random.seed(seed)`` (a
  value is an array [runs, tasks, ...], or a tuple of them resampled independently). ``func``
  takes one resample, as rliable's does; ``batched``: it takes a block of them, [n, runs, ...],
  and returns [n, k] (much faster, and equal up to float summation order). Resamples are drawn
  and evaluated in blocks of ``BLOCK``, in rliable's order, to bound the memory."""
  alpha = (1.0 - CONFIDENCE) / 2  # as arch computes the percentiles
  points, intervals = {}, {}
  with seeded(seed):
    for key, value in scores.items():
      arrays = tuple(
        np.asarray(a, float) for a in (value if isinstance(value, tuple) else (value,))
      )
      points[key] = func(*(a[None] for a in arrays))[0] if batched else func(*arrays)
      blocks = []
      for start in range(0, reps, BLOCK):
        resampled = _resamples(arrays, min(BLOCK, reps - start))
        if batched:
          blocks.append(np.asarray(func(*resampled), float).reshape(len(resampled[0]), -1))
        else:
          n = len(resampled[0])
          blocks.append(np.array([np.ravel(func(*(r[i] for r in resampled))) for i in range(n)]))
      values = np.concatenate(blocks)
      bounds = [
        np.percentile(values[:, i], [100 * alpha, 100 * (1 - alpha)])
        for i in range(values.shape[1])
      ]
      intervals[key] = np.array(bounds).T
  return points, intervals


def _mean_and_iqm(s: np.ndarray) -> np.ndarray:
  """rliable's aggregate_mean and aggregate_iqm of each resample of s [reps, runs, tasks]: the
  mean of the per-task means, and the 25%-trimmed mean of all runs x tasks (scipy's
  trim_mean)."""
  flat = np.sort(s.reshape(len(s), -1), axis=1)
  cut = int(0.25 * flat.shape[1])
  return np.stack([s.mean(axis=1).mean(axis=1), flat[:, cut : flat.shape[1] - cut].mean(axis=1)], 1)


def mean_iqm(x: np.ndarray, reps: int = REPS, seed: int = 0) -> dict[str, float]:
  """Mean and interquartile mean of [seeds] or [seeds, tasks] scores, each with its 95%
  stratified-bootstrap interval (rliable's)."""
  x = np.asarray(x, float).reshape(len(x), -1)
  point, interval = interval_estimates({"x": x}, _mean_and_iqm, reps, seed, batched=True)
  (mean, iqm), ((mean_lo, iqm_lo), (mean_hi, iqm_hi)) = point["x"], interval["x"]
  return {
    "mean": float(mean),
    "mean_lo": float(mean_lo),
    "mean_hi": float(mean_hi),
    "iqm": float(iqm),
    "iqm_lo": float(iqm_lo),
    "iqm_hi": float(iqm_hi),
  }


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
  """rliable's probability_of_improvement of each resample, x [reps, nx, tasks], y [reps, ny,
  tasks]: P(X > Y) per task (ties count half; the Mann-Whitney U over nx ny), averaged over
  tasks."""
  gt = (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2))
  eq = (x[:, :, None, :] == y[:, None, :, :]).mean(axis=(1, 2))
  return (gt + 0.5 * eq).mean(axis=1)


def improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0) -> dict:
  """Unpaired P(X > Y): the probability that a random run of X scores above a random run of Y
  (ties count half), averaged over tasks, with its 95% stratified-bootstrap interval (rliable's,
  X and Y resampled independently). x, y: [seeds] or [seeds, tasks]."""
  x = np.asarray(x, float).reshape(len(x), -1)
  y = np.asarray(y, float).reshape(len(y), -1)
  point, interval = interval_estimates({"p": (x, y)}, _improvement, reps, seed, batched=True)
  lo, hi = np.ravel(interval["p"])
  return {"p": float(np.ravel(point["p"])[0]), "lo": float(lo), "hi": float(hi), "paired": False}


def _mean(s: np.ndarray) -> np.ndarray:
  return s.reshape(len(s), -1).mean(axis=1)


def paired_improvement(a: np.ndarray, b: np.ndarray, reps: int = REPS, seed: int = 0) -> dict:
  """Paired P(B > A): the fraction of seed pairs in which b's seed scores above a's (ties count
  half), with the 95% percentile-bootstrap interval over the pairs (rliable's bootstrap of the
  mean of the per-pair indicator). a, b: [seeds], seed i of one paired with seed i of the
  other."""
  won = (b > a) + 0.5 * (b == a)
  point, interval = interval_estimates({"p": won[:, None]}, _mean, reps, seed, batched=True)
  lo, hi = np.ravel(interval["p"])
  return {"p": float(point["p"]), "lo": float(lo), "hi": float(hi), "paired": True}


def difference(a: np.ndarray, b: np.ndarray, pair: bool, reps: int = REPS, seed: int = 0) -> dict:
  """b - a in means with its 95% percentile-bootstrap interval: of the per-pair differences
  (``pair``; seed i of a with seed i of b) or of each sample resampled on its own."""
  a, b = np.asarray(a, float), np.asarray(b, float)
  if pair:
    point, interval = interval_estimates({"d": (b - a)[:, None]}, _mean, reps, seed, batched=True)
  else:
    point, interval = interval_estimates(
      {"d": (b[:, None], a[:, None])}, lambda y, x: _mean(y) - _mean(x), reps, seed, batched=True
    )
  lo, hi = np.ravel(interval["d"])
  return {"diff": float(point["d"]), "lo": float(lo), "hi": float(hi)}


def rank_test(a: np.ndarray, b: np.ndarray, pair: bool, alternative: str = "two-sided") -> float:
  """The p of Wilcoxon's signed-rank test on the pairs (b_i - a_i; scipy's defaults: pairs with
  a zero difference dropped, exact distribution without ties or zeros) or of the Mann-Whitney U
  test; ``alternative`` "greater": b is larger. 1 where the samples cannot differ (every
  difference zero, or equal samples)."""
  if alternative not in ALTERNATIVES:
    raise ValueError(f"alternative {alternative!r}; valid: {', '.join(ALTERNATIVES)}")
  if pair:
    return float(stats.wilcoxon(b, a, alternative=alternative).pvalue) if np.any(b != a) else 1.0
  if np.array_equal(np.sort(a), np.sort(b)) or np.ptp(np.concatenate([a, b])) == 0:
    return 1.0
  return float(stats.mannwhitneyu(b, a, alternative=alternative).pvalue)


def mcnemar(a_hit: np.ndarray, b_hit: np.ndarray, alternative: str = "two-sided") -> float:
  """The exact McNemar test of paired yes/no outcomes (seed i of a with seed i of b): the
  binomial test of the discordant pairs, those where only b's seed or only a's seed said yes,
  against 1/2; "greater": b says yes more often. 1 with no discordant pair."""
  only_b, only_a = int(np.sum(b_hit & ~a_hit)), int(np.sum(a_hit & ~b_hit))
  if only_a + only_b == 0:
    return 1.0
  return float(stats.binomtest(only_b, only_a + only_b, 0.5, alternative=alternative).pvalue)


def paired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict[str, float]:
  """Difference b - a of paired per-seed values: mean, percentile-bootstrap 95% CI over the
  seeds (``RESAMPLES`` resamples), two-sided Wilcoxon signed-rank p (1 if all equal). For the
  experiment scripts that bootstrap with their own generator; the report uses ``difference``."""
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


def smallest_p(n: int, m: int | None = None, alternative: str = "two-sided") -> float:
  """The smallest p the exact test can give: Wilcoxon signed-rank (or McNemar, or any sign
  test) on n pairs, all differences of one sign; or Mann-Whitney U on samples of n and m,
  completely separated. Two-sided twice the one-sided value. Above 0.05, no outcome of so few
  seeds can be significant."""
  one = 1.0 / 2**n if m is None else 1.0 / math.comb(n + m, n)
  return min(1.0, one if alternative == "greater" else 2 * one)


def holm(ps: list[float], weights: list[float] | None = None) -> list[float]:
  """Holm's adjusted p-values, in the input order; with ``weights``, Holm's weighted form (Holm
  1979), which gives each hypothesis a fixed share of the level in proportion to its weight
  while still controlling the familywise error of the whole family. The hypotheses are ordered
  by p / weight (ties in input order); the k-th in that order gets the largest, over j <= k, of
  min(1, p_(j) x (the weights of the j-th and all after it, summed) / w_(j)). Without weights,
  or with equal ones, that is Holm-Bonferroni's (m - j + 1) p_(j), exactly."""
  w = np.ones(len(ps)) if weights is None else np.asarray(weights, float)
  if w.shape != (len(ps),):
    raise ValueError(f"holm: {w.size} weights for {len(ps)} p-values; give one per p-value")
  if not np.all(np.isfinite(w) & (w > 0)):
    raise ValueError(f"holm: weights must be positive finite numbers, got {w.tolist()}")
  if len(set(w.tolist())) <= 1:
    w = np.ones(len(ps))  # equal weights are unweighted Holm: ones give its values exactly
  order = np.argsort(np.asarray(ps, float) / w, kind="stable")
  tail = np.cumsum(w[order][::-1])[::-1]  # the weights of each hypothesis and all after it
  adjusted, running = np.empty(len(ps)), 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, ps[i] * tail[rank] / w[i]))
    adjusted[i] = running
  return adjusted.tolist()
