"""D4PG: categorical projection, distributional target, TAP shaping, a probe and a smoke run."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import rlax

from tapjax.agents import TargetParams
from tapjax.agents.d4pg import (
  categorical_l2_project,
  clipped_mass,
  d4pg_target,
  make_d4pg,
)
from tapjax.config import TrainConfig, check_resolved, resolve
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks
from tapjax.replay import n_step_window
from tapjax.shaping.base import shaping_reward
from tapjax.validation import validate

from .conftest import bound, hp, tiny

OBS_DIM = 5


def project_by_hand(z_p, probs, v_min, v_max, num_atoms):
  """Brute-force C51 projection, one source atom at a time, in float64."""
  dz = (v_max - v_min) / (num_atoms - 1)
  out = np.zeros(num_atoms)
  for x, p in zip(np.asarray(z_p, np.float64), np.asarray(probs, np.float64), strict=True):
    b = (min(max(x, v_min), v_max) - v_min) / dz
    lo, hi = math.floor(b), math.ceil(b)
    if lo == hi:  # exactly on a support point: all the mass to that atom
      out[lo] += p
    else:
      out[lo] += p * (hi - b)
      out[hi] += p * (b - lo)
  return out


def _random_case(key, n, m, v_min, v_max, spread=1.5):
  k1, k2 = jax.random.split(key)
  half = spread * (v_max - v_min) / 2
  mid = (v_max + v_min) / 2
  z_p = jnp.sort(jax.random.uniform(k1, (n,), minval=mid - half, maxval=mid + half))
  probs = jax.nn.softmax(jax.random.normal(k2, (n,)))
  return z_p, probs, jnp.linspace(v_min, v_max, m)


@pytest.mark.parametrize("n,m,v_min,v_max", [(51, 51, -100.0, 100.0), (7, 11, 0.0, 10.0)])
def test_projection_matches_brute_force_and_rlax(n, m, v_min, v_max):
  for seed in range(5):
    z_p, probs, z_q = _random_case(jax.random.PRNGKey(seed), n, m, v_min, v_max)
    got = categorical_l2_project(z_p, probs, z_q)
    np.testing.assert_allclose(got, project_by_hand(z_p, probs, v_min, v_max, m), atol=1e-6)
    np.testing.assert_allclose(got, rlax.categorical_l2_project(z_p, probs, z_q), atol=1e-6)
    np.testing.assert_allclose(jnp.sum(got), 1.0, atol=1e-6)
    assert jnp.all(got >= 0.0)


def test_projection_preserves_the_mean_inside_the_support():
  z_p, probs, z_q = _random_case(jax.random.PRNGKey(7), 51, 51, -100.0, 100.0, spread=0.9)
  got = categorical_l2_project(z_p, probs, z_q)
  np.testing.assert_allclose(got @ z_q, probs @ z_p, rtol=1e-5)


def test_atom_exactly_on_a_support_point():
  z_q = jnp.linspace(-2.0, 2.0, 5)  # [-2, -1, 0, 1, 2]
  got = categorical_l2_project(jnp.array([0.0, 1.0, 2.0]), jnp.array([0.2, 0.3, 0.5]), z_q)
  np.testing.assert_allclose(got, [0.0, 0.0, 0.2, 0.3, 0.5], atol=1e-7)
  # The whole default support: every atom shifted by exactly one atom spacing (4.0).
  z = jnp.linspace(-100.0, 100.0, 51)
  probs = jax.nn.softmax(jnp.linspace(-1.0, 1.0, 51))
  got = categorical_l2_project(z + 4.0, probs, z)
  expected = np.concatenate([[0.0], probs[:-2], [probs[-2] + probs[-1]]])
  np.testing.assert_allclose(got, expected, atol=1e-6)
  np.testing.assert_allclose(jnp.sum(got), 1.0, atol=1e-6)


def test_mass_beyond_either_end_goes_to_the_end_atom():
  z_q = jnp.linspace(0.0, 10.0, 11)
  got = categorical_l2_project(jnp.array([-50.0, -0.5, 10.5, 1e6]), jnp.full(4, 0.25), z_q)
  expected = np.zeros(11)
  expected[0], expected[-1] = 0.5, 0.5
  np.testing.assert_allclose(got, expected, atol=1e-7)


def test_target_and_clipped_mass_by_hand():
  z = jnp.linspace(0.0, 10.0, 11)
  probs = jnp.arange(1.0, 12.0) / 66.0
  # z_p = 2 - 4 + 0.5 z = [-2, -1.5, ..., 3]: the first four atoms fall below v_min = 0.
  target, low, high = d4pg_target(jnp.float32(2.0), jnp.float32(0.5), jnp.float32(-4.0), probs, z)
  np.testing.assert_allclose(low, probs[:4].sum(), rtol=1e-6)
  assert float(high) == 0.0
  z_p = -2.0 + 0.5 * z
  np.testing.assert_allclose(target, project_by_hand(z_p, probs, 0.0, 10.0, 11), atol=1e-6)
  # z_p = 8 + z: the atom landing exactly on v_max = 10 is not clipped, the eight above are.
  target, low, high = d4pg_target(jnp.float32(8.0), jnp.float32(1.0), jnp.float32(0.0), probs, z)
  assert float(low) == 0.0
  np.testing.assert_allclose(high, probs[3:].sum(), rtol=1e-6)
  np.testing.assert_allclose(target[8:], [probs[0], probs[1], probs[2:].sum()], rtol=1e-6)
  np.testing.assert_allclose(clipped_mass(z, probs, 0.0, 10.0), (0.0, 0.0))


def _window(r, d, included, gamma):
  g, disc, k = n_step_window(jnp.array(r), jnp.array(d), jnp.array(included), gamma)
  return float(g), gamma * float(disc), int(k)  # gamma * disc: the bootstrap discount


def test_n_step_window_by_hand():
  g, boot, k = _window([1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [True] * 3, 0.9)
  np.testing.assert_allclose([g, boot], [1.0 + 0.9 * 2.0 + 0.81 * 3.0, 0.9**3], rtol=1e-6)
  assert k == 3
  # A true terminal at the second step: the window ends there and does not bootstrap.
  g, boot, k = _window([1.0, 2.0, 3.0], [1.0, 0.0, 1.0], [True, True, False], 0.9)
  np.testing.assert_allclose([g, boot], [1.0 + 0.9 * 2.0, 0.0], atol=1e-6)
  assert k == 2
  # A time limit after the first step: a 1-step window that still bootstraps, with gamma.
  g, boot, k = _window([0.7, 5.0, 5.0], [1.0, 1.0, 1.0], [True, False, False], 0.99)
  np.testing.assert_allclose([g, boot], [0.7, 0.99], rtol=1e-6)
  assert k == 1


def test_n_step_shaping_telescopes():
  """n-step return of TAP-shaped rewards == G + gamma^k Phi(s_k) - Phi(s_0)."""
  gamma, r = 0.95, jnp.array([0.3, 1.0, 0.2, 0.8])
  d = jnp.ones(4)
  phi = jnp.array([4.0, -1.0, 2.5, 3.0, 7.0])  # Phi(s_0) .. Phi(s_4)
  shaped = r + gamma * d * phi[1:] - phi[:-1]
  g_shaped, _, _ = _window(shaped, d, [True] * 4, gamma)
  g, boot, _ = _window(r, d, [True] * 4, gamma)
  np.testing.assert_allclose(g_shaped, g + boot * phi[-1] - phi[0], rtol=1e-5)
  np.testing.assert_allclose(boot, gamma**4, rtol=1e-6)


def test_default_support_is_the_tasks_value_bound():
  """--v-max unset is the task's largest value, max reward / (1 - gamma): the Control Suite's
  [-100, 100] exactly as before (1/(1 - 0.99) rounded, so its atoms are unchanged), Meta-World's
  [-1000, 1000] (rewards up to 10); for gamma 1 the largest reward times the episode length.
  --v-min unset mirrors --v-max, given or not; a given bound is kept; an unresolved config is
  refused."""
  cartpole = resolve(TrainConfig(task="cartpole_balance"))
  assert (cartpole.v_min, cartpole.v_max) == (-100.0, 100.0)
  reach = resolve(TrainConfig(task="metaworld_reach"))
  assert (reach.v_min, reach.v_max) == (-1000.0, 1000.0)
  assert resolve(TrainConfig(task="cartpole_balance", gamma=0.9)).v_max == 10.0
  undiscounted = resolve(TrainConfig(task="metaworld_reach", gamma=1.0, episode_length=200))
  assert undiscounted.v_max == 2000.0
  given = resolve(TrainConfig(task="metaworld_reach", v_max=50.0))
  assert (given.v_min, given.v_max) == (-50.0, 50.0)
  given = resolve(TrainConfig(task="metaworld_reach", v_min=0.0))
  assert (given.v_min, given.v_max) == (0.0, 1000.0)
  with pytest.raises(TapjaxError, match=r"v_max=None means the task's value bound"):
    check_resolved(TrainConfig(policy_freq=2, episode_length=1000, v_min=-1.0))


def test_config_validation():
  validate(tiny(algo="d4pg", policy_freq=1))
  with pytest.raises(TapjaxError, match="--algo d4pg .* pass --policy-freq 1 \\(got 2\\)"):
    validate(tiny(algo="d4pg", policy_freq=2))
  validate(tiny(algo="d4pg", policy_freq=1, n_step=3))
  with pytest.raises(TapjaxError, match="--n-step 100000 must not exceed the replay capacity"):
    validate(tiny(algo="d4pg", policy_freq=1, n_step=100_000))
  with pytest.raises(TapjaxError, match="--v-min 5.0 must be below --v-max 5.0"):
    validate(tiny(algo="d4pg", policy_freq=1, v_min=5.0, v_max=5.0))
  with pytest.raises(TapjaxError, match="--num-atoms must be an integer >= 2"):
    validate(tiny(algo="d4pg", policy_freq=1, num_atoms=1))


def _agent(shaping="base", **overrides):
  prior = "p" if shaping == "tap-same" else None
  config = tiny(algo="d4pg", shaping=shaping, hidden=(16, 16), prior=prior, **overrides)
  nets = make_networks(OBS_DIM, 1, config.hidden, 1, config.num_atoms)
  return config, nets, make_d4pg(config, nets)


def _jit_update(config, agent, phi=None):
  """``agent.update`` jitted with ``config``'s shaping bound inside, as the trainer does:
  (state, batch, shaping state, key) -> (state, metrics)."""

  def update(state, batch, shaping_state, key):
    shaper = bound(config, batch, shaping_state, phi)
    return agent.update(state, batch, shaper, key, hp(config), 0)

  return jax.jit(update)


def _batch(key, b=8, r_t=None):
  k = jax.random.split(key, 3)
  return Transition(
    obs_tm1=jax.random.normal(k[0], (b, OBS_DIM)),
    a_tm1=jax.random.uniform(k[1], (b, 1), minval=-1, maxval=1),
    r_t=jnp.linspace(0, 1, b) if r_t is None else jnp.full((b,), r_t),
    discount_t=jnp.full(b, 0.99),  # a sampled batch's discount: gamma d
    obs_t=jax.random.normal(k[2], (b, OBS_DIM)),
  )


def _np_softmax(x):
  e = np.exp(x - x.max(axis=-1, keepdims=True))
  return e / e.sum(axis=-1, keepdims=True)


def _mean_by_hand(nets, params, obs, z, action=None):
  action = nets.actor(params.actor, obs) if action is None else action
  logits = np.asarray(nets.critic(params.critic, obs, action), np.float64)[0]  # [B, atoms]
  return _np_softmax(logits) @ z, _np_softmax(logits)


def _other_targets(nets, seed):
  return TargetParams(
    actor=nets.actor_init(jax.random.PRNGKey(seed)),
    critic=nets.critic_init(jax.random.PRNGKey(seed + 1)),
  )


@pytest.mark.parametrize("shaping", ["base", "tap-self", "frozen"])
def test_update_matches_hand_computation(shaping):
  """Shaping term (Eq. 6 with Phi = mean of the target distribution), target and loss."""
  config, nets, agent = _agent("tap-same" if shaping == "frozen" else shaping)
  z = np.linspace(config.v_min, config.v_max, config.num_atoms)
  state = agent.init(jax.random.PRNGKey(1))
  # Targets (and a prior) that differ from the online nets, so using the wrong params would show.
  state = state.replace(target_params=_other_targets(nets, 2))
  prior = _other_targets(nets, 4)
  potential_params = {"base": None, "tap-self": state.target_params, "frozen": prior}[shaping]
  batch = _batch(jax.random.PRNGKey(6))
  # tap-same with the agent's own value function on other params: a frozen prior's potential.
  update = _jit_update(config, agent, phi=agent.value if shaping == "frozen" else None)
  frozen = prior if shaping == "frozen" else None
  _, metrics = update(state, batch, frozen, jax.random.PRNGKey(7))

  if shaping == "base":
    shaping_t = np.zeros(8)
  else:
    phi_t, _ = _mean_by_hand(nets, potential_params, batch.obs_t, z)
    phi_tm1, _ = _mean_by_hand(nets, potential_params, batch.obs_tm1, z)
    shaping_t = 0.99 * phi_t - phi_tm1
    generic = shaping_reward(
      agent.value, potential_params, batch.obs_tm1, batch.obs_t, batch.discount_t
    )
    np.testing.assert_allclose(generic, shaping_t, rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(metrics["shaping_mean"], shaping_t.mean(), rtol=1e-4, atol=1e-5)

  # Bootstrap distribution: target critic at (s_t, pi'(s_t)), no smoothing noise.
  v_t, probs_t = _mean_by_hand(nets, state.target_params, batch.obs_t, z)
  r = np.asarray(batch.r_t, np.float64)
  np.testing.assert_allclose(
    metrics["target_mean"], (r + shaping_t + 0.99 * v_t).mean(), rtol=1e-4, atol=1e-5
  )
  target = np.stack(
    [
      project_by_hand(r[i] + shaping_t[i] + 0.99 * z, probs_t[i], config.v_min, config.v_max, 51)
      for i in range(8)
    ]
  )
  logits = np.asarray(nets.critic(state.critic_params, batch.obs_tm1, batch.a_tm1), np.float64)[0]
  log_p = logits - np.log(np.exp(logits).sum(axis=-1, keepdims=True))
  np.testing.assert_allclose(metrics["critic_loss"], -(target * log_p).sum(-1).mean(), rtol=1e-4)
  np.testing.assert_allclose(metrics["q_mean"], (_np_softmax(logits) @ z).mean(), rtol=1e-4)
  z_p = r[:, None] + shaping_t[:, None] + 0.99 * z[None]
  low, high = (probs_t * (z_p < config.v_min)).sum(-1), (probs_t * (z_p > config.v_max)).sum(-1)
  np.testing.assert_allclose(metrics["clipped_low"], low.mean(), atol=1e-6)
  np.testing.assert_allclose(metrics["clipped_high"], high.mean(), atol=1e-6)


def test_clipped_metrics_in_the_update():
  config, _, agent = _agent(v_min=-10.0, v_max=10.0)
  state = agent.init(jax.random.PRNGKey(0))
  update = _jit_update(config, agent)
  _, m = update(state, _batch(jax.random.PRNGKey(1), r_t=50.0), None, None)
  np.testing.assert_allclose([m["clipped_low"], m["clipped_high"]], [0.0, 1.0], atol=1e-6)
  _, m = update(state, _batch(jax.random.PRNGKey(1), r_t=-50.0), None, None)
  np.testing.assert_allclose([m["clipped_low"], m["clipped_high"]], [1.0, 0.0], atol=1e-6)


def test_every_update_moves_actor_and_targets():
  config, _, agent = _agent()
  state = agent.init(jax.random.PRNGKey(0))
  batch = _batch(jax.random.PRNGKey(1))
  new, m = _jit_update(config, agent)(state, batch, None, None)
  assert set(m) == set(agent.metric_names)
  assert not all(
    jax.tree.leaves(jax.tree.map(jnp.array_equal, new.actor_params, state.actor_params))
  )
  expected = jax.tree.map(
    lambda t, o: 0.005 * o + 0.995 * t,
    state.target_params,
    TargetParams(actor=new.actor_params, critic=new.critic_params),
  )
  diff = jax.tree.map(lambda a, b: jnp.max(jnp.abs(a - b)), expected, new.target_params)
  assert max(jax.tree.leaves(diff)) < 1e-6
  assert int(new.updates) == 1


def _probe(config, agent, prior=None, steps=1500, b=32):
  """A one-state chain: constant obs, any action, reward 1, never terminal."""
  obs = jnp.full((b, OBS_DIM), 0.5)
  phi = agent.value if prior is not None else None

  def body(state, key):
    a = jax.random.uniform(key, (b, 1), minval=-1.0, maxval=1.0)
    batch = Transition(obs, a, jnp.ones(b), jnp.full(b, config.gamma), obs)
    state, m = agent.update(state, batch, bound(config, batch, prior, phi), key, hp(config), 0)
    return state, m["q_mean"]

  run = jax.jit(lambda s, k: jax.lax.scan(body, s, jax.random.split(k, steps)))
  state, q = run(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
  return state, np.asarray(q), obs


def test_probe_mean_converges_to_the_analytic_value():
  """gamma 0.9, r 1: Q = V = 10. TAP-Self learns Q - V/2 = 5 (its fixed point, REFERENCE.md);
  a frozen prior Phi learns Q - Phi (Eq. 9)."""
  probe = dict(gamma=0.9, tau=0.1, v_min=-20.0, v_max=20.0)
  config, _, base = _agent("base", **probe)
  state, q, obs = _probe(config, base)
  assert abs(q[0]) < 2.0  # starts near 0, far from the answer
  np.testing.assert_allclose(q[-100:].mean(), 10.0, atol=0.05)
  np.testing.assert_allclose(base.value(state.target_params, obs[:1]), [10.0], atol=0.05)

  config, _, tap = _agent("tap-self", **probe)
  state, q, _ = _probe(config, tap)
  np.testing.assert_allclose(q[-100:].mean(), 5.0, atol=0.05)
  np.testing.assert_allclose(tap.value(state.target_params, obs[:1]), [5.0], atol=0.05)

  config, _, same = _agent("tap-same", **probe)
  prior = state.target_params  # the TAP-Self run's targets: Phi_prior ~ 5
  phi_prior = float(same.value(prior, obs[:1])[0])
  _, q, _ = _probe(config, same, prior=prior)
  np.testing.assert_allclose(q[-100:].mean(), 10.0 - phi_prior, atol=0.05)


@pytest.mark.slow
def test_tiny_d4pg_tap_self_run_end_to_end():
  """With 3-step returns (the replay windows are checked in test_replay.py)."""
  from tapjax.trainer import LOOP_METRICS, advance, compile_trainer, make_trainer

  config = tiny(algo="d4pg", shaping="tap-self", hidden=(16, 16), n_step=3)
  validate(config)
  compiled = compile_trainer(make_trainer(config))
  states = compiled.init(np.asarray([0, 1], np.int32))
  metrics, step = [], 0
  for _ in range(3):
    states, m = advance(compiled, config, states, step)
    step += config.chunk_steps
    metrics.append(jax.device_get(m))
  names = set(compiled.trainer.agent.metric_names + LOOP_METRICS)
  assert {"clipped_low", "clipped_high"} <= names
  for m in metrics:
    assert set(m) == names | {"finite"} and m["finite"].all()  # "finite": the NaN check
  assert np.isnan(metrics[0]["critic_loss"]).all()  # collect chunk: no updates
  for m in metrics[1:]:
    for name in ("critic_loss", "actor_loss", "q_mean", "target_mean", "shaping_mean"):
      assert np.isfinite(m[name]).all(), name
    assert ((m["clipped_low"] >= 0) & (m["clipped_high"] <= 1)).all()
  assert states.agent.updates.tolist() == [2 * config.chunk_steps] * 2
