"""Regenerates every experiment's results table with ``tapjax report`` and writes
experiments/RESULTS.md, one table of every result.

    PYTHONPATH=. .venv/bin/python experiments/results.py                  # every experiment
    PYTHONPATH=. .venv/bin/python experiments/results.py cartpole_cross   # one (RESULTS.md too)

Each entry below is the ``tapjax report`` command of that experiment's README (the runs it
compares, some read in place from another experiment, and its threshold); its outputs
(results.md, results.json, learning_curves.png) go to the experiment's folder, replacing the
ones there: they are derived from the committed CSVs, which nothing here changes. Experiments
with a question of their own (bf16_learning, sweep_demo) keep their own report scripts.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from tapjax.config import read_saved
from tapjax.report import report

ROOT = Path(__file__).parents[1]
TD3 = "experiments/cartpole_balance_td3/runs"

# name: (run directories or experiment folders, threshold for steps to threshold)
EXPERIMENTS: dict[str, tuple[list[str], float]] = {
  "cartpole_balance_td3": (["experiments/cartpole_balance_td3"], 800),
  "cartpole_balance_d4pg": (["experiments/cartpole_balance_d4pg"], 800),
  "cartpole_priors": ([f"{TD3}/base", f"{TD3}/tap-self", "experiments/cartpole_priors"], 800),
  "cartpole_dpbrs": (
    [f"{TD3}/base", f"{TD3}/tap-self", "experiments/cartpole_priors/runs/tap-same"]
    + ["experiments/cartpole_dpbrs"],
    800,
  ),
  "cartpole_cross": (["experiments/cartpole_cross"], 600),
  "d4pg_support": (
    ["experiments/cartpole_balance_d4pg/runs/base", "experiments/d4pg_support"],
    800,
  ),
  "hurl_heuristic": ([f"{TD3}/base", "experiments/hurl_heuristic"], 800),
  # Not the whole folder: its runs/prior is HuRL's prior (Base to 50k), not a variant.
  "hurl_mixed": ([f"{TD3}/base", "experiments/hurl_mixed/runs/hurl"], 800),
  # eta = 0 is Base's targets (the committed Base run), eta = 1 the committed TAP-Self run.
  "cartpole_eta": ([f"{TD3}/base", f"{TD3}/tap-self", "experiments/cartpole_eta"], 800),
  # Across two tasks (one threshold for both: swingup's).
  "cartpole_tasks": (
    [f"{TD3}/base", f"{TD3}/tap-self"]
    + ["experiments/cartpole_cross/runs/base", "experiments/cartpole_cross/runs/tap-self"],
    600,
  ),
  "finger_spin": (["experiments/finger_spin"], 500),
}
OTHER = {
  "bf16_learning": "float32 vs bf16 matmuls, same seeds: `experiments/bf16_learning/report.py`",
  "sweep_demo": "a --sweep run against separate runs: `experiments/sweep_demo/report.py`",
  "quadruped_port": "the quadruped port's 10-seed TAP-Self smoke run (no Base run)",
  "fig4_tsne": "the paper's Fig. 4: t-SNE of Base and TAP-Self replay samples",
  "potentials_finger": "short finger_spin runs behind the potentials notebook",
  "make_train": "the `make train` default, timed",
}


def command(name: str) -> str:
  runs, threshold = EXPERIMENTS[name]
  flags = ["--out", f"experiments/{name}", "--threshold", f"{threshold:g}", "--overwrite"]
  return shlex.join([".venv/bin/tapjax", "report", *runs, *flags])


def regenerate(name: str, out: Path | None = None) -> dict:
  """Writes the experiment's report into its folder (or ``out``)."""
  runs, threshold = EXPERIMENTS[name]
  return report(
    [ROOT / r for r in runs],
    out or ROOT / "experiments" / name,
    threshold,
    overwrite=True,
    command=command(name),
  )


def _ci(e: dict, key: str) -> str:
  return f"{e[key]:.0f} [{e[key + '_lo']:.0f}, {e[key + '_hi']:.0f}]"


def verdict(tests: list[dict]) -> str:
  """Better / worse than the baseline where a Holm-corrected test says so at 5%, per metric."""
  if all(t["min_p"] > 0.05 for t in tests):
    return f"too few seeds for any test to reach 5% ({tests[0]['seeds']})"
  said = []
  for t in tests:
    if t["holm_p"] < 0.05:
      better = (t["diff"] < 0) if t["metric"] == "steps" else (t["diff"] > 0)
      said.append(f"{'better' if better else 'worse'} {t['metric']}")
  return ", ".join(said) or "no difference detected"


def results_md(results: dict[str, dict]) -> str:
  lines = [
    "# Every result",
    "",
    "Regenerate (rewrites each experiment's results.md, results.json and learning_curves.png "
    "from its committed CSVs, then this file): "
    "`PYTHONPATH=. .venv/bin/python experiments/results.py`",
    "",
    "Per experiment and variant, over the evaluation steps all its variants share (*range*; "
    "the budget as a fraction of the paper's, Appendix B): the final evaluation return and "
    "the AUC (trapezoid mean return over the range), mean and IQM with 95% stratified-"
    "bootstrap CIs over seeds; against Base: P(improvement) of the final return [95% CI] and "
    "the verdict, where a two-sided test (Wilcoxon signed-rank on paired seeds, Mann-Whitney "
    "U otherwise) on the final return, the AUC or the steps to the threshold is significant "
    "at 5% after Holm's correction over that experiment's tests. Each experiment's own "
    "`results.md` has every step, the steps to the threshold and each test.",
    "",
    "| experiment | task, algo | range | variant | seeds | final mean | final IQM | AUC IQM | "
    "P(impr.) final | against Base |",
    "|---|---|---|---|---:|---:|---:|---:|---:|---|",
  ]
  for name, result in results.items():
    for task, t in result["tasks"].items():
      for variant, row in t["variants"].items():
        tests = [x for x in t["tests"] if x["variant"] == variant]
        imp = next((x["improvement"] for x in tests if x["metric"] == "final"), None)
        lines.append(
          f"| [{name}]({name}/README.md) | {task}, {t['algo']} | {t['budget']} | {variant} | "
          f"{row['seeds']} | {_ci(row['final'], 'mean')} | {_ci(row['final'], 'iqm')} | "
          f"{_ci(row['auc'], 'iqm')} | "
          + (f"{imp['p']:.2f} [{imp['lo']:.2f}, {imp['hi']:.2f}]" if imp else "")
          + f" | {verdict(tests) if tests else '(baseline)' if variant == 'base' else ''} |"
        )
  lines += ["", "## Where a shaping method beat Base, and where it did not", ""]
  for name, result in results.items():
    for task, t in result["tasks"].items():
      for variant in t["variants"]:
        tests = [x for x in t["tests"] if x["variant"] == variant]
        if tests:
          lines.append(
            f"- {name} ({task}, {t['algo']}, {t['budget']}): {variant} vs base: {verdict(tests)}."
          )
  lines += ["", "Other experiments (their own questions and reports):", ""]
  lines += [f"- [{name}]({name}/README.md): {what}" for name, what in OTHER.items()]
  return "\n".join(lines) + "\n"


def redraw_run_curves() -> list[Path]:
  """Each committed run's learning_curve.png, drawn as tapjax train draws it now (the older
  ones had t-intervals), from its evals.csv and config.json."""
  from tapjax import plotting
  from tapjax.train import _read_csv

  redrawn = []
  for png in sorted((ROOT / "experiments").glob("*/run*/**/learning_curve.png")):
    run = png.parent
    if not (run / "evals.csv").exists() or not (run / "config.json").exists():
      continue
    config = read_saved(json.loads((run / "config.json").read_text()))
    label = config["shaping"]
    plotting.run_plot(
      {label: _read_csv(run / "evals.csv")}, png, config["algo"], config["task"],
      config["episode_length"],
    )  # fmt: skip
    redrawn.append(png)
  return redrawn


def main(names: list[str]) -> None:
  unknown = sorted(set(names) - set(EXPERIMENTS))
  if unknown:
    raise SystemExit(f"unknown experiment(s) {unknown}; valid: {', '.join(EXPERIMENTS)}")
  results = {}
  for name in EXPERIMENTS:
    if not names or name in names:
      regenerate(name)
    results[name] = json.loads((ROOT / "experiments" / name / "results.json").read_text())
  (ROOT / "experiments" / "RESULTS.md").write_text(results_md(results))
  if not names:
    redraw_run_curves()


if __name__ == "__main__":
  main(sys.argv[1:])
