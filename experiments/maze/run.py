"""The tabular maze study (TAP paper Fig. 1, Fig. 8): every figure, CSV and this folder's README.

    .venv/bin/python experiments/maze/run.py            # the paper's setting: 10 seeds
    .venv/bin/python experiments/maze/run.py --quick    # seconds; writes into --out

Flags are ``tapjax.maze.MazeConfig``'s (``--seeds``, ``--steps``, ``--alpha``, ...).
"""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from pathlib import Path

import jax
import tyro

from tapjax import maze

HERE = Path(__file__).resolve().parent


def _fmt(x) -> str:
  if x is None:
    return "never"
  if isinstance(x, float):
    return f"{x:.3f}"
  return str(x)


def readme(summary: dict, command: str, wall_s: float) -> str:
  c = summary["config"]
  cl = summary["claims"]
  faster, at_once, trap = (
    cl["later_prior_learns_faster"],
    cl["last_prior_success_1_at_once"],
    cl["better_prior_fewer_trap_visits"],
  )
  names = list(faster["mean_success_over_run"])
  rows = "\n".join(
    f"| {n} | {faster['mean_success_over_run'][n]:.3f} | "
    f"{_fmt(faster['steps_to_mean_success_0.9'][n])} | "
    f"{_fmt(faster['steps_to_mean_success_1'][n])} | "
    f"{trap['trap_visit_percent'][n]:.2f} | {trap['high_value_cells_visit_percent'][n]:.1f} |"
    for n in names
  )
  t2 = summary["theorem2_on_maze"]
  t2_rows = "\n".join(
    f"| {n} | {v.get('norm_|Phi-Q*|', v.get('norm_|Q0-Q*|')):.2f} | {v['bound']:.1f} | "
    f"{v['iterations']:.1f} |"
    for n, v in t2.items()
    if n != "eps"
  )
  stage_names = names[1 : 1 + len(c["stages"])]
  prior_err = ", ".join(
    f"{n} {v:.2f}" for n, v in faster["prior_error_sup_norm_|Vprior-V*|"].items()
  )
  first, last = stage_names[0], stage_names[-1]
  header = (
    "| variant | mean success over the run (after step 0) | first step, mean success >= 0.9 |"
    " first step, mean success = 1 | trap visits % | high-value cells visits % |\n"
    "|---|---|---|---|---|---|"
  )
  yes = lambda b: "**held**" if b else "**not held**"
  return f"""# Tabular maze study (TAP paper Fig. 1, Fig. 8)

Command (from the repository root):

    {command}

Wall time: {wall_s:.0f} s on {platform.machine()} CPU (jax {jax.__version__}; the machine's 2
cores were shared with other jobs), of which training the priors took
{summary["wall_s"]["priors"]:.0f} s and all {len(names)} variants x {c["seeds"]} seeds (one jitted
call) {summary["wall_s"]["variants"]:.0f} s, compilation included.

Setting (`tapjax.maze.MazeConfig`; layout and conventions in `tapjax/maze.py`'s docstring):
{c["seeds"]} seeds, {c["steps"]} training steps per run, Q-learning alpha={c["alpha"]},
gamma={c["gamma"]}, epsilon={c["epsilon"]}, training episodes capped at
{c["max_episode_steps"]} steps (truncation, bootstrapped), priors = Q-tables of independent Base
runs at steps {", ".join(str(k) for k in c["stages"])}; success = fraction of
{c["eval_trials"]} greedy episodes (random tie-breaks, cap {c["eval_max_steps"]} steps) that
reach the goal, evaluated every {c["eval_every"]} steps. The paper gives no step size, exploration
rate or discount for this experiment; these are this study's choices.

Files: `fig1_maze.png` (a-e in one row), `fig1b_success.png`, `fig8_random_init.png`,
`success.csv` (per variant, step: seed-mean and per-seed success), `visits.csv` (percent of
training steps per cell, pooled over seeds), `summary.json` (all numbers below).

## The paper's claims

1. *A prior from a later stage learns faster* (Fig. 1b): {yes(faster["held"])} by the rule
   "{faster["rule"]}". Strictly increasing at every stage: {yes(faster["strictly_increasing"])};
   first step with mean success >= 0.9 never later for a later prior:
   {yes(faster["steps_to_0.9_non_increasing"])}. Prior quality, sup over cells of
   |max_a Q_prior - V*| (seed mean): {prior_err}.
2. *The {last} prior gives success rate 1 at once*: {yes(at_once["held"])}: seed-mean success
   {at_once["success_at_first_eval"]:.2f} at the first evaluation (step
   {at_once["first_eval_step"]}); {at_once["success_at_step_0"]:.2f} at step 0, before any update
   (a shaped table starts at 0, so the greedy policy there is a random walk).
3. *Better priors mean fewer trap visits* (Fig. 1c-e): {yes(trap["held"])}: trap (0, 3) visits
   Base {trap["trap_visit_percent"]["Base"]:.2f} %, {first}
   {trap["trap_visit_percent"][first]:.2f} %, {last} {trap["trap_visit_percent"][last]:.2f} %.
   Seed by seed (same seed index, independent keys): Base > {first} in
   {trap[f"seeds_with_Base_gt_{first}"]} of {c["seeds"]} seeds, {first} > {last} in
   {trap[f"seeds_with_{first}_gt_{last}"]} of {c["seeds"]}.
   Visits to the paper's high-value cells rise Base < {first} < {last}:
   {yes(trap["high_value_more_visited"])}.

{header}
{rows}

`Base-rand5` is Base with Q_0 ~ U(0, 5), `TAP-rand5` is TAP with a random U(0, 5) table as the
prior: the two readings of the paper's Fig. 8 ("Random initialize Q table to 5").

## Theorem 2 on the maze MDP (exact value iteration, eps = {t2["eps"]})

Iterations of value iteration from 0 until ||Q_n - Q*|| <= eps, shaped with each stage's prior
(seed means), against the bound ln(eps / ||Phi - Q*||) / ln(gamma). The theorem assumes
0 < Phi <= Q*, which the maze does not satisfy (values are negative far from the goal), so part 3
(a smaller bound with the prior) need not hold; parts 1-2 hold for any Phi, as
n <= ceil(bound) (value iteration's contraction; the paper's real-valued n <= bound can be
exceeded by a fraction of an iteration, see `tests/test_theory.py`). On this deterministic maze
value iteration is exact after (longest shortest path + 1) iterations, far below the bound.

| prior | sup-norm distance to Q* | bound | iterations |
|---|---|---|---|
{t2_rows}
"""


def main(argv: list[str]) -> None:
  quick = "--quick" in argv
  args = [a for a in argv if a != "--quick"]
  default = dataclasses.replace(
    maze.QUICK if quick else maze.MazeConfig(), out=str(HERE / "quick" if quick else HERE)
  )
  config = tyro.cli(maze.MazeConfig, args=args, default=default, prog="experiments/maze/run.py")
  t0 = time.perf_counter()
  result = maze.run_study(config)
  out = Path(config.out)
  summary = maze.write_outputs(result, out)
  wall = time.perf_counter() - t0
  command = " ".join([".venv/bin/python experiments/maze/run.py", *argv])
  (out / "README.md").write_text(readme(summary, command, wall))
  held = {k: v["held"] for k, v in summary["claims"].items()}
  print(f"maze study: {wall:.1f} s; claims held: {held}; outputs in {out}")


if __name__ == "__main__":
  main(sys.argv[1:])
