"""DPBRS, the paper's other baseline: potential, running range, replay column, updates, loop."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import replay
from tapjax.agents.d4pg import make_d4pg
from tapjax.agents.td3 import make_td3
from tapjax.envs import Transition
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks
from tapjax.shaping.dpbrs import (
  dpbrs_phi,
  episodic_shaping,
  returns_range_init,
  returns_range_update,
)
from tapjax.validation import validate

from .conftest import ACTOR_STEP, bound, hp, tiny
from .helpers import batch_1d


def test_shaping_by_hand_and_zero_without_a_range():
  g_tm1 = jnp.array([0.0, 20.0, 25.0])
  r_t = jnp.array([1.0, 0.5, 1.0])
  discount_t = jnp.array([0.99, 0.99, 0.0])  # the last row ends in a true terminal
  got = episodic_shaping(dpbrs_phi, jnp.array([10.0, 30.0]), g_tm1, r_t, discount_t)
  phi = lambda g: (g - 10.0) / 20.0  # noqa: E731
  expected = [0.99 * phi(1.0) - phi(0.0), 0.99 * phi(20.5) - phi(20.0), -phi(25.0)]
  np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
  # No completed episode yet, or a single distinct return: no shaping at all.
  for empty in (returns_range_init(), jnp.array([5.0, 5.0])):
    assert not np.any(episodic_shaping(dpbrs_phi, empty, g_tm1, r_t, discount_t))


def test_range_widens_with_completed_episodes_only():
  r = returns_range_init()
  steps = [(False, 3.0), (True, 12.0), (True, 7.0), (False, 50.0), (True, 30.0), (True, 9.0)]
  seen = []
  for ended, ret in steps:
    r = returns_range_update(r, jnp.bool_(ended), jnp.float32(ret))
    seen += [ret] if ended else []
    np.testing.assert_array_equal(r, [min(seen), max(seen)] if seen else [np.inf, -np.inf])


@pytest.mark.parametrize("compact", [False, True])
def test_replay_keeps_the_return_column_only_when_asked(compact):
  plain = replay.init(6, 2, 1, compact)
  assert plain.extras == {}
  # No new leaves: a checkpoint of a run without the column restores as before.
  arrays = [f for f in dataclasses.fields(plain) if f.name != "extras"]
  assert len(jax.tree.leaves(plain)) == len(arrays)

  buf = replay.init(6, 2, 1, compact, episode_length=3, columns=("g_tm1",))
  stage = replay.stage_init(4, 2, 1, columns=("g_tm1",))
  for i in range(4):  # one segment: obs_t of each row is the next row's obs_tm1
    tr = Transition(
      jnp.full(2, float(i)), jnp.zeros(1), jnp.float32(i), jnp.float32(1.0),
      jnp.full(2, i + 1.0), {"g_tm1": jnp.float32(10.0 * i)},
    )  # fmt: skip
    stage = replay.stage_add(stage, tr, jnp.bool_(True))
  idx = jnp.array([3, 0, 2])
  staged = replay._staged_rows(buf, stage, idx)
  np.testing.assert_array_equal(staged.extras["g_tm1"], [30.0, 0.0, 20.0])
  committed = replay._rows(replay.commit(buf, stage), idx)
  np.testing.assert_array_equal(committed.extras["g_tm1"], [30.0, 0.0, 20.0])
  # A staging without the column drops it from transitions that carry one.
  plain_stage = replay.stage_add(replay.stage_init(4, 2, 1), tr, jnp.bool_(True))
  assert plain_stage.data.extras == {}


@pytest.mark.parametrize("make", [make_td3, make_d4pg], ids=["td3", "d4pg"])
def test_update_is_the_base_update_with_the_shaped_reward(make):
  """The shaping enters only through the reward of the target: a DPBRS update equals a Base
  update on r + gamma * phi(g_tm1 + r) - phi(g_tm1), bit for bit (actor step included)."""
  algo = "d4pg" if make is make_d4pg else "td3"
  config = tiny(algo=algo, shaping="dpbrs", hidden=(8, 8))
  nets = make_networks(5, 1, (8, 8), 2 if algo == "td3" else 1, 1 if algo == "td3" else 51)
  agent = make(config, nets)
  state = agent.init(jax.random.PRNGKey(0))
  g_tm1 = jnp.linspace(0.0, 80.0, 8)
  batch = batch_1d(jax.random.PRNGKey(1))._replace(extras={"g_tm1": g_tm1})
  returns_range = jnp.array([20.0, 90.0])
  key = jax.random.PRNGKey(2)
  got, metrics = agent.update(
    state, batch, bound(config, batch, returns_range), key, hp(config), ACTOR_STEP
  )

  phi = lambda g: (np.asarray(g) - 20.0) / 70.0  # noqa: E731
  shaping = 0.99 * phi(g_tm1 + batch.r_t) - phi(g_tm1)
  np.testing.assert_allclose(metrics["shaping_mean"], np.mean(shaping), rtol=1e-5)
  shaped = batch._replace(r_t=batch.r_t + jnp.asarray(shaping, jnp.float32), extras={})
  base = dataclasses.replace(config, shaping="base")
  want, _ = agent.update(state, shaped, bound(base, shaped), key, hp(base), ACTOR_STEP)
  jax.tree.map(np.testing.assert_array_equal, got, want)


def test_config_refuses_n_step_and_a_prior():
  with pytest.raises(TapjaxError, match="--n-step 1 only"):
    validate(tiny(shaping="dpbrs", n_step=3))
  with pytest.raises(TapjaxError, match="--prior is only used by"):
    validate(tiny(shaping="dpbrs", prior="runs/x"))


@pytest.mark.slow
def test_loop_stores_returns_so_far_and_normalises_with_completed_episodes():
  """Tiny run (episodes of 30 steps, chunks of 20, 4 chunks): the buffer's g_tm1 is each
  episode's running return, the range is the min/max of the completed episodes' returns,
  and shaping starts only once two episodes have ended (the range has a width)."""
  from tapjax.trainer import advance, compile_trainer, make_trainer

  config = tiny(shaping="dpbrs")
  compiled = compile_trainer(make_trainer(config))
  states = compiled.init(np.asarray([0], np.int32))
  shaping = []
  for chunk in range(4):  # collect, then train chunks ending at steps 40, 60, 80
    states, m = advance(compiled, config, states, chunk * config.chunk_steps)
    shaping.append(float(m["shaping_mean"][0]))
  rows = replay._rows(jax.tree.map(lambda x: x[0], states.replay), jnp.arange(80))
  g, r = np.asarray(rows.extras["g_tm1"]), np.asarray(rows.r_t)
  episodes = [slice(0, 30), slice(30, 60), slice(60, 80)]
  for e in episodes:  # g_tm1 is 0 at each reset, then the running sum of the rewards
    np.testing.assert_array_equal(g[e][0], 0.0)
    np.testing.assert_allclose(g[e][1:], np.cumsum(r[e])[:-1], rtol=1e-5)
  completed = [g[e][-1] + r[e][-1] for e in episodes[:2]]
  assert completed[0] != completed[1]
  np.testing.assert_allclose(states.shaping[0], [min(completed), max(completed)], rtol=1e-6)
  np.testing.assert_array_equal([m["returns_min"][0], m["returns_max"][0]], states.shaping[0])
  # Chunk 1 (steps 20-40) sees at most one completed return (no width): no shaping. The
  # second episode ends at step 60, and the update of that same step already normalises with
  # it: the last update of chunk 2 and all of chunk 3 are shaped.
  assert shaping[1] == 0.0 and shaping[2] != 0.0 and shaping[3] != 0.0
