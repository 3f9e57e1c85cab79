"""Deterministic-policy evaluation, as the paper: episodes on environment seeds seed+100."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def eval_keys(seed: chex.Array, episodes: int) -> chex.Array:
  """The reset keys [episodes, 2] of a seed's evaluation episodes (key seed+100)."""
  return jax.random.split(jax.random.PRNGKey(seed + 100), episodes)


def make_evaluate(env, act, episodes: int):
  """Returns ``evaluate(actor_params, seed) -> returns [episodes]`` for one seed (vmap over seeds).

  The same ``episodes`` initial states (from key seed+100) are used at every evaluation, like the
  TD3 authors' ``eval_env.seed(seed + 100)``. An episode whose physics faults stops scoring.
  """

  def evaluate(actor_params, seed: chex.Array) -> chex.Array:
    states = jax.vmap(env.reset)(eval_keys(seed, episodes))

    def body(carry, _):
      states, ret, alive = carry
      actions = jax.vmap(act, in_axes=(None, 0))(actor_params, states.pipeline.obs)
      states, transition, info = jax.vmap(env.step)(states, actions)
      alive = alive & info.valid
      ret = ret + jnp.where(alive, transition.r_t, 0.0)
      return (states, ret, alive), None

    init = (states, jnp.zeros(episodes), jnp.ones(episodes, bool))
    (_, ret, _), _ = jax.lax.scan(body, init, None, length=env.episode_length)
    return ret

  return evaluate
