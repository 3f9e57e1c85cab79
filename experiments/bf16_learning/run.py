"""bfloat16 matmuls vs float32, same seeds: rerun a committed float32 cartpole run in bf16.

    python experiments/bf16_learning/run.py --algo td3 --shaping base
    python experiments/bf16_learning/run.py --algo td3 --shaping tap-self
    python experiments/bf16_learning/run.py --algo d4pg --shaping base --steps 20000 --seeds 5

The config is the float32 run's own ``config.json`` (experiments/cartpole_balance_<algo>/runs/
<shaping>) with ``matmul_dtype="bfloat16"`` and this experiment's run directory, so seeds,
initial networks and evaluation states are the float32 run's and only the matmul dtype (and,
with --steps and --seeds, the budget and how many of its seeds) differs. Checkpoints every 10k
steps; rerunning resumes from the last. ``report.py`` compares each pair seed by seed.
"""

import argparse
import dataclasses
import json
from pathlib import Path

import jax

from tapjax import checkpoint
from tapjax.config import TrainConfig
from tapjax.train import run

HERE = Path(__file__).parent
ROOT = HERE.parents[1]


def reference_dir(algo: str, shaping: str) -> Path:
  return ROOT / "experiments" / f"cartpole_balance_{algo}" / "runs" / shaping


def run_dir(algo: str, shaping: str) -> Path:
  return HERE / "runs" / f"{algo}-{shaping}"


if __name__ == "__main__":
  parser = argparse.ArgumentParser()
  parser.add_argument("--algo", required=True, choices=["td3", "d4pg"])
  parser.add_argument("--shaping", required=True, choices=["base", "tap-self"])
  parser.add_argument("--steps", type=int, default=0, help="0: the float32 run's budget")
  parser.add_argument(
    "--seeds",
    type=int,
    default=0,
    help="0: the float32 run's; N: its first N (seed i of a run "
    "is the same run whatever the seed count)",
  )
  args = parser.parse_args()
  jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
  reference = json.loads((reference_dir(args.algo, args.shaping) / "config.json").read_text())
  out = run_dir(args.algo, args.shaping)
  config = dataclasses.replace(
    TrainConfig.from_dict(reference),
    matmul_dtype="bfloat16",
    steps=args.steps or reference["steps"],
    seeds=args.seeds or reference["seeds"],
    out=str(out),
    overwrite=False,
    progress=False,
    potential_every=0,
  )
  resume = bool(checkpoint.steps(out / "checkpoints"))
  result = run(config, resume=resume)
  print("done", result.out)
