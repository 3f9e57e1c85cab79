"""The TAP paper's task set and per-environment budgets (its Appendix B), and ``--preset paper``.

The paper runs 20 tasks in 8 DMC environments and gives budgets by environment: 5e6 steps,
evaluated every 5e4, for humanoid, hopper and dog; 2e6 / 2e4 for quadruped and fish; 1e6 / 1e4
for cartpole and finger. It names walker among its environments but gives it no budget: tapjax
uses 2e6 / 2e4, the paper's "medium complexity locomotion" budget (walker is a 2-D walker like
hopper but learns faster than it; this is tapjax's choice, not the paper's). Its appendix's
Fig. 7 runs Meta-World's reach-v3 for 0.5M steps and states no evaluation interval: tapjax
evaluates it every 1e4 (its choice, as claim C6 of experiments/claims registers it).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import NamedTuple

from tapjax.errors import TapjaxError
from tapjax.tasks import UNAVAILABLE, file_safe  # noqa: F401  (UNAVAILABLE: re-exported)


class Budget(NamedTuple):
  steps: int
  eval_every: int


PAPER_BUDGETS: dict[str, Budget] = {
  "humanoid": Budget(5_000_000, 50_000),
  "hopper": Budget(5_000_000, 50_000),
  "dog": Budget(5_000_000, 50_000),
  "quadruped": Budget(2_000_000, 20_000),
  "fish": Budget(2_000_000, 20_000),
  "walker": Budget(2_000_000, 20_000),  # not in Appendix B: tapjax's choice (module docstring)
  "cartpole": Budget(1_000_000, 10_000),
  "finger": Budget(1_000_000, 10_000),
  "metaworld": Budget(500_000, 10_000),  # Fig. 7; the interval is tapjax's (module docstring)
}
"""Steps per seed and evaluation interval by environment (the task name's first word)."""

PRESETS = ("paper",)
CHECKPOINTS_PER_RUN = 10
"""``--preset paper`` checkpoints every tenth of the run (unless --checkpoint-every is given):
paper budgets take hours to days here, so a run must survive being stopped."""


def environment(task: str) -> str:
  """The DMC environment of a task: ``humanoid_walk`` and ``playground/humanoid_walk`` ->
  ``humanoid``."""
  return task.rsplit("/", 1)[-1].split("_")[0]


def paper_budget(task: str) -> Budget | None:
  """The paper's budget for ``task``'s environment, or None if the paper does not run it."""
  return PAPER_BUDGETS.get(environment(task))


def apply(preset: str, config, given: set[str]):
  """``config`` with ``preset``'s fields set, except those the user gave (``given``: field
  names). ``paper``: Appendix B's steps and evaluation interval for the task, its 10 seeds, and
  checkpoints every tenth of the run; the paper's other settings (start steps, buffer, batch,
  rates, noise) are already the defaults (Tables 1 and 2)."""
  if preset not in PRESETS:
    raise TapjaxError(f"unknown --preset {preset!r}; valid: {', '.join(PRESETS)}")
  budget = paper_budget(config.task)
  if budget is None:
    raise TapjaxError(
      f"--preset paper: the paper runs no {environment(config.task)!r} task; its environments: "
      f"{', '.join(PAPER_BUDGETS)}"
    )
  fields = {
    "seeds": 10,
    "steps": budget.steps,
    "eval_every": budget.eval_every,
    "checkpoint_every": budget.steps // CHECKPOINTS_PER_RUN,
  }
  return dataclasses.replace(config, **{k: v for k, v in fields.items() if k not in given})


def bench_files(task: str) -> list[Path]:
  """Where a benchmark of ``task`` may be: the newest ``make bench`` output, then the
  committed one."""
  committed = Path(__file__).parents[1] / "benchmarks"  # in a source checkout
  name = f"{file_safe(task)}.json"
  return [Path("runs/bench") / name, committed / name]


def predicted_wall(config) -> str:
  """One line: the wall time ``config`` should take on this machine, from the end-to-end
  seed-steps/s of the closest benchmark row of its task (same algo, shaping and matmul dtype
  if recorded, else the nearest), or that no benchmark of the task is on record."""
  for path in bench_files(config.task):
    if path.exists():
      rows = json.loads(path.read_text()).get("end_to_end", [])
      if rows:
        break
  else:
    return (
      f"no benchmark of {config.task} on record, so no wall-time estimate "
      f"(`make bench TASK={config.task}` measures one)"
    )

  def distance(row):
    return (
      row["algo"] != config.algo,
      row["shaping"] != config.shaping,
      row.get("matmul_dtype", "float32") != config.matmul_dtype,
      abs(row["seeds"] - config.seeds),
    )

  row = min(rows, key=distance)
  hours = config.steps * config.seeds / row["seed_steps_per_s"] / 3600
  return (
    f"expected wall time about {hours:.1f} h for {config.seeds} seed(s) x {config.steps:g} "
    f"steps, from {path} ({row['algo']} {row['shaping']} {row.get('matmul_dtype', 'float32')}, "
    f"{row['seeds']} seeds: {row['seed_steps_per_s']:.0f} seed-steps/s); this machine's speed "
    "varies 25-40% from hour to hour"
  )
