"""bf16 vs float32 learning, seed by seed: ``python experiments/bf16_learning/report.py``.

Each bf16 run in ``runs/<algo>-<shaping>`` is paired with the committed float32 run it was
made from (``run.py``: same config, seeds, initial networks and evaluation states), seed by
seed over the bf16 run's seeds. Over the evaluations both have (step 0 to the bf16 run's
last), per seed:

* AUC: trapezoid mean evaluation return over those steps;
* final: the return at the last of them.

For each, the paired difference bf16 - float32 over the seeds: its mean with a 95% percentile
bootstrap interval (10,000 resamples of the seeds), the Wilcoxon signed-rank p-value
(two-sided; seeds with equal values dropped), and Holm's correction over every test in the
table. Mean and IQM (interquartile mean, scipy's 25% trimmed mean) of each side are shown too.
Writes ``results.md`` and ``learning_curves.png`` here.

(rliable is not a dependency yet; its stratified bootstrap over one task is this bootstrap over
seeds, and it has no paired test: issue 19's ``tapjax report`` is where that belongs.)
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from run import reference_dir  # this directory's run.py
from scipy import stats

from tapjax.config import TrainConfig
from tapjax.rundir import read_csv
from tapjax.stats import RESAMPLES, auc, holm, paired, per_seed

HERE = Path(__file__).parent


def main() -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  rng = np.random.default_rng(0)
  pairs = [d for d in sorted((HERE / "runs").iterdir()) if (d / "evals.csv").exists()]
  rows, curves = [], []
  for bf16_dir in pairs:
    algo, shaping = bf16_dir.name.split("-", 1)
    ref_dir = reference_dir(algo, shaping)
    bf16_rows, ref_rows = read_csv(bf16_dir / "evals.csv"), read_csv(ref_dir / "evals.csv")
    cfg_a, cfg_b = (
      dataclasses.asdict(TrainConfig.from_dict(json.loads((d / "config.json").read_text())))
      for d in (ref_dir, bf16_dir)
    )
    ignored = ("out", "steps", "seeds", "potential_every")
    differ = sorted(k for k in cfg_b if cfg_a[k] != cfg_b[k] and k not in ignored)
    assert differ == ["matmul_dtype"], f"{bf16_dir.name}: configs differ in {differ}"
    steps = sorted({int(r["step"]) for r in bf16_rows})
    steps = [s for s in steps if s in {int(r["step"]) for r in ref_rows}]
    if len(steps) < 2:
      continue  # not yet evaluated after step 0
    seeds = sorted({int(r["seed"]) for r in bf16_rows})  # seed i is seed i in any seed count
    a, b = per_seed(ref_rows, steps, seeds), per_seed(bf16_rows, steps, seeds)
    curves.append((bf16_dir.name, steps, a, b))
    for metric, fa, fb in [
      (
        "AUC",
        np.trapezoid(a, steps, axis=1) / steps[-1],
        np.trapezoid(b, steps, axis=1) / steps[-1],
      ),
      ("final", a[:, -1], b[:, -1]),
    ]:
      row = {"run": bf16_dir.name, "steps": steps[-1], "seeds": len(fa), "metric": metric}
      row |= {"f32_mean": fa.mean(), "bf16_mean": fb.mean()}
      row |= {"f32_iqm": stats.trim_mean(fa, 0.25), "bf16_iqm": stats.trim_mean(fb, 0.25)}
      rows.append(row | paired(fa, fb, rng))
  for row, p in zip(rows, holm([r["p"] for r in rows]), strict=True):
    row["p_holm"] = p

  lines = [
    "| run | steps | seeds | metric | float32 mean | bf16 mean | float32 IQM | bf16 IQM | "
    "bf16 - float32 [95% CI] | Wilcoxon p | Holm p |",
    "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for r in rows:
    lines.append(
      f"| {r['run']} | {r['steps']} | {r['seeds']} | {r['metric']} | {r['f32_mean']:.1f} | "
      f"{r['bf16_mean']:.1f} | {r['f32_iqm']:.1f} | {r['bf16_iqm']:.1f} | {r['diff']:+.1f} "
      f"[{r['lo']:+.1f}, {r['hi']:+.1f}] | {r['p']:.3f} | {r['p_holm']:.3f} |"
    )
  # Does TAP-Self's lead over Base hold in both dtypes? (Same seeds: shared initial networks.)
  by_name = {name: (steps, a, b) for name, steps, a, b in curves}
  for algo in ("td3", "d4pg"):
    if f"{algo}-base" not in by_name or f"{algo}-tap-self" not in by_name:
      continue
    (s_base, a_base, b_base), (s_tap, a_tap, b_tap) = (
      by_name[f"{algo}-base"],
      by_name[f"{algo}-tap-self"],
    )
    steps = sorted(set(s_base) & set(s_tap))
    at_base, at_tap = [s_base.index(s) for s in steps], [s_tap.index(s) for s in steps]
    tests = []
    for dt, base_x, tap_x in [("float32", a_base, a_tap), ("bfloat16", b_base, b_tap)]:
      t = paired(auc(base_x[:, at_base], steps), auc(tap_x[:, at_tap], steps), rng)
      tests.append((dt, t))
    lines += [
      "",
      f"{algo.upper()} TAP-Self - Base, AUC over 0-{steps[-1]} steps, paired by seed, in each "
      "dtype (Holm over these two):",
      "",
      "| matmul | TAP-Self - Base [95% CI] | Wilcoxon p | Holm p |",
      "|---|---:|---:|---:|",
    ]
    for (dt, t), p_holm in zip(tests, holm([t["p"] for _, t in tests]), strict=True):
      ci = f"{t['diff']:+.1f} [{t['lo']:+.1f}, {t['hi']:+.1f}]"
      lines.append(f"| {dt} | {ci} | {t['p']:.4f} | {p_holm:.4f} |")
  (HERE / "results.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))

  fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.6), squeeze=False)
  for ax, (name, steps, a, b) in zip(axes[0], curves, strict=True):
    for label, x in [("float32", a), ("bfloat16", b)]:
      boot = x[rng.integers(0, len(x), (RESAMPLES, len(x)))].mean(1)  # [resamples, steps]
      lo, hi = np.clip(np.percentile(boot, [2.5, 97.5], axis=0), 0, 1000)
      ax.plot(steps, x.mean(0), label=f"{label} ({len(x)} seeds)")
      ax.fill_between(steps, lo, hi, alpha=0.2)
    ax.set(
      title=f"cartpole_balance {name}", xlabel="env steps", ylabel="eval return", ylim=(0, 1000)
    )
    ax.legend(loc="lower right")
  fig.suptitle("mean and 95% bootstrap CI over seeds (clipped to the return range)", fontsize=9)
  fig.tight_layout()
  fig.savefig(HERE / "learning_curves.png", dpi=80)
  print("wrote", HERE / "results.md", "and learning_curves.png")


if __name__ == "__main__":
  main()
