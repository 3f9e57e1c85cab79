"""Bench rows before/after the shaping-module redesign (issue 15), measured in one session.

    PYTHONPATH=. .venv/bin/python benchmarks/issue15_before_after/compare.py

Reads ``before_*.json`` (``tapjax bench`` of commit 857f5e3) and ``after_*.json`` (this code),
run alternately on the same machine (see README.md there), and prints each row's median over
the runs of each side and the after/before ratio.
"""

import json
import statistics
from pathlib import Path

HERE = Path(__file__).parent


def rows(result):
  for u in result["updates"]:
    yield f"update {u['algo']} {u['shaping']} {u['seeds']} seeds", "updates/s", u["updates_per_s"]
  for e in result["end_to_end"]:
    name = f"end to end {e['algo']} {e['shaping']} {e['seeds']} seeds"
    yield name, "seed-steps/s", e["seed_steps_per_s"]
    yield name, "compile s", e["compile_s"]


def table(side):
  runs = [json.loads(p.read_text()) for p in sorted(HERE.glob(f"{side}_*.json"))]
  values = {}
  for run in runs:
    for name, unit, v in rows(run):
      values.setdefault((name, unit), []).append(v)
  return values, len(runs)


before, nb = table("before")
after, na = table("after")
print(f"| row | unit | before (median of {nb}) | after (median of {na}) | after / before |")
print("|---|---|---:|---:|---:|")
for key in before:
  b, a = statistics.median(before[key]), statistics.median(after[key])
  runs_b = ", ".join(f"{x:.1f}" for x in before[key])
  runs_a = ", ".join(f"{x:.1f}" for x in after[key])
  print(f"| {key[0]} | {key[1]} | {b:.1f} ({runs_b}) | {a:.1f} ({runs_a}) | {a / b:.3f} |")
