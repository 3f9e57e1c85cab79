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

* ``hurl`` -- not PBRS: HuRL (Cheng et al., 2021), the baseline of the paper's Sec. 5, with a
  frozen heuristic h from a prior run: a value net fit to Monte-Carlo returns of its snapshots
  (``tapjax.heuristics``, HuRL-MC as the paper) or its own V_prior. The critic learns with
  the reward ``r + (1 - lam) * gamma * d * h(s')`` and the discount ``lam * gamma * d``, lam
  annealed from ``--hurl-lambda0`` to 1 (``hurl_lambda``, ``heuristic_terms``); at lam = 1 it
  is the base algorithm exactly.

* ``dpbrs`` -- a baseline of the paper's Sec. 5, DPBRS (Badnava et al.), reconstructed from
  summaries of its paper (the paper itself was not available to us): the potential of a state
  is its episode's return so far, normalised by the smallest and largest returns of the
  episodes completed so far, ``phi = (G - G_min) / (G_max - G_min)`` (0 until two different
  returns were seen). Its params are that running range, kept per seed in the train state and
  updated as episodes end; the replay buffer keeps each row's ``G`` (``g_tm1``), and the next
  state's is ``g_tm1 + r_t``. The potential is then a function of the return so far, not of
  the observation: PBRS on the MDP whose state is augmented with G.

Adding a method is one ``Potential`` plus a registry line.
"""

from __future__ import annotations

import math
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
  heuristic: True if phi is HuRL's heuristic h, mixed into reward and discount
    (``heuristic_terms``), instead of a PBRS potential.
  episodic: True if phi is a function of the episode's return so far (params, g [B]) -> [B],
    not of the observation (DPBRS, ``episodic_shaping``); the params are the running range of
    completed episodes' returns (``returns_range_init``/``returns_range_update``).
  """

  name: str
  select: Any
  uses_agent_value: bool
  phi: Any = None
  needs_prior: bool = False
  heuristic: bool = False
  episodic: bool = False


def zero_phi(params: Any, obs: chex.Array) -> chex.Array:
  """The Base potential: exactly zero."""
  del params
  return jnp.zeros(obs.shape[:-1], obs.dtype)


def dpbrs_phi(returns_range: chex.Array, g: chex.Array) -> chex.Array:
  """DPBRS's potential of returns so far ``g`` [B]: ``(g - G_min) / (G_max - G_min)`` with
  ``returns_range = [G_min, G_max]``; 0 while G_max <= G_min (no or one distinct return)."""
  chex.assert_shape(returns_range, (2,))
  g_min, g_max = returns_range[0], returns_range[1]
  width = g_max - g_min
  return jnp.where(width > 0, (g - g_min) / jnp.where(width > 0, width, 1.0), 0.0)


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
  "hurl": Potential(
    "hurl",
    select=lambda agent, frozen: frozen,
    uses_agent_value=False,
    needs_prior=True,
    heuristic=True,
  ),
  "dpbrs": Potential(
    "dpbrs",
    select=lambda agent, frozen: frozen,  # the train state's running range, not frozen
    uses_agent_value=False,
    phi=dpbrs_phi,
    episodic=True,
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


def episodic_shaping(
  phi: Any,
  params: Any,
  g_tm1: chex.Array,
  r_t: chex.Array,
  discount_t: chex.Array,
) -> chex.Array:
  """Eq. (6) with a potential of the return so far: ``discount_t * phi(g_tm1 + r_t) -
  phi(g_tm1)``; ``g_tm1`` is the episode's return before the step, so ``g_tm1 + r_t`` is the
  next state's. Gradients are stopped.

  Shapes: g_tm1, r_t, discount_t [B] -> [B].
  """
  chex.assert_rank([g_tm1, r_t, discount_t], 1)
  chex.assert_equal_shape([g_tm1, r_t, discount_t])
  return jax.lax.stop_gradient(discount_t * phi(params, g_tm1 + r_t) - phi(params, g_tm1))


def returns_range_init() -> chex.Array:
  """``[G_min, G_max]`` before any episode ended: an empty range (+inf, -inf)."""
  return jnp.array([jnp.inf, -jnp.inf], jnp.float32)


def returns_range_update(
  returns_range: chex.Array, ended: chex.Array, episode_return: chex.Array
) -> chex.Array:
  """Widens ``[G_min, G_max]`` by ``episode_return`` if ``ended`` (a completed episode: a
  time limit, not a physics fault, whose return is partial). Shapes: [2], [], [] -> [2]."""
  chex.assert_shape(returns_range, (2,))
  g_min = jnp.where(ended, jnp.minimum(returns_range[0], episode_return), returns_range[0])
  g_max = jnp.where(ended, jnp.maximum(returns_range[1], episode_return), returns_range[1])
  return jnp.stack([g_min, g_max]).astype(returns_range.dtype)


_ARTANH_099 = math.atanh(0.99)


def hurl_lambda(
  updates: chex.Array, lambda0: float, epoch_updates: int, n_epochs: float
) -> chex.Array:
  """HuRL's mixing coefficient after ``updates`` critic updates, as in the authors' code:

      lam_k = lam0 + (1 - lam0) * min(1, tanh(k / (N - 1) * artanh(0.99)) / 0.99)

  clipped to [0, 1], with epoch k = updates // epoch_updates (it changes once per epoch) and
  N = ls_rate * (training epochs) passed as ``n_epochs``; lam reaches 1 at epoch N - 1.
  """
  k = (updates // epoch_updates).astype(jnp.float32)
  ramp = jnp.tanh(k / max(n_epochs - 1.0, 1.0) * _ARTANH_099) / 0.99
  return jnp.clip(lambda0 + (1.0 - lambda0) * jnp.minimum(1.0, ramp), 0.0, 1.0)


def heuristic_terms(
  h: Any, params: Any, obs_t: chex.Array, discount_t: chex.Array, lam: chex.Array
) -> tuple[chex.Array, chex.Array]:
  """HuRL's reshaped problem on a batch: the extra reward ``(1 - lam) * discount_t * h(obs_t)``
  and the new discount ``lam * discount_t`` (``discount_t`` includes gamma and is 0 at a true
  terminal, which also masks h). The target is then ``r + extra + discount * Q'``.

  Shapes: obs_t [B, obs_dim]; discount_t [B]; lam [] -> ([B], [B]).
  """
  chex.assert_rank([obs_t, discount_t, lam], [2, 1, 0])
  h_t = h(params, obs_t)
  chex.assert_equal_shape([h_t, discount_t])
  extra = jax.lax.stop_gradient((1.0 - lam) * discount_t * h_t)
  return extra, lam * discount_t


def hurl_lambda_of(config: Any, updates: chex.Array) -> chex.Array:
  """``hurl_lambda`` with a ``TrainConfig``'s schedule: an epoch is ``chunk_steps`` updates,
  and the run trains (steps - start_steps) / chunk_steps epochs, times ``hurl_ls_rate``."""
  epochs = (config.steps - config.start_steps) // config.chunk_steps
  return hurl_lambda(updates, config.hurl_lambda0, config.chunk_steps, config.hurl_ls_rate * epochs)
