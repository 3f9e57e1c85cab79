"""SAC (tapjax.agents.sac): its policy, its target and TAP's shaped reward against hand
computations, its temperature's direction, a learning check on a fixed batch, a tiny run
through the trainer, a seed in a batch against it alone, and TAP-Same from a saved SAC run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax.agents import sac
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.validation import validate

from .conftest import bound, hp, tiny

OBS, ACT = 5, 2


def _agent(shaping="base", **overrides):
  config = tiny(algo="sac", shaping=shaping, hidden=(16, 16), **overrides)
  nets = sac.networks(config, OBS, ACT)
  return config, nets, sac.make(config, nets)


def _batch(key, b=8):
  k = jax.random.split(key, 3)
  return Transition(
    obs_tm1=jax.random.normal(k[0], (b, OBS)),
    a_tm1=jax.random.uniform(k[1], (b, ACT), minval=-1, maxval=1),
    r_t=jnp.linspace(0, 1, b),
    discount_t=jnp.full(b, 0.99).at[-1].set(0.0),  # the last row a true terminal
    obs_t=jax.random.normal(k[2], (b, OBS)),
  )


def _soft_value(nets, critic, policy, log_alpha, obs, eps=None):
  """min_i Q_i(s, a) - alpha log pi(a|s) by hand (numpy), at tanh(mu + sigma eps)."""
  mu, log_std = np.split(np.asarray(nets.actor(policy, obs)), 2, axis=-1)
  log_std = np.clip(log_std, -20.0, 2.0)
  u = mu if eps is None else mu + np.exp(log_std) * np.asarray(eps)
  a = np.tanh(u)
  logp = (-0.5 * ((u - mu) / np.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
  logp -= np.log(1.0 - a**2 + 1e-12).sum(-1)
  q = np.asarray(nets.critic(critic, obs, a)).min(axis=0)
  return q - np.exp(float(log_alpha)) * logp, a


def test_act_is_the_mean_action_and_explore_samples_the_policy():
  _, nets, agent = _agent()
  state = agent.init(jax.random.PRNGKey(0))
  obs = jax.random.normal(jax.random.PRNGKey(1), (OBS,))
  mu = np.split(np.asarray(nets.actor(state.actor_params, obs[None]))[0], 2)[0]
  np.testing.assert_allclose(agent.act(state.actor_params, obs), np.tanh(mu), rtol=1e-6)
  draws = np.stack([agent.explore(state, obs, jax.random.PRNGKey(k), {}) for k in range(64)])
  assert np.abs(draws).max() <= 1.0 and draws.std(axis=0).min() > 0.05  # alpha 1: wide
  assert not np.allclose(draws.mean(axis=0), np.tanh(mu), atol=1e-3)  # tanh(E u) != E tanh(u)
  np.testing.assert_array_equal(
    agent.explore(state, obs, jax.random.PRNGKey(3), {}),
    agent.explore(state, obs, jax.random.PRNGKey(3), {}),
  )


def test_value_is_the_target_soft_value_at_the_mean_action():
  _, nets, agent = _agent()
  state = agent.init(jax.random.PRNGKey(0))
  obs = jax.random.normal(jax.random.PRNGKey(1), (6, OBS))
  target = state.target_params
  want, _ = _soft_value(nets, target.critic, target.actor["policy"], 0.0, obs)
  np.testing.assert_allclose(agent.value(target, obs), want, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("shaping", ["base", "tap-self"])
def test_update_target_and_shaped_reward_by_hand(shaping):
  config, nets, agent = _agent(shaping)
  state = agent.init(jax.random.PRNGKey(0))
  batch, key = _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
  new, m = agent.update(state, batch, bound(config, batch), key, hp(config), 0)

  eps = jax.random.normal(jax.random.split(key)[0], (8, ACT))
  target = state.target_params
  soft_next, _ = _soft_value(nets, target.critic, state.actor_params, 0.0, batch.obs_t, eps)
  d = np.asarray(batch.discount_t)
  shaping_t = np.zeros(8)
  if shaping == "tap-self":  # gamma d V'(s_t) - V'(s_tm1), V' at the mean action
    v_t = np.asarray(agent.value(target, batch.obs_t))
    v_tm1 = np.asarray(agent.value(target, batch.obs_tm1))
    shaping_t = d * v_t - v_tm1
    assert np.abs(shaping_t).max() > 1e-3
  y = np.asarray(batch.r_t) + shaping_t + d * soft_next
  np.testing.assert_allclose(m["shaping_mean"], shaping_t.mean(), rtol=1e-4, atol=1e-6)
  np.testing.assert_allclose(m["target_mean"], y.mean(), rtol=1e-4, atol=1e-5)
  q = np.asarray(nets.critic(state.critic_params, batch.obs_tm1, batch.a_tm1))
  np.testing.assert_allclose(m["critic_loss"], ((q - y) ** 2).mean(axis=1).sum(), rtol=1e-4)
  # Every update steps the critics, the actor, the temperature and the targets (by tau).
  assert int(new.updates) == 1
  expected = jax.tree.map(lambda t, o: 0.005 * o + 0.995 * t, target.critic, new.critic_params)
  gap = jax.tree.map(lambda a, b: jnp.max(jnp.abs(a - b)), expected, new.target_params.critic)
  assert max(jax.tree.leaves(gap)) < 1e-6
  assert new.target_params.actor["policy"] is new.actor_params
  assert float(new.target_params.actor["log_alpha"]) == float(new.log_alpha)


def test_temperature_falls_while_the_policy_is_more_random_than_its_target_entropy():
  # A fresh policy's entropy (about 1.4 nats per dimension before tanh) is far above the target
  # -|A|, so alpha must fall, and it rises back when the target entropy is out of reach.
  config, nets, agent = _agent()
  state = agent.init(jax.random.PRNGKey(0))
  batch = _batch(jax.random.PRNGKey(1))
  new, m = agent.update(state, batch, bound(config, batch), jax.random.PRNGKey(2), hp(config), 0)
  assert float(m["entropy"]) > -ACT
  assert float(new.log_alpha) < float(state.log_alpha)
  np.testing.assert_allclose(float(new.log_alpha), -1e-3, rtol=1e-3)  # Adam's first step: lr


def test_critic_fits_a_fixed_batch():
  """A learning check: repeated updates on one batch drive the critic loss down."""
  config, _, agent = _agent()
  batch = _batch(jax.random.PRNGKey(1), b=32)

  @jax.jit
  def steps(state, key):
    def body(state, k):
      return agent.update(state, batch, bound(config, batch), k, hp(config), 0)

    return jax.lax.scan(body, state, jax.random.split(key, 300))

  state, metrics = steps(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(3))
  loss = np.asarray(metrics["critic_loss"])
  assert np.isfinite(loss).all() and loss[-20:].mean() < 0.1 * loss[:5].mean()


def test_sac_refuses_a_delayed_actor():
  with pytest.raises(TapjaxError, match="--algo sac updates actor, temperature and targets"):
    validate(tiny(algo="sac", policy_freq=2))


@pytest.fixture(scope="module")
def sac_trainer():
  """The tiny SAC TAP-Self config and its trainer, compiled once for the two tests below (in
  one xdist group, so one worker compiles it)."""
  from tapjax.trainer import compile_trainer, make_trainer

  config = tiny(algo="sac", shaping="tap-self", hidden=(16, 16))
  validate(config)
  return config, compile_trainer(make_trainer(config))


@pytest.mark.slow
@pytest.mark.xdist_group("sac")
def test_tiny_sac_tap_self_run_through_the_trainer(sac_trainer):
  from tapjax.trainer import LOOP_METRICS, advance

  config, compiled = sac_trainer
  states = compiled.init(np.asarray([0, 1], np.int32))
  metrics = []
  for k in range(3):
    states, m = advance(compiled, config, states, k * config.chunk_steps)
    metrics.append(jax.device_get(m))
  assert set(metrics[-1]) == set(compiled.trainer.agent.metric_names + LOOP_METRICS) | {"finite"}
  for m in metrics[1:]:
    assert m["finite"].all()
    for name in ("critic_loss", "actor_loss", "alpha", "entropy", "shaping_mean"):
      assert np.isfinite(m[name]).all(), name
  assert states.agent.updates.tolist() == [2 * config.chunk_steps] * 2
  returns = jax.device_get(compiled.evaluate(states))["return"]
  assert returns.shape == (2, config.eval_episodes) and np.isfinite(returns).all()


@pytest.mark.slow
@pytest.mark.xdist_group("sac")
def test_seed_inside_a_sac_batch_matches_it_trained_alone(sac_trainer):
  """Seed 1 of a 2-seed SAC TAP-Self run equals seed 1 trained alone (1 collect + 2 train
  chunks), to 1e-5 over every leaf of the train state, as test_trainer checks for TD3."""
  from tapjax.trainer import advance

  from .helpers import max_abs_diff, member

  config, compiled = sac_trainer
  finals = []
  for seeds in ([0, 1], [1]):
    states = compiled.init(np.asarray(seeds, np.int32))
    for k in range(3):
      states, _ = advance(compiled, config, states, k * config.chunk_steps)
    finals.append(states)
  batched, alone = member(finals[0], 1), member(finals[1], 0)
  np.testing.assert_array_equal(batched.key, alone.key)
  assert max_abs_diff(batched, alone) <= 1e-5
  assert max_abs_diff(member(finals[0], 0).agent.actor_params, batched.agent.actor_params) > 1e-3


@pytest.mark.slow
def test_tap_same_shapes_with_a_saved_sac_run(tmp_path):
  """TAP-Same from a saved SAC run: the prior loads SAC's target policy and temperature (the
  temperature as trained, not its initial value) and its soft value shapes every update."""
  from tapjax.shaping import load_prior
  from tapjax.train import run
  from tapjax.trainer import advance, compile_trainer, make_trainer

  prior_dir = tmp_path / "sac-base"
  run(tiny(algo="sac", shaping="base", hidden=(16, 16), seeds=2, out=str(prior_dir)))
  config = tiny(algo="sac", shaping="tap-same", hidden=(16, 16), seeds=2, prior=str(prior_dir))
  validate(config)
  prior = load_prior(config)
  log_alpha = np.asarray(prior.params.actor["log_alpha"])
  assert log_alpha.shape == (2,) and np.all(np.abs(log_alpha - np.log(sac.INIT_ALPHA)) > 1e-4)
  compiled = compile_trainer(make_trainer(config, prior))
  states = compiled.init(np.asarray([0, 1], np.int32), prior.params)
  for k in range(3):
    states, m = advance(compiled, config, states, k * config.chunk_steps)
    if k:
      shaping_mean = np.asarray(m["shaping_mean"])
      assert np.isfinite(shaping_mean).all() and np.all(np.abs(shaping_mean) > 1e-4)
