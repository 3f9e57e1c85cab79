"""What a shaping method is, and how it meets an agent.

A method is to an agent what an optax transformation is to an optimizer loop: a few pure
functions that keep their own state and rewrite one thing, here the reward and the discount of
the critic's target. The agent's update never asks which method it was given:

* ``init(frozen) -> state``: one seed's shaping state from its frozen params (a prior run's
  networks, a fitted heuristic) or None; the state rides in ``TrainState.shaping``.
* ``observe(state, info) -> state``: after every environment step (``envs.StepInfo``), for
  methods whose state follows the episodes (DPBRS's range of returns).
* ``apply(state, ShapingInput) -> Shaped``: inside the jitted update, from the params of that
  moment: the term added to ``r_t`` and the bootstrap discount of the target, plus metrics. A
  method is built once from the static config; the traced hyperparameters it uses (e.g.
  ``shaping_scale``) come in ``ShapingInput.hp``.

and a few static facts: ``value_at`` (the batch observations at which ``apply`` needs the
agent's own target value V'(s) = Q'(s, pi'(s)); the agent evaluates them in the same pass as
its bootstrap, TAP-Self's fused pass), ``columns`` (values the replay buffer keeps with each
transition for this method only) and the names of the metrics it reports.

Conventions: a batch's ``discount_t`` is the bootstrap discount ``gamma^k d`` (gamma included,
as rlax; d = 0 only at a true terminal), so the target is
``r_t + shaping_t + discount_t * Q'(s_t, .)`` with ``(shaping_t, discount_t)`` from ``apply``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from tapjax.envs import Transition


class ShapingInput(NamedTuple):
  """What ``apply`` sees in an update (one seed, a batch of B rows)."""

  batch: Transition  # leaves [B, ...]; discount_t [B] = gamma^k d
  values: dict[str, chex.Array]  # {name in value_at: V'(batch.<name>) [B]}, agent's targets
  updates: chex.Array  # [] int32, critic updates done before this one
  hp: dict[str, chex.Array]  # this member's traced hyperparameters (shaping_scale, ...), {name: []}


class Shaped(NamedTuple):
  """What ``apply`` returns: the target is ``r_t + shaping_t + discount_t * Q'``."""

  shaping_t: chex.Array  # [B], gradients stopped
  discount_t: chex.Array  # [B]
  metrics: dict[str, chex.Array]  # scalars, keys ``Method.metric_names``


class Column(NamedTuple):
  """A replay column a method needs: ``read(env_state)`` before each step, stored per row."""

  name: str
  read: Any  # (envs.EnvState) -> [] float32


def _keep(state: Any, info: Any) -> Any:
  del info
  return state


def _init_none(frozen: Any) -> Any:
  del frozen
  return None


class Method(NamedTuple):
  """A shaping method (see the module docstring). Built by its module's ``make``."""

  name: str
  apply: Any  # (state, ShapingInput) -> Shaped
  init: Any = _init_none  # (frozen params of one seed, or None) -> state
  observe: Any = _keep  # (state, envs.StepInfo) -> state
  value_at: tuple[str, ...] = ()  # subset of ("obs_t", "obs_tm1")
  columns: tuple[Column, ...] = ()
  metric_names: tuple[str, ...] = ()  # keys of Shaped.metrics
  state_metrics: Any = None  # (state) -> {name: []}, logged at every chunk's end
  state_metric_names: tuple[str, ...] = ()


class Shaper(NamedTuple):
  """A method bound to its state and one batch: what an agent's update is handed.

  The agent computes ``values`` (its target V' at ``value_at``) and calls
  ``apply(values, updates)``.
  """

  value_at: tuple[str, ...]
  apply: Any  # (values, updates) -> Shaped


def bind(method: Method, state: Any, batch: Transition, hp: dict[str, chex.Array]) -> Shaper:
  """``method`` with its ``state`` and this member's traced hyperparameters ``hp`` for the
  update on ``batch``."""

  def apply(values: dict[str, chex.Array], updates: chex.Array) -> Shaped:
    missing = set(method.value_at) - set(values)
    if missing:
      raise ValueError(f"the agent did not evaluate {sorted(missing)} for {method.name}")
    return method.apply(state, ShapingInput(batch, values, updates, hp))

  return Shaper(method.value_at, apply)


def potential_difference(
  discount_t: chex.Array, phi_t: chex.Array, phi_tm1: chex.Array, scale: float = 1.0
) -> chex.Array:
  """PBRS, TAP paper Eq. (6): ``scale * (discount_t * phi(s_t) - phi(s_tm1))``, a target
  (gradients stopped). ``discount_t`` includes gamma and is 0 at a true terminal, where the
  next potential is zero; ``scale`` is BSRS's eta (1: the paper's). Shapes: [B] -> [B]."""
  chex.assert_equal_shape([discount_t, phi_t, phi_tm1])
  return jax.lax.stop_gradient(scale * (discount_t * phi_t - phi_tm1))


def shaping_reward(
  phi: Any,
  params: Any,
  obs_tm1: chex.Array,
  obs_t: chex.Array,
  discount_t: chex.Array,
  scale: float = 1.0,
) -> chex.Array:
  """Eq. (6) with a potential function ``phi(params, obs [B', obs_dim]) -> [B']``, both
  potentials from one batched pass over ``[obs_tm1; obs_t]``.

  Shapes: obs_tm1, obs_t [B, obs_dim]; discount_t [B] -> [B].
  """
  chex.assert_rank([obs_tm1, obs_t, discount_t], [2, 2, 1])
  batch = obs_tm1.shape[0]
  both = phi(params, jnp.concatenate([obs_tm1, obs_t], axis=0))
  chex.assert_shape(both, (2 * batch,))
  return potential_difference(discount_t, both[batch:], both[:batch], scale)


def no_checks(config: Any, *args: Any) -> None:
  del config, args


class Entry(NamedTuple):
  """A registry line's value: how the trainer builds and checks one method.

  make:        (resolved TrainConfig, priors.Prior or None) -> Method
  validate:    (TrainConfig) -> None; raises a one-line TapjaxError on this method's flags
  needs_prior: the method shapes with a prior run (``--prior RUN_DIR``)
  check_prior: (TrainConfig, the prior run's TrainConfig) -> None; refuses a wrong prior
  load_prior:  (TrainConfig) -> priors.Prior, or None for ``priors.load_prior`` (the prior's
    target networks as they were saved)
  budget_bound: why the method depends on the run's total ``steps`` (a schedule over it), so
    that ``--resume`` cannot extend its run; empty: it does not
  """

  make: Any
  validate: Any = no_checks
  needs_prior: bool = False
  check_prior: Any = no_checks
  load_prior: Any = None
  budget_bound: str = ""
