"""TD3 (Fujimoto et al., 2018) with a pluggable shaping potential, TAP paper Table 1.

``make_td3`` returns pure functions; the delayed actor/target update is a static flag so the
trainer can unroll ``policy_freq`` critic updates per scan step instead of masking work away.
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
from tapjax.potentials import (
  Potential,
  episodic_shaping,
  heuristic_terms,
  hurl_lambda_of,
  potential_phi,
  shaping_reward,
)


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


def make_td3(config, networks, potential: Potential) -> Agent:
  """TD3 as a pure-function agent. ``config`` is a ``TrainConfig``."""
  actor_opt = optax.adam(config.actor_lr)
  critic_opt = optax.adam(config.critic_lr)

  def init(key: chex.Array) -> ActorCriticState:
    return init_actor_critic(key, networks, actor_opt, critic_opt)

  def act(actor_params: Any, obs: chex.Array) -> chex.Array:
    return networks.actor(actor_params, obs[None])[0]

  def value(params: TargetParams, obs: chex.Array) -> chex.Array:
    """V(s) = Q'(s, pi'(s)); ``config.tap_critic`` picks Q1' or the min of the twins."""
    q = networks.critic(params.critic, obs, networks.actor(params.actor, obs))
    return q[0] if config.tap_critic == "q1" else jnp.min(q, axis=0)

  phi = potential_phi(potential, value)

  def update(
    state: ActorCriticState,
    batch: Transition,
    potential_params: Any,
    key: chex.Array,
    update_actor: bool,
  ):
    chex.assert_rank([batch.obs_tm1, batch.a_tm1, batch.r_t], [2, 2, 1])
    discount_t = config.gamma * batch.discount_t
    targets = state.target_params

    # Target policy smoothing: eps ~ clip(N(0, 0.2), -0.5, 0.5).
    noise = jnp.clip(
      config.policy_noise * jax.random.normal(key, batch.a_tm1.shape),
      -config.noise_clip,
      config.noise_clip,
    )
    if potential.name == "tap-self":
      # Fused TAP-Self pass (same values as the generic path, fewer and larger matmuls): one
      # target-actor pass over [s_t; s_tm1] and one target-critic pass over
      # [(s_t, pi'(s_t) + eps); (s_t, pi'(s_t)); (s_tm1, pi'(s_tm1))].
      b = batch.r_t.shape[0]
      pi = networks.actor(potential_params.actor, jnp.concatenate([batch.obs_t, batch.obs_tm1]))
      pi_t, pi_tm1 = pi[:b], pi[b:]
      a_t = jnp.clip(pi_t + noise, -1.0, 1.0)
      q = networks.critic(
        potential_params.critic,
        jnp.concatenate([batch.obs_t, batch.obs_t, batch.obs_tm1]),
        jnp.concatenate([a_t, pi_t, pi_tm1]),
      )
      reduce = (lambda v: v[0]) if config.tap_critic == "q1" else (lambda v: jnp.min(v, axis=0))
      q_t, phi_t, phi_tm1 = q[:, :b], reduce(q[:, b : 2 * b]), reduce(q[:, 2 * b :])
      shaping_t = jax.lax.stop_gradient(discount_t * phi_t - phi_tm1)  # Eq. (6)
    else:
      a_t = jnp.clip(networks.actor(targets.actor, batch.obs_t) + noise, -1.0, 1.0)
      q_t = networks.critic(targets.critic, batch.obs_t, a_t)
      if potential.name == "base":
        shaping_t = jnp.zeros_like(batch.r_t)
      elif potential.heuristic:  # HuRL: extra reward and a smaller discount, not PBRS
        lam = hurl_lambda_of(config, state.updates)
        shaping_t, discount_t = heuristic_terms(phi, potential_params, batch.obs_t, discount_t, lam)
      elif potential.episodic:  # DPBRS: a potential of the return so far
        shaping_t = episodic_shaping(phi, potential_params, batch.g_tm1, batch.r_t, discount_t)
      else:
        shaping_t = shaping_reward(phi, potential_params, batch.obs_tm1, batch.obs_t, discount_t)
    y = td3_target(batch.r_t, discount_t, q_t, shaping_t)

    def critic_loss(critic_params):
      q = networks.critic(critic_params, batch.obs_tm1, batch.a_tm1)  # [2, B]
      return jnp.sum(jnp.mean(jnp.square(q - y[None]), axis=1)), q

    state, c_loss, q = critic_step(state, critic_loss, critic_opt)
    critic_params = state.critic_params
    metrics = {
      "critic_loss": c_loss,
      "q_mean": jnp.mean(q),
      "shaping_mean": jnp.mean(shaping_t),
      "target_mean": jnp.mean(y),
    }

    if potential.heuristic:
      metrics["hurl_lambda"] = lam

    def actor_loss(actor_params):
      a = networks.actor(actor_params, batch.obs_tm1)
      return -jnp.mean(networks.critic_member(critic_params, 0, batch.obs_tm1, a))

    state, a_loss = maybe_actor_step(state, actor_loss, actor_opt, config.tau, update_actor)
    return state, metrics if a_loss is None else {**metrics, "actor_loss": a_loss}

  names = ("critic_loss", "actor_loss", "q_mean", "target_mean", "shaping_mean")
  names += ("hurl_lambda",) if potential.heuristic else ()
  return Agent(init=init, act=act, value=value, update=update, metric_names=names)
