"""Meta-World's own reach-v3 playing tapjax's trained actors: the metaworld venv's half of
``transfer.py`` (which runs it; Meta-World pins mujoco 3.3.0, so it cannot run in tapjax's venv).

  .venv-metaworld/bin/python experiments/metaworld_reach/metaworld_eval.py PARAMS.npz OUT.npz \
      --episodes 20 --episode-length 500

PARAMS.npz holds every seed's actor as ``kernel_<i>`` [seeds, in, out] and ``bias_<i>`` [seeds,
out], layer by layer; the actor is tapjax's (``tapjax.networks.Actor``: ReLU hidden layers, tanh
output), evaluated here in float32 numpy. Each seed plays ``--episodes`` deterministic episodes
of Meta-World's env configured as the port is (tests/scripts/metaworld_reach_reference.py's
``make_env``: goal observable, a fresh goal per reset), its resets drawn by ``np.random`` seeded
with 100 + seed. OUT.npz: ``returns`` and ``success`` [seeds, episodes], success as Meta-World's
own evaluation counts it (``info["success"]`` at some step of the episode).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[2] / "tests" / "scripts"))
from metaworld_reach_reference import make_env  # noqa: E402


def actor(layers: list[tuple[np.ndarray, np.ndarray]], obs: np.ndarray) -> np.ndarray:
  x = obs.astype(np.float32)
  for i, (kernel, bias) in enumerate(layers):
    x = x @ kernel + bias
    x = np.maximum(x, 0) if i < len(layers) - 1 else np.tanh(x)
  return x


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("params")
  parser.add_argument("out")
  parser.add_argument("--episodes", type=int, default=20)
  parser.add_argument("--episode-length", type=int, default=500)
  args = parser.parse_args()
  params = np.load(args.params)
  n_layers = len([k for k in params if k.startswith("kernel_")])
  seeds = params["seeds"]
  env = make_env()
  if not 1 <= args.episode_length <= env.max_path_length:
    limit = env.max_path_length
    raise SystemExit(f"--episode-length must be 1..{limit}, got {args.episode_length}")
  returns = np.zeros((len(seeds), args.episodes))
  success = np.zeros((len(seeds), args.episodes), bool)
  for s, seed in enumerate(seeds):
    layers = [(params[f"kernel_{i}"][s], params[f"bias_{i}"][s]) for i in range(n_layers)]
    np.random.seed(100 + int(seed))  # reset_model draws the goal and object with np.random
    for e in range(args.episodes):
      obs, _ = env.reset()
      for _ in range(args.episode_length):
        obs, reward, terminated, truncated, info = env.step(actor(layers, obs))
        returns[s, e] += reward
        success[s, e] |= bool(info["success"])
        if terminated or truncated:
          break
  np.savez(args.out, returns=returns, success=success, seeds=seeds)


if __name__ == "__main__":
  main()
