"""Shaping potentials: ``phi(potential_params, obs) -> value``, any pytree of params.

The shaping term is the potential difference of PBRS, TAP paper Eq. (6)::

    rbar_t = gamma * (1 - terminal_t) * phi(p, obs_t) - phi(p, obs_tm1)

and the shaped reward is ``r_t + rbar_t`` (Eq. 7). Which params ``p`` a potential uses is its
``select`` function, called inside the jitted update with the params of that moment:

* ``base``     -- no shaping: phi is exactly zero.
* ``tap-self`` -- the agent's live target networks: phi(s) = Q_theta'(s, pi_phi'(s)) (Eq. 5).
* ``tap-same`` / ``tap-cross`` -- the frozen target networks of another run on the same task /
  on another task with equal observation and action sizes (Sec. 5), restored by
  ``tapjax.priors``; phi is the prior run's own value function V_prior(s), and ``select``
  returns the frozen pytree carried in the train state, never updated.

Adding a method is one ``Potential`` plus a registry line.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from tapjax.errors import TapjaxError


class Potential(NamedTuple):
  """A shaping method.

  select: (agent_state, frozen_params) -> potential params used for this update.
  uses_agent_value: True if phi is the agent's state value V(p, obs) = Q_p(obs, pi_p(obs)).
  phi: otherwise the potential function (params, obs [B, obs_dim]) -> [B]; None is zero.
  needs_prior: True if the frozen params come from another run (``--prior``).
  """

  name: str
  select: Any
  uses_agent_value: bool
  phi: Any = None
  needs_prior: bool = False


def zero_phi(params: Any, obs: chex.Array) -> chex.Array:
  """The Base potential: exactly zero."""
  del params
  return jnp.zeros(obs.shape[:-1], obs.dtype)


POTENTIALS: dict[str, Potential] = {
  "base": Potential("base", select=lambda agent, frozen: None, uses_agent_value=False),
  "tap-self": Potential(
    "tap-self", select=lambda agent, frozen: agent.target_params, uses_agent_value=True
  ),
  # phi is the prior run's value function, filled in when the prior is loaded.
  "tap-same": Potential(
    "tap-same", select=lambda agent, frozen: frozen, uses_agent_value=False, needs_prior=True
  ),
  "tap-cross": Potential(
    "tap-cross", select=lambda agent, frozen: frozen, uses_agent_value=False, needs_prior=True
  ),
}


def potential_phi(potential: Potential, agent_value: Any) -> Any:
  """The phi an agent shapes with: its own ``value``, the potential's own phi, or zero."""
  if potential.uses_agent_value:
    return agent_value
  return potential.phi if potential.phi is not None else zero_phi


def get_potential(name: str) -> Potential:
  if name not in POTENTIALS:
    raise TapjaxError(f"unknown shaping {name!r}; valid: {', '.join(POTENTIALS)}")
  return POTENTIALS[name]


def shaping_reward(
  phi: Any,
  params: Any,
  obs_tm1: chex.Array,
  obs_t: chex.Array,
  discount_t: chex.Array,
) -> chex.Array:
  """TAP paper Eq. (6) on a batch: ``discount_t * phi(obs_t) - phi(obs_tm1)``.

  ``discount_t`` already includes gamma and is 0 only at a true terminal, where the next
  potential is zero. Both potentials come from one batched pass of ``phi``. The result is a
  target: gradients are stopped.

  Shapes: obs_tm1, obs_t [B, obs_dim]; discount_t [B] -> [B].
  """
  chex.assert_rank([obs_tm1, obs_t, discount_t], [2, 2, 1])
  batch = obs_tm1.shape[0]
  both = phi(params, jnp.concatenate([obs_tm1, obs_t], axis=0))
  chex.assert_shape(both, (2 * batch,))
  phi_tm1, phi_t = both[:batch], both[batch:]
  return jax.lax.stop_gradient(discount_t * phi_t - phi_tm1)
