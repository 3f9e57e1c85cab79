"""The sweep demo against the separate runs: ``python experiments/sweep_demo/report.py``.

``run/`` is one process, ``tapjax train --sweep shaping_scale=0,1 --seeds 10`` (TD3 TAP-Self on
cartpole_balance, 20 members); its points are compared with the committed separate 10-seed runs
``experiments/cartpole_balance_td3/runs/{base,tap-self}`` over the steps both have: eta = 0
(the shaping term exactly 0: Base's targets) with Base, eta = 1 (the paper's TAP) with
TAP-Self. Seeds are paired (seed i has the same initial networks and evaluation states in
every run). Per seed: AUC (trapezoid mean return over the common steps) and the final return;
paired differences with a 95% bootstrap CI over seeds, Wilcoxon p and Holm's correction
(``tapjax.stats``). Then TAP-Self - Base as the sweep measures it and as the separate runs do.
Writes ``results.md`` and ``learning_curves.png`` here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats as sps

from tapjax.rundir import read_csv
from tapjax.stats import RESAMPLES, auc, holm, paired, per_seed

HERE = Path(__file__).parent
SEPARATE = HERE.parent / "cartpole_balance_td3" / "runs"
PAIRS = [("shaping_scale=0", "base"), ("shaping_scale=1", "tap-self")]


def main() -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  rng = np.random.default_rng(0)
  sweep = {p: read_csv(HERE / "run" / p / "evals.csv") for p, _ in PAIRS}
  separate = {s: read_csv(SEPARATE / s / "evals.csv") for _, s in PAIRS}
  steps = sorted(set.intersection(*({int(r["step"]) for r in rows} for rows in
                                    [*sweep.values(), *separate.values()])))  # fmt: skip
  seeds = sorted({int(r["seed"]) for r in sweep[PAIRS[0][0]]})
  x = {k: per_seed(rows, steps, seeds) for k, rows in (sweep | separate).items()}
  wall = max(r["wall_time"] for rows in sweep.values() for r in rows if r["step"] <= steps[-1])
  lines = [
    f"TD3 TAP-Self on cartpole_balance, {len(seeds)} seeds, steps 0-{steps[-1]} "
    f"({steps[-1] / 1e6:.0%} of the paper's 1e6 budget). Sweep: one process, "
    f"{len(seeds) * len(PAIRS)} members, {wall / 60:.0f} min wall to step {steps[-1]} (including "
    "the pauses listed in README.md). Command: `python experiments/sweep_demo/report.py`.",
    "",
    "| step | " + " | ".join(f"{k} mean [95% CI]" for k in x) + " |",
    "|---:|" + "---:|" * len(x),
  ]
  for j, s in enumerate(steps):
    cells = []
    for v in x.values():
      boot = v[rng.integers(0, len(v), (RESAMPLES, len(v))), j].mean(1)
      lo, hi = np.clip(np.percentile(boot, [2.5, 97.5]), 0, 1000)
      cells.append(f"{v[:, j].mean():.0f} [{lo:.0f}, {hi:.0f}]")
    lines.append(f"| {s} | " + " | ".join(cells) + " |")
  tests = []
  for point, run in PAIRS:
    for metric, f in (("AUC", lambda v: auc(v, steps)), ("final", lambda v: v[:, -1])):
      a, b = f(x[run]), f(x[point])
      tests.append((f"{point} vs separate {run}", metric, a, b, paired(a, b, rng)))
  lines += [
    "",
    "Sweep point - separate run, paired by seed (Holm over the four tests):",
    "",
    "| comparison | metric | separate mean | sweep mean | separate IQM | sweep IQM | "
    "sweep - separate [95% CI] | Wilcoxon p | Holm p |",
    "|---|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for (name, metric, a, b, t), p_holm in zip(tests, holm([t[-1]["p"] for t in tests]), strict=True):
    lines.append(
      f"| {name} | {metric} | {a.mean():.1f} | {b.mean():.1f} | {sps.trim_mean(a, 0.25):.1f} | "
      f"{sps.trim_mean(b, 0.25):.1f} | {t['diff']:+.1f} [{t['lo']:+.1f}, {t['hi']:+.1f}] | "
      f"{t['p']:.3f} | {p_holm:.3f} |"
    )
  effects = [
    ("sweep (eta 1 - eta 0)", paired(auc(x["shaping_scale=0"], steps),
                                     auc(x["shaping_scale=1"], steps), rng)),
    ("separate runs (TAP-Self - Base)", paired(auc(x["base"], steps),
                                               auc(x["tap-self"], steps), rng)),
  ]  # fmt: skip
  lines += [
    "",
    f"TAP-Self's effect, AUC over 0-{steps[-1]}, paired by seed (Holm over these two):",
    "",
    "| measured by | TAP-Self - Base [95% CI] | Wilcoxon p | Holm p |",
    "|---|---:|---:|---:|",
  ]
  for (name, t), p_holm in zip(effects, holm([t["p"] for _, t in effects]), strict=True):
    lines.append(
      f"| {name} | {t['diff']:+.1f} [{t['lo']:+.1f}, {t['hi']:+.1f}] | {t['p']:.4f} | "
      f"{p_holm:.4f} |"
    )
  (HERE / "results.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))

  fig, ax = plt.subplots(figsize=(6, 3.8))
  for (k, v), style in zip(x.items(), ["-", "-", "--", "--"], strict=True):
    ax.plot(steps, v.mean(0), style, label=f"{k} ({len(v)} seeds)")
  ax.set(xlabel="env steps", ylabel="eval return (mean over seeds)", ylim=(0, 1000))
  ax.set_title("one sweep process (solid) vs separate runs (dashed)")
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(HERE / "learning_curves.png", dpi=100)


if __name__ == "__main__":
  main()
