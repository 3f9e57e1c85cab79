"""Shared fixtures: one tiny config and its compiled trainer, reused across test modules."""

import dataclasses
import os
from pathlib import Path

import jax
import pytest

# One persistent cache per pytest-xdist worker: JAX writes cache entries without a lock, so two
# workers writing the same entry could read an entry that another is still writing.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "main")
jax.config.update(
  "jax_compilation_cache_dir", str(Path(__file__).parents[1] / ".jax_cache" / _WORKER)
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from tapjax.config import TrainConfig, resolve  # noqa: E402

# Small shapes, same code paths: every chunk trains (start_steps < steps), episodes truncate.
_TINY = TrainConfig(
  task="cartpole_balance",
  shaping="tap-self",
  seeds=1,
  steps=80,
  start_steps=20,
  chunk_steps=20,
  eval_every=40,
  eval_episodes=2,
  episode_length=30,
  batch_size=16,
  buffer_size=1000,
  hidden=(32, 32),
  progress=False,
)


def tiny(**overrides) -> TrainConfig:
  """The tiny config with ``overrides``, resolved (as ``make_trainer`` takes it)."""
  return resolve(dataclasses.replace(_TINY, **overrides))


TINY = tiny()


def bound(config: TrainConfig, batch, state=None, phi=None):
  """``config.shaping``'s method bound to ``state`` and ``batch``, as the trainer binds it in
  each update; ``phi`` is the potential function of a prior (what ``load_prior`` supplies)."""
  from types import SimpleNamespace

  from tapjax import shaping

  prior = None if phi is None else SimpleNamespace(phi=phi)
  return shaping.bind(shaping.make_method(config, prior), state, batch, hp(config))


# ``Agent.update``'s ``index`` for TD3 at its default policy_freq 2: update 1 of a period steps
# the actor and the targets, update 0 only the critic (D4PG steps both on every update).
ACTOR_STEP, CRITIC_ONLY = 1, 0


def hp(config: TrainConfig):
  """One member's traced hyperparameters for ``config`` (what ``Agent.update`` reads)."""
  from tapjax import sweep

  return sweep.hparams_of(config)


# The tests that train the tiny config (any traced hyperparameters) share two xdist groups, so that
# one worker compiles each of its programs: each member count is a program of its own (~45 s to
# compile), and `tapjax train`'s programs are the jitted ones (the worker's persistent cache serves
# them). TINY_GROUP: 1 or 4 members (``tiny_compiled``'s tests, 2 x 2 sweeps); PAIR_GROUP: 2.
TINY_GROUP = pytest.mark.xdist_group("tiny")
PAIR_GROUP = pytest.mark.xdist_group("tiny-2-members")


@pytest.fixture(scope="session")
def tiny_compiled():
  from tapjax.train import compile_trainer, make_trainer

  return compile_trainer(make_trainer(TINY))
