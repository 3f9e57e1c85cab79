"""TD3 (Fujimoto et al., 2018), TAP paper Table 1, shaped by whatever method it is handed.

``make_td3`` returns pure functions. ``update`` takes a ``tapjax.shaping.Shaper`` (a shaping
method bound to its state and the batch): the agent evaluates its target networks at the
observations the method asks for (``value_at``) in the same pass as its bootstrap, hands it
those values, and builds the clipped double-Q target from the reward term and discount the
method returns. The delayed actor/target step is ``update_actor``: a Python bool, or a traced
bool inside the trainer's scan (``lax.cond``, see ``agents.base.maybe_actor_step``).
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax

from tapjax.agents.base import (
  ActorCriticState,
  Agent,
  TargetParams,
  critic_step,
  init_actor_critic,
  maybe_actor_step,
)
from tapjax.envs import Transition
from tapjax.shaping.base import Shaper


def td3_target(
  r_t: chex.Array,
  discount_t: chex.Array,
  q_t: chex.Array,
  shaping_t: chex.Array,
) -> chex.Array:
  """Clipped double-Q target with a shaped reward, for a batch.

  y = (r_t + rbar_t) + discount_t * min_i Q'_i(s_t, a~_t), TAP paper Eqs. (2), (7).
  ``q_t`` [2, B] are the twin target critics at the smoothed target action. At a time limit
  ``discount_t`` is still gamma: a truncation bootstraps.
  """
  chex.assert_rank([r_t, discount_t, q_t, shaping_t], [1, 1, 2, 1])
  return jax.lax.stop_gradient(r_t + shaping_t + discount_t * jnp.min(q_t, axis=0))


def make_td3(config, networks) -> Agent:
  """TD3 as a pure-function agent. ``config`` is a resolved ``TrainConfig``."""
  actor_opt = optax.adam(config.actor_lr)
  critic_opt = optax.adam(config.critic_lr)

  def init(key: chex.Array) -> ActorCriticState:
    return init_actor_critic(key, networks, actor_opt, critic_opt)

  def act(actor_params: Any, obs: chex.Array) -> chex.Array:
    return networks.actor(actor_params, obs[None])[0]

  def reduce(q: chex.Array) -> chex.Array:
    """V from the twin critics [2, B]: ``config.tap_critic`` picks Q1' or their minimum."""
    return q[0] if config.tap_critic == "q1" else jnp.min(q, axis=0)

  def value(params: TargetParams, obs: chex.Array) -> chex.Array:
    """V(s) = Q'(s, pi'(s)), TAP's potential (Eq. 5)."""
    return reduce(networks.critic(params.critic, obs, networks.actor(params.actor, obs)))

  def update(
    state: ActorCriticState,
    batch: Transition,
    shaper: Shaper,
    key: chex.Array,
    update_actor: bool,
  ):
    chex.assert_rank([batch.obs_tm1, batch.a_tm1, batch.r_t], [2, 2, 1])
    targets = state.target_params
    b = batch.r_t.shape[0]

    # Target policy smoothing: eps ~ clip(N(0, 0.2), -0.5, 0.5).
    noise = jnp.clip(
      config.policy_noise * jax.random.normal(key, batch.a_tm1.shape),
      -config.noise_clip,
      config.noise_clip,
    )
    # One target-actor pass over s_t and the other observations the shaping asks V' at, and
    # one target-critic pass over (s_t, pi'(s_t) + eps) and each (s, pi'(s)) asked for: fewer,
    # larger matmuls than one pass each (TAP-Self: [s_t; s_tm1] and three row blocks).
    names = shaper.value_at
    others = [name for name in names if name != "obs_t"]
    pi = networks.actor(
      targets.actor, jnp.concatenate([batch.obs_t, *(getattr(batch, n) for n in others)])
    )
    pi_at = {"obs_t": pi[:b], **{n: pi[(j + 1) * b : (j + 2) * b] for j, n in enumerate(others)}}
    a_t = jnp.clip(pi_at["obs_t"] + noise, -1.0, 1.0)
    q = networks.critic(
      targets.critic,
      jnp.concatenate([batch.obs_t, *(getattr(batch, n) for n in names)]),
      jnp.concatenate([a_t, *(pi_at[n] for n in names)]),
    )  # [2, (1 + len(names)) * B]
    q_t = q[:, :b]
    values = {n: reduce(q[:, (i + 1) * b : (i + 2) * b]) for i, n in enumerate(names)}
    shaped = shaper.apply(values, state.updates)
    y = td3_target(batch.r_t, shaped.discount_t, q_t, shaped.shaping_t)

    def critic_loss(critic_params):
      q = networks.critic(critic_params, batch.obs_tm1, batch.a_tm1)  # [2, B]
      return jnp.sum(jnp.mean(jnp.square(q - y[None]), axis=1)), q

    state, c_loss, q = critic_step(state, critic_loss, critic_opt)
    critic_params = state.critic_params
    metrics = {
      "critic_loss": c_loss,
      "q_mean": jnp.mean(q),
      "shaping_mean": jnp.mean(shaped.shaping_t),
      "target_mean": jnp.mean(y),
      **shaped.metrics,
    }

    def actor_loss(actor_params):
      a = networks.actor(actor_params, batch.obs_tm1)
      return -jnp.mean(networks.critic_member(critic_params, 0, batch.obs_tm1, a))

    state, a_loss = maybe_actor_step(state, actor_loss, actor_opt, config.tau, update_actor)
    return state, metrics if a_loss is None else {**metrics, "actor_loss": a_loss}

  names = ("critic_loss", "actor_loss", "q_mean", "target_mean", "shaping_mean")
  return Agent(init=init, act=act, value=value, update=update, metric_names=names)
