"""``tapjax report RUN_DIR... [--out DIR] [--threshold T] [--baseline NAME]``: the statistics of
training runs, as a Markdown table and PNGs.

Each RUN_DIR is a run directory (one with an ``evals.csv``), a directory of them (a ``--sweep``
run's grid points), or an experiment folder with a ``runs/`` subdirectory; each run is one
variant, named after its directory. A directory with no ``config.json`` whose subdirectories
are runs of one config over disjoint seeds (``--seed S --seeds N`` each, so a long variant can
be trained in parts), each named ``seeds-A-B``, is one variant of all their seeds: seed i has
the same keys, initial networks and evaluation states in any part. Variants are grouped by
task. Per task, over the evaluation steps every variant shares (the common range, so that no
variant's AUC covers more steps than another's), each variant's seeds give three per-seed
metrics:

- final: the evaluation return at the last common step;
- AUC: the trapezoid mean evaluation return over the common range;
- steps to T: the step where the return first reaches T and holds it at the next evaluation,
  interpolated between evaluations; a seed that never does is censored one evaluation interval
  past the range (``tapjax.stats.steps_to_threshold``); how many seeds reached it is shown.

Each metric is given as mean and IQM with 95% stratified-bootstrap intervals (50,000
resamples), and against the baseline variant of the same task as the probability of
improvement, the difference with its bootstrap interval and a two-sided test: paired (Wilcoxon
signed-rank; P(improvement) the fraction of seed pairs the variant wins) where the two runs'
seeds share initial networks and evaluation states (same task, algorithm, first seed, network
sizes and random start steps), unpaired (Mann-Whitney U; rliable's P(improvement)) otherwise;
the p-values of the whole report are Holm-corrected together (``--no-holm``: not). Across
several tasks: the IQM of the final return normalised by the task's largest return
(``tasks.return_range``: the episode length on a Control Suite task, whose rewards lie in
[0, 1]) with stratified bootstrap over tasks, and performance profiles.

``tapjax report --ledger FILE [--out RESULTS.md]`` reports a claims ledger instead
(``load_ledger``; experiments/claims/README.md): each claim names its two runs, seeds, budget,
metrics and tests; every registered test that can reach 5% is corrected in one Holm family, and
each claim gets a verdict by the rules of ``VERDICT_RULES``; a claim whose runs are missing or
short is planned or running, and shows no result.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from tapjax import plotting, rundir, stats
from tapjax.config import read_saved
from tapjax.errors import TapjaxError, check_out_dir
from tapjax.presets import paper_budget
from tapjax.tasks import file_safe, return_range

# Config fields that fix a seed's initial networks, random start-up actions and evaluation
# states: runs that agree on them are compared seed by seed.
PAIRING_FIELDS = (
  "task",
  "algo",
  "seed",
  "hidden",
  "start_steps",
  "eval_episodes",
  "episode_length",
)
METRICS = ("final", "auc", "steps")
OUTPUTS = ("results.md", "results.json")
NO_HOLM = ["--no-holm"]
HOLM_ELSEWHERE = (
  "the claims ledger (experiments/claims/claims.toml) corrects every test it registers together, "
  "one Holm family, and gives the verdicts (experiments/RESULTS.md)"
)


@dataclasses.dataclass
class Variant:
  label: str
  path: Path
  config: dict[str, Any]
  rows: list[dict[str, Any]]
  parts: list[Path] = dataclasses.field(default_factory=list)  # run dirs; [path] if one

  def __post_init__(self):
    self.parts = self.parts or [self.path]

  @property
  def task(self) -> str:
    return self.config["task"]


# Config fields in which the parts of a variant trained in parts may differ.
PART_FIELDS = ("seed", "seeds", "out")


def _is_run(d: Path) -> bool:
  return (d / rundir.EVALS).exists()


def _parts(d: Path) -> list[Path]:
  """The runs of a variant trained in parts: ``d`` has no config.json (a sweep's directory has
  one) and its subdirectories are runs named ``seeds-A-B``."""
  if not d.is_dir() or _is_run(d) or (d / rundir.CONFIG).exists():
    return []
  runs = sorted(p for p in d.iterdir() if _is_run(p))
  return runs if runs and all(p.name.startswith("seeds-") for p in runs) else []


def _run_dirs(path: Path) -> list[Path]:
  if _is_run(path) or _parts(path):
    return [path]
  for where in (path, path / "runs"):
    found = where.is_dir() and sorted(d for d in where.iterdir() if _is_run(d) or _parts(d))
    if found:
      return found
  raise TapjaxError(
    f"{path} holds no evals.csv, nor do its subdirectories or {path / 'runs'}: pass run "
    "directories written by tapjax train (or folders of them)"
  )


def _config(d: Path) -> dict[str, Any]:
  if not (d / rundir.CONFIG).exists():
    raise TapjaxError(f"{d} has an evals.csv but no config.json: not a tapjax run directory")
  return read_saved(json.loads((d / rundir.CONFIG).read_text()))


def _load_variant(d: Path) -> Variant:
  parts = _parts(d) or [d]
  configs, rows = [_config(p) for p in parts], [rundir.read_csv(p / rundir.EVALS) for p in parts]
  for p, r in zip(parts, rows, strict=True):
    if not r:
      raise TapjaxError(f"{p / 'evals.csv'} holds no evaluations yet")
  if len(parts) == 1:  # a run, or a variant with one part so far
    return Variant(d.name, d, configs[0], rows[0], parts)
  same = [{k: v for k, v in c.items() if k not in PART_FIELDS} for c in configs]
  if any(c != same[0] for c in same):
    diff = sorted({k for c in same for k in c if c.get(k) != same[0].get(k)})
    raise TapjaxError(
      f"{d}: its parts {', '.join(p.name for p in parts)} differ in {', '.join(diff)}; the "
      f"parts of one variant may differ only in {', '.join(PART_FIELDS)}"
    )
  seeds = [stats.seeds_of(r) for r in rows]
  if len({i for s in seeds for i in s}) < sum(map(len, seeds)):
    raise TapjaxError(f"{d}: its parts {', '.join(p.name for p in parts)} share seeds")
  first = min(c["seed"] for c in configs)
  config = configs[0] | {"seed": first, "seeds": sum(map(len, seeds)), "out": str(d)}
  return Variant(d.name, d, config, [x for r in rows for x in r], parts)


def load(paths: list[str | Path]) -> list[Variant]:
  """The variants under ``paths`` (see the module docstring), named after their directories;
  two of one task with one name are told apart by the folder above their ``runs/``."""
  dirs = [d for p in paths for d in _run_dirs(Path(p))]
  if len(set(dirs)) < len(dirs):
    raise TapjaxError("a run directory was given twice: " + ", ".join(map(str, dirs)))
  out = [_load_variant(d) for d in dirs]
  for v in out:  # one name twice in a task: the folder above runs/ tells them apart
    if sum(w.label.split("/")[-1] == v.label and w.task == v.task for w in out) > 1:
      parent = v.path.parent.parent if v.path.parent.name == "runs" else v.path.parent
      v.label = f"{parent.name}/{v.label}"
  labels = [(v.task, v.label) for v in out]
  if len(set(labels)) < len(labels):
    raise TapjaxError(f"two runs of one task share a name even with their folder: {labels}")
  return out


def paired(a: Variant, b: Variant) -> bool:
  return all(a.config.get(k) == b.config.get(k) for k in PAIRING_FIELDS)


def _common(variants: list[Variant]) -> tuple[list[int], list[int]]:
  """The evaluation steps and seeds that every variant of one task has."""
  grids = [stats.common_steps(v.rows) for v in variants]
  steps = sorted(set.intersection(*map(set, grids)))
  seeds = [stats.seeds_of(v.rows) for v in variants]
  if len(steps) < 2:
    raise TapjaxError(
      f"the runs of task {variants[0].task} share fewer than two evaluation steps "
      f"({', '.join(f'{v.label}: {g}' for v, g in zip(variants, grids, strict=True))})"
    )
  return steps, seeds


def task_table(
  variants: list[Variant], threshold: float, baseline: str, reps: int
) -> dict[str, Any]:
  """Everything the report prints for one task's variants."""
  steps, seeds = _common(variants)
  per_metric = {}
  for v, s in zip(variants, seeds, strict=True):
    x = stats.per_seed(v.rows, steps, s)
    to_t, reached = stats.steps_to_threshold(x, steps, threshold)
    per_metric[v.label] = {"final": x[:, -1], "auc": stats.auc(x, steps), "steps": to_t}
    per_metric[v.label] |= {"reached": int(reached.sum()), "seed_ids": s}
  rows = {}
  for v in variants:
    m = per_metric[v.label]
    rows[v.label] = {
      "seeds": len(m["final"]),
      "last_step": max(r["step"] for r in v.rows),
      "reached": m["reached"],
      **{k: stats.mean_iqm(m[k], reps) for k in METRICS},
    }
  base = next((v for v in variants if v.label == baseline), None)
  tests = []
  if base is not None:
    for v in variants:
      if v is base:
        continue
      mb, mv = per_metric[base.label], per_metric[v.label]
      shared = sorted(set(mb["seed_ids"]) & set(mv["seed_ids"]))
      pair = paired(base, v) and len(shared) >= 2  # on the seeds both have
      ib = [mb["seed_ids"].index(i) for i in shared] if pair else slice(None)
      iv = [mv["seed_ids"].index(i) for i in shared] if pair else slice(None)
      for k in METRICS:
        a, b = mb[k][ib], mv[k][iv]
        tests.append(
          {
            "variant": v.label,
            "metric": k,
            "paired": pair,
            "seeds": f"{len(a)} paired" if pair else f"{len(b)} vs {len(a)}",
            "min_p": stats.smallest_p(len(a), None if pair else len(b)),
            **compare(a, b, pair, reps, better_low=k == "steps"),
          }
        )
  return {"steps": steps, "per_metric": per_metric, "rows": rows, "tests": tests}


def compare(
  a: np.ndarray,
  b: np.ndarray,
  pair: bool,
  reps: int,
  better_low: bool = False,
  alternative: str = "two-sided",
  seed: int = 0,
) -> dict[str, Any]:
  """Variant b against baseline a, one per-seed metric: the difference b - a in means with its
  bootstrap interval, P(improvement) (paired where the seeds are; ``better_low``: fewer is
  better, as for steps to a threshold) and the rank test's p (paired Wilcoxon or Mann-Whitney;
  ``alternative`` "greater": b better)."""
  sign = -1.0 if better_low else 1.0
  imp = (
    stats.paired_improvement(sign * a, sign * b, reps, seed)
    if pair
    else stats.improvement(sign * b, sign * a, reps, seed)
  )
  p = stats.rank_test(sign * a, sign * b, pair, alternative)
  return {**stats.difference(a, b, pair, reps, seed), "p": p, "improvement": imp}


def _budget(config: dict[str, Any], last: int) -> str:
  paper = paper_budget(config["task"])
  if paper is None:
    return f"{_k(last)} steps"
  paper_steps = f"{paper.steps:.0e}".replace("e+0", "e")
  return f"{_k(last)} steps = {100 * last / paper.steps:.3g}% of the paper's {paper_steps}"


def _k(step: float) -> str:
  return f"{step / 1000:.1f}k" if step % 1000 else f"{step / 1000:.0f}k"


def _est(e: dict[str, float], key: str, fmt=lambda x: f"{x:.0f}") -> str:
  return f"{fmt(e[key])} [{fmt(e[key + '_lo'])}, {fmt(e[key + '_hi'])}]"


def markdown(
  command: str,
  tasks: dict[str, list[Variant]],
  tables: dict,
  threshold: float,
  baseline: str,
  reps: int,
  holm: bool = True,
) -> list[str]:
  lines = [
    "# Report",
    "",
    f"Regenerate: `{command}`",
    "",
    f"Every interval is a 95% percentile bootstrap over seeds, {reps:,} resamples (rliable's "
    "stratified bootstrap, its draws); "
    "IQM = interquartile mean. Over the steps all variants of a task share: *final* = the "
    "return at the last of them, *AUC* = the trapezoid mean return over them, *steps to "
    f"{threshold:g}* = where the return first reaches {threshold:g} and holds it at the next "
    "evaluation, interpolated between evaluations; a seed that never does is censored one "
    "evaluation interval past the range (*reached* counts the others).",
  ]
  all_tests = [t for table in tables.values() for t in table["tests"]]
  for task, variants in tasks.items():
    table = tables[task]
    steps = table["steps"]
    c = variants[0].config
    algos = ", ".join(sorted({v.config["algo"] for v in variants}))
    lines += [
      "",
      f"## {task}, {algos}: steps {_k(steps[0])}-{_k(steps[-1])} ({_budget(c, steps[-1])})",
      "",
      "Mean evaluation return over seeds [95% bootstrap CI], per evaluation step:",
      "",
      "| step | "
      + " | ".join(f"{v.label} ({table['rows'][v.label]['seeds']})" for v in variants)
      + " |",
      "|---:|" + "---:|" * len(variants),
    ]
    bands = table["bands"]
    all_steps = sorted(set().union(*(set(b[0].tolist()) for b in bands.values())))
    for s in all_steps:
      cells = []
      for v in variants:
        st, mean, lo, hi = bands[v.label]
        idx = np.flatnonzero(st == s)
        cells.append(f"{mean[idx[0]]:.0f} [{lo[idx[0]]:.0f}, {hi[idx[0]]:.0f}]" if len(idx) else "")
      lines.append(f"| {_k(s)} | " + " | ".join(cells) + " |")
    lines += [
      "",
      f"| variant | seeds | last step | final mean | final IQM | AUC mean | AUC IQM | "
      f"steps to {threshold:g}, mean | IQM | reached |",
      "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for v in variants:
      r = table["rows"][v.label]
      lines.append(
        f"| {v.label} | {r['seeds']} | {_k(r['last_step'])} | {_est(r['final'], 'mean')} | "
        f"{_est(r['final'], 'iqm')} | {_est(r['auc'], 'mean')} | {_est(r['auc'], 'iqm')} | "
        f"{_est(r['steps'], 'mean', _k)} | {_est(r['steps'], 'iqm', _k)} | "
        f"{r['reached']}/{r['seeds']} |"
      )
    if len(variants) > 1 and not any(v.label == baseline for v in variants):
      lines += ["", f"No run of this task is named {baseline}: nothing is tested against it."]
    if table["tests"]:
      corrected = (
        f"Holm = p corrected over every test in this report ({len(all_tests)})"
        if holm
        else f"p is not corrected here: {HOLM_ELSEWHERE}"
      )
      lines += [
        "",
        f"Against {baseline} (fewer steps to {threshold:g} is better): P(improvement) [95% CI] "
        f"= on paired seeds, the fraction of pairs in which the variant's seed beats {baseline}'s "
        "(ties count half), bootstrapped over the pairs; on unpaired ones (rliable's), the "
        f"probability that a random seed of the variant beats a random one of {baseline}; "
        f"difference = variant - {baseline} in means [95% CI]; p = two-sided Wilcoxon "
        f"signed-rank (paired seeds) or Mann-Whitney U (unpaired); {corrected}. Steps to "
        f"{threshold:g}: {stats.CENSORING}.",
        "",
        "| variant | metric | P(improvement) | difference | seeds | p |"
        + (" Holm p |" if holm else ""),
        "|---|---|---:|---:|---|---:|" + ("---:|" if holm else ""),
      ]
    for t in table["tests"]:
      fmt = _k if t["metric"] == "steps" else (lambda x: f"{x:.0f}")
      imp = t["improvement"]
      lines.append(
        f"| {t['variant']} | {t['metric']} | {imp['p']:.2f} [{imp['lo']:.2f}, {imp['hi']:.2f}]"
        f"{'' if imp['paired'] else ' (unpaired)'} | "
        f"{fmt(t['diff'])} [{fmt(t['lo'])}, {fmt(t['hi'])}] | {t['seeds']} | {t['p']:.3g} |"
        + (f" {t['holm_p']:.3g} |" if holm else "")
      )
    lines += _support_lines(variants)
  return lines


def _support_lines(variants: list[Variant]) -> list[str]:
  """D4PG: the probability mass of the projected targets outside [v_min, v_max]."""
  clipped = {}
  for v in variants:
    rows = [r for p in v.parts for r in rundir.read_csv(p / rundir.METRICS)]
    rows = [r for r in rows if not math.isnan(r.get("clipped_low", math.nan))]  # trained chunks
    if rows:
      clipped[v.label] = (v, rows)
  if not clipped:
    return []
  lines = [
    "",
    "D4PG support: probability mass of the projected targets below v_min / above v_max, per "
    "1000-step chunk mean over the batch (metrics.csv), over all training chunks and seeds; "
    "and the largest chunk value.",
    "",
    "| variant | support | mean below | max below | mean above | max above |",
    "|---|---|---:|---:|---:|---:|",
  ]
  for v, rows in clipped.values():
    lo = [r["clipped_low"] for r in rows]
    hi = [r["clipped_high"] for r in rows]
    lines.append(
      f"| {v.label} | [{v.config['v_min']:g}, {v.config['v_max']:g}] | "
      f"{sum(lo) / len(lo):.2e} | {max(lo):.2e} | {sum(hi) / len(hi):.2e} | {max(hi):.2e} |"
    )
  return lines


def across_tasks(tasks: dict[str, list[Variant]], tables: dict, reps: int, out: Path) -> list[str]:
  """IQM of the normalised final return over tasks x seeds, and performance profiles, for the
  variants present in every task."""
  labels = [v.label for v in next(iter(tasks.values()))]
  common = [lab for lab in labels if all(lab in t["per_metric"] for t in tables.values())]
  if len(tasks) < 2 or not common:
    return []
  scores = {}
  for lab in common:
    cols = []
    for task, variants in tasks.items():
      length = next(v for v in variants if v.label == lab).config["episode_length"]
      cols.append(tables[task]["per_metric"][lab]["final"] / return_range(task, length)[1])
    n = min(map(len, cols))
    scores[lab] = np.stack([c[:n] for c in cols], axis=1)  # [seeds, tasks]
  lines = [
    "",
    f"## Across {len(tasks)} tasks",
    "",
    "Final return / the task's largest return (its episode length on a Control Suite task), IQM "
    "and mean over tasks x seeds [95% stratified bootstrap CI]; performance profiles in "
    "`performance_profile.png`.",
    "",
    "| variant | IQM | mean |",
    "|---|---:|---:|",
  ]
  for lab, s in scores.items():
    e = stats.mean_iqm(s, reps)
    f = lambda x: f"{x:.3f}"  # noqa: E731
    lines.append(f"| {lab} | {_est(e, 'iqm', f)} | {_est(e, 'mean', f)} |")
  _profiles(scores, out / "performance_profile.png", reps)
  return lines


def _profiles(scores: dict[str, np.ndarray], path: Path, reps: int) -> None:
  from matplotlib.figure import Figure

  taus = np.linspace(0.0, 1.0, 101)
  # rliable's create_performance_profile (score distributions), on all resamples at once
  profiles, cis = stats.interval_estimates(
    scores, lambda s: (s.reshape(len(s), -1)[:, :, None] > taus).mean(axis=1), reps, batched=True
  )
  fig = Figure(figsize=(6, 4))
  ax = fig.subplots()
  for lab, p in profiles.items():
    (line,) = ax.plot(taus, p, label=lab)
    ax.fill_between(taus, *cis[lab], alpha=0.25, color=line.get_color())
  ax.set_xlabel("normalised final return τ")
  ax.set_ylabel("fraction of runs with score > τ")
  ax.grid(alpha=0.3)
  ax.legend()
  fig.tight_layout()
  fig.savefig(path, dpi=120)


def report(
  paths: list[str | Path],
  out: str | Path,
  threshold: float = 800.0,
  baseline: str = "base",
  reps: int = stats.REPS,
  overwrite: bool = False,
  command: str = "",
  holm: bool = True,
) -> dict[str, Any]:
  """Writes OUT/results.md, OUT/results.json, a learning-curve PNG per task and, across tasks,
  OUT/performance_profile.png; returns what results.json holds. ``holm``: correct the report's
  p-values together (Holm); without it they are left uncorrected, for runs whose tests the
  claims ledger corrects (``ledger_report``)."""
  out = check_out_dir(out)
  existing = [f for f in OUTPUTS if (out / f).exists()]
  if existing and not overwrite:
    raise TapjaxError(
      f"--out {out} already holds a report ({', '.join(existing)}); pass --overwrite to "
      "replace it, or another --out"
    )
  variants = load(paths)
  if baseline != "base" and baseline not in {v.label for v in variants}:
    raise TapjaxError(
      f"--baseline {baseline}: no run is named so; the runs: "
      + ", ".join(sorted({v.label for v in variants}))
    )
  if not command:
    flags = ["--out", str(out), "--threshold", f"{threshold:g}", "--baseline", baseline]
    command = shlex.join(["tapjax", "report", *map(str, paths), *flags, *NO_HOLM[: not holm]])
  tasks: dict[str, list[Variant]] = {}
  for v in variants:
    tasks.setdefault(v.task, []).append(v)
  tables = {task: task_table(vs, threshold, baseline, reps) for task, vs in tasks.items()}
  for task, vs in tasks.items():  # one bootstrap per curve, for the table and the PNG
    returns = return_range(task, vs[0].config["episode_length"])
    tables[task]["bands"] = {v.label: plotting.curve(v.rows, returns, reps) for v in vs}
  tests = [t for table in tables.values() for t in table["tests"]]
  if holm:
    for t, p in zip(tests, stats.holm([t["p"] for t in tests]) if tests else [], strict=True):
      t["holm_p"] = p  # one family: every test of the report
  out.mkdir(parents=True, exist_ok=True)
  lines = markdown(command, tasks, tables, threshold, baseline, reps, holm)
  lines += across_tasks(tasks, tables, reps, out)
  for task, vs in tasks.items():
    name = "learning_curves.png" if len(tasks) == 1 else f"learning_curves_{file_safe(task)}.png"
    plotting.learning_curve(
      {v.label: v.rows for v in vs},
      out / name,
      title=f"{task}, {vs[0].config['algo']}: mean, 95% bootstrap CI",
      return_range=return_range(task, vs[0].config["episode_length"]),
      reps=reps,
      bands=tables[task]["bands"],
    )
  result = {
    "command": command,
    "threshold": threshold,
    "baseline": baseline,
    "reps": reps,
    "holm": holm,
    "tasks": {
      task: {
        "algo": ", ".join(sorted({v.config["algo"] for v in tasks[task]})),
        "steps": t["steps"],
        "budget": _budget(tasks[task][0].config, t["steps"][-1]),
        "variants": t["rows"],
        "tests": t["tests"],
      }
      for task, t in tables.items()
    },
  }
  (out / "results.md").write_text("\n".join(lines) + "\n")
  (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
  print("\n".join(lines))
  return result
