"""How far seed i of a 5-seed part drifts from seed i of a 10-seed run (same config otherwise).

    PYTHONPATH=. .venv/bin/python experiments/finger_spin/parts_check.py WHOLE_RUN PART_RUN

Per evaluation step both runs have: on how many shared seeds the evaluation return is equal,
and the largest difference; per logged training step: the median over shared seeds of the
relative difference of the chunk-mean critic loss and mean Q (metrics.csv).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tapjax.rundir import read_csv


def _table(path: Path, key: str) -> dict[tuple[int, int], float]:
  return {(r["step"], r["seed"]): r[key] for r in read_csv(path) if not np.isnan(r[key])}


def main(whole: Path, part: Path) -> None:
  a, b = _table(whole / "evals.csv", "return"), _table(part / "evals.csv", "return")
  print("| eval step | seeds equal | max abs difference |\n|---:|---:|---:|")
  for step in sorted({s for s, _ in a.keys() & b.keys()}):
    keys = sorted(k for k in a.keys() & b.keys() if k[0] == step)
    d = np.array([abs(a[k] - b[k]) for k in keys])
    print(f"| {step} | {int((d == 0).sum())}/{len(keys)} | {d.max():.1f} |")
  print("\n| train step | critic loss, median rel. diff | mean Q, median rel. diff |")
  print("|---:|---:|---:|")
  m = {
    key: [_table(r / "metrics.csv", key) for r in (whole, part)]
    for key in ("critic_loss", "q_mean")
  }
  shared = m["critic_loss"][0].keys() & m["critic_loss"][1].keys()
  for step in sorted({s for s, _ in shared})[::10]:
    keys = [k for k in shared if k[0] == step]
    rel = [np.median([abs(x[k] - y[k]) / abs(x[k]) for k in keys]) for x, y in m.values()]
    print(f"| {step} | {rel[0]:.2g} | {rel[1]:.2g} |")


if __name__ == "__main__":
  if len(sys.argv) != 3:
    raise SystemExit("usage: parts_check.py WHOLE_RUN PART_RUN (two tapjax run directories)")
  main(*map(Path, sys.argv[1:3]))
