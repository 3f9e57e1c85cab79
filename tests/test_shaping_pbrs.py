"""PBRS methods (TAP paper Eqs. 5-7): the shaping term against hand computations, the registry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import shaping
from tapjax.agents import TargetParams
from tapjax.agents.td3 import make_td3
from tapjax.envs import Transition
from tapjax.networks import make_networks
from tapjax.shaping.base import shaping_reward

from .conftest import ACTOR_STEP, CRITIC_ONLY, bound, hp, tiny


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


def test_base_shaping_is_exactly_zero_and_keeps_the_discount():
  k = jax.random.split(jax.random.PRNGKey(0), 2)
  batch = Transition(
    jax.random.normal(k[0], (7, 5)), jnp.zeros((7, 1)), jnp.ones(7),
    jnp.full((7,), 0.99).at[3].set(0.0), jax.random.normal(k[1], (7, 5)),
  )  # fmt: skip
  shaper = bound(tiny(shaping="base"), batch)
  assert shaper.value_at == ()
  got = shaper.apply({}, jnp.int32(0))
  assert jnp.all(got.shaping_t == 0.0) and got.metrics == {}
  np.testing.assert_array_equal(got.discount_t, batch.discount_t)


def test_unknown_shaping_is_a_clear_error():
  with pytest.raises(ValueError, match="unknown shaping 'nope'; valid: base, tap-self"):
    shaping.get("nope")


def test_every_registered_method_builds_and_the_agents_know_none():
  """One registry: every name builds a Method of that name; the agents' source names none."""
  from pathlib import Path
  from types import SimpleNamespace

  prior = SimpleNamespace(phi=lambda p, obs: obs[:, 0])
  for name, entry in shaping.METHODS.items():
    config = tiny(shaping=name, prior="p" if entry.needs_prior else None)
    assert shaping.make_method(config, prior if entry.needs_prior else None).name == name
  agents = Path(shaping.__file__).parents[1] / "agents"
  for source in agents.glob("*.py"):
    text = source.read_text()
    for name in shaping.METHODS:
      if name != "base":
        assert name not in text, f"{source.name} mentions {name}"


@pytest.mark.parametrize("tap_critic", ["min", "q1"])
def test_td3_tap_self_shaping_matches_hand_computation(tap_critic):
  """The fused TAP-Self pass inside the TD3 update gives r' - r = gamma Phi(s') - Phi(s)."""
  config = tiny(tap_critic=tap_critic, hidden=(8, 8))
  nets = make_networks(5, 1, config.hidden)
  agent = make_td3(config, nets)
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
    discount_t=jnp.full(6, 0.99),
    obs_t=jax.random.normal(k[2], (6, 5)),
  )
  key = jax.random.PRNGKey(5)
  _, metrics = agent.update(state, batch, bound(config, batch), key, hp(config), CRITIC_ONLY)

  def phi_by_hand(obs):
    q = np.asarray(nets.critic(targets.critic, obs, nets.actor(targets.actor, obs)))
    return q[0] if tap_critic == "q1" else q.min(axis=0)

  expected = 0.99 * phi_by_hand(batch.obs_t) - phi_by_hand(batch.obs_tm1)
  np.testing.assert_allclose(metrics["shaping_mean"], expected.mean(), rtol=1e-5, atol=1e-6)
  # The generic path (agent.value as phi) agrees with the fused one.
  generic = shaping_reward(agent.value, targets, batch.obs_tm1, batch.obs_t, batch.discount_t)
  np.testing.assert_allclose(generic, expected, rtol=1e-5, atol=1e-6)


def _update_with(shaping, scale):
  """One TD3 update (actor step included) of a fixed state on a fixed batch, and its metrics."""
  from types import SimpleNamespace

  from tapjax import shaping as shaping_lib

  prior_dir = "p" if shaping == "tap-same" else None
  config = tiny(shaping=shaping, shaping_scale=scale, hidden=(8, 8), prior=prior_dir)
  nets = make_networks(5, 1, config.hidden)
  agent = make_td3(config, nets)
  state = agent.init(jax.random.PRNGKey(1))
  prior = TargetParams(
    nets.actor_init(jax.random.PRNGKey(2)), nets.critic_init(jax.random.PRNGKey(3))
  )
  k = jax.random.split(jax.random.PRNGKey(4), 3)
  batch = Transition(
    jax.random.normal(k[0], (6, 5)), jax.random.uniform(k[1], (6, 1), minval=-1, maxval=1),
    jnp.linspace(0, 1, 6), jnp.full(6, 0.99), jax.random.normal(k[2], (6, 5)),
    {"g_tm1": jnp.linspace(0.0, 50.0, 6)},
  )  # fmt: skip
  frozen = {"tap-same": prior, "dpbrs": jnp.array([0.0, 60.0])}.get(shaping)
  method = shaping_lib.make_method(config, SimpleNamespace(phi=agent.value))
  shaper = shaping_lib.bind(method, frozen, batch, hp(config))
  return agent.update(state, batch, shaper, jax.random.PRNGKey(5), hp(config), ACTOR_STEP), shaper


@pytest.mark.parametrize("shaping", ["tap-self", "tap-same", "dpbrs"])
def test_shaping_scale_multiplies_the_term_and_zero_is_base(shaping):
  """--shaping-scale eta (BSRS's): the term is eta times Eq. (6); at eta = 0 the update is
  Base's, to the bit for the methods whose potential is a separate pass, and to float
  rounding for TAP-Self, whose fused target pass is a larger matmul than Base's."""
  (_, m1), shaper1 = _update_with(shaping, 1.0)
  (_, m_half), shaper_half = _update_with(shaping, 0.5)
  values = {}
  if shaper1.value_at:  # the agent's V' at the asked observations, any fixed numbers will do
    values = {"obs_t": jnp.arange(6.0), "obs_tm1": jnp.ones(6)}
  one = shaper1.apply(values, jnp.int32(0)).shaping_t
  half = shaper_half.apply(values, jnp.int32(0)).shaping_t
  assert np.abs(np.asarray(one)).max() > 1e-3
  np.testing.assert_array_equal(half, 0.5 * np.asarray(one))  # exact: a power-of-two scale
  np.testing.assert_allclose(m_half["shaping_mean"], 0.5 * m1["shaping_mean"], rtol=1e-6)

  (zero_state, m0), _ = _update_with(shaping, 0.0)
  (base_state, mb), _ = _update_with("base", 1.0)
  assert float(m0["shaping_mean"]) == 0.0
  if shaping == "tap-self":
    diff = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), zero_state, base_state)
    assert max(jax.tree.leaves(diff)) < 1e-6
  else:
    jax.tree.map(np.testing.assert_array_equal, zero_state, base_state)


def test_shaping_scale_is_validated():
  from tapjax.errors import TapjaxError
  from tapjax.validation import validate

  with pytest.raises(TapjaxError, match="--shaping-scale must be a finite number, got inf"):
    validate(tiny(shaping="tap-self", shaping_scale=float("inf")))
  with pytest.raises(TapjaxError, match="HuRL is not PBRS"):
    validate(tiny(shaping="hurl", prior="p", shaping_scale=0.5))
  validate(tiny(shaping="dpbrs", shaping_scale=2.0))
