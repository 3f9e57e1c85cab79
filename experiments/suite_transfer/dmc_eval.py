"""A saved tapjax policy scored in tapjax and in DeepMind's own dm_control (native MuJoCo).

    PYTHONPATH=. .venv/bin/python experiments/suite_transfer/dmc_eval.py RUN_DIR [RUN_DIR ...] \
        [--episodes 20] [--step STEP] [--out FILE.csv] [--episodes-out FILE.csv]
    PYTHONPATH=. .venv/bin/python experiments/suite_transfer/dmc_eval.py --table FILE.csv

For each run and each of its seeds: the actor at ``--step`` (default: the latest kept), its
return over ``--episodes`` episodes of the run's own task in tapjax (``tapjax eval``'s
evaluation: initial states from key seed+100) and over as many episodes of dm_control's
``suite.load(domain, task)`` (environment seeds 10000 + 100 * seed + episode), the same
deterministic actor fed dm_control's flattened observation. dm_control receives the actor's
[-1, 1] action mapped onto its action spec as the task's port maps it (tapjax's own ports:
``dm_control_action``; Playground's ports pass the action as the control, and every task here
has ctrlrange [-1, 1], where the two agree). One CSV row per seed: mean returns, their 95%
bootstrap intervals over episodes (10,000 resamples), whether the tapjax mean lies inside
dm_control's interval (the check the experiment fixed before its runs), and the difference of
the two means (tapjax - dm_control) with its 95% bootstrap interval (the two sets of episodes
resampled independently) and a two-sided Mann-Whitney U p-value: the comparison that also
means something where dm_control's interval is a fraction of a point wide. ``--episodes-out``
writes every episode's return (long format).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import jax
import numpy as np
from scipy.stats import mannwhitneyu

from tapjax import playback
from tapjax.envs import load_task, task_spec
from tapjax.presets import environment
from tapjax.shaping import priors

ROOT = Path(__file__).parents[2]
jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))


def bootstrap_ci(x: np.ndarray, reps: int = 10_000, seed: int = 0) -> tuple[float, float]:
  """95% percentile-bootstrap interval of the mean of ``x``."""
  rng = np.random.default_rng(seed)
  means = rng.choice(x, (reps, len(x))).mean(axis=1)
  return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def dm_control_returns(task: str, act, actor_params, seed: int, episodes: int) -> np.ndarray:
  """Returns [episodes] of one seed's actor in dm_control's own ``task`` (the bare name)."""
  from dm_control import suite

  name = task.rsplit("/", 1)[-1]
  domain, dm_task = environment(name), name[len(environment(name)) + 1 :]
  spec = task_spec(task)
  to_command = (
    load_task(task).dm_control_action if spec.source == "tapjax" else lambda a: np.asarray(a)
  )
  policy = jax.jit(lambda obs: act(actor_params, obs))
  out = []
  for ep in range(episodes):
    env = suite.load(domain, dm_task, task_kwargs={"random": 10_000 + 100 * seed + ep})
    ts, total = env.reset(), 0.0
    while not ts.last():
      obs = np.concatenate([np.ravel(v) for v in ts.observation.values()]).astype(np.float32)
      ts = env.step(to_command(np.asarray(policy(obs), np.float64)))
      total += ts.reward
    out.append(total)
  return np.asarray(out)


def difference_ci(a: np.ndarray, b: np.ndarray, reps: int = 10_000, seed: int = 0):
  """95% percentile-bootstrap interval of mean(a) - mean(b), each resampled on its own."""
  rng = np.random.default_rng(seed)
  d = rng.choice(a, (reps, len(a))).mean(axis=1) - rng.choice(b, (reps, len(b))).mean(axis=1)
  return float(np.percentile(d, 2.5)), float(np.percentile(d, 97.5))


def evaluate_run(run_dir: Path, step: int | None, episodes: int) -> list[dict]:
  config = playback.run_config(run_dir)
  step = playback.choose_step(run_dir, step)
  policy = playback.load_policy(run_dir, config, step)
  ours = playback.evaluate_returns(config, policy.actor_params, episodes)  # [seeds, episodes]
  act = priors.prior_agent(config).act
  rows = []
  for i, seed in enumerate(range(config.seed, config.seed + config.seeds)):
    params = jax.tree.map(lambda x, i=i: x[i], policy.actor_params)
    theirs = dm_control_returns(config.task, act, params, seed, episodes)
    lo, hi = bootstrap_ci(theirs)
    row = {
      "run": str(run_dir),
      "task": config.task,
      "source": task_spec(config.task).source,
      "steps": step,
      "seed": seed,
      "episodes": episodes,
      "tapjax_mean": float(ours[i].mean()),
      "tapjax_ci": "[{:.1f}, {:.1f}]".format(*bootstrap_ci(ours[i])),
      "dm_control_mean": float(theirs.mean()),
      "dm_control_ci": f"[{lo:.1f}, {hi:.1f}]",
      "tapjax_in_dm_control_ci": bool(lo <= ours[i].mean() <= hi),
      "difference": float(ours[i].mean() - theirs.mean()),
      "difference_ci": "[{:.2f}, {:.2f}]".format(*difference_ci(np.asarray(ours[i]), theirs)),
      "mann_whitney_p": float(mannwhitneyu(np.asarray(ours[i]), theirs).pvalue)
      if np.ptp(np.r_[ours[i], theirs])
      else 1.0,
      "tapjax_returns": " ".join(f"{x:.3f}" for x in np.asarray(ours[i])),
      "dm_control_returns": " ".join(f"{x:.3f}" for x in theirs),
    }
    print(row, flush=True)
    rows.append(row)
  return rows


def table(path: Path) -> str:
  """The README's markdown table of a ``--out`` CSV, with Holm's correction over its rows'
  Mann-Whitney p-values."""
  from tapjax.stats import holm

  with path.open() as f:
    rows = list(csv.DictReader(f))
  adjusted = holm([float(r["mann_whitney_p"]) for r in rows])
  lines = [
    "| task | seed | in tapjax | in dm_control | tapjax mean inside dm_control's interval "
    "| difference [95% CI] | Mann-Whitney p | Holm p |",
    "|---|---|---|---|---|---|---|---|",
  ]
  for r, h in zip(rows, adjusted, strict=True):
    lines.append(
      f"| {r['task']} | {r['seed']} | {float(r['tapjax_mean']):.1f} {r['tapjax_ci']} "
      f"| {float(r['dm_control_mean']):.1f} {r['dm_control_ci']} "
      f"| {'yes' if r['tapjax_in_dm_control_ci'] == 'True' else 'no'} "
      f"| {float(r['difference']):+.2f} {r['difference_ci']} "
      f"| {float(r['mann_whitney_p']):.2g} | {h:.2g} |"
    )
  return "\n".join(lines)


def main(argv: list[str]) -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("runs", nargs="+", type=Path)
  parser.add_argument("--episodes", type=int, default=20)
  parser.add_argument("--step", type=int, default=None)
  parser.add_argument("--out", type=Path, default=None)
  parser.add_argument("--episodes-out", type=Path, default=None)
  parser.add_argument("--table", action="store_true", help="print the table of the CSV RUN_DIR")
  args = parser.parse_args(argv)
  if args.table:
    print(table(args.runs[0]))
    return
  for out in (args.out, args.episodes_out):
    if out is not None and out.exists():
      sys.exit(f"{out} exists; remove it first (results are not overwritten unasked)")
  rows = [r for run in args.runs for r in evaluate_run(run, args.step, args.episodes)]
  episode_columns = ("tapjax_returns", "dm_control_returns")
  if args.out is not None:
    with args.out.open("w", newline="") as f:
      fields = [k for k in rows[0] if k not in episode_columns]
      writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
      writer.writeheader()
      writer.writerows(rows)
    print(f"wrote {args.out}")
  if args.episodes_out is not None:
    with args.episodes_out.open("w", newline="") as f:
      writer = csv.writer(f)
      writer.writerow(["run", "seed", "in", "episode", "return"])
      for r in rows:
        for where, column in zip(("tapjax", "dm_control"), episode_columns, strict=True):
          for ep, x in enumerate(r[column].split()):
            writer.writerow([r["run"], r["seed"], where, ep, x])
    print(f"wrote {args.episodes_out}")


if __name__ == "__main__":
  main(sys.argv[1:])
