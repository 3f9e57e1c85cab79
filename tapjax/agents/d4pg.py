"""D4PG (Barth-Maron et al., 2018), TAP paper Table 2, shaped by whatever method it is handed.

One critic outputs the logits of a categorical return distribution on ``num_atoms`` evenly spaced
atoms ``z`` on [v_min, v_max]. The critic is trained by cross-entropy against the L2 (Cramer)
projection of ``r' + discount * z`` onto ``z``, where the next-state distribution is the target
critic's at (s', pi'(s')) and ``r'`` is the shaped reward (TAP paper Eqs. 2, 6, 7). The
deterministic tanh actor follows the distributional policy gradient, i.e. it maximises the mean
of the critic's distribution, E[Z(s, pi(s))].

Choices, and why:

* No target policy smoothing: D4PG bootstraps from pi'(s') itself, and Table 2 lists no policy
  noise (its "noise clip" row has nothing to clip). ``config.policy_noise`` is unused here.
* No delayed policy update: D4PG updates actor and targets after every critic update (its
  ``period`` is 1 and it ignores the update's ``index``); ``config.validate`` requires
  ``policy_freq == 1`` for D4PG.
* Exploration as TD3's: Gaussian noise ``hp["expl_noise"]`` on the deterministic action, and
  uniform random actions before training starts.
* TAP's potential is the mean of the target distribution, Phi(s) = E[Z'(s, pi'(s))]
  (``value``). The shaped critic then learns Q - Phi (Eq. 9), which is negative where the
  potential overestimates Q, so the default support is symmetric, [-V, V] with V the task's
  largest value (``config.value_bound``: 100 on the Control Suite, 1000 on Meta-World).
* n-step returns (``config.n_step``, default 1 as the paper's code): the replay sampler reads
  the window from consecutive rows (``replay.sample_n_staged``) and hands the update its
  return as ``r_t`` and the bootstrap discount gamma^k d as ``discount_t``, as for a 1-step
  row (gamma d). Shaping needs no change: the shaping terms of a window telescope to
  gamma^k Phi(s_k) - Phi(s_0).
* The shaping method (a ``tapjax.shaping.Shaper``) asks for the target value V' at some batch
  observations (``value_at``); they join the bootstrap pass over s_t, and with no target
  smoothing V'(s_t) is the mean of the bootstrap distribution itself.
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
  actor_and_target_step,
  block,
  critic_step,
  gaussian_exploration,
  init_actor_critic,
  target_rows,
  uniform_action,
)
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks

if TYPE_CHECKING:  # the shaping package imports the agents (through its priors)
  from tapjax.shaping.base import Shaper


def categorical_l2_project(z_p: chex.Array, probs: chex.Array, z_q: chex.Array) -> chex.Array:
  """Projects the categorical distribution (z_p, probs) onto the evenly spaced support z_q.

  The L2 (Cramer) projection of Bellemare et al. (2017): an atom at x between support points
  z_k <= x <= z_k+1 splits its mass linearly between them, (z_k+1 - x)/dz to z_k and
  (x - z_k)/dz to z_k+1; an atom exactly on z_k gives it all its mass; atoms outside
  [z_q[0], z_q[-1]] are first clipped onto the end atoms. Equal to ``rlax.categorical_l2_project``
  for an evenly spaced z_q (``z_q`` must be, e.g. ``jnp.linspace``; this is not checked).
  Working in atom-index units keeps the weights of each source atom summing to 1 exactly.

  Shapes: z_p [n], probs [n], z_q [m] (m >= 2) -> [m].
  """
  chex.assert_rank([z_p, probs, z_q], 1)
  chex.assert_equal_shape([z_p, probs])
  m = z_q.shape[0]
  dz = (z_q[-1] - z_q[0]) / (m - 1)
  b = (jnp.clip(z_p, z_q[0], z_q[-1]) - z_q[0]) / dz  # [n], fractional atom index in [0, m-1]
  w = jnp.clip(1.0 - jnp.abs(b[None, :] - jnp.arange(m, dtype=b.dtype)[:, None]), 0.0, 1.0)
  return w @ probs  # [m]


def clipped_mass(
  z_p: chex.Array, probs: chex.Array, v_min: float, v_max: float
) -> tuple[chex.Array, chex.Array]:
  """Mass of (z_p, probs) strictly below v_min and strictly above v_max, before projection.

  Shapes: z_p [n], probs [n] -> ([], []).
  """
  chex.assert_rank([z_p, probs], 1)
  low = jnp.sum(jnp.where(z_p < v_min, probs, 0.0))
  high = jnp.sum(jnp.where(z_p > v_max, probs, 0.0))
  return low, high


def d4pg_target(
  r_t: chex.Array,
  discount_t: chex.Array,
  shaping_t: chex.Array,
  probs_t: chex.Array,
  z: chex.Array,
) -> tuple[chex.Array, chex.Array, chex.Array]:
  """Distributional target for one transition, TAP paper Eqs. (2), (7) with Z in place of Q.

  The target distribution puts mass ``probs_t[j]`` at ``r_t + shaping_t + discount_t * z[j]``;
  it is projected onto ``z``. ``discount_t`` includes gamma (gamma^n for n-step returns) and is
  0 only at a true terminal; a time limit still bootstraps.

  Shapes: r_t, discount_t, shaping_t []; probs_t [atoms]; z [atoms] ->
  (target probs [atoms], clipped-low mass [], clipped-high mass []).
  """
  chex.assert_rank([r_t, discount_t, shaping_t, probs_t, z], [0, 0, 0, 1, 1])
  z_p = r_t + shaping_t + discount_t * z
  low, high = clipped_mass(z_p, probs_t, z[0], z[-1])
  target = categorical_l2_project(z_p, probs_t, z)
  return jax.lax.stop_gradient(target), low, high


def networks(config, obs_dim: int, action_dim: int):
  """D4PG's actor and one categorical critic with ``config.num_atoms`` logits."""
  return make_networks(obs_dim, action_dim, config.hidden, 1, config.num_atoms, config.matmul_dtype)


def validate(config) -> None:
  """D4PG steps actor and targets on every update: ``policy_freq`` 1."""
  if config.policy_freq != 1:
    raise TapjaxError(
      "--algo d4pg updates actor and targets after every critic update; pass --policy-freq 1 "
      f"(got {config.policy_freq})"
    )


def make_d4pg(config, networks) -> Agent:
  """D4PG as a pure-function agent. ``config`` is a ``TrainConfig``; ``networks`` must have one
  critic with ``config.num_atoms`` outputs (``make_networks(..., 1, config.num_atoms)``)."""
  z = jnp.linspace(config.v_min, config.v_max, config.num_atoms, dtype=jnp.float32)  # [atoms]

  def logits_fn(critic_params: Any, obs: chex.Array, action: chex.Array) -> chex.Array:
    logits = networks.critic_member(critic_params, 0, obs, action)
    chex.assert_shape(logits, (obs.shape[0], config.num_atoms))
    return logits  # [B, atoms]

  def mean_fn(logits: chex.Array) -> chex.Array:
    return jax.nn.softmax(logits) @ z  # [B]

  def init(key: chex.Array) -> ActorCriticState:
    # Adam's state does not depend on its learning rate, which each update reads from hp.
    adam = optax.adam(config.actor_lr), optax.adam(config.critic_lr)
    return init_actor_critic(key, networks, *adam)

  def act(actor_params: Any, obs: chex.Array) -> chex.Array:
    return networks.actor(actor_params, obs[None])[0]

  def value(params: TargetParams, obs: chex.Array) -> chex.Array:
    """V(s) = E[Z'(s, pi'(s))], the mean of the critic's distribution; TAP's Phi (Eq. 5)."""
    return mean_fn(logits_fn(params.critic, obs, networks.actor(params.actor, obs)))

  def update(
    state: ActorCriticState,
    batch: Transition,
    shaper: Shaper,
    key: chex.Array,
    hp: dict[str, chex.Array],
    index: int | chex.Array,
  ):
    del key, index  # no target policy smoothing, no schedule: every update is a full one
    chex.assert_rank([batch.obs_tm1, batch.a_tm1, batch.r_t, batch.discount_t], [2, 2, 1, 1])
    targets = state.target_params
    b = batch.r_t.shape[0]

    # One target pass over s_t and the other observations the shaping asks V' at: the
    # bootstrap distribution at (s_t, pi'(s_t)) and, by its mean, V'(s_t) come from the same
    # rows (TAP-Self: one pass over [s_t; s_tm1]).
    obs, at = target_rows(batch, shaper.value_at)
    probs = jax.nn.softmax(logits_fn(targets.critic, obs, networks.actor(targets.actor, obs)))
    probs_t = probs[:b]
    values = {}
    if shaper.value_at:
      v = probs @ z
      values = {n: block(v, at[n], b) for n in shaper.value_at}
    shaped = shaper.apply(values, state.updates)
    shaping_t, discount_t = shaped.shaping_t, shaped.discount_t
    target_probs, low, high = jax.vmap(d4pg_target, in_axes=(0, 0, 0, 0, None))(
      batch.r_t, discount_t, shaping_t, probs_t, z
    )
    target_mean = batch.r_t + shaping_t + discount_t * (probs_t @ z)  # before projection

    def critic_loss(critic_params):
      logits = logits_fn(critic_params, batch.obs_tm1, batch.a_tm1)
      ce = -jnp.sum(target_probs * jax.nn.log_softmax(logits), axis=-1)  # [B]
      return jnp.mean(ce), logits

    state, c_loss, logits = critic_step(state, critic_loss, optax.adam(hp["critic_lr"]))
    critic_params = state.critic_params
    metrics = {
      "critic_loss": c_loss,
      "q_mean": jnp.mean(mean_fn(logits)),
      "shaping_mean": jnp.mean(shaping_t),
      "target_mean": jnp.mean(jax.lax.stop_gradient(target_mean)),
      "clipped_low": jnp.mean(low),
      "clipped_high": jnp.mean(high),
      **shaped.metrics,
    }

    def actor_loss(actor_params):
      a = networks.actor(actor_params, batch.obs_tm1)
      return -jnp.mean(mean_fn(logits_fn(critic_params, batch.obs_tm1, a)))

    actor_opt = optax.adam(hp["actor_lr"])
    state, a_loss = actor_and_target_step(state, actor_loss, actor_opt, hp["tau"])
    return state, {**metrics, "actor_loss": a_loss}

  names = (
    "critic_loss",
    "actor_loss",
    "q_mean",
    "target_mean",
    "shaping_mean",
    "clipped_low",
    "clipped_high",
  )
  return Agent(
    init=init,
    act=act,
    explore=gaussian_exploration(act),
    warmup=uniform_action(networks.action_dim),
    value=value,
    update=update,
    metric_names=names,
  )


make = make_d4pg
