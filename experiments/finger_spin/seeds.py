"""Per seed of every variant's parts: final and best evaluation return, mean Q at the last
logged step, and the range of the chunk-mean shaping reward with how many chunks are below 0.

    PYTHONPATH=. .venv/bin/python experiments/finger_spin/seeds.py

The README's per-seed figures ("What the logs show", the learners' finals) are these rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tapjax.rundir import read_csv

RUNS = Path(__file__).parent / "runs"


def main() -> None:
  print("| variant | seed | final | best | mean Q at end | shaping min..max | chunks < 0 |")
  print("|---|---:|---:|---:|---:|---:|---:|")
  for part in sorted(RUNS.glob("*/seeds-*")):
    evals, metrics = read_csv(part / "evals.csv"), read_csv(part / "metrics.csv")
    for seed in sorted({r["seed"] for r in evals}):
      ret = [r["return"] for r in evals if r["seed"] == seed]
      m = [r for r in metrics if r["seed"] == seed]
      sh = np.array([r["shaping_mean"] for r in m if not np.isnan(r["shaping_mean"])])
      print(
        f"| {part.parent.name} | {seed} | {ret[-1]:.1f} | {max(ret):.1f} | {m[-1]['q_mean']:.3g} "
        f"| {sh.min():.2g}..{sh.max():.2g} | {(sh < 0).sum()}/{sh.size} |"
      )


if __name__ == "__main__":
  main()
