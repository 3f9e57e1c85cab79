"""Plays the committed finger_spin runs' saved target policies and writes ``episodes.npz``, the
visited states that notebooks/potentials.ipynb (sections 5 and 6) evaluates the potentials on.

    PYTHONPATH=. .venv/bin/python experiments/potentials_finger/episodes.py

Each run (``runs/base``, ``runs/tap-same``) plays its ``--eval-episodes`` deterministic episodes
from its own evaluation states (``tapjax.evaluate.eval_keys``: key seed+100) with the target actor
of its saved potential (``tapjax.shaping.priors.load_targets``), by ``tapjax.playback.rollout`` (the
episode ``tapjax eval`` plays). Stored per run NAME: ``NAME/obs`` [episodes, T, 9] (the observation
before each step), ``NAME/r`` [episodes, T] (the scored reward) and ``NAME/alive`` [episodes, T],
and ``NAME/step`` (the potential's step). The notebook loads this file instead of rolling out
itself: compiling finger_spin's MJX step takes minutes on a 2-core CPU, and the test suite
re-executes the notebook."""

from __future__ import annotations

import functools
import logging
from pathlib import Path

import jax
import numpy as np

from tapjax.envs import make_env
from tapjax.evaluate import eval_keys
from tapjax.playback import rollout
from tapjax.shaping.priors import load_targets, prior_agent

HERE = Path(__file__).resolve().parent
RUNS = ("base", "tap-same")


def main() -> None:
  # orbax warns on every restore that the saved potentials lack its optional metadata file
  logging.getLogger("absl").setLevel(logging.ERROR)
  loaded = {name: load_targets(HERE / "runs" / name) for name in RUNS}
  first = loaded[RUNS[0]][0]
  for name, (config, _, _) in loaded.items():
    same = (config.task, config.algo, config.hidden, config.episode_length)
    if same != (first.task, first.algo, first.hidden, first.episode_length):
      raise SystemExit(f"{name}: another task or networks than {RUNS[0]}; one rollout plays both")
  env = make_env(first.task, first.episode_length)
  # One compiled rollout for both runs: their actors have the same networks (checked above).
  play = jax.jit(
    jax.vmap(functools.partial(rollout, env, prior_agent(first).act), in_axes=(None, 0))
  )
  out = {}
  for name, (config, targets, step) in loaded.items():
    actor = jax.tree.map(lambda x: x[0], targets.actor)  # seed 0, the only one
    pipelines, rewards, alive = jax.device_get(
      play(actor, eval_keys(config.seed, config.eval_episodes))
    )
    out |= {
      f"{name}/obs": np.asarray(pipelines.obs, np.float32),
      f"{name}/r": np.asarray(rewards, np.float32),
      f"{name}/alive": np.asarray(alive),
      f"{name}/step": np.asarray(step),
    }
    returns = ", ".join(f"{r:.0f}" for r in rewards.sum(axis=1))
    print(f"{name}: target actor of potentials/{step}, episode returns {returns}", flush=True)
  np.savez_compressed(HERE / "episodes.npz", **out)
  print(f"wrote {HERE / 'episodes.npz'}")


if __name__ == "__main__":
  main()
