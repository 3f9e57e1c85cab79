"""Trains one variant of a 10-seed comparison experiment, resumably.

    python experiments/compare.py run DIR VARIANT [--algo td3] [--task T] [--prior RUN]
        [--shaping-scale ETA] [--seed S --seeds N --part] ...

Trains one variant (a shaping method) into DIR/runs/VARIANT with the paper's hyperparameters;
by default 10 seeds and 100k steps (10% of the paper's 1e6-step cartpole budget, its Appendix
B), eval every 10k; checkpointing every 10k steps and resuming from the last checkpoint when
rerun, so a run cut off by a session limit continues where it stopped (and a rerun with other
flags is refused). With ``--part`` it trains seeds S .. S+N-1 into
DIR/runs/VARIANT/seeds-S-(S+N-1), one part of a variant too long for one session; ``tapjax
report`` reads the parts as one variant (seed i has the same keys in any part). The statistics are
``tapjax report``'s; ``experiments/results.py`` holds each experiment's report command.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

ROOT = Path(__file__).parents[1]


def run_variant(args) -> None:
  import jax

  from tapjax import checkpoint
  from tapjax.config import TrainConfig, resolve
  from tapjax.train import run

  jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
  out = Path(args.dir) / "runs" / args.variant
  if args.part:
    out = out / f"seeds-{args.seed}-{args.seed + args.seeds - 1}"
  config = TrainConfig(
    task=args.task,
    algo=args.algo,
    shaping=args.shaping or args.variant,
    prior=args.prior,
    prior_step=args.prior_step,
    shaping_scale=args.shaping_scale,
    seed=args.seed,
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


if __name__ == "__main__":
  parser = argparse.ArgumentParser(epilog="The report is `tapjax report` (experiments/results.py).")
  parser.add_argument("cmd", choices=["run"])
  parser.add_argument("dir")
  parser.add_argument("variant", help="run name; also the shaping unless --shaping is given")
  parser.add_argument("--shaping", default=None)
  parser.add_argument("--algo", default="td3")
  parser.add_argument("--task", default="cartpole_balance")
  parser.add_argument("--prior", default=None)
  parser.add_argument("--prior-step", type=int, default=0)
  parser.add_argument("--shaping-scale", type=float, default=1.0, help="eta (BSRS's scale)")
  parser.add_argument("--seeds", type=int, default=10)
  parser.add_argument("--seed", type=int, default=0, help="the first seed")
  parser.add_argument("--part", action="store_true", help="train one part of the variant (above)")
  parser.add_argument("--steps", type=int, default=100_000)
  parser.add_argument("--potential-every", type=int, default=10_000)
  run_variant(parser.parse_args())
