"""SAC (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and Applications": twin critics,
automatic temperature), shaped by whatever method it is handed: TAP on a base method the paper
did not use.

The paper's settings where it has them (Table 1: 256-256 networks, batch 256, Adam 1e-3 for
actor and critics, tau 0.005, 8000 random start steps); SAC's own otherwise. Choices, and why:

* Actor: a Gaussian on the pre-tanh action, mean and log-std from one MLP head (log-std clipped
  to [-20, 2], as Haarnoja's code), squashed by tanh with the log-likelihood corrected for it
  (Appendix C of the paper above). It acts by sampling (``explore``; ``--expl-noise`` is
  unused) and is evaluated at its mean action tanh(mu(s)) (``act``), as SAC is evaluated.
* Temperature alpha = exp(log_alpha), learned towards the target entropy -|A| (the paper's
  heuristic), starting at alpha = 1 (its code's default), with the actor's learning rate.
* Critic target: y = r + shaping + discount * (min_i Q'_i(s', a') - alpha log pi(a'|s')), one
  sample a' ~ pi(.|s') of the current policy; SAC keeps no target actor. The target critics are
  Polyak-averaged after every update (``policy_freq`` 1: the actor steps on every update too).
* TAP's potential (``value``, and TAP-Self inside the update): the target soft value
  V'(s) = min_i Q'_i(s, a) - alpha log pi(a|s), evaluated at the mean action a = tanh(mu(s))
  rather than at a sample, so that the potential is a deterministic function of the params of
  the moment (a sampled potential would add its own noise to every shaped target) and a frozen
  prior's potential is the same function (TAP-Same/Cross, HuRL's ``critic`` heuristic). For
  that, SAC's ``target_params`` holds the target critics and, as its "actor", the current
  policy with its temperature (``{"policy", "log_alpha"}``), refreshed after every actor step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from tapjax.agents.base import Agent, TargetParams, block, target_rows, uniform_action
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.networks import MLP, Networks, make_networks

if TYPE_CHECKING:  # the shaping package imports the agents (through its priors)
  from tapjax.shaping.base import Shaper

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
INIT_ALPHA = 1.0


@struct.dataclass
class SACState:
  actor_params: Any  # the Gaussian policy's head
  critic_params: Any  # twin critics stacked on a leading axis
  target_params: TargetParams  # actor: {"policy": actor_params, "log_alpha"}; critic: targets
  log_alpha: chex.Array  # [] float32
  actor_opt: Any
  critic_opt: Any
  alpha_opt: Any
  updates: chex.Array  # [] int32, critic updates done


def networks(config, obs_dim: int, action_dim: int) -> Networks:
  """Twin scalar critics, and a policy head with 2 x action_dim outputs (mean, log-std);
  ``Networks.actor`` returns that head's raw output [B, 2 * action_dim]."""
  critics = make_networks(obs_dim, action_dim, config.hidden, 2, 1, config.matmul_dtype)
  head = MLP(tuple(config.hidden), 2 * action_dim, config.matmul_dtype)
  obs = jnp.zeros((1, obs_dim), jnp.float32)
  return critics._replace(
    actor_init=lambda key: head.init(key, obs)["params"],
    actor=lambda p, o: head.apply({"params": p}, o),
  )


def validate(config) -> None:
  """SAC steps its actor, temperature and targets on every update."""
  if config.policy_freq != 1:
    raise TapjaxError(
      "--algo sac updates actor, temperature and targets after every critic update; pass "
      f"--policy-freq 1 (got {config.policy_freq})"
    )


def squashed_gaussian(head: chex.Array, eps: chex.Array | None) -> tuple[chex.Array, chex.Array]:
  """(action, log pi(action)) of the tanh-squashed Gaussian whose mean and log-std are
  ``head``'s halves [B, 2A]: at mu + sigma * eps, or at the mean if ``eps`` is None. The
  log-likelihood includes tanh's correction, sum log(1 - tanh(u)^2), in its stable form."""
  mu, log_std = jnp.split(head, 2, axis=-1)
  log_std = jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)
  u = mu if eps is None else mu + jnp.exp(log_std) * eps
  z = (u - mu) * jnp.exp(-log_std)
  log_normal = -0.5 * jnp.square(z) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
  log_tanh = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))  # log(1 - tanh(u)^2)
  return jnp.tanh(u), jnp.sum(log_normal - log_tanh, axis=-1)


def make_sac(config, networks) -> Agent:
  """SAC as a pure-function agent. ``config`` is a resolved ``TrainConfig`` (static fields read
  here; learning rates and tau come in each update's ``hp``); ``networks`` from ``networks``."""
  action_dim = networks.action_dim
  target_entropy = -float(action_dim)

  def init(key: chex.Array) -> SACState:
    k_actor, k_critic = jax.random.split(key)
    actor_params = networks.actor_init(k_actor)
    critic_params = networks.critic_init(k_critic)
    log_alpha = jnp.asarray(jnp.log(INIT_ALPHA), jnp.float32)
    adam = optax.adam(config.actor_lr)  # Adam's state does not depend on its learning rate
    return SACState(
      actor_params=actor_params,
      critic_params=critic_params,
      target_params=TargetParams(
        actor={"policy": actor_params, "log_alpha": log_alpha}, critic=critic_params
      ),
      log_alpha=log_alpha,
      actor_opt=adam.init(actor_params),
      critic_opt=adam.init(critic_params),
      alpha_opt=adam.init(log_alpha),
      updates=jnp.zeros((), jnp.int32),
    )

  def act(actor_params: Any, obs: chex.Array) -> chex.Array:
    return squashed_gaussian(networks.actor(actor_params, obs[None]), None)[0][0]

  def explore(state: SACState, obs: chex.Array, key: chex.Array, hp: dict[str, chex.Array]):
    del hp  # SAC explores by sampling its policy
    head = networks.actor(state.actor_params, obs[None])
    return squashed_gaussian(head, jax.random.normal(key, (1, action_dim)))[0][0]

  def soft_value(critic_params, head, log_alpha, obs, eps=None) -> chex.Array:
    a, logp = squashed_gaussian(head, eps)
    q = networks.critic(critic_params, obs, a)  # [2, B]
    return jnp.min(q, axis=0) - jnp.exp(log_alpha) * logp

  def value(params: TargetParams, obs: chex.Array) -> chex.Array:
    """V'(s) = min_i Q'_i(s, a) - alpha log pi(a|s) at the mean action (module docstring)."""
    head = networks.actor(params.actor["policy"], obs)
    return soft_value(params.critic, head, params.actor["log_alpha"], obs)

  def update(
    state: SACState,
    batch: Transition,
    shaper: Shaper,
    key: chex.Array,
    hp: dict[str, chex.Array],
    index: int | chex.Array,
  ):
    del index  # no schedule: every update steps critics, actor, temperature and targets
    chex.assert_rank([batch.obs_tm1, batch.a_tm1, batch.r_t], [2, 2, 1])
    b = batch.r_t.shape[0]
    k_next, k_actor = jax.random.split(key)
    alpha = jnp.exp(state.log_alpha)

    # One policy pass over s_t and the other observations the shaping asks V' at; one target
    # critic pass over (s_t, a' ~ pi) and each (s, tanh(mu(s))) asked for.
    names = shaper.value_at
    obs, at = target_rows(batch, names)
    head = networks.actor(state.actor_params, obs)
    a_next, logp_next = squashed_gaussian(
      block(head, 0, b), jax.random.normal(k_next, (b, action_dim))
    )
    means = [squashed_gaussian(block(head, at[n], b), None) for n in names]
    q = networks.critic(
      state.target_params.critic,
      jnp.concatenate([batch.obs_t, *(getattr(batch, n) for n in names)]),
      jnp.concatenate([a_next, *(a for a, _ in means)]),
    )  # [2, (1 + len(names)) * B]
    soft_next = jnp.min(q[:, :b], axis=0) - alpha * logp_next
    values = {
      n: jnp.min(q[:, (i + 1) * b : (i + 2) * b], axis=0) - alpha * logp
      for i, (n, (_, logp)) in enumerate(zip(names, means, strict=True))
    }
    shaped = shaper.apply(values, state.updates)
    y = jax.lax.stop_gradient(batch.r_t + shaped.shaping_t + shaped.discount_t * soft_next)

    def critic_loss(critic_params):
      q = networks.critic(critic_params, batch.obs_tm1, batch.a_tm1)  # [2, B]
      return jnp.sum(jnp.mean(jnp.square(q - y[None]), axis=1)), q

    (c_loss, q_tm1), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic_params)
    updates, critic_opt = optax.adam(hp["critic_lr"]).update(grads, state.critic_opt)
    critic_params = optax.apply_updates(state.critic_params, updates)

    eps = jax.random.normal(k_actor, (b, action_dim))

    def actor_loss(actor_params):
      a, logp = squashed_gaussian(networks.actor(actor_params, batch.obs_tm1), eps)
      q = jnp.min(networks.critic(critic_params, batch.obs_tm1, a), axis=0)
      return jnp.mean(alpha * logp - q), logp

    (a_loss, logp), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor_params)
    updates, actor_opt = optax.adam(hp["actor_lr"]).update(grads, state.actor_opt)
    actor_params = optax.apply_updates(state.actor_params, updates)

    entropy_gap = jax.lax.stop_gradient(jnp.mean(logp) + target_entropy)
    alpha_grad = -entropy_gap  # d/d log_alpha of -log_alpha * (log pi + target entropy)
    updates, alpha_opt = optax.adam(hp["actor_lr"]).update(alpha_grad, state.alpha_opt)
    log_alpha = optax.apply_updates(state.log_alpha, updates)

    target_critic = optax.incremental_update(critic_params, state.target_params.critic, hp["tau"])
    state = SACState(
      actor_params=actor_params,
      critic_params=critic_params,
      target_params=TargetParams(
        actor={"policy": actor_params, "log_alpha": log_alpha}, critic=target_critic
      ),
      log_alpha=log_alpha,
      actor_opt=actor_opt,
      critic_opt=critic_opt,
      alpha_opt=alpha_opt,
      updates=state.updates + 1,
    )
    metrics = {
      "critic_loss": c_loss,
      "actor_loss": a_loss,
      "q_mean": jnp.mean(q_tm1),
      "target_mean": jnp.mean(y),
      "shaping_mean": jnp.mean(shaped.shaping_t),
      "alpha": alpha,
      "entropy": -jnp.mean(logp),
      **shaped.metrics,
    }
    return state, metrics

  names = (
    "critic_loss",
    "actor_loss",
    "q_mean",
    "target_mean",
    "shaping_mean",
    "alpha",
    "entropy",
  )
  return Agent(
    init=init,
    act=act,
    explore=explore,
    warmup=uniform_action(action_dim),
    value=value,
    update=update,
    metric_names=names,
  )


make = make_sac
