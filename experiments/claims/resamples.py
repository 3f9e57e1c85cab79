"""How many bootstrap resamples the ledger needs: every interval endpoint RESULTS.md prints,
recomputed with fewer resamples and with other bootstrap seeds, compared as printed.

    PYTHONPATH=. .venv/bin/python experiments/claims/resamples.py

Prints, for each resample count against RESULTS.md's own (50,000, seed 0), how many printed
endpoints differ and by how much; and the same for 50,000 resamples drawn from other seeds,
which is the noise of the bootstrap itself at that count. Fewer resamples would do only if they
printed the same endpoints as 50,000.
"""

from __future__ import annotations

import sys
from pathlib import Path

from tapjax.claims import ledger_results, load_ledger
from tapjax.report import _k

ROOT = Path(__file__).parents[2]
REFERENCE = (50_000, 0)  # RESULTS.md's resamples and bootstrap seed


def endpoints(res: dict) -> dict[str, tuple[str, float]]:
  """Every printed interval endpoint of the complete claims: name -> (as printed, value)."""
  out = {}
  for c in res["claims"]:
    if c["status"] != "complete":
      continue
    for side in ("treatment", "baseline"):
      for metric in ("final", "auc", "steps"):
        if metric not in c[side]:
          continue
        fmt = _k if metric == "steps" else (lambda x: f"{x:.0f}")
        for key in ("mean_lo", "mean_hi", "iqm_lo", "iqm_hi"):
          value = c[side][metric][key]
          out[f"{c['id']} {side} {metric} {key}"] = (fmt(value), value)
    for t in c["tests"]:
      fmt = _k if t["metric"] == "steps" else (lambda x: f"{x:.0f}")
      for key in ("lo", "hi"):
        out[f"{c['id']} {t['metric']} difference {key}"] = (fmt(t[key]), t[key])
        value = t["improvement"][key]
        out[f"{c['id']} {t['metric']} P(improvement) {key}"] = (f"{value:.2f}", value)
  return out


def compare(ref: dict, other: dict) -> tuple[int, float, str]:
  """(how many printed endpoints differ, the largest difference in return points (steps and
  probabilities left out), the endpoint where it is)."""
  changed = [k for k in ref if ref[k][0] != other[k][0]]
  returns = [k for k in ref if "steps" not in k and "P(improvement)" not in k]
  worst = max(returns, key=lambda k: abs(ref[k][1] - other[k][1]))
  return len(changed), abs(ref[worst][1] - other[worst][1]), worst


def main() -> None:
  ledger = load_ledger(ROOT / "experiments" / "claims" / "claims.toml")
  ref = endpoints(ledger_results(ledger, *REFERENCE))
  print(f"{len(ref)} printed interval endpoints; reference: {REFERENCE[0]:,} resamples, seed 0")
  print()
  print("| resamples | seed | endpoints printed differently | largest difference (return) | at |")
  print("|---:|---:|---:|---:|---|")
  runs = [(2_000, 0), (10_000, 0), (20_000, 0), (50_000, 1), (50_000, 2), (50_000, 3)]
  for reps, seed in runs:
    n, worst, where = compare(ref, endpoints(ledger_results(ledger, reps, seed)))
    print(f"| {reps:,} | {seed} | {n} of {len(ref)} | {worst:.2f} | {where} |")
    sys.stdout.flush()


if __name__ == "__main__":
  main()
