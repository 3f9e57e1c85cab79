"""HuRL (Cheng et al., 2021), the paper's shaping baseline: schedule, target terms, updates."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax.agents import TargetParams
from tapjax.agents.d4pg import make_d4pg
from tapjax.agents.td3 import make_td3
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks
from tapjax.shaping.heuristics import discounted_returns, label_steps, make_fit
from tapjax.shaping.hurl import heuristic_terms, hurl_lambda, schedule
from tapjax.validation import validate

from .conftest import ACTOR_STEP, CRITIC_ONLY, bound, hp, tiny
from .helpers import batch_1d


def _lambda_by_hand(updates, lambda0, epoch_updates, n_epochs):
  k = updates // epoch_updates
  ramp = math.tanh(k / (n_epochs - 1) * math.atanh(0.99)) / 0.99
  return min(1.0, max(0.0, lambda0 + (1 - lambda0) * min(1.0, ramp)))


def test_lambda_schedule_by_hand():
  lam = lambda u: float(hurl_lambda(jnp.int32(u), 0.7, 10, 5.0))  # noqa: E731
  for u in (0, 9, 10, 25, 39, 40, 49, 1000):
    np.testing.assert_allclose(lam(u), _lambda_by_hand(u, 0.7, 10, 5.0), rtol=1e-6)
  assert lam(0) == pytest.approx(0.7) and lam(9) == lam(0)  # changes once per epoch
  per_epoch = [lam(10 * k) for k in range(5)]
  assert all(a < b for a, b in zip(per_epoch, per_epoch[1:], strict=False))  # rises ...
  assert per_epoch[-1] == pytest.approx(1.0, abs=1e-6) and lam(1000) == pytest.approx(1.0)
  # The config's schedule: (80 - 20) / 20 = 3 training epochs of 20 updates, ls_rate 1.
  config = tiny(shaping="hurl", prior="p", hurl_lambda0=0.5)
  assert schedule(config) == (0.5, 20, 3.0)
  for u in (0, 20, 40, 59):
    got = float(hurl_lambda(jnp.int32(u), *schedule(config)))
    np.testing.assert_allclose(got, _lambda_by_hand(u, 0.5, 20, 3), rtol=1e-6)


def test_heuristic_terms_by_hand():
  h = lambda p, obs: obs @ p  # noqa: E731
  p = jnp.array([1.0, -2.0])
  obs_t = jnp.array([[0.0, 1.0], [2.0, 0.5]])
  discount_t = jnp.array([0.99, 0.0])  # the second row ends in a true terminal: h masked
  extra, discount = heuristic_terms(h, p, obs_t, discount_t, jnp.float32(0.8))
  np.testing.assert_allclose(extra, [0.2 * 0.99 * -2.0, 0.0], rtol=1e-6)
  np.testing.assert_allclose(discount, [0.8 * 0.99, 0.0], rtol=1e-6)


def _targets(nets, seed):
  return TargetParams(
    actor=nets.actor_init(jax.random.PRNGKey(seed)),
    critic=nets.critic_init(jax.random.PRNGKey(seed + 1)),
  )


def _hurl_agent(make, config, nets):
  """The agent, and ``update(state, batch, prior, key, index)`` with h = V of the
  frozen prior's networks (what ``load_prior`` supplies with ``--hurl-heuristic critic``)."""
  agent = make(config, nets)

  def update(state, batch, prior, key, index):
    shaper = bound(config, batch, prior, agent.value)
    return agent.update(state, batch, shaper, key, hp(config), index)

  return agent, update, agent.value


def test_td3_hurl_target_by_hand_and_lambda0_one_is_base_exactly():
  config = tiny(shaping="hurl", prior="p", hidden=(8, 8))
  nets = make_networks(5, 1, config.hidden)
  agent, update, value = _hurl_agent(make_td3, config, nets)
  state = agent.init(jax.random.PRNGKey(0))
  state = state.replace(target_params=_targets(nets, 2), updates=jnp.int32(25))  # epoch 1
  prior = _targets(nets, 4)
  batch, key = batch_1d(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
  _, metrics = update(state, batch, prior, key, CRITIC_ONLY)

  lam = _lambda_by_hand(25, 0.7, 20, 3)
  np.testing.assert_allclose(metrics["hurl_lambda"], lam, rtol=1e-6)
  noise = np.clip(0.2 * np.asarray(jax.random.normal(key, batch.a_tm1.shape)), -0.5, 0.5)
  a_t = np.clip(np.asarray(nets.actor(state.target_params.actor, batch.obs_t)) + noise, -1, 1)
  q_t = np.asarray(nets.critic(state.target_params.critic, batch.obs_t, a_t)).min(axis=0)
  h_t = np.asarray(value(prior, batch.obs_t))  # the prior's V at s' only, not at s
  extra = (1 - lam) * 0.99 * h_t
  y = np.asarray(batch.r_t) + extra + lam * 0.99 * q_t
  np.testing.assert_allclose(metrics["shaping_mean"], extra.mean(), rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(metrics["target_mean"], y.mean(), rtol=1e-5, atol=1e-6)
  q = np.asarray(nets.critic(state.critic_params, batch.obs_tm1, batch.a_tm1))
  np.testing.assert_allclose(metrics["critic_loss"], ((q - y) ** 2).mean(axis=1).sum(), rtol=1e-4)

  # lam0 = 1: HuRL is the base algorithm, to the bit, actor step included.
  _, one, _ = _hurl_agent(
    make_td3, tiny(shaping="hurl", prior="p", hidden=(8, 8), hurl_lambda0=1.0), nets
  )
  base_config = tiny(shaping="base", hidden=(8, 8))
  base = make_td3(base_config, nets)
  s1, _ = one(state, batch, prior, key, ACTOR_STEP)
  s0, _ = base.update(state, batch, bound(base_config, batch), key, hp(base_config), ACTOR_STEP)
  assert all(jax.tree.leaves(jax.tree.map(jnp.array_equal, s1, s0)))


def test_d4pg_hurl_target_mean_by_hand():
  config = tiny(algo="d4pg", shaping="hurl", prior="p", hidden=(16, 16))
  nets = make_networks(5, 1, config.hidden, 1, config.num_atoms)
  agent, update, value = _hurl_agent(make_d4pg, config, nets)
  state = agent.init(jax.random.PRNGKey(0))
  state = state.replace(
    target_params=_targets(nets, 2), updates=jnp.int32(25)
  )  # epoch 1 of 3: lam < 1
  prior = _targets(nets, 4)
  batch = batch_1d(jax.random.PRNGKey(1))
  _, metrics = update(state, batch, prior, jax.random.PRNGKey(2), CRITIC_ONLY)

  lam = _lambda_by_hand(25, 0.7, 20, 3)
  assert lam < 0.99
  np.testing.assert_allclose(metrics["hurl_lambda"], lam, rtol=1e-6)
  v_t = np.asarray(value(state.target_params, batch.obs_t))  # bootstrap mean at (s', pi'(s'))
  h_t = np.asarray(value(prior, batch.obs_t))
  y = np.asarray(batch.r_t) + (1 - lam) * 0.99 * h_t + lam * 0.99 * v_t
  np.testing.assert_allclose(metrics["target_mean"], y.mean(), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
  "overrides,message",
  [
    ({"hurl_lambda0": 1.5}, r"--hurl-lambda0 must be in \[0, 1\], got 1.5"),
    ({"hurl_ls_rate": 0.0}, "--hurl-ls-rate must be > 0, got 0.0"),
    ({"n_step": 3}, "--shaping hurl supports --n-step 1 only"),
    ({"prior": None}, "--shaping hurl needs --prior RUN_DIR"),
    ({"hurl_heuristic": "oracle"}, "--hurl-heuristic must be 'mc' or 'critic', got 'oracle'"),
    ({"hurl_mc_episodes": 0}, "--hurl-mc-episodes must be a positive integer, got 0"),
  ],
)
def test_hurl_flags_are_validated(overrides, message):
  with pytest.raises(TapjaxError, match=message):
    validate(tiny(**{"shaping": "hurl", "prior": "p", **overrides}))


def test_discounted_returns_by_hand():
  r = jnp.array([1.0, 2.0, 3.0, 4.0])
  alive = jnp.array([True, True, True, False])  # a fault at the last step: dropped, no credit
  g = discounted_returns(r, alive, 0.5)
  np.testing.assert_allclose(g, [1 + 0.5 * 3.5, 2 + 0.5 * 3.0, 3.0, 0.0], rtol=1e-6)


def test_value_fit_regresses_the_weighted_rows_only():
  k = jax.random.split(jax.random.PRNGKey(0), 2)
  obs = jax.random.normal(k[0], (512, 3))
  g = obs @ jnp.array([1.0, -2.0, 0.5]) + 3.0
  weight = (jnp.arange(512) % 4 != 0).astype(jnp.float32)  # every 4th row is not a sample ...
  g = jnp.where(weight > 0, g, 1e3)  # ... and carries a label that would wreck the fit
  fit, apply = make_fit((32, 32), steps=1500, batch_size=64, lr=3e-3)
  params, loss = jax.jit(fit)(obs, g, weight, k[1])
  pred = apply(params, obs)
  mse = float(jnp.sum(weight * (pred - g) ** 2) / jnp.sum(weight))
  var = float(jnp.var(g[weight > 0]))
  assert mse < 0.02 * var and float(loss) < 0.05 * var, (mse, var, float(loss))
  # Far off the data h stays inside the range of the returns it was fit on.
  labels = g[weight > 0]
  np.testing.assert_allclose([params["lo"], params["hi"]], [labels.min(), labels.max()])
  far = apply(params, 100.0 * obs)
  assert float(far.min()) >= float(labels.min()) and float(far.max()) <= float(labels.max())
  unclipped = apply({**params, "lo": -jnp.inf, "hi": jnp.inf}, 100.0 * obs)
  assert float(jnp.max(jnp.abs(unclipped))) > float(labels.max())  # the clip is what holds it


def test_labels_stop_where_the_time_limit_cuts_the_return_by_more_than_one_percent():
  assert label_steps(1000, 0.99) == 1000 - 459  # 0.99^459 < 0.01 < 0.99^458
  assert 0.99**459 < 0.01 < 0.99**458
  assert label_steps(30, 0.99) == 15  # short episodes: the first half
  assert label_steps(1000, 1.0) == 500
