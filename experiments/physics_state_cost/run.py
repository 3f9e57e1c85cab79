"""Why cartpole_balance stepped at about half cartpole_swingup's rate in `tapjax bench --suites`.

Two measurements, each interleaved over rounds so that the machine's drift moves all rows alike:

1. ``physics.csv``: env-steps/s of tapjax's env (10 envs x 200 steps, ``bench._physics_call``)
   at zero and at uniform random actions, per task.
2. ``solver.csv``: cartpole_swingup's bare MJX step (10 envs x 200 steps, one compiled program)
   started from its own reset states (the pole hanging) and from the same states with the pole
   turned upright (it falls), with the model's solver settings (Newton, up to 100 iterations,
   tolerance 1e-8) and with one solver and line-search iteration: if the solver's iterations
   are what the state changes, the gap closes with one iteration.

  nice -n 5 .venv/bin/python experiments/physics_state_cost/run.py            # --out DIR
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
TASKS = (
  "cartpole_balance",
  "cartpole_swingup",
  "playground/cartpole_balance",
  "playground/cartpole_swingup",
  "finger_spin",
  "humanoid_walk",
)
ENVS, STEPS, ROUNDS = 10, 200, 3


def interleaved(calls: dict) -> dict:
  """Median, min and max env-steps/s of each call over ``ROUNDS`` interleaved rounds
  (``bench.time_rounds``: every round calls each once, the order rotated by one each round)."""
  from tapjax.bench import spread, time_rounds

  return {
    k: spread([ENVS * STEPS / t for t in times]) for k, times in time_rounds(calls, ROUNDS).items()
  }


def physics_rows() -> list[dict]:
  from tapjax.bench import PHYSICS_ACTIONS, _physics_call

  calls = {(t, a): _physics_call(t, ENVS, STEPS, actions=a) for t in TASKS for a in PHYSICS_ACTIONS}
  return [{"task": t, "actions": a, **r} for (t, a), r in interleaved(calls).items()]


def solver_rows() -> list[dict]:
  import jax
  import jax.numpy as jnp
  from mujoco import mjx

  from tapjax.envs import load_task

  task = load_task("cartpole_swingup")
  hanging = jax.jit(jax.vmap(task.reset))(jax.random.split(jax.random.PRNGKey(0), ENVS))
  hanging = hanging.pipeline_state
  upright = hanging.replace(qpos=hanging.qpos.at[:, 1].add(-jnp.pi))
  model = task.mjx_model
  models = {
    "as is": model,
    "1 iteration": model.replace(opt=model.opt.replace(iterations=1, ls_iterations=1)),
  }
  calls = {}
  for name, m in models.items():

    def run(d, m=m):
      step = jax.vmap(lambda x: mjx.step(m, x))
      return jax.lax.scan(lambda c, _: (step(c), None), d, None, length=STEPS)[0]

    f = jax.jit(run)
    for start, d in (("hanging", hanging), ("upright", upright)):
      jax.block_until_ready(f(d))
      calls[(name, start)] = lambda f=f, d=d: jax.block_until_ready(f(d))
  return [{"solver": s, "start": st, **r} for (s, st), r in interleaved(calls).items()]


def write(path: Path, rows: list[dict]) -> None:
  from tapjax.rundir import write_csv

  write_csv(
    path, [{k: f"{v:.0f}" if isinstance(v, float) else v for k, v in r.items()} for r in rows]
  )
  print(path.read_text())


def main(argv: list[str] | None = None) -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--out", type=Path, default=HERE, help="folder for the two CSVs")
  parser.add_argument("--overwrite", action="store_true", help="replace existing CSVs")
  args = parser.parse_args(argv)
  paths = [args.out / "physics.csv", args.out / "solver.csv"]
  if not args.overwrite and any(p.exists() for p in paths):
    sys.exit(f"{args.out} already holds physics.csv or solver.csv: pass --overwrite or --out DIR")
  args.out.mkdir(parents=True, exist_ok=True)
  t0 = time.time()
  write(paths[0], physics_rows())
  write(paths[1], solver_rows())
  print(f"wall {time.time() - t0:.0f} s")


if __name__ == "__main__":
  main()
