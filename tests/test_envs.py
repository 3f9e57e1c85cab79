"""Every task traces with its recorded sizes and impl="jax", one Playground port per model runs
under jit (tapjax's own ports are compiled and checked against dm_control in
tests/test_port_<environment>.py); truncation keeps the true s'; a saved run keeps its suite; a
task brings its episode length and return range."""

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax import replay
from tapjax.config import TrainConfig, check_resolved, read_saved, resolve
from tapjax.envs import PLAYGROUND_PREFIX, TASKS, file_safe, load_task, make_env, task_spec
from tapjax.errors import TapjaxError
from tapjax.presets import environment
from tapjax.tasks import return_range

# One Playground port per MuJoCo model is compiled and run; the other tasks of a domain share its
# physics and differ in reward/initial-state code, which tracing (eval_shape) checks without an
# XLA compile. Compiling all 25 took most of the suite's time; TAPJAX_ALL_TASKS=1 compiles and
# steps every task.
ONE_PER_MODEL = {
  PLAYGROUND_PREFIX + name
  for name in (
    "acrobot_swingup",
    "ball_in_cup",
    "cartpole_balance",
    "cheetah_run",
    "finger_turn_hard",
    "fish_swim",
    "hopper_hop",
    "humanoid_walk",
    "pendulum_swingup",
    "point_mass",
    "reacher_hard",
    "swimmer_swimmer6",
    "walker_walk",
  )
}
RUN_UNDER_JIT = set(TASKS) if os.environ.get("TAPJAX_ALL_TASKS") == "1" else ONE_PER_MODEL


def _reset_and_step(env):
  def reset_and_step(key):
    state = env.reset(key)
    action = jnp.full((env.action_dim,), 0.1)
    return state, env.step(state, action)

  return reset_and_step


@pytest.mark.parametrize("task", sorted(TASKS))
def test_task_traces_with_its_recorded_sizes(task):
  env = make_env(task, episode_length=1000)
  inner = load_task(task)
  assert inner.mjx_model.impl.value == "jax"
  assert (inner.observation_size, inner.action_size) == (env.obs_dim, env.action_dim)
  state, (nxt, transition, info) = jax.eval_shape(_reset_and_step(env), jax.random.PRNGKey(0))
  assert transition.obs_tm1.shape == transition.obs_t.shape == (env.obs_dim,)
  assert transition.a_tm1.shape == (env.action_dim,) and transition.r_t.shape == ()
  assert jax.tree.structure(nxt) == jax.tree.structure(state)


def test_every_domain_is_compiled():
  domains = {environment(task) for task, spec in TASKS.items() if spec.source == "playground"}
  assert {environment(task) for task in ONE_PER_MODEL} == domains
  assert ONE_PER_MODEL <= set(TASKS)


def test_suites_are_spelled_apart():
  """A bare name is tapjax's own port, ``playground/<task>`` Playground's, and every tapjax
  port has a compiled check against dm_control (tests/test_port_<environment>.py)."""
  for name, spec in TASKS.items():
    assert (spec.source == "playground") == name.startswith(PLAYGROUND_PREFIX), name
  tests = Path(__file__).parent
  for name, spec in TASKS.items():
    if spec.source == "tapjax":
      assert (tests / f"test_port_{environment(name)}.py").exists(), name
  assert file_safe("playground/walker_walk") == "playground-walker_walk"


def test_saved_runs_keep_their_suite():
  """A config.json saved before the faithful suite (no ``format`` key) meant Playground's port
  by a bare name; one saved now means tapjax's own; a task Playground lacks keeps its name."""
  saved = json.loads(TrainConfig(task="humanoid_walk").to_json())
  assert saved["format"] == 2 and TrainConfig.from_dict(saved).task == "humanoid_walk"
  legacy = {k: v for k, v in saved.items() if k != "format"}
  assert TrainConfig.from_dict(legacy).task == "playground/humanoid_walk"
  assert read_saved(legacy | {"task": "quadruped_walk"})["task"] == "quadruped_walk"
  assert read_saved(saved | {"task": "playground/walker_run"})["task"] == "playground/walker_run"


def test_a_task_brings_its_episode_length_and_return_range():
  """``--episode-length 0`` (the default) is the task's own time limit: dm_control's 1000 steps,
  Meta-World's 500; a given length is kept. The return range that plots and reports use is the
  task's largest reward times the length (Meta-World's rewards reach 10)."""
  assert resolve(TrainConfig(task="cartpole_balance")).episode_length == 1000
  assert resolve(TrainConfig(task="playground/walker_walk")).episode_length == 1000
  assert resolve(TrainConfig(task="metaworld_reach")).episode_length == 500
  assert resolve(TrainConfig(task="metaworld_reach", episode_length=200)).episode_length == 200
  with pytest.raises(TapjaxError, match=r"^unknown task 'nope'; valid tasks: "):
    resolve(TrainConfig(task="nope"))
  with pytest.raises(TapjaxError, match=r"episode_length=0 means the task's"):
    check_resolved(TrainConfig(policy_freq=2))
  assert return_range("cartpole_balance", 1000) == (0.0, 1000.0)
  assert return_range("metaworld_reach", 500) == (0.0, 5000.0)


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(RUN_UNDER_JIT))
def test_task_resets_and_steps_under_jit(task):
  env = make_env(task, episode_length=1000)
  state, (nxt, transition, info) = jax.jit(_reset_and_step(env))(jax.random.PRNGKey(0))
  assert transition.obs_tm1.shape == (env.obs_dim,)
  assert bool(jnp.all(jnp.isfinite(transition.obs_t)))
  assert bool(info.valid) and not bool(info.truncated)
  assert int(nxt.t) == 1
  np.testing.assert_array_equal(transition.obs_tm1, state.pipeline.obs)


def test_unknown_task_lists_valid_ones():
  with pytest.raises(ValueError, match=r"unknown task 'cartpole'; valid tasks: cartpole_balance"):
    task_spec("cartpole")


@pytest.fixture(scope="module")
def short_env():
  return make_env("cartpole_balance", episode_length=3)


@pytest.mark.slow
def test_truncation_carries_true_last_observation_and_resets_fresh(short_env):
  env = short_env
  step = jax.jit(env.step)
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  first_obs = state.pipeline.obs
  action = jnp.array([0.5])
  for _ in range(2):
    state, transition, info = step(state, action)
    assert not bool(info.truncated)
  stepped_obs = inner_step_obs(env, state, action)
  state, transition, info = step(state, action)
  assert bool(info.truncated) and bool(info.valid)
  assert float(transition.discount_t) == 1.0  # a time limit is not a terminal
  np.testing.assert_array_equal(transition.obs_t, stepped_obs)  # the true s', not a reset obs
  assert int(state.t) == 0
  assert not np.allclose(state.pipeline.obs, transition.obs_t)
  # Each reset draws a fresh random initial state, not the cached first one.
  assert not np.allclose(state.pipeline.obs, first_obs)
  for _ in range(3):
    state, _, info = step(state, action)
  assert bool(info.truncated)
  second_reset = state.pipeline.obs
  assert not np.allclose(second_reset, first_obs)


def inner_step_obs(env, state, action):
  return jax.jit(load_task("cartpole_balance").step)(state.pipeline, action).obs


@pytest.mark.slow
def test_nan_physics_is_reset_counted_and_never_stored(short_env):
  env = short_env
  state = jax.jit(env.reset)(jax.random.PRNGKey(1))
  state, transition, info = jax.jit(env.step)(state, jnp.array([jnp.nan]))
  assert bool(info.fault) and not bool(info.valid)
  assert int(state.t) == 0 and bool(jnp.all(jnp.isfinite(state.pipeline.obs)))
  buf = replay.init(4, env.obs_dim, env.action_dim)
  after = replay.add(buf, transition, info.valid)
  assert int(after.size) == 0 and int(after.pos) == 0
  assert bool(jnp.all(after.obs_t == 0)) and bool(jnp.all(after.a_tm1 == 0))
