"""tapjax's MJX walker ports (stand, walk, run) against DeepMind's own dm_control (native MuJoCo,
float64).

Every check that steps runs through ONE compiled function: the very step the trainer runs,
``tapjax.envs.make_env("walker_walk").step``, under ``jit`` and ``vmap`` over 2 envs
(``tests.port_checks.Rig``); its time-limit reset supplies the fresh initial states. The three
tasks share model, reset, physics and observation and differ only in the reward, so stand's and
run's rewards are computed with the port's reward function on host arrays: of dm_control's
states (exactly, no compilation) and of the port's own post-step states in the re-synced check.
``test_one_compilation`` proves nothing recompiled.

Tolerances are absolute, float32 MJX against float64 C. The re-synced check asserts two per
part: the largest per-step deviation and the 90th percentile of the per-step deviations, each
about 10x what experiments/suite_ports/planar_deviation.py measured over 2 x 1000 re-synced
random-action steps of these very episodes (walker_deviation.csv; the test runs the first 100).
The largest is set by rare contact events, the 90th percentile by float32 arithmetic:
- the walker's torso and thighs graze the floor when it falls, contacts 1e-5 to 1e-4 m deep
  that make and break from one 2.5 ms substep to the next; float32 decides a few of them
  differently and the step's velocities jump. It is the model's own sensitivity: native
  MuJoCo (float64) started from dm_control's state rounded to float32 is off by 0.062 rad/s
  at the step where the port is (step 652), and from 1e-6 random perturbations by up to
  1.3 rad/s at other steps. 3 of the 1000 steps (each the larger of the 2 envs) deviate by
  more than 0.01 rad/s (0.050, 0.061, 0.062), 10x the 99th percentile (4.9e-4);
- orientations 1.5e-2 / p90 1e-5 (seen 1.3e-3 / 8.3e-7; the test's 100 steps 8.3e-5 /
  7.9e-7): xx, xz entries of the body frames;
- height 3e-3 / p90 3e-6 m (seen 3.1e-4 / 2.4e-7; test 2.3e-6 / 1.9e-7);
- velocity 0.6 / p90 5e-4 (seen 0.062 / 4.2e-5; test 0.05 / 4.6e-5): 10 substeps of the
  float32 Newton solve of the contacts; |qvel| reaches 48 over these episodes;
- reward/stand 2e-3 / p90 5e-7 (seen 1.7e-4 / 3.9e-8; test 1.4e-6 / 8.1e-8), reward/walk
  2e-3 / 6e-7 (seen 1.8e-4 / 5.8e-8; test 3.1e-7 / 7.4e-8), reward/run 5e-4 / 1.5e-7 (seen
  4.2e-5 / 1.1e-8; test 2.3e-7 / 1.8e-8): smooth functions of the torso's height, upright
  cosine and subtree x velocity, so about their error.
Resets: the observation 3e-6 (seen 3e-7 over 300 resets: kinematics only, velocities 0 in
both). The free rollout's horizon (steps until any observation coordinate is more than
FREE_LEVEL off) is printed, not asserted.
"""

import sys

import jax
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL
from dm_control.suite import walker as dm_walker

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import walker
from tests.port_checks import (
  Rig,
  assert_model_is_dm_controls,
  assert_resets_match,
  assert_within,
  dm_flat,
  dm_reset_obs,
  free_rollout_horizon,
  resynced_all_tasks,
  summary,
)

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_walker")]

TASK_SPEEDS = {"stand": 0.0, "walk": walker.WALK_SPEED, "run": walker.RUN_SPEED}
RIG_TASK = "walk"
RESYNC_STEPS = 100
FREE_STEPS = 100
FREE_LEVEL = 1e-2
N_RESETS = 300

RESYNC_TOL = {  # the largest per-step deviation
  "orientations": 1.5e-2,
  "height": 3e-3,
  "velocity": 0.6,
  "reward/stand": 2e-3,
  "reward/walk": 2e-3,
  "reward/run": 5e-4,
}
RESYNC_TOL_P90 = {  # the 90th percentile of the per-step deviations
  "orientations": 1e-5,
  "height": 3e-6,
  "velocity": 5e-4,
  "reward/stand": 5e-7,
  "reward/walk": 6e-7,
  "reward/run": 1.5e-7,
}
RESET_OBS_TOL = 3e-6


def split_parts(obs):
  """dm_control's observation parts."""
  obs = np.asarray(obs)
  return {"orientations": obs[..., :14], "height": obs[..., 14:15], "velocity": obs[..., 15:24]}


@pytest.fixture(scope="module")
def rig():
  return Rig(f"walker_{RIG_TASK}")


@pytest.fixture(scope="module")
def port_resets(rig):
  return rig.resets(N_RESETS)


def _dm_env(task, seed):
  env = suite.load("walker", task, task_kwargs={"random": seed})
  env.reset()
  return env


def test_registry_and_sizes():
  for task in TASK_SPEEDS:
    name = f"walker_{task}"
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (24, 6) == ports.PORTS[name][2:4]
    port = load_task(name)
    assert isinstance(port, walker.Walker) and port._move_speed == TASK_SPEEDS[task]
  assert (port.observation_size, port.action_size) == (24, 6)
  assert port.mjx_model.impl.value == "jax" and port.n_substeps == 10 and port.dt == 0.025


@pytest.mark.parametrize("task", list(TASK_SPEEDS))
def test_vendored_model_is_dm_controls(task):
  assert_model_is_dm_controls(
    load_task(f"walker_{task}").mj_model, _dm_env(task, 0).physics.model.ptr
  )


@pytest.mark.parametrize("task", list(TASK_SPEEDS))
def test_observation_and_reward_on_dm_states(task):
  """The port's observation and reward functions on 2 x 100 dm_control states (host arrays)."""
  port = load_task(f"walker_{task}")
  env, rng = _dm_env(task, 3), np.random.RandomState(3)
  rewards = []
  for t in range(200):
    if t == 100:
      env.reset()
    ts = env.step(rng.uniform(-1, 1, 6))
    d = env.physics.data
    np.testing.assert_allclose(port.observation(d), dm_flat(ts.observation), atol=1e-5)
    np.testing.assert_allclose(float(port.reward_terms(d)[0]), ts.reward, atol=1e-6)
    rewards.append(ts.reward)
  assert np.ptp(rewards) > 0.05  # the check saw rewards that vary


def test_resets_are_dm_controls(port_resets):
  """Each fresh reset of the wrapper is at rest, and its observation is dm_control's at its qpos."""
  env = _dm_env("walk", 0)
  worst = 0.0
  for state in port_resets:
    assert not state.pipeline_state.qvel.any()
    dm_obs = dm_reset_obs(env, state.pipeline_state.qpos.astype(np.float64))
    worst = max(worst, float(np.abs(state.obs - dm_obs).max()))
  print(f"reset observation, largest deviation over {len(port_resets)}: {worst:.2g}")
  assert worst <= RESET_OBS_TOL


def test_reset_distribution_is_dm_controls(port_resets):
  """300 fresh resets against 300 of dm_control's (other seeds), per qpos and qvel coordinate."""
  p, raw = assert_resets_match(port_resets, _dm_env("walk", 5000), N_RESETS)
  print(f"reset qpos/qvel, smallest Holm p: {p:.3g} (smallest unadjusted KS p: {raw:.3g})")


def resync_envs():
  """The re-synced check's two dm_control episodes (seeds 10, 11)."""
  return [_dm_env(RIG_TASK, s) for s in (10, 11)]


def free_envs():
  """The free rollout's start: dm_control's state after 20 random steps (seeds 20, 21)."""
  envs, rng = [_dm_env(RIG_TASK, s) for s in (20, 21)], np.random.RandomState(20)
  for env in envs:
    for _ in range(20):
      env.step(rng.uniform(-1, 1, 6))
  return envs


RESTART = None  # the episodes run on from their reset


def _rewards():
  return {
    task: (load_task(f"walker_{task}").reward_terms, dm_walker.PlanarWalker(speed).get_reward)
    for task, speed in TASK_SPEEDS.items()
  }


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step of both, the same command; all
  three tasks' rewards on the port's and dm_control's post-step states."""
  per_step, nonzero = resynced_all_tasks(
    rig, resync_envs(), split_parts, RESYNC_STEPS, np.random.RandomState(1), _rewards(), RESTART
  )
  print("re-synced deviations:", summary(per_step))
  assert_within(per_step, RESYNC_TOL, RESYNC_TOL_P90)
  assert nonzero["run"] > 0  # the run reward (the smallest) was exercised


def test_free_rollout_horizon(rig):
  """100 steps of both from one identical state (dm_control's after 20 random steps), never
  re-synced: prints the first step at which an observation coordinate is FREE_LEVEL off."""
  rng = np.random.RandomState(2)
  horizon, curve = free_rollout_horizon(rig, free_envs(), FREE_STEPS, FREE_LEVEL, rng)
  print(f"free rollout: first step over {FREE_LEVEL}: {horizon} of {FREE_STEPS};", end=" ")
  print("largest deviation every 10th step:", " ".join(f"{c:.1g}" for c in curve[::10]))


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
  assert jax.tree.leaves(rig.state)  # the rig was used
