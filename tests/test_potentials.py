"""Shaping reward (TAP paper Eqs. 5-7) against hand computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax.agents import TargetParams
from tapjax.agents.td3 import make_td3
from tapjax.envs import Transition
from tapjax.networks import make_networks
from tapjax.potentials import get_potential, shaping_reward, zero_phi

from .conftest import tiny


def test_shaping_reward_matches_hand_computation():
  # phi(p, s) = p . s (a linear potential), so everything is computable by hand.
  phi = lambda p, obs: obs @ p  # noqa: E731
  p = jnp.array([1.0, -2.0])
  obs_tm1 = jnp.array([[1.0, 0.0], [0.5, 0.5]])
  obs_t = jnp.array([[0.0, 1.0], [2.0, 1.0]])
  discount_t = jnp.array([0.99, 0.0])  # second transition ends in a true terminal
  got = shaping_reward(phi, p, obs_tm1, obs_t, discount_t)
  # row 0: 0.99 * (0 - 2) - (1 - 0) = -2.98 ; row 1: 0 * (2 - 2) - (0.5 - 1) = 0.5
  np.testing.assert_allclose(got, [-2.98, 0.5], rtol=1e-6)


def test_base_potential_is_exactly_zero():
  obs = jax.random.normal(jax.random.PRNGKey(0), (7, 5))
  got = shaping_reward(zero_phi, None, obs, obs + 1.0, jnp.full((7,), 0.99))
  assert jnp.all(got == 0.0)
  assert get_potential("base").select(None, None) is None


def test_unknown_shaping_is_a_clear_error():
  with pytest.raises(ValueError, match="unknown shaping 'nope'; valid: base, tap-self"):
    get_potential("nope")


@pytest.mark.parametrize("tap_critic", ["min", "q1"])
def test_td3_tap_self_shaping_matches_hand_computation(tap_critic):
  """The fused TAP-Self pass inside the TD3 update gives r' - r = gamma Phi(s') - Phi(s)."""
  config = tiny(tap_critic=tap_critic, hidden=(8, 8))
  nets = make_networks(5, 1, config.hidden)
  agent = make_td3(config, nets, get_potential("tap-self"))
  state = agent.init(jax.random.PRNGKey(1))
  # Targets that differ from the online nets, so using the wrong params would show.
  targets = TargetParams(
    actor=nets.actor_init(jax.random.PRNGKey(2)), critic=nets.critic_init(jax.random.PRNGKey(3))
  )
  state = state.replace(target_params=targets)
  k = jax.random.split(jax.random.PRNGKey(4), 3)
  batch = Transition(
    obs_tm1=jax.random.normal(k[0], (6, 5)),
    a_tm1=jax.random.uniform(k[1], (6, 1), minval=-1, maxval=1),
    r_t=jnp.linspace(0, 1, 6),
    discount_t=jnp.ones(6),
    obs_t=jax.random.normal(k[2], (6, 5)),
  )
  _, metrics = agent.update(state, batch, targets, jax.random.PRNGKey(5), False)

  def phi_by_hand(obs):
    q = np.asarray(nets.critic(targets.critic, obs, nets.actor(targets.actor, obs)))
    return q[0] if tap_critic == "q1" else q.min(axis=0)

  expected = 0.99 * phi_by_hand(batch.obs_t) - phi_by_hand(batch.obs_tm1)
  np.testing.assert_allclose(metrics["shaping_mean"], expected.mean(), rtol=1e-5, atol=1e-6)
  # The generic path (agent.value as phi) agrees with the fused one.
  generic = shaping_reward(
    agent.value, targets, batch.obs_tm1, batch.obs_t, 0.99 * batch.discount_t
  )
  np.testing.assert_allclose(generic, expected, rtol=1e-5, atol=1e-6)
