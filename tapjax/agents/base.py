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
  """The params of an agent's target value V', TAP's potential params (paper Eq. 5): the
  slowly-moving target networks (SAC, which keeps no target actor: its current policy and
  temperature as ``actor``)."""

  actor: Any
  critic: Any


def mean_over_chunk(metrics: dict[str, chex.Array], index: chex.Array) -> dict[str, chex.Array]:
  """A chunk's metrics: the mean of each over its updates (``Agent.summarize``'s default)."""
  del index
  return {name: jnp.mean(v) for name, v in metrics.items()}


class Agent(NamedTuple):
  """Pure functions of an agent; the trainer calls these and knows no algorithm.

  init:    (key) -> agent state (has ``.actor_params``, what ``act`` takes, and
    ``.target_params``, what ``value`` takes)
  act:     (actor_params, obs [obs_dim]) -> the evaluation policy's action [action_dim]
  explore: (state, obs [obs_dim], key, hp) -> the action taken while training
  warmup:  (key) -> the action taken before training starts (``start_steps``)
  value:   (target_params, obs [B, obs_dim]) -> [B], the target value V'(s), TAP's potential
  update:  (state, batch, shaper, key, hp, index) -> (state, metrics). ``shaper`` is a
    ``tapjax.shaping.Shaper`` (the shaping method bound to its state and this batch: the agent
    evaluates its target value V' where the shaper asks and builds its target from the reward
    term and discount the shaper returns). ``hp`` is this member's traced hyperparameters
    (``{name: []}``, the ``traced`` fields of ``TrainConfig``). ``index`` is the update's
    position in its chunk, the same for every member: a Python int, or a traced int32 that is
    not batched over members, so a schedule on it (TD3's delayed actor) stays a real branch
  period:  the update schedule repeats every ``period`` updates (a chunk holds whole periods)
  summarize: (metrics {name: [K]}, index [K]) -> {name: []}, a chunk's metrics from its updates'
  metric_names: every key ``update`` may return
  """

  init: Any
  act: Any
  explore: Any
  warmup: Any
  value: Any
  update: Any
  metric_names: tuple[str, ...]
  period: int = 1
  summarize: Any = mean_over_chunk


def uniform_action(action_dim: int) -> Any:
  """``warmup`` drawing each action uniformly from [-1, 1]^action_dim (TD3's start steps)."""

  def warmup(key: chex.Array) -> chex.Array:
    return jax.random.uniform(key, (action_dim,), minval=-1.0, maxval=1.0)

  return warmup


def gaussian_exploration(act: Any) -> Any:
  """``explore`` adding N(0, hp["expl_noise"]) to the deterministic action, clipped to
  [-1, 1] (TD3's and D4PG's exploration, paper Table 1)."""

  def explore(state: Any, obs: chex.Array, key: chex.Array, hp: dict[str, chex.Array]):
    action = act(state.actor_params, obs)
    noise = hp["expl_noise"] * jax.random.normal(key, action.shape)
    return jnp.clip(action + noise, -1.0, 1.0)

  return explore


def target_rows(batch: Any, value_at: tuple[str, ...]) -> tuple[chex.Array, dict[str, int]]:
  """The observations of one fused target pass: ``[s_t; the others value_at names]`` [(1 + n)
  * B, obs_dim], and each name's row block in it (``s_t`` is block 0). The agents evaluate their
  bootstrap and the shaping's V' in this one pass: fewer, larger matmuls than one pass each."""
  others = [name for name in value_at if name != "obs_t"]
  obs = jnp.concatenate([batch.obs_t, *(getattr(batch, n) for n in others)])
  return obs, {"obs_t": 0, **{n: j + 1 for j, n in enumerate(others)}}


def block(x: chex.Array, j: int, b: int) -> chex.Array:
  """Row block ``j`` (of ``b`` rows) of ``x``'s leading axis."""
  return x[j * b : (j + 1) * b]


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
