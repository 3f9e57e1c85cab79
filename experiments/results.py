"""Regenerates every experiment's results table with ``tapjax report``, then
experiments/RESULTS.md from the claims ledger (experiments/claims/claims.toml).

    PYTHONPATH=. .venv/bin/python experiments/results.py                  # every experiment
    PYTHONPATH=. .venv/bin/python experiments/results.py cartpole_cross   # one (RESULTS.md too)

Each entry below is the ``tapjax report`` command of that experiment's README (the runs it
compares, some read in place from another experiment, and its threshold); its outputs
(results.md, results.json, learning_curves.png) go to the experiment's folder, replacing the
ones there: they are derived from the committed CSVs, which nothing here changes. Their
p-values are uncorrected (``--no-holm``): which tests are corrected together, and the verdicts,
are the ledger's (``tapjax report --ledger``: one Holm family over every test it registers).
Experiments with a question of their own (bf16_learning, sweep_demo) keep their own report
scripts.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from tapjax.claims import ledger_report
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
LEDGER = "experiments/claims/claims.toml"


def command(name: str) -> str:
  runs, threshold = EXPERIMENTS[name]
  flags = ["--out", f"experiments/{name}", "--threshold", f"{threshold:g}", "--overwrite"]
  return shlex.join([".venv/bin/tapjax", "report", *runs, *flags, "--no-holm"])


def regenerate(name: str, out: Path | None = None) -> dict:
  """Writes the experiment's report into its folder (or ``out``). Its p-values are left
  uncorrected: the claims ledger corrects every test it registers together."""
  runs, threshold = EXPERIMENTS[name]
  return report(
    [ROOT / r for r in runs],
    out or ROOT / "experiments" / name,
    threshold,
    overwrite=True,
    command=command(name),
    holm=False,
  )


def ledger_command(out: str = "experiments/RESULTS.md") -> str:
  return shlex.join([".venv/bin/tapjax", "report", "--ledger", LEDGER, "--out", out, "--overwrite"])


def results_md(out: Path | None = None, data: Path | None = None) -> dict:
  """Writes experiments/RESULTS.md and experiments/claims/results.json (or ``out``, ``data``)
  from the claims ledger: one row per claim, one Holm family over all its tests."""
  out = out or ROOT / "experiments" / "RESULTS.md"
  return ledger_report(
    ROOT / LEDGER, out, overwrite=True, command=ledger_command(), data=data,
    links_from=ROOT / "experiments",
  )  # fmt: skip


def redraw_run_curves() -> list[Path]:
  """Each committed run's learning_curve.png, drawn as tapjax train draws it now (the older
  ones had t-intervals), from its evals.csv and config.json."""
  from tapjax import plotting
  from tapjax.rundir import read_csv

  redrawn = []
  for png in sorted((ROOT / "experiments").glob("*/run*/**/learning_curve.png")):
    run = png.parent
    if not (run / "evals.csv").exists() or not (run / "config.json").exists():
      continue
    config = read_saved(json.loads((run / "config.json").read_text()))
    label = config["shaping"]
    plotting.run_plot(
      {label: read_csv(run / "evals.csv")}, png, config["algo"], config["task"],
      config["episode_length"],
    )  # fmt: skip
    redrawn.append(png)
  return redrawn


def main(names: list[str]) -> None:
  unknown = sorted(set(names) - set(EXPERIMENTS))
  if unknown:
    raise SystemExit(f"unknown experiment(s) {unknown}; valid: {', '.join(EXPERIMENTS)}")
  for name in EXPERIMENTS:
    if not names or name in names:
      regenerate(name)
  results_md()
  if not names:
    redraw_run_curves()


if __name__ == "__main__":
  main(sys.argv[1:])
