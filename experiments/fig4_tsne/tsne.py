"""The TAP paper's Fig. 4 for tapjax: a joint t-SNE map of (state, action, reward) samples from
the replay buffers of a Base and a TAP-Self run at matched steps, with coverage statistics.

For each task, the final checkpoints of RUNS/TASK-base and RUNS/TASK-tap-self (same task, seeds,
steps) are restored with tapjax's own code (``tapjax.playback.restore_train_state``: the TrainState
the trainer builds, restored leaf by path); ``--samples`` rows per variant are drawn uniformly
without replacement from the filled rows of all its seeds' buffers (fixed numpy seed). Each row
gives one feature vector ``[obs_tm1, a_tm1, r_t]`` (the compact layout stores ``obs_tm1`` per row,
so no ``obs_t`` is needed), standardised over the union of both variants, and the union is embedded
jointly by openTSNE (one map, fixed ``random_state``).

Both variants of a seed take the same uniformly random actions for the first ``start_steps`` steps
(same keys, and shaping never enters the buffer), so those rows are bit-identical between the two
buffers; the script checks this and reports every statistic twice: over all sampled rows and over
the policy phase only (rows written at or after ``start_steps``).

Statistics, in the 2-D embedding and in the standardised feature space:

* kNN two-sample statistic (Schilling 1986): the mean fraction of each point's k nearest
  neighbours that come from its own group; about 0.5 when the groups are mixed, 1 when they are
  apart. The p-value permutes the group labels over the fixed neighbour graph; the 95% interval
  is a bootstrap over points. Computed for Base vs TAP-Self, and (with 2+ seeds) seed 0 vs seed 1
  within each variant, the yardstick of how different two runs of the same method already are.
* Grid coverage: the share of the cells of a G x G grid over the embedding occupied by each
  variant, among the cells either occupies, with a label-permutation null for the difference.

Python-side analysis script, not jittable. Run from the repository root:

  PYTHONPATH=. .venv/bin/python experiments/fig4_tsne/tsne.py
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from openTSNE import TSNE
from sklearn.neighbors import NearestNeighbors

from tapjax import checkpoint, stats
from tapjax.config import TrainConfig, resolve
from tapjax.playback import restore_train_state

HERE = Path(__file__).resolve().parent
VARIANTS = ("base", "tap-self")
LABEL = {"base": "Base (TD3)", "tap-self": "TAP-Self"}
PAPER_STEPS = {"cartpole_balance": 1_000_000, "humanoid_walk": 5_000_000}  # Appendix B


def load_buffer(run_dir: Path) -> dict[str, Any]:
  """The filled replay rows of every seed at the run's latest checkpoint, in write order.

  Returns obs [n, obs_dim], action [n, action_dim], reward [n], seed [n] (member index) and
  order [n] (the row's position in its seed's write order: 0 is the oldest stored row), the
  checkpoint step and the config."""
  config = resolve(TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())))
  step = checkpoint.steps(run_dir / "checkpoints")[-1]
  states = restore_train_state(run_dir, config, step)
  replay = jax.device_get(states.replay)
  capacity = replay.r_t.shape[1]
  parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "action", "reward", "seed", "order")}
  for s in range(replay.r_t.shape[0]):
    size, pos = int(replay.size[s]), int(replay.pos[s])
    rows = np.arange(size) if size < capacity else (pos + np.arange(capacity)) % capacity
    parts["obs"].append(replay.obs_tm1[s, rows])
    parts["action"].append(replay.a_tm1[s, rows])
    parts["reward"].append(replay.r_t[s, rows])
    parts["seed"].append(np.full(size, s))
    parts["order"].append(np.arange(size))
  out = {k: np.concatenate(v) for k, v in parts.items()}
  out.update(
    step=step,
    config=config,
    nan_resets=[int(x) for x in np.asarray(jax.device_get(states.nan_resets))],
  )
  return out


def knn_same_fraction(neighbours: np.ndarray, labels: np.ndarray) -> np.ndarray:
  """Per point, the fraction of its neighbours (indices [n, k], self excluded) sharing its label."""
  return (labels[neighbours] == labels[:, None]).mean(axis=1)


def neighbours_of(x: np.ndarray, k: int) -> np.ndarray:
  """Indices [n, k] of each row's k nearest other rows of ``x``."""
  return NearestNeighbors(n_neighbors=k + 1).fit(x).kneighbors(x, return_distance=False)[:, 1:]


def knn_test(
  x: np.ndarray, labels: np.ndarray, k: int, permutations: int, rng: np.random.Generator
) -> dict[str, float]:
  """Schilling's kNN two-sample statistic of the 0/1 ``labels`` in space ``x``, with a label
  permutation p-value (one-sided: more same-group neighbours than chance) and a bootstrap 95%
  interval over points."""
  neighbours = neighbours_of(x, k)
  per_point = knn_same_fraction(neighbours, labels)
  stat = float(per_point.mean())
  null = np.array(
    [knn_same_fraction(neighbours, rng.permutation(labels)).mean() for _ in range(permutations)]
  )
  boot = np.array(
    [per_point[rng.integers(0, len(per_point), len(per_point))].mean() for _ in range(200)]
  )
  return dict(
    stat=stat,
    ci_lo=float(np.quantile(boot, 0.025)),
    ci_hi=float(np.quantile(boot, 0.975)),
    group0=float(per_point[labels == 0].mean()),
    group1=float(per_point[labels == 1].mean()),
    null_mean=float(null.mean()),
    null_hi=float(np.quantile(null, 0.975)),
    p=float((1 + np.sum(null >= stat)) / (1 + permutations)),
    n0=int(np.sum(labels == 0)),
    n1=int(np.sum(labels == 1)),
  )


def grid_coverage(
  y: np.ndarray,
  labels: np.ndarray,
  edges: tuple[np.ndarray, np.ndarray],
  permutations: int,
  rng: np.random.Generator,
) -> dict[str, float]:
  """Cells of the grid ``edges`` over the embedding ``y`` occupied by group 0 and group 1 (share
  of the cells either occupies), and a label-permutation p-value for |share1 - share0|."""

  def shares(lab):
    occ = [np.histogram2d(*y[lab == g].T, bins=edges)[0] > 0 for g in (0, 1)]
    union = np.sum(occ[0] | occ[1])
    return (
      np.sum(occ[0]) / union,
      np.sum(occ[1]) / union,
      np.sum(occ[0] & ~occ[1]) / union,
      np.sum(occ[1] & ~occ[0]) / union,
      int(union),
    )

  s0, s1, only0, only1, union = shares(labels)
  null = np.array(
    [abs(np.subtract(*shares(rng.permutation(labels))[:2])) for _ in range(permutations)]
  )
  return dict(
    share0=float(s0),
    share1=float(s1),
    only0=float(only0),
    only1=float(only1),
    cells=union,
    p=float((1 + np.sum(null >= abs(s1 - s0))) / (1 + permutations)),
  )


def pair_separation(x: dict[int, np.ndarray], k: int) -> np.ndarray:
  """s[a, b]: Schilling's kNN statistic of runs a and b alone (each run's rows ``x[a]``, the
  same number per run): the mean fraction of a point's k nearest neighbours, in the union of
  the two runs' rows, that come from its own run. 0.5: the two runs' data are mixed; 1: apart."""
  runs = sorted(x)
  s = np.full((len(runs), len(runs)), np.nan)
  for i, a in enumerate(runs):
    for j in range(i + 1, len(runs)):
      b = runs[j]
      labels = np.repeat([0, 1], [len(x[a]), len(x[b])])
      neighbours = neighbours_of(np.concatenate([x[a], x[b]]), k)
      s[i, j] = s[j, i] = knn_same_fraction(neighbours, labels).mean()
  return s


def separation_test(s: np.ndarray, seeds: int) -> dict[str, Any]:
  """Runs as the unit: are a Base run and a TAP-Self run of different seeds further apart than
  two runs of one method? ``s`` is ``pair_separation`` over 2 x ``seeds`` runs, Base's seeds
  first. T = (mean s over cross-method pairs of different seeds) - (mean s over same-method pairs
  of different seeds). Exact p (one-sided, T larger) over the 2^seeds relabelings that swap the
  two runs of a seed (exchangeable under no effect of the method: they share the seed's initial
  networks and random-phase actions); same-seed pairs enter neither mean."""

  seed = np.tile(np.arange(seeds), 2)
  i, j = np.triu_indices(2 * seeds, 1)
  other = seed[i] != seed[j]

  def means(swap: np.ndarray) -> tuple[float, float]:
    """(cross-method, same-method) mean s over pairs of different seeds, after ``swap``."""
    method = np.concatenate([swap, 1 - swap])  # run r's method after the relabeling
    cross = other & (method[i] != method[j])
    same = other & (method[i] == method[j])
    return float(s[i[cross], j[cross]].mean()), float(s[i[same], j[same]].mean())

  cross_mean, same_mean = means(np.zeros(seeds, int))
  observed = cross_mean - same_mean
  null = np.array(
    [np.subtract(*means(np.array([(m >> b) & 1 for b in range(seeds)]))) for m in range(2**seeds)]
  )
  return dict(
    t=observed,
    p=float(np.mean(null >= observed - 1e-12)),
    smallest_p=float(np.mean(null >= null.max() - 1e-12)),
    relabelings=int(2**seeds),
    cross_mean=cross_mean,
    same_method_mean=same_mean,
    same_seed=[float(s[k, seeds + k]) for k in range(seeds)],
  )


def run_level(
  data: dict[str, dict[str, Any]],
  start: int,
  center: np.ndarray,
  scale: np.ndarray,
  y: np.ndarray,
  variant: np.ndarray,
  seed: np.ndarray,
  policy: np.ndarray,
  edges: tuple[np.ndarray, np.ndarray],
  args: argparse.Namespace,
  rng: np.random.Generator,
) -> dict[str, Any]:
  """The run-level tests registered in README.md ("Runs as the unit"), on policy-phase rows,
  seed i of Base paired with seed i of TAP-Self. Per run: M1 the mean reward of all its rows;
  M2 the share of its rows at or below the 10th percentile of all runs' rows pooled; M3 the
  separation test (``separation_test`` on ``--run-rows`` rows per run in the map's standardised
  feature space); M4 the cells of the map's grid occupied by ``n`` of its rows in the embedded
  sample (``n``: the fewest any run has there). Wilcoxon signed-rank on the pairs for M1, M2 and
  M4; Holm over the four p's. One-sided, in the paper's direction: TAP-Self has the higher
  reward (M1), less of its data in low reward (M2), is further from Base than runs of one
  method are from each other (M3), and occupies more cells (M4)."""
  seeds = len(np.unique(data["base"]["seed"]))
  phase = {v: data[v]["order"] >= start for v in VARIANTS}
  reward = {v: data[v]["reward"][phase[v]] for v in VARIANTS}
  member = {v: data[v]["seed"][phase[v]] for v in VARIANTS}
  low = float(np.quantile(np.concatenate([reward[v] for v in VARIANTS]), 0.1))
  per_run = {
    "M1 mean reward": {
      v: [reward[v][member[v] == i].mean() for i in range(seeds)] for v in VARIANTS
    },
    "M2 share at or below the pooled 10th percentile": {
      v: [np.mean(reward[v][member[v] == i] <= low) for i in range(seeds)] for v in VARIANTS
    },
  }
  n_cells = min(
    int(np.sum(policy & (variant == k) & (seed == i))) for k in (0, 1) for i in range(seeds)
  )
  feats, cells = {}, {v: [] for v in VARIANTS}
  for k, v in enumerate(VARIANTS):
    d = data[v]
    for i in range(seeds):
      idx = np.flatnonzero((d["seed"] == i) & phase[v])
      idx = np.sort(rng.choice(idx, size=min(args.run_rows, len(idx)), replace=False))
      x = np.concatenate([d["obs"][idx], d["action"][idx], d["reward"][idx, None]], axis=1)
      feats[k * seeds + i] = (x.astype(np.float64) - center) / scale
      pts = y[np.flatnonzero(policy & (variant == k) & (seed == i))]
      pts = pts[rng.choice(len(pts), size=n_cells, replace=False)]
      cells[v].append(int(np.sum(np.histogram2d(*pts.T, bins=edges)[0] > 0)))
  per_run["M4 grid cells occupied"] = cells
  n_run = min(len(x) for x in feats.values())
  out: dict[str, Any] = dict(
    seeds=seeds,
    low_reward=low,
    rows_per_run_m3=n_run,
    rows_per_run_m4=n_cells,
    smallest_p_wilcoxon=stats.smallest_p(seeds, alternative="greater"),
  )
  for name, values in per_run.items():
    base, tap = (np.asarray(values[v], float) for v in VARIANTS)
    lower = name.startswith("M2")  # the paper's direction: TAP-Self lower
    a, b = (tap, base) if lower else (base, tap)  # b larger is the claimed direction
    out[name] = dict(
      base=base.tolist(),
      tap_self=tap.tolist(),
      claimed="TAP-Self lower" if lower else "TAP-Self higher",
      **stats.difference(base, tap, pair=True),  # TAP-Self - Base
      p=stats.rank_test(a, b, pair=True, alternative="greater"),
    )
  out["M3 separation"] = separation_test(
    pair_separation({r: x[:n_run] for r, x in feats.items()}, args.k), seeds
  )
  names = [n for n in out if n[:2] in ("M1", "M2", "M3", "M4")]
  for name, adjusted in zip(names, stats.holm([out[n]["p"] for n in names]), strict=True):
    out[name]["holm_p"] = adjusted
  return out


def print_run_level(task: str, r: dict[str, Any]) -> None:
  print(
    f"runs as the unit ({task}, {r['seeds']} seed pairs, policy phase; the smallest one-sided "
    f"Wilcoxon p is {r['smallest_p_wilcoxon']:.3g}, the separation test's "
    f"{r['M3 separation']['smallest_p']:.3g}):"
  )
  for name in (n for n in r if n[:2] in ("M1", "M2", "M4")):
    m = r[name]
    print(
      f"  {name} ({m['claimed']} claimed): Base mean {np.mean(m['base']):.4g}, TAP-Self "
      f"{np.mean(m['tap_self']):.4g}; paired TAP-Self - Base {m['diff']:.4g} [95% CI "
      f"{m['lo']:.4g}, {m['hi']:.4g}], Wilcoxon p {m['p']:.3g}, Holm p {m['holm_p']:.3g}"
    )
  m = r["M3 separation"]
  print(
    f"  M3 separation: cross-method pairs {m['cross_mean']:.3f}, same-method pairs "
    f"{m['same_method_mean']:.3f} (T {m['t']:.4f}), exact p {m['p']:.3g} over "
    f"{m['relabelings']} relabelings, Holm p {m['holm_p']:.3g}; same-seed pairs "
    f"{np.round(m['same_seed'], 3).tolist()}"
  )
  print(
    f"  (M2's level: reward {r['low_reward']:.4g}; M3: {r['rows_per_run_m3']} rows per run; "
    f"M4: {r['rows_per_run_m4']} rows per run)"
  )


def plot(task, y, variant, reward, policy, out_path, gridsize, meta):
  """Row 1: all sampled rows; row 2: the policy phase only. Columns: Base density, TAP-Self
  density (same axes and colour scale per row), and the mean reward per hexagon (row 1) or the
  log ratio of TAP-Self to Base counts per hexagon (row 2)."""
  pad = 0.02 * (y.max(0) - y.min(0))
  lo, hi = y.min(0) - pad, y.max(0) + pad
  extent = (lo[0], hi[0], lo[1], hi[1])
  fig = Figure(figsize=(13.5, 8.6), layout="constrained")
  axes = fig.subplots(2, 3)
  for ax in axes.flat:
    ax.set(xlim=extent[:2], ylim=extent[2:], xticks=[], yticks=[], facecolor="#e8e8e8")
  for row, keep in enumerate((np.ones_like(policy), policy)):
    phase = "all sampled rows" if row == 0 else "policy phase only"
    hexes = []
    for v, name in enumerate(VARIANTS):
      sel = keep & (variant == v)
      ax = axes[row, v]
      hexes.append(
        ax.hexbin(*y[sel].T, gridsize=gridsize, extent=extent, mincnt=1, cmap="viridis", lw=0)
      )
      ax.set_title(f"{LABEL[name]}: {phase} (n={sel.sum()})")
    top = max(h.get_array().max() for h in hexes)
    for h in hexes:
      h.set_norm(LogNorm(1, top))
    fig.colorbar(hexes[-1], ax=axes[row, :2], label="samples per hexagon", shrink=0.85)
    ax = axes[row, 2]
    common = dict(gridsize=gridsize // 2, extent=extent, mincnt=1, lw=0)
    if row == 0:
      hb = ax.hexbin(*y.T, C=reward, reduce_C_function=np.mean, cmap="plasma", **common)
      ax.set_title("both variants: mean reward r_t per hexagon")
      fig.colorbar(hb, ax=ax, label="reward", shrink=0.85)
    else:
      # log((TAP + 1) / (Base + 1)) of the counts per hexagon: a reduce over both groups' points.
      hb = ax.hexbin(
        *y[policy].T,
        C=(variant[policy] == 1).astype(np.float64),
        reduce_C_function=lambda w: np.log((np.sum(w) + 1) / (len(w) - np.sum(w) + 1)),
        cmap="RdBu_r",
        vmin=-3,
        vmax=3,
        **common,
      )
      ax.set_title("policy phase: log((TAP+1)/(Base+1)) per hexagon")
      fig.colorbar(hb, ax=ax, label="red: more TAP-Self, blue: more Base", shrink=0.85)
  fig.suptitle(
    f"{task}: joint t-SNE of (state, action, reward) replay samples at step {meta['step']} "
    f"({meta['seeds']} seed(s), {meta['budget']:.1%} of the paper's budget)"
  )
  fig.savefig(out_path, dpi=60)


def analyse(task: str, args: argparse.Namespace) -> dict[str, Any]:
  """Map and statistics of ``task``'s runs: RUNS/TASK-VARIANT, or ``--dirs`` (then ``task``
  is only a name: the task is the runs')."""
  t0 = time.perf_counter()
  runs = {v: args.runs / f"{task}-{v}" for v in VARIANTS}
  if args.dirs:
    runs = dict(zip(VARIANTS, args.dirs, strict=True))
  data = {v: load_buffer(runs[v]) for v in VARIANTS}
  base, tap = data["base"], data["tap-self"]
  cb, ct = base["config"], tap["config"]
  for field in ("task", "algo", "seed", "seeds", "steps", "start_steps", "buffer_size"):
    if getattr(cb, field) != getattr(ct, field):
      raise SystemExit(
        f"{task}: the runs differ in {field}: {getattr(cb, field)} vs {getattr(ct, field)}"
      )
  if base["step"] != tap["step"]:
    raise SystemExit(f"{task}: checkpoints at different steps: {base['step']} vs {tap['step']}")
  start = cb.start_steps
  # Rows at the same (seed, write position) of the random phase: bit-identical in both buffers?
  same_shape = base["obs"].shape == tap["obs"].shape
  rand = base["order"] < start
  identical = same_shape and all(
    np.array_equal(base[k][rand].view(np.int32), tap[k][rand].view(np.int32))
    for k in ("obs", "action", "reward")
  )
  identical_policy = float(
    np.mean(np.all(base["obs"][~rand] == tap["obs"][~rand], axis=1)) if same_shape else np.nan
  )
  t_load = time.perf_counter() - t0
  print(
    f"\n== {task}: step {base['step']}, {cb.seeds} seed(s), {len(base['reward'])} filled rows per "
    f"variant; random-phase rows (first {start}) bit-identical between variants: {identical}; "
    f"policy-phase rows with equal obs: {identical_policy:.4f}; nan_resets base "
    f"{base['nan_resets']} tap-self {tap['nan_resets']} (restored in {t_load:.1f} s)"
  )

  rng = np.random.default_rng(args.seed)
  picks = {}
  for v in VARIANTS:
    n = len(data[v]["reward"])
    picks[v] = np.sort(rng.choice(n, size=min(args.samples, n), replace=False))
  feats = []
  variant, seed, reward, policy = [], [], [], []
  for i, v in enumerate(VARIANTS):
    d, idx = data[v], picks[v]
    feats.append(np.concatenate([d["obs"][idx], d["action"][idx], d["reward"][idx, None]], axis=1))
    variant.append(np.full(len(idx), i))
    seed.append(d["seed"][idx])
    reward.append(d["reward"][idx])
    policy.append(d["order"][idx] >= start)
  x = np.concatenate(feats).astype(np.float64)
  variant, seed = np.concatenate(variant), np.concatenate(seed)
  reward, policy = np.concatenate(reward), np.concatenate(policy)
  center, sd = x.mean(0), x.std(0)
  scale = np.where(sd > 0, sd, 1.0)
  x = (x - center) / scale
  print(
    f"features: {x.shape[1]} (obs {base['obs'].shape[1]}, action {base['action'].shape[1]}, "
    f"1 reward); samples per variant: {[len(picks[v]) for v in VARIANTS]}"
  )

  t1 = time.perf_counter()
  cache = args.runs / f"embedding_{task}.npz"  # git-ignored; --reuse redraws without t-SNE
  if args.reuse and cache.exists() and np.load(cache)["y"].shape[0] == len(x):
    y, reused = np.load(cache)["y"], True
    print(f"embedding reused from {cache}")
  else:
    tsne = TSNE(perplexity=args.perplexity, n_jobs=args.jobs, random_state=args.seed)
    y, reused = np.asarray(tsne.fit(x)), False
    np.savez_compressed(cache, y=y)
    print(f"openTSNE of {len(x)} points: {time.perf_counter() - t1:.1f} s")
  t_tsne = time.perf_counter() - t1

  edges = tuple(np.linspace(y[:, d].min(), y[:, d].max(), args.grid + 1) for d in range(2))
  rows = []
  coverage = {}
  for phase, keep in (("all", np.ones_like(policy)), ("policy", policy)):
    comparisons = [("base vs tap-self", keep, variant)]
    if cb.seeds > 1:
      for i, v in enumerate(VARIANTS):
        comparisons.append((f"{v}: seed 0 vs seed 1", keep & (variant == i) & (seed <= 1), seed))
    for name, sel, lab in comparisons:
      for space, z in (("embedding", y), ("features", x)):
        r = knn_test(z[sel], lab[sel], args.k, args.permutations, rng)
        rows.append(dict(task=task, phase=phase, comparison=name, space=space, k=args.k, **r))
        print(
          f"kNN k={args.k} {phase:6s} {name:24s} {space:9s}: same-group {r['stat']:.3f} "
          f"[95% CI {r['ci_lo']:.3f}, {r['ci_hi']:.3f}] (group0 {r['group0']:.3f}, group1 "
          f"{r['group1']:.3f}; null mean {r['null_mean']:.3f}, null 97.5% {r['null_hi']:.3f}, "
          f"p={r['p']:.3g}; n={r['n0']}+{r['n1']})"
        )
    c = grid_coverage(y[keep], variant[keep], edges, args.permutations, rng)
    coverage[phase] = c
    print(
      f"grid {args.grid}x{args.grid} {phase:6s}: of {c['cells']} occupied cells, Base "
      f"{c['share0']:.3f}, TAP-Self {c['share1']:.3f}; only Base {c['only0']:.3f}, only "
      f"TAP-Self {c['only1']:.3f} (permutation p={c['p']:.3g} for the difference)"
    )
  units = None
  if cb.seeds > 1:  # after the row-level statistics, so that their random draws stay as they were
    units = run_level(data, start, center, scale, y, variant, seed, policy, edges, args, rng)
    print_run_level(task, units)
  rewards = {}
  for i, v in enumerate(VARIANTS):
    for phase, keep in (("all", np.ones_like(policy)), ("policy", policy)):
      r = reward[keep & (variant == i)]
      rewards[f"{v}/{phase}"] = dict(
        mean=float(r.mean()),
        q10=float(np.quantile(r, 0.1)),
        q50=float(np.median(r)),
        q90=float(np.quantile(r, 0.9)),
        n=int(len(r)),
      )
      print(
        f"reward {v:8s} {phase:6s}: mean {r.mean():.3f}, q10 {np.quantile(r, 0.1):.3f}, "
        f"median {np.median(r):.3f}, q90 {np.quantile(r, 0.9):.3f} (n={len(r)})"
      )
  budget = base["step"] / PAPER_STEPS.get(cb.task, np.nan)
  meta = dict(step=base["step"], seeds=cb.seeds, budget=budget)
  png = args.out / f"fig4_{task}.png"
  plot(task, y, variant, reward, policy, png, args.hexes, meta)
  print(
    f"wrote {png} ({png.stat().st_size / 1e3:.0f} kB); {task} took {time.perf_counter() - t0:.1f} s"
  )
  return dict(
    task=task,
    step=int(base["step"]),
    seeds=int(cb.seeds),
    paper_steps=PAPER_STEPS.get(cb.task),
    budget_fraction=float(budget),
    start_steps=int(start),
    filled_rows_per_variant=int(len(base["reward"])),
    samples_per_variant={v: int(len(picks[v])) for v in VARIANTS},
    random_phase_bit_identical=bool(identical),
    policy_phase_equal_obs_fraction=identical_policy,
    nan_resets={v: data[v]["nan_resets"] for v in VARIANTS},
    features=int(x.shape[1]),
    tsne=dict(
      perplexity=args.perplexity,
      random_state=args.seed,
      seconds=None if reused else round(t_tsne, 1),
    ),
    grid=args.grid,
    coverage=coverage,
    reward=rewards,
    knn=rows,
    run_level=units,
  )


def main() -> None:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("tasks", nargs="*", default=["cartpole_balance", "humanoid_walk"])
  p.add_argument("--runs", type=Path, default=HERE / "runs", help="holds TASK-base, TASK-tap-self")
  p.add_argument("--out", type=Path, default=HERE, help="where the PNGs and summary go")
  p.add_argument("--samples", type=int, default=20000, help="rows per variant (paper: 1e6)")
  p.add_argument("--seed", type=int, default=0, help="numpy sampling seed and t-SNE random_state")
  p.add_argument("--perplexity", type=float, default=30.0)
  p.add_argument("--jobs", type=int, default=1, help="openTSNE threads")
  p.add_argument("--k", type=int, default=15, help="neighbours of the kNN statistic")
  p.add_argument("--permutations", type=int, default=200)
  p.add_argument("--grid", type=int, default=40, help="G of the G x G coverage grid")
  p.add_argument("--hexes", type=int, default=40, help="hexbin grid size of the density panels")
  p.add_argument("--reuse", action="store_true", help="reuse RUNS/embedding_TASK.npz if present")
  p.add_argument(
    "--run-rows", type=int, default=5000, help="policy-phase rows per run of the separation test"
  )
  p.add_argument(
    "--dirs",
    nargs=2,
    type=Path,
    metavar=("BASE", "TAP_SELF"),
    help="the two run directories (instead of RUNS/TASK-VARIANT); TASK names the outputs",
  )
  args = p.parse_args()
  if args.dirs and len(args.tasks) != 1:
    p.error(f"--dirs takes one name for its outputs (e.g. humanoid_walk_c1), got {args.tasks}")
  results = [analyse(task, args) for task in args.tasks]
  path = args.out / "summary.json"
  old = json.loads(path.read_text()) if path.exists() else {}
  old.update({r["task"]: r for r in results})
  path.write_text(json.dumps(old, indent=1) + "\n")
  print(f"wrote {path}")


if __name__ == "__main__":
  main()
