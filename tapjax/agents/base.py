"""What every agent provides, so the trainer and the shaping methods need not know which one
runs."""

from __future__ import annotations

from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct


@struct.dataclass
class TargetParams:
  """The slowly-moving target networks; TAP's potential params (paper Eq. 5)."""

  actor: Any
  critic: Any


class Agent(NamedTuple):
  """Pure functions of an agent.

  init:   (key) -> agent state (has ``.target_params`` and ``.actor_params``)
  act:    (actor_params, obs [obs_dim]) -> deterministic action [action_dim]
  value:  (TargetParams, obs [B, obs_dim]) -> [B], V(s) = Q(s, pi(s)) used as TAP potential
  update: (state, batch, shaper, key, update_actor) -> (state, metrics); ``shaper`` is a
    ``tapjax.shaping.Shaper`` (the shaping method bound to its state and this batch: the agent
    evaluates its target value V' where the shaper asks and builds its target from the reward
    term and discount the shaper returns); update_actor is a Python bool or a traced scalar
    bool (see ``maybe_actor_step``)
  metric_names: every key ``update`` may return; ``actor_loss`` is the actor step's (NaN, or
    absent for a static False, when the step skipped the actor).
  """

  init: Any
  act: Any
  value: Any
  update: Any
  metric_names: tuple[str, ...]


@struct.dataclass
class ActorCriticState:
  """Params, targets and optimizer states of a deterministic actor-critic (TD3, D4PG)."""

  actor_params: Any
  critic_params: Any  # critic ensemble stacked on a leading axis (TD3: 2, D4PG: 1)
  target_params: TargetParams
  actor_opt: Any
  critic_opt: Any
  updates: chex.Array  # [] int32, critic updates done


def init_actor_critic(key: chex.Array, networks, actor_opt, critic_opt) -> ActorCriticState:
  """Fresh networks; the targets start equal to them."""
  k_actor, k_critic = jax.random.split(key)
  actor_params = networks.actor_init(k_actor)
  critic_params = networks.critic_init(k_critic)
  return ActorCriticState(
    actor_params=actor_params,
    critic_params=critic_params,
    target_params=TargetParams(actor=actor_params, critic=critic_params),
    actor_opt=actor_opt.init(actor_params),
    critic_opt=critic_opt.init(critic_params),
    updates=jnp.zeros((), jnp.int32),
  )


def critic_step(
  state: ActorCriticState, critic_loss: Any, critic_opt
) -> tuple[ActorCriticState, chex.Array, Any]:
  """One optimizer step on ``critic_loss(critic_params) -> (loss, aux)``; counts the update."""
  (loss, aux), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic_params)
  updates, opt_state = critic_opt.update(grads, state.critic_opt, state.critic_params)
  critic_params = optax.apply_updates(state.critic_params, updates)
  state = state.replace(
    critic_params=critic_params, critic_opt=opt_state, updates=state.updates + 1
  )
  return state, loss, aux


def actor_and_target_step(
  state: ActorCriticState, actor_loss: Any, actor_opt, tau: float
) -> tuple[ActorCriticState, chex.Array]:
  """One actor step on ``actor_loss(actor_params)``, then Polyak-averages both targets
  towards the new actor and the (already updated) critic."""
  loss, grads = jax.value_and_grad(actor_loss)(state.actor_params)
  updates, opt_state = actor_opt.update(grads, state.actor_opt, state.actor_params)
  actor_params = optax.apply_updates(state.actor_params, updates)
  target_params = optax.incremental_update(
    TargetParams(actor=actor_params, critic=state.critic_params), state.target_params, tau
  )
  state = state.replace(actor_params=actor_params, actor_opt=opt_state, target_params=target_params)
  return state, loss


def maybe_actor_step(
  state: ActorCriticState, actor_loss: Any, actor_opt, tau: float, update_actor: bool | chex.Array
) -> tuple[ActorCriticState, chex.Array | None]:
  """``actor_and_target_step`` if ``update_actor``: a Python bool decides at trace time (loss
  None when skipped); a traced bool through ``lax.cond`` (loss NaN when skipped), so a scan
  body holds one update that does the delayed actor step only on every d-th iteration."""
  if isinstance(update_actor, bool):
    if not update_actor:
      return state, None
    return actor_and_target_step(state, actor_loss, actor_opt, tau)
  return jax.lax.cond(
    update_actor,
    lambda s: actor_and_target_step(s, actor_loss, actor_opt, tau),
    lambda s: (s, jnp.full((), jnp.nan, jnp.float32)),
    state,
  )
