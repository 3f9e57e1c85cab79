"""Shared driver of the 10-seed comparison experiments: resumable variant runs and the report.

    python experiments/compare.py run DIR VARIANT [--algo td3] [--task T] [--prior RUN] ...
    python experiments/compare.py report DIR [--threshold 800] [--include OTHER/runs/V ...]

``run`` trains one variant (a shaping method) into DIR/runs/VARIANT with the paper's
hyperparameters; by default 10 seeds and 100k steps (10% of the paper's 1e6-step cartpole
budget, its Appendix B), eval every 10k; checkpointing every 10k steps and resuming from the
last checkpoint when rerun, so a run cut off by a session limit continues where it stopped.
``report`` writes DIR/learning_curves.png and DIR/results.md for every variant under DIR/runs
(or every grid point of DIR, a ``tapjax train --sweep`` run directory):
mean ± 95% t-interval per evaluation, and per-seed AUC and steps to the threshold with 95% CIs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

ROOT = Path(__file__).parents[1]


def run_variant(args) -> None:
  import jax

  from tapjax import checkpoint
  from tapjax.config import TrainConfig, resolve
  from tapjax.train import run

  jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
  out = Path(args.dir) / "runs" / args.variant
  config = TrainConfig(
    task=args.task,
    algo=args.algo,
    shaping=args.shaping or args.variant,
    prior=args.prior,
    prior_step=args.prior_step,
    seeds=args.seeds,
    steps=args.steps,
    eval_every=10_000,
    out=str(out),
    checkpoint_every=10_000,
    keep_checkpoints=1,
    potential_every=args.potential_every,
    progress=False,
  )
  resume = bool(checkpoint.steps(out / "checkpoints"))
  if resume:  # the saved config is the run's; refuse a different one
    saved = TrainConfig.from_dict(json.loads((out / "config.json").read_text()))
    # A run started before the compact replay layout keeps its two-array buffers.
    config = dataclasses.replace(config, compact_replay=saved.compact_replay)
    if resolve(saved) != resolve(config):  # policy_freq=0 means the algo's default
      raise SystemExit(f"{out} holds a different config; remove it or pass the same flags")
  result = run(config, resume=resume)
  print("done", result.out, flush=True)


def report(args) -> None:
  from tapjax.plotting import curve, learning_curve, summary
  from tapjax.train import _read_csv

  here = Path(args.dir)
  runs, paths = {}, {}
  # Runs of another experiment (--include DIR/runs/VARIANT) are read where they are, not copied.
  if (here / "runs").is_dir():
    own = sorted((here / "runs").iterdir())
  else:  # a --sweep run directory: its grid points are the variants
    from tapjax.config import TrainConfig
    from tapjax.sweep import points

    top = TrainConfig.from_dict(json.loads((here / "config.json").read_text()))
    own = [here / p.name for p in points(top) if p.name]
  dirs = [Path(d) for d in args.include] + own
  for d in dirs:
    rows = _read_csv(d / "evals.csv")
    if rows:
      runs[d.name], paths[d.name] = rows, d
  config = json.loads((dirs[-1] / "config.json").read_text())
  learning_curve(
    {f"{v} ({len({r['seed'] for r in rows})} seeds)": rows for v, rows in runs.items()},
    here / "learning_curves.png",
    title=f"{config['task']}, {config['algo']}, mean and 95% CI",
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
  t = args.threshold
  lines += [
    "",
    f"Per seed, mean ± 95% t-interval over seeds: AUC = trapezoid mean evaluation return over "
    f"the evaluated steps; steps to {t:.0f} = first evaluation at or above {t:.0f}, over the "
    f"seeds that reach it; censored = the same with a seed that never reaches it counted at "
    f"its last step (a lower bound on the mean over all seeds).",
    "",
    f"| variant | seeds | last step | final mean | AUC | steps to {t:.0f} | censored | "
    "seeds not reaching |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for v, rows in runs.items():
    st = summary(rows, t)
    last = max(r["step"] for r in rows)
    final = curves[v][1][-1]
    lines.append(
      f"| {v} | {st['seeds']} | {last} | {final:.1f} | {st['auc_mean']:.0f} ± "
      f"{st['auc_ci']:.0f} | {st['steps_to_threshold_mean']:.0f} ± "
      f"{st['steps_to_threshold_ci']:.0f} | {st['steps_to_threshold_censored_mean']:.0f} ± "
      f"{st['steps_to_threshold_censored_ci']:.0f} | {st['seeds_not_reaching']} |"
    )
  clipped = {}
  for v in runs:
    rows = _read_csv(paths[v] / "metrics.csv")
    rows = [r for r in rows if not math.isnan(r.get("clipped_low", math.nan))]  # trained chunks
    if rows:
      clipped[v] = rows
  if clipped:  # D4PG: target mass outside [v_min, v_max] before projection
    lines += [
      "",
      "D4PG support: probability mass of the projected targets that fell below v_min / above "
      "v_max, per 1000-step chunk mean over the batch (metrics.csv), over all training chunks "
      "and seeds; and the largest chunk value.",
      "",
      "| variant | support | mean below | max below | mean above | max above |",
      "|---|---|---:|---:|---:|---:|",
    ]
    for v, rows in clipped.items():
      cfg = json.loads((paths[v] / "config.json").read_text())
      lo = [r["clipped_low"] for r in rows]
      hi = [r["clipped_high"] for r in rows]
      lines.append(
        f"| {v} | [{cfg['v_min']:g}, {cfg['v_max']:g}] | {sum(lo) / len(lo):.2e} | "
        f"{max(lo):.2e} | {sum(hi) / len(hi):.2e} | {max(hi):.2e} |"
      )
  (here / "results.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))


if __name__ == "__main__":
  parser = argparse.ArgumentParser()
  sub = parser.add_subparsers(dest="cmd", required=True)
  p = sub.add_parser("run")
  p.add_argument("dir")
  p.add_argument("variant", help="run name; also the shaping unless --shaping is given")
  p.add_argument("--shaping", default=None)
  p.add_argument("--algo", default="td3")
  p.add_argument("--task", default="cartpole_balance")
  p.add_argument("--prior", default=None)
  p.add_argument("--prior-step", type=int, default=0)
  p.add_argument("--seeds", type=int, default=10)
  p.add_argument("--steps", type=int, default=100_000)
  p.add_argument("--potential-every", type=int, default=10_000)
  p = sub.add_parser("report")
  p.add_argument("dir")
  p.add_argument("--threshold", type=float, default=800.0)
  p.add_argument("--include", nargs="*", default=[], help="run dirs of other experiments")
  args = parser.parse_args()
  run_variant(args) if args.cmd == "run" else report(args)
