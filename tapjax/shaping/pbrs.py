"""Potential-based shaping (PBRS, Ng et al. 1999) with TAP's potentials, TAP paper Eqs. (5)-(7).

The shaping term is ``eta * (discount_t * phi(p, s_t) - phi(p, s_tm1))`` (Eq. 6 at eta = 1),
added to the reward of the critic's target (Eq. 7), computed from the params of the moment of
each update:

* ``base``      -- no shaping: the term is exactly zero.
* ``tap-self``  -- the agent's live target networks: phi(s) = Q'(s, pi'(s)) (Eq. 5), read from
  the agent's own target pass (``value_at``), which the agent fuses with its bootstrap pass.
* ``tap-same`` / ``tap-cross`` -- the frozen target networks of another run on the same task /
  on another task with equal observation and action sizes (Sec. 5): phi is that run's own value
  function V_prior(s), its params the frozen pytree in the train state (``tapjax.shaping.priors``).

``eta`` is ``--shaping-scale`` (default 1, the paper's TAP; 0 is Base). TAP-Self with a free eta
is BSRS (Adamczyk et al., AAAI 2025, "Bootstrapped Reward Shaping"), which shapes with the
agent's own value estimate times eta.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp

from tapjax.errors import TapjaxError
from tapjax.shaping.base import (
  Entry,
  Method,
  Shaped,
  ShapingInput,
  potential_difference,
  shaping_reward,
)


def validate_scale(config: Any) -> None:
  if not math.isfinite(config.shaping_scale):
    raise TapjaxError(f"--shaping-scale must be a finite number, got {config.shaping_scale}")


def make_base(config: Any, prior: Any = None) -> Method:
  del config, prior

  def apply(state: None, x: ShapingInput) -> Shaped:
    del state
    return Shaped(jnp.zeros_like(x.batch.r_t), x.batch.discount_t, {})

  return Method("base", apply)


def make_tap_self(config: Any, prior: Any = None) -> Method:
  del config, prior

  def apply(state: None, x: ShapingInput) -> Shaped:
    del state
    d, eta = x.batch.discount_t, x.hp["shaping_scale"]
    return Shaped(potential_difference(d, x.values["obs_t"], x.values["obs_tm1"], eta), d, {})

  return Method("tap-self", apply, value_at=("obs_t", "obs_tm1"))


def make_frozen(config: Any, prior: Any) -> Method:
  """TAP-Same/Cross: the prior's value function ``prior.phi`` on its frozen params."""

  def init(frozen: Any) -> Any:
    return frozen  # never updated: the potential's params, one seed's slice

  def apply(frozen: Any, x: ShapingInput) -> Shaped:
    b, d, eta = x.batch, x.batch.discount_t, x.hp["shaping_scale"]
    return Shaped(shaping_reward(prior.phi, frozen, b.obs_tm1, b.obs_t, d, eta), d, {})

  return Method(config.shaping, apply, init=init)


def check_same_task(config: Any, prior: Any) -> None:
  if prior.task != config.task:
    raise TapjaxError(
      f"--shaping tap-same needs a prior on the same task, but --prior {config.prior} is a "
      f"{prior.task} run and this run is {config.task}; use --shaping tap-cross"
    )


def check_other_task(config: Any, prior: Any) -> None:
  if prior.task == config.task:
    raise TapjaxError(
      f"--shaping tap-cross needs a prior from another task, but --prior {config.prior} is "
      f"also a {config.task} run; use --shaping tap-same"
    )


BASE = Entry(make_base)
TAP_SELF = Entry(make_tap_self, validate=validate_scale)
TAP_SAME = Entry(
  make_frozen, validate=validate_scale, needs_prior=True, check_prior=check_same_task
)
TAP_CROSS = Entry(
  make_frozen, validate=validate_scale, needs_prior=True, check_prior=check_other_task
)
