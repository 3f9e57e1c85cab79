"""A run's plan, computed once from its config: its members (``--sweep`` grid points x seeds),
each member's seed and traced hyperparameters, the frozen prior (TAP-Same/Cross, HuRL) with its
params per member, the device mesh, and the pure trainer built for them. ``tapjax.train.run``,
``tapjax bench``'s end-to-end rows and ``tapjax eval``'s restore of a train state start from
one, so they agree on what member i is.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np

from tapjax import parallel, shaping, sweep
from tapjax.config import TrainConfig
from tapjax.trainer import Trainer, make_trainer


class Plan(NamedTuple):
  config: TrainConfig  # resolved
  prior: Any  # tapjax.shaping.priors.Prior, or None for a method without one
  seeds: np.ndarray  # [members] int32, point-major (``sweep.member_seeds``)
  hp: dict[str, np.ndarray]  # {traced field: [members] float32} (``sweep.hparams``)
  prior_params: Any  # the prior's params per member, leaves [members, ...]; or None
  trainer: Trainer

  @property
  def members(self) -> int:
    return len(self.seeds)

  def mesh(self) -> Any:
    """The device mesh of ``config.devices`` for these members, or None for one device."""
    return parallel.make_mesh(self.config.devices, self.members)

  def abstract_state(self) -> Any:
    """Every member's train state as shapes and dtypes (what a checkpoint restores into)."""
    return jax.eval_shape(jax.vmap(self.trainer.init), self.seeds, self.prior_params)


_LOAD = object()


def make_plan(config: TrainConfig, prior: Any = _LOAD) -> Plan:
  """The plan of the resolved ``config``; its prior loaded from ``config.prior`` (as
  ``tapjax.shaping.load_prior`` does) unless ``prior`` is given (a benchmark's stand-in)."""
  if prior is _LOAD:
    prior = shaping.load_prior(config)
  prior_params = None if prior is None else sweep.per_member(prior.params, config)
  return Plan(
    config=config,
    prior=prior,
    seeds=sweep.member_seeds(config),
    hp=sweep.hparams(config),
    prior_params=prior_params,
    trainer=make_trainer(config, prior),
  )
