"""tapjax's MJX hopper ports (stand, hop) against DeepMind's own dm_control (native MuJoCo,
float64).

Every check that steps runs through ONE compiled function: the very step the trainer runs,
``tapjax.envs.make_env("hopper_hop").step``, under ``jit`` and ``vmap`` over 2 envs
(``tests.port_checks.Rig``); its time-limit reset supplies the fresh initial states. The two
tasks share model, reset, physics and observation and differ only in the reward, so stand's
reward is computed with the port's reward function on host arrays: of dm_control's states
(exactly, no compilation) and of the port's own post-step states in the re-synced check.
``test_one_compilation`` proves nothing recompiled. Random-action episodes from dm_control's
reset never earn a hopper reward (the hopper is folded or falls), so the checks also start
hoppers upright (qpos0, leg straight, 6 cm above the floor), again every 25 steps.

Tolerances are absolute, float32 MJX against float64 C. The re-synced check asserts two per
part: the largest per-step deviation and the 90th percentile of the per-step deviations (the
latter catches a systematic error that a rare contact event would hide in the largest), each
about 10x what experiments/suite_ports/planar_deviation.py measured over 2 x 1000 re-synced
random-action steps of these very episodes (hopper_deviation.csv; the test runs the first 100):
- position 3e-5 / p90 3e-6 (seen 2.5e-6 / 2.7e-7; the test's 100 steps 5.4e-7 / 2.4e-7): a
  velocity error integrated over 0.02 s plus float32 rounding of coordinates of order 1;
- velocity 3e-3 / p90 8e-5 (seen 2.7e-4 / 7.7e-6; test 4.3e-5 / 6.6e-6): 4 substeps of the
  float32 Newton solve of the capsule contacts (solref 0.02 s), largest in a step where a
  contact makes or breaks; |qvel| reaches 16 over these episodes;
- touch 1e-2 / p90 4e-4 (seen 9.2e-4 / 3.7e-5; test 6.1e-5 / 2.5e-5): log1p of the foot's
  contact normal forces, so a relative error of the contact solve;
- reward/stand 1e-6 / p90 6e-7 (seen 8.0e-8 / 5.4e-8; test 7e-8 / 5.1e-8): the standing
  indicator never flipped (the height's error is ~1e-6 m) times small_control, a
  quadratic of the same command, so float32 rounding only;
- reward/hop 1e-5 / p90 1e-6 (seen 9.9e-7 / 6.9e-8; test 3.6e-7 / 7e-8): standing times a
  linear tolerance of the subtree x velocity (slope 0.5 per m/s), about its error.
The hop reward was nonzero in 310 and the stand reward in 768 of the 2000 env-steps (39 and
84 of the test's 200). Resets: the observation at rest 1e-5 (seen 1.2e-6 over 300 resets: qpos
rounded to float32); the touch of a reset with the toe in the floor 1e-4 (seen 8e-6
at touch log1p 6.0: a relative error of the float32 solve). The free rollout's horizon (steps
until any observation coordinate is more than FREE_LEVEL off) is printed, not asserted.
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL
from dm_control.suite import hopper as dm_hopper

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import hopper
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

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_hopper")]

TASKS_HOPPING = {"stand": False, "hop": True}
RIG_TASK = "hop"
RESYNC_STEPS = 100
FREE_STEPS = 100
FREE_LEVEL = 1e-2
N_RESETS = 300

RESYNC_TOL = {  # the largest per-step deviation
  "position": 3e-5,
  "velocity": 3e-3,
  "touch": 1e-2,
  "reward/stand": 1e-6,
  "reward/hop": 1e-5,
}
RESYNC_TOL_P90 = {  # the 90th percentile of the per-step deviations
  "position": 3e-6,
  "velocity": 8e-5,
  "touch": 4e-4,
  "reward/stand": 6e-7,
  "reward/hop": 1e-6,
}
RESET_OBS_TOL = 1e-5
RESET_TOUCH_TOL = 1e-4


def split_parts(obs):
  """dm_control's observation parts."""
  obs = np.asarray(obs)
  return {"position": obs[..., :6], "velocity": obs[..., 6:13], "touch": obs[..., 13:15]}


@pytest.fixture(scope="module")
def rig():
  return Rig(f"hopper_{RIG_TASK}")


@pytest.fixture(scope="module")
def port_resets(rig):
  return rig.resets(N_RESETS)


def _dm_env(task, seed, upright=False):
  """A reset dm_control hopper; ``upright``: then set to qpos0 (its reset_context)."""
  env = suite.load("hopper", task, task_kwargs={"random": seed})
  env.reset()
  if upright:
    with env.physics.reset_context():
      pass
  return env


def test_registry_and_sizes():
  for task, hopping in TASKS_HOPPING.items():
    name = f"hopper_{task}"
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (15, 4) == ports.PORTS[name][2:4]
    port = load_task(name)
    assert isinstance(port, hopper.Hopper) and port._hopping is hopping
  assert (port.observation_size, port.action_size) == (15, 4)
  assert port.mjx_model.impl.value == "jax" and port.n_substeps == 4 and port.dt == 0.02


@pytest.mark.parametrize("task", list(TASKS_HOPPING))
def test_vendored_model_is_dm_controls(task):
  assert_model_is_dm_controls(
    load_task(f"hopper_{task}").mj_model, _dm_env(task, 0).physics.model.ptr
  )


@pytest.mark.parametrize("task", list(TASKS_HOPPING))
def test_observation_and_reward_on_dm_states(task):
  """The port's observation and reward functions on 2 x 100 dm_control states (host arrays):
  100 steps from dm_control's reset, then 100 from upright starts (a new one every 25 steps)."""
  port = load_task(f"hopper_{task}")
  env, rng = _dm_env(task, 3), np.random.RandomState(3)
  rewards, touches = [], []
  for t in range(200):
    if t >= 100 and t % 25 == 0:
      with env.physics.reset_context():
        pass
    ts = env.step(rng.uniform(-1, 1, 4))
    d = env.physics.data
    np.testing.assert_allclose(port.observation(d), dm_flat(ts.observation), atol=1e-5)
    np.testing.assert_allclose(float(port.reward_terms(d)[0]), ts.reward, atol=1e-6)
    rewards.append(ts.reward)
    touches.append(ts.observation["touch"])
  # The check saw rewards that vary and touch readings.
  rewards = np.asarray(rewards)
  print(f"{task}: {np.sum(rewards > 0)} nonzero rewards, largest {rewards.max():.3g}")
  assert np.sum(rewards > 0) >= 10 and np.ptp(rewards) > 1e-3
  assert (np.asarray(touches) > 0.1).any()


def test_resets_are_dm_controls(port_resets):
  """Each fresh reset of the wrapper is at rest, and its observation is dm_control's at its qpos."""
  env = _dm_env("hop", 0)
  worst, touching = 0.0, 0
  for state in port_resets:
    assert not state.pipeline_state.qvel.any()
    dm_obs = dm_reset_obs(env, state.pipeline_state.qpos.astype(np.float64))
    worst = max(worst, float(np.abs(state.obs - dm_obs).max()))
    touching += bool(dm_obs[13:].any())
  print(f"reset observation, largest deviation over {len(port_resets)}: {worst:.2g}", end=" ")
  print(f"({touching} touching)")
  assert worst <= RESET_OBS_TOL


def test_reset_touch_is_dm_controls(rig):
  """The touch observation of resets with the toe in the floor (0.12 % of dm_control's):
  the wrapper's fresh reset at keys whose draw dm_control finds touching."""
  port = rig.port

  @jax.jit
  def wrapper_qpos(keys):  # the qpos make_env's reset draws from each key
    return jax.vmap(lambda k: port.random_qpos(jax.random.split(k)[1]))(keys)

  keys = jax.random.split(jax.random.PRNGKey(7), 4000)
  env, found = _dm_env("hop", 0), []
  for i, qpos in enumerate(np.asarray(wrapper_qpos(keys))):
    if dm_reset_obs(env, qpos.astype(np.float64))[13:].any():
      found.append(i)
  assert len(found) >= 2, found
  state = rig.state.replace(key=keys[jnp.array(found[:2])])
  fresh = rig.fresh(state)
  worst = 0.0
  for i in range(2):
    qpos = np.asarray(fresh.pipeline.pipeline_state.qpos[i], np.float64)
    dm_obs = dm_reset_obs(env, qpos)
    assert dm_obs[13:].any()
    worst = max(worst, float(np.abs(np.asarray(fresh.pipeline.obs[i]) - dm_obs).max()))
    print(f"touching reset: dm touch {dm_obs[13:]}, port {np.asarray(fresh.pipeline.obs[i, 13:])}")
  rig.state = fresh
  assert worst <= RESET_TOUCH_TOL


def test_reset_distribution_is_dm_controls(port_resets):
  """300 fresh resets against 300 of dm_control's (other seeds), per qpos and qvel coordinate."""
  p, raw = assert_resets_match(port_resets, _dm_env("hop", 5000), N_RESETS)
  print(f"reset qpos/qvel, smallest Holm p: {p:.3g} (smallest unadjusted KS p: {raw:.3g})")


def resync_envs():
  """The re-synced check's two dm_control episodes: seed 10 from its reset, seed 11 upright."""
  return [_dm_env(RIG_TASK, 10), _dm_env(RIG_TASK, 11, upright=True)]


def RESTART(t, envs):  # noqa: N802 (the walker test's RESTART is None)
  """Sets the second episode upright again every 25 steps, where the rewards are nonzero."""
  if t % 25 == 0:
    with envs[1].physics.reset_context():
      pass


def free_envs():
  """The free rollout's start: upright dm_control hoppers after 5 random steps (seeds 20, 21)."""
  envs, rng = [_dm_env(RIG_TASK, s, upright=True) for s in (20, 21)], np.random.RandomState(20)
  for env in envs:
    for _ in range(5):
      env.step(rng.uniform(-1, 1, 4))
  return envs


def _rewards():
  return {
    task: (load_task(f"hopper_{task}").reward_terms, dm_hopper.Hopper(hopping).get_reward)
    for task, hopping in TASKS_HOPPING.items()
  }


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step of both, the same command; both
  tasks' rewards on the port's and dm_control's post-step states."""
  per_step, nonzero = resynced_all_tasks(
    rig, resync_envs(), split_parts, RESYNC_STEPS, np.random.RandomState(1), _rewards(), RESTART
  )
  print("re-synced deviations:", summary(per_step), "; nonzero rewards:", nonzero)
  assert_within(per_step, RESYNC_TOL, RESYNC_TOL_P90)
  assert nonzero["hop"] > 0 and nonzero["stand"] > 0  # the rewards were exercised


def test_free_rollout_horizon(rig):
  """100 steps of both from one identical state, never re-synced: prints the first step at
  which an observation coordinate is FREE_LEVEL off."""
  rng = np.random.RandomState(2)
  horizon, curve = free_rollout_horizon(rig, free_envs(), FREE_STEPS, FREE_LEVEL, rng)
  print(f"free rollout: first step over {FREE_LEVEL}: {horizon} of {FREE_STEPS};", end=" ")
  print("largest deviation every 10th step:", " ".join(f"{c:.1g}" for c in curve[::10]))


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
