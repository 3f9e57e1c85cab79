"""cartpole_balance, TD3, 10 seeds, 100k steps (10% of the paper's 1e6 cartpole budget): Base vs
TAP-Self with the paper's hyperparameters.

    python experiments/cartpole_balance_td3/run.py --shaping base
    python experiments/cartpole_balance_td3/run.py --shaping tap-self

Each variant checkpoints every 10k steps and resumes from its last checkpoint when rerun, so a
run cut off by a session limit continues where it stopped. ``report.py`` makes the figure.
"""

import argparse
from pathlib import Path

import jax

from tapjax import checkpoint
from tapjax.config import TrainConfig
from tapjax.train import run

HERE = Path(__file__).parent

if __name__ == "__main__":
  parser = argparse.ArgumentParser()
  parser.add_argument("--shaping", required=True, choices=["base", "tap-self"])
  parser.add_argument("--steps", type=int, default=100_000)
  args = parser.parse_args()
  jax.config.update("jax_compilation_cache_dir", str(HERE.parents[1] / ".jax_cache"))
  out = HERE / "runs" / args.shaping
  config = TrainConfig(
    task="cartpole_balance",
    algo="td3",
    shaping=args.shaping,
    seeds=10,
    steps=args.steps,
    eval_every=10_000,
    out=str(out),
    checkpoint_every=10_000,
    keep_checkpoints=1,
    progress=False,
  )
  resume = bool(checkpoint.steps(out / "checkpoints"))
  result = run(config, resume=resume)
  print("done", result.out)
