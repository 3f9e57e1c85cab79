"""Figure and table for the cartpole_balance Base vs TAP-Self comparison.

    python experiments/cartpole_balance_td3/report.py

Reads runs/{base,tap-self}/evals.csv, writes learning_curves.png and results.md (mean and
95% t-interval over seeds at every evaluation, first evaluation step with mean >= 800, and per
seed the area under the curve and the steps to a first evaluation >= 800, with 95% CIs).
"""

from pathlib import Path

from tapjax.plotting import curve, learning_curve, summary
from tapjax.train import _read_csv

HERE = Path(__file__).parent
VARIANTS = ("base", "tap-self")

if __name__ == "__main__":
  runs = {v: _read_csv(HERE / "runs" / v / "evals.csv") for v in VARIANTS}
  runs = {v: rows for v, rows in runs.items() if rows}
  seeds = {v: len({r["seed"] for r in rows}) for v, rows in runs.items()}
  learning_curve(
    {f"TD3 {v} ({seeds[v]} seeds)": rows for v, rows in runs.items()},
    HERE / "learning_curves.png",
    title="cartpole_balance, TD3, mean and 95% CI",
  )
  curves = {v: curve(rows) for v, rows in runs.items()}
  steps = sorted(set().union(*[set(c[0].tolist()) for c in curves.values()]))
  lines = [
    "| step | " + " | ".join(f"{v} mean ± 95% CI" for v in curves) + " |",
    "|---:|" + "---:|" * len(curves),
  ]
  for s in steps:
    cells = []
    for st, mean, half in curves.values():
      idx = list(st).index(s) if s in st else None
      cells.append(f"{mean[idx]:.0f} ± {half[idx]:.0f}" if idx is not None else "")
    lines.append(f"| {s} | " + " | ".join(cells) + " |")
  lines.append("")
  for v, (st, mean, _) in curves.items():
    above = [int(s) for s, m in zip(st, mean, strict=True) if m >= 800]
    lines.append(
      f"- {v}: last evaluated step {int(st[-1])}, mean {mean[-1]:.1f}; first step with "
      f"mean >= 800: {above[0] if above else 'not reached'}"
    )
  lines += [
    "",
    "Per seed, mean ± 95% t-interval over seeds: AUC = trapezoid mean evaluation return over the",
    "evaluated steps; steps to 800 = first evaluation at or above 800.",
    "",
    "| variant | seeds | last step | AUC | steps to 800 | seeds not reaching 800 |",
    "|---|---:|---:|---:|---:|---:|",
  ]
  for v, rows in runs.items():
    st = summary(rows, 800.0)
    lines.append(
      f"| {v} | {st['seeds']} | {max(r['step'] for r in rows)} | {st['auc_mean']:.0f} ± "
      f"{st['auc_ci']:.0f} | {st['steps_to_threshold_mean']:.0f} ± "
      f"{st['steps_to_threshold_ci']:.0f} | {st['seeds_not_reaching']} |"
    )
  (HERE / "results.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))
