"""Deterministic-policy evaluation, as the paper: episodes on environment seeds seed+100."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def eval_keys(seed: chex.Array, episodes: int) -> chex.Array:
  """The reset keys [episodes, 2] of a seed's evaluation episodes (key seed+100)."""
  return jax.random.split(jax.random.PRNGKey(seed + 100), episodes)


def make_evaluate(env, act, episodes: int):
  """Returns ``evaluate(actor_params, seed) -> {"return": [episodes]}`` for one seed (vmap over
  seeds), with ``"success"`` [episodes] (bool) for a task that has a success test: whether it
  held at some step of the episode, Meta-World's definition (its ``evaluation`` ends an episode
  at the first success and counts it).

  The same ``episodes`` initial states (from key seed+100) are used at every evaluation, like the
  TD3 authors' ``eval_env.seed(seed + 100)``. An episode whose physics faults stops scoring.
  """

  def evaluate(actor_params, seed: chex.Array) -> dict[str, chex.Array]:
    states = jax.vmap(env.reset)(eval_keys(seed, episodes))
    has_success = []  # set while the body is traced: whether the task's steps carry a success

    def body(carry, _):
      states, ret, alive, success = carry
      actions = jax.vmap(act, in_axes=(None, 0))(actor_params, states.pipeline.obs)
      states, transition, info = jax.vmap(env.step)(states, actions)
      alive = alive & info.valid
      ret = ret + jnp.where(alive, transition.r_t, 0.0)
      if info.success is not None:
        has_success.append(True)
        success = success | (alive & info.success)
      return (states, ret, alive, success), None

    never = jnp.zeros(episodes, bool)
    init = (states, jnp.zeros(episodes), ~never, never)
    (_, ret, _, success), _ = jax.lax.scan(body, init, None, length=env.episode_length)
    return {"return": ret} | ({"success": success} if has_success else {})

  return evaluate
