"""HuRL-MC's heuristic (Cheng et al., 2021; the variant the TAP paper compares with): a value
network fit by Monte-Carlo regression on episodes rolled out by snapshots of a prior run.

For each target seed, every saved snapshot of its prior seed (``potentials/STEP`` up to
``--prior-step``, so policies of mixed quality) acts in the *target* task for
``--hurl-mc-episodes`` episodes, with the run's exploration noise. Each visited state is
labelled with its discounted return to the episode's end, ``G_t = r_t + gamma * G_{t+1}``
(no bootstrap at the time limit, as a Monte-Carlo return). A return that the time limit cuts
off misses gamma^(T-t) V(s_T), which no function of the state alone can fit (at gamma 0.99
and T = 1000 that is over 1% of V in the last 459 steps), so only the steps with
gamma^(T-t) <= 0.01 are labels (the first 541 of 1000; at most the first half of a shorter
episode), and none from a physics fault on. An MLP ``h(s) -> G`` of the run's hidden widths
is fit to them by mean squared error with Adam. The fitted params are the frozen pytree HuRL
shapes with.

Hand-written because it is a few jitted lines on top of the environment and Flax/optax: no
library fits a value net on MJX rollouts of a saved policy.
"""

from __future__ import annotations

import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

from tapjax import envs
from tapjax.networks import MLP


def discounted_returns(r: chex.Array, alive: chex.Array, gamma: float) -> chex.Array:
  """``G_t = r_t + gamma * G_{t+1}`` over one episode [T], zero where not ``alive``."""
  chex.assert_equal_shape([r, alive])

  def back(g_next, x):
    r_t, alive_t = x
    g = jnp.where(alive_t, r_t + gamma * g_next, 0.0)
    return g, g

  _, g = jax.lax.scan(back, jnp.zeros((), r.dtype), (r, alive), reverse=True)
  return g


def label_steps(episode_length: int, gamma: float, tol: float = 0.01) -> int:
  """How many leading steps of an episode are regression labels: those whose return the time
  limit cuts off by a weight gamma^(T-t) <= ``tol``, and at most half of the episode."""
  horizon = math.ceil(math.log(tol) / math.log(gamma)) if gamma < 1.0 else episode_length
  return max(episode_length - horizon, episode_length // 2)


def make_rollout(env, act, episodes: int, noise: float, gamma: float):
  """``rollout(actor_params, key) -> (obs [E*T, obs_dim], G [E*T], weight [E*T])`` for one
  policy: ``episodes`` episodes from fresh random initial states; ``weight`` is 1 on the steps
  that are labels (``label_steps``, before any physics fault)."""
  labelled = jnp.arange(env.episode_length) < label_steps(env.episode_length, gamma)

  def one_episode(actor_params, key):
    k_reset, k_noise = jax.random.split(key)
    state = env.reset(k_reset)

    def body(carry, k):
      state, alive = carry
      obs = state.pipeline.obs
      a = act(actor_params, obs)
      a = jnp.clip(a + noise * jax.random.normal(k, a.shape), -1.0, 1.0)
      state, transition, info = env.step(state, a)
      alive = alive & info.valid
      return (state, alive), (obs, transition.r_t, alive)

    keys = jax.random.split(k_noise, env.episode_length)
    _, (obs, r, alive) = jax.lax.scan(body, (state, jnp.ones((), bool)), keys)
    return obs, discounted_returns(r, alive, gamma), alive & labelled

  def rollout(actor_params, key):
    obs, g, weight = jax.vmap(one_episode, in_axes=(None, 0))(
      actor_params, jax.random.split(key, episodes)
    )
    return obs.reshape(-1, obs.shape[-1]), g.reshape(-1), weight.reshape(-1)

  return rollout


def value_net(hidden: tuple[int, ...], matmul_dtype: str = "float32"):
  """(init(key, obs_dim) -> MLP params, apply(params, obs [B, obs_dim]) -> [B]). ``apply``
  takes ``{"net": MLP params, "lo": [], "hi": []}`` and clips to [lo, hi]: the range of the
  returns h was fit on. Off the states it saw, an MLP extrapolates freely (on cartpole_balance,
  fit on a balancing policy's states, it gave 57-287 on random-action states whose returns
  average 28; HuRL then drove the critic's values past 500)."""
  mlp = MLP(tuple(hidden), 1, matmul_dtype)

  def init(key, obs_dim):
    return mlp.init(key, jnp.zeros((1, obs_dim), jnp.float32))["params"]

  def apply(params, obs):
    return jnp.clip(mlp.apply({"params": params["net"]}, obs)[..., 0], params["lo"], params["hi"])

  return init, apply


def make_fit(
  hidden: tuple[int, ...], steps: int, batch_size: int, lr: float, matmul_dtype: str = "float32"
):
  """``fit(obs [N, d], G [N], weight [N], key) -> (params, final loss)``: Adam on the weighted
  mean squared error, minibatches drawn uniformly from the rows with weight > 0; ``params``
  also hold the range of those rows' returns, which ``apply`` clips to."""
  init, apply = value_net(hidden, matmul_dtype)
  mlp_apply = lambda params, obs: apply({"net": params, "lo": -jnp.inf, "hi": jnp.inf}, obs)  # noqa: E731
  opt = optax.adam(lr)

  def fit(obs, g, weight, key):
    k_init, k_batch = jax.random.split(key)
    params = init(k_init, obs.shape[-1])
    p_row = weight / jnp.sum(weight)

    def loss_fn(params, idx):
      return jnp.mean(jnp.square(mlp_apply(params, obs[idx]) - g[idx]))

    def step(carry, k):
      params, opt_state = carry
      idx = jax.random.choice(k, obs.shape[0], (batch_size,), p=p_row)
      loss, grads = jax.value_and_grad(loss_fn)(params, idx)
      updates, opt_state = opt.update(grads, opt_state, params)
      return (optax.apply_updates(params, updates), opt_state), loss

    (params, _), losses = jax.lax.scan(
      step, (params, opt.init(params)), jax.random.split(k_batch, steps)
    )
    labelled = weight > 0
    lo, hi = jnp.min(jnp.where(labelled, g, jnp.inf)), jnp.max(jnp.where(labelled, g, -jnp.inf))
    return {"net": params, "lo": lo, "hi": hi}, losses[-1]

  return fit, apply


def fit_mc_heuristic(config: Any, env, act, snapshots: Any) -> tuple[Any, Any, np.ndarray]:
  """Fits one heuristic per target seed. ``snapshots``: the prior's actor params with leaves
  [target seeds, snapshots, ...]. Returns (h, params [seeds, ...], final fit loss [seeds])."""
  rollout = make_rollout(env, act, config.hurl_mc_episodes, config.expl_noise, config.gamma)
  fit, apply = make_fit(
    config.hidden,
    config.hurl_mc_fit_steps,
    config.batch_size,
    config.critic_lr,
    config.matmul_dtype,
  )

  def per_seed(actor_snapshots, seed):
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 0x4857)  # "HW": apart from training keys
    k_roll, k_fit = jax.random.split(key)
    n = jax.tree.leaves(actor_snapshots)[0].shape[0]
    obs, g, weight = jax.vmap(rollout)(actor_snapshots, jax.random.split(k_roll, n))
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    return fit(flat(obs), flat(g), flat(weight).astype(jnp.float32), k_fit)

  seeds = jnp.arange(config.seed, config.seed + config.seeds, dtype=jnp.int32)
  params, loss = envs.jit(config.task, jax.vmap(per_seed))(snapshots, seeds)
  return apply, params, np.asarray(loss)
