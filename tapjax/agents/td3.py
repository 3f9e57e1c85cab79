"""TD3 (Fujimoto et al., 2018), TAP paper Table 1, shaped by whatever method it is handed.

``make_td3`` returns pure functions. ``update`` takes a ``tapjax.shaping.Shaper`` (a shaping
method bound to its state and the batch): the agent evaluates its target networks at the
observations the method asks for (``value_at``) in the same pass as its bootstrap, hands it
those values, and builds the clipped double-Q target from the reward term and discount the
method returns. TD3 owns its schedule: the actor and the targets step on every
``policy_freq``-th update of a chunk (its ``index``: a Python int, or the trainer's scan index,
then a ``lax.cond``, see ``agents.base.maybe_actor_step``). Its exploration is Gaussian noise on
the deterministic action, its warm-up uniform random actions. The swept hyperparameters (learning
rates, tau, the target-smoothing noise) come in ``hp``; the optimizers are built from them inside
the update, as ``optax.inject_hyperparams`` does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import chex
import jax
import jax.numpy as jnp
import optax

from tapjax.agents.base import (
  ActorCriticState,
  Agent,
  TargetParams,
  block,
  critic_step,
  gaussian_exploration,
  init_actor_critic,
  maybe_actor_step,
  target_rows,
  uniform_action,
)
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks

if TYPE_CHECKING:  # the shaping package imports the agents (through its priors)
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


def networks(config, obs_dim: int, action_dim: int):
  """TD3's actor and twin scalar critics."""
  return make_networks(obs_dim, action_dim, config.hidden, 2, 1, config.matmul_dtype)


def validate(config) -> None:
  """A chunk holds whole periods of the delayed actor step."""
  if config.chunk_steps % config.policy_freq:
    raise TapjaxError(
      f"--chunk-steps {config.chunk_steps} must be a multiple of --policy-freq {config.policy_freq}"
    )


def make_td3(config, networks) -> Agent:
  """TD3 as a pure-function agent. ``config`` is a resolved ``TrainConfig`` (its static fields
  are read here; the traced ones come in each update's ``hp``)."""
  d = config.policy_freq

  def init(key: chex.Array) -> ActorCriticState:
    # Adam's state does not depend on its learning rate, which each update reads from hp.
    adam = optax.adam(config.actor_lr), optax.adam(config.critic_lr)
    return init_actor_critic(key, networks, *adam)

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
    hp: dict[str, chex.Array],
    index: int | chex.Array,
  ):
    chex.assert_rank([batch.obs_tm1, batch.a_tm1, batch.r_t], [2, 2, 1])
    targets = state.target_params
    b = batch.r_t.shape[0]
    update_actor = True if d == 1 else index % d == d - 1

    # Target policy smoothing: eps ~ clip(N(0, 0.2), -0.5, 0.5).
    noise = jnp.clip(
      hp["policy_noise"] * jax.random.normal(key, batch.a_tm1.shape),
      -hp["noise_clip"],
      hp["noise_clip"],
    )
    # One target-actor pass over s_t and the other observations the shaping asks V' at, and
    # one target-critic pass over (s_t, pi'(s_t) + eps) and each (s, pi'(s)) asked for: fewer,
    # larger matmuls than one pass each (TAP-Self: [s_t; s_tm1] and three row blocks).
    names = shaper.value_at
    obs, at = target_rows(batch, names)
    pi = networks.actor(targets.actor, obs)
    pi_at = {n: block(pi, j, b) for n, j in at.items()}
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

    state, c_loss, q = critic_step(state, critic_loss, optax.adam(hp["critic_lr"]))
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

    actor_opt = optax.adam(hp["actor_lr"])
    state, a_loss = maybe_actor_step(state, actor_loss, actor_opt, hp["tau"], update_actor)
    return state, metrics if a_loss is None else {**metrics, "actor_loss": a_loss}

  def summarize(metrics: dict[str, chex.Array], index: chex.Array) -> dict[str, chex.Array]:
    # The actor's loss is NaN on updates without an actor step: average the others only (a
    # NaN from a diverged actor step still shows).
    actor_steps = index % d == d - 1
    return {
      name: jnp.sum(jnp.where(actor_steps, v, 0.0)) / jnp.sum(actor_steps)
      if name == "actor_loss"
      else jnp.mean(v)
      for name, v in metrics.items()
    }

  names = ("critic_loss", "actor_loss", "q_mean", "target_mean", "shaping_mean")
  return Agent(
    init=init,
    act=act,
    explore=gaussian_exploration(act),
    warmup=uniform_action(networks.action_dim),
    value=value,
    update=update,
    metric_names=names,
    period=d,
    summarize=summarize,
  )


make = make_td3
