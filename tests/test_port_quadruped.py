"""tapjax's MJX quadruped ports against DeepMind's own dm_control (native MuJoCo, float64).

The quadruped compiles slowly, so every check runs through ONE compiled function: the very step
the trainer runs, ``tapjax.envs.make_env("quadruped_walk").step``, under ``jit`` and ``vmap``
over 2 envs. It also yields fresh resets: a step at the time limit returns the wrapper's fresh
random initial state (the port's own ``reset``), which is how the reset checks get theirs.
``test_one_compilation`` proves nothing recompiled.

Tolerances are absolute, float32 MJX against float64 C, each about 10x the largest deviation
seen over a 1000-step random-action rollout (experiments/quadruped_port/deviation.csv):
- re-synced step (the port set to dm_control's exact state, then one control step = 4
  substeps of both): hinge velocities 2e-2 rad/s (seen 1.9e-3; they carry the float32 Newton
  solve of stiff contacts, solref 0.01 s, largest in a step where a contact makes or breaks;
  velocities reach 8 rad/s); hinge angles 3e-4 rad (seen 2.8e-5: a velocity error integrated
  over 0.02 s); activations 1e-6 (seen 1e-7: a linear filter of the command, no contact
  dependence, so float32 rounding only); torso velocity 5e-4 m/s (seen 4.8e-5); upright 5e-6
  (seen 3.2e-7); imu 5e-2 (seen 4.2e-3: the accelerometer reads contact-driven accelerations
  of up to 64 m/s^2); force_torque 5e-2 (seen 6.3e-3: arcsinh of toe forces of up to 7.6e3 N,
  so a relative error of the contact solve); reward 5e-4 (seen 4.8e-5: the product of two
  linear tolerances of upright and torso velocity, so about the torso velocity's error).
- free rollout of 15 steps (0.3 s) from one identical start: errors compound step to step,
  and a contact made a substep apart changes the force sensors, so about 10x looser.
"""

import sys
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL
from dm_control.suite import quadruped as dm_quadruped

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import quadruped
from tests.port_checks import (
  N_ENVS,
  Rig,
  assert_model_is_dm_controls,
  assert_same_distribution,
  dm_flat,
  resynced_deviation,
  worst_deviation,
)

# One worker runs this module in order: test_one_compilation counts the compilations of the
# tests before it, which under load distribution could run on the other worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ports")]

RESYNC_STEPS = 60
FREE_STEPS = 15

RESYNC_TOL = {
  "hinge_pos": 3e-4,
  "hinge_vel": 2e-2,
  "act": 1e-6,
  "torso_velocity": 5e-4,
  "torso_upright": 5e-6,
  "imu": 5e-2,
  "force_torque": 5e-2,
  "reward": 5e-4,
}
FREE_TOL = {
  "hinge_pos": 3e-3,
  "hinge_vel": 0.2,
  "act": 1e-5,
  "torso_velocity": 5e-3,
  "torso_upright": 5e-5,
  "imu": 0.5,
  "force_torque": 0.5,
  "reward": 5e-3,
}


def split_parts(obs):
  """dm_control's observation parts, egocentric_state split into its three pieces."""
  obs = np.asarray(obs)
  ego, rest = obs[..., :44], obs[..., 44:]
  return {
    "hinge_pos": ego[..., :16],
    "hinge_vel": ego[..., 16:32],
    "act": ego[..., 32:44],
    "torso_velocity": rest[..., 0:3],
    "torso_upright": rest[..., 3:4],
    "imu": rest[..., 4:10],
    "force_torque": rest[..., 10:34],
  }


@pytest.fixture(scope="module")
def rig():
  return Rig("quadruped_walk")


def test_registry_and_sizes():
  for name in ("quadruped_walk", "quadruped_run"):
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (78, 12) == ports.PORTS[name][2:4]
  port = load_task("quadruped_run")
  assert isinstance(port, quadruped.Quadruped)
  assert (port.observation_size, port.action_size) == (78, 12)
  assert port.mjx_model.impl.value == "jax" and port.n_substeps == 4


@pytest.mark.parametrize("task", ["walk", "run"])
def test_vendored_model_is_dm_controls(task):
  theirs = suite.load("quadruped", task).physics.model.ptr
  ours = load_task(f"quadruped_{task}").mj_model
  assert_model_is_dm_controls(ours, theirs)


def test_run_reward_is_dm_controls():
  """The run port's reward on dm_control run states (host arrays, no compilation)."""
  port = load_task("quadruped_run")
  dm = suite.load("quadruped", "run", task_kwargs={"random": 3})
  dm.reset()
  spec, rng = dm.action_spec(), np.random.RandomState(3)
  for _ in range(40):
    ts = dm.step(rng.uniform(spec.minimum, spec.maximum))
    data = dm.physics.data
    upright, move = port.reward_terms(
      SimpleNamespace(xmat=data.xmat.reshape(-1, 3, 3), sensordata=data.sensordata)
    )
    np.testing.assert_allclose(float(upright * move), ts.reward, atol=1e-6)


def test_heights_are_dm_controls_search():
  """The closed-form height equals dm_control's 1 cm search on 64 random orientations."""
  port = load_task("quadruped_walk")
  physics = suite.load("quadruped", "walk").physics
  rng = np.random.RandomState(0)
  quats = rng.randn(64, 4)
  quats /= np.linalg.norm(quats, axis=1, keepdims=True)
  heights = jax.jit(jax.vmap(port.nonpenetrating_height))(jnp.asarray(quats, jnp.float32))
  for quat, height in zip(quats, np.asarray(heights), strict=True):
    dm_quadruped._find_non_contacting_height(physics, quat)
    assert physics.data.ncon == 0
    np.testing.assert_allclose(height, physics.named.data.qpos["root"][2], atol=1e-6)


def test_resets_are_dm_controls(rig):
  """8 of the wrapper's fresh resets against dm_control's initial state at their orientation."""
  physics = suite.load("quadruped", "walk").physics
  for pipeline in rig.resets(8):
    quat = pipeline.pipeline_state.qpos[3:7].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(quat), 1, atol=1e-6)
    with physics.reset_context():  # dm_control's Move.initialize_episode at this orientation
      dm_quadruped._find_non_contacting_height(physics, quat)
    assert physics.data.ncon == 0
    np.testing.assert_allclose(pipeline.pipeline_state.qpos, physics.data.qpos, atol=1e-6)
    dm_obs = dm_flat(dm_quadruped._common_observations(physics))
    np.testing.assert_allclose(pipeline.obs, dm_obs, atol=1e-4)


def test_reset_distribution_is_dm_controls(rig):
  """300 fresh resets against 300 of dm_control's, per qpos coordinate (qvel is 0 in both)."""
  ours = np.stack([p.pipeline_state.qpos for p in rig.resets(300)])
  theirs = []
  for seed in range(300):
    env = suite.load("quadruped", "walk", task_kwargs={"random": 5000 + seed})
    env.reset()
    theirs.append(env.physics.data.qpos.copy())
    assert not env.physics.data.qvel.any()
  names = [f"qpos[{i}]" for i in range(ours.shape[1])]
  print("reset qpos, smallest Holm p:", assert_same_distribution(ours, np.stack(theirs), names))


def _dm_envs(seeds):
  envs = [suite.load("quadruped", "walk", task_kwargs={"random": s}) for s in seeds]
  for env in envs:
    env.reset()
  return envs


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step of both, same command."""
  worst = resynced_deviation(
    rig, _dm_envs([10, 11]), split_parts, RESYNC_STEPS, np.random.RandomState(1)
  )
  print("re-synced largest deviations:", worst)
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_free_rollout_stays_close(rig):
  """15 steps of both from one identical start, never re-synced; also the wrapper's run:
  finite observations, valid steps, the step counter. The start is dm_control's state after
  50 random steps, when the quadruped has landed (from a reset it would fall for ~0.4 s)."""
  envs = _dm_envs([20, 21])
  rng = np.random.RandomState(2)
  for env in envs:
    for _ in range(50):
      env.step(rig.port.dm_control_action(rng.uniform(-1, 1, 12)))
  state = rig.set_physics(rig.state, [e.physics for e in envs])
  worst = dict.fromkeys(FREE_TOL, 0.0)
  for t in range(FREE_STEPS):
    actions = rng.uniform(-1, 1, (N_ENVS, 12))
    state, transition, info = rig(state, actions)
    timesteps = [e.step(c) for e, c in zip(envs, rig.dm_command(actions), strict=True)]
    step_worst = worst_deviation(split_parts, transition.obs_t, transition.r_t, timesteps)
    worst = {k: max(worst[k], step_worst[k]) for k in worst}
    assert bool(info.valid.all()) and bool(jnp.isfinite(transition.obs_t).all())
    assert (np.asarray(state.t) == t + 1).all()
  print("free-running largest deviations:", worst)
  for part, tol in FREE_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
