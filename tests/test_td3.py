"""TD3 target and update against hand computations."""

import jax
import jax.numpy as jnp
import numpy as np

from tapjax.agents.td3 import make_td3, td3_target
from tapjax.networks import make_networks

from .conftest import ACTOR_STEP, CRITIC_ONLY, bound, hp, tiny
from .helpers import batch_1d


def test_td3_target_clipped_double_q_and_truncation():
  r_t = jnp.array([1.0, 0.5, 0.0])
  # Row 0: mid-episode. Row 1: a time limit (truncation): still bootstraps with gamma.
  # Row 2: a true terminal: discount 0, no bootstrap.
  discount_t = jnp.array([0.99, 0.99, 0.0])
  q_t = jnp.array([[10.0, 3.0, 7.0], [8.0, 4.0, -1.0]])  # twin critics
  shaping = jnp.array([0.1, -0.2, 0.0])
  got = td3_target(r_t, discount_t, q_t, shaping)
  expected = [1.0 + 0.1 + 0.99 * 8.0, 0.5 - 0.2 + 0.99 * 3.0, 0.0]
  np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_td3_update_target_smoothing_and_delayed_actor():
  config = tiny(shaping="base", hidden=(8, 8))
  nets = make_networks(5, 1, config.hidden)
  agent = make_td3(config, nets)
  state = agent.init(jax.random.PRNGKey(0))
  batch = batch_1d(jax.random.PRNGKey(1))
  key = jax.random.PRNGKey(2)

  new, metrics = agent.update(state, batch, bound(config, batch), key, hp(config), CRITIC_ONLY)
  # Hand computation of the target: smoothed target action, min of twins, gamma bootstrap.
  noise = np.clip(0.2 * np.asarray(jax.random.normal(key, batch.a_tm1.shape)), -0.5, 0.5)
  a_t = np.clip(np.asarray(nets.actor(state.target_params.actor, batch.obs_t)) + noise, -1, 1)
  q_t = np.asarray(nets.critic(state.target_params.critic, batch.obs_t, a_t)).min(axis=0)
  y = np.asarray(batch.r_t) + 0.99 * q_t
  np.testing.assert_allclose(metrics["target_mean"], y.mean(), rtol=1e-5)
  q = np.asarray(nets.critic(state.critic_params, batch.obs_tm1, batch.a_tm1))
  np.testing.assert_allclose(metrics["critic_loss"], ((q - y) ** 2).mean(axis=1).sum(), rtol=1e-4)

  # A critic-only update leaves actor and targets alone; the delayed one moves them by tau.
  same = jax.tree.map(jnp.array_equal, new.target_params, state.target_params)
  assert all(jax.tree.leaves(same))
  assert all(jax.tree.leaves(jax.tree.map(jnp.array_equal, new.actor_params, state.actor_params)))
  assert not jnp.array_equal(
    new.critic_params["VmapMLP_0"]["Dense_1"]["kernel"],
    state.critic_params["VmapMLP_0"]["Dense_1"]["kernel"],
  )
  after, m2 = agent.update(new, batch, bound(config, batch), key, hp(config), ACTOR_STEP)
  assert "actor_loss" in m2
  expected_target = jax.tree.map(
    lambda t, o: 0.005 * o + 0.995 * t, new.target_params.critic, after.critic_params
  )
  got = jax.tree.map(
    lambda a, b: jnp.max(jnp.abs(a - b)), expected_target, after.target_params.critic
  )
  assert max(jax.tree.leaves(got)) < 1e-6
  assert int(after.updates) == 2
