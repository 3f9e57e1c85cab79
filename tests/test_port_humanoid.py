"""tapjax's MJX humanoid ports against DeepMind's own dm_control (native MuJoCo, float64).

The humanoid compiles slowly, so every check that steps MJX runs through ONE compiled function:
the very step the trainer runs, ``tapjax.envs.make_env("humanoid_walk").step``, under ``jit``
and ``vmap`` over 2 envs (``tests.port_checks.Rig``); its time-limit reset supplies the fresh
initial states. Stand and run differ from walk only in the reward, which is checked for all
three tasks with host arrays on dm_control's states (no compilation), as are the observation
and the reset's penetration test. ``test_one_compilation`` proves nothing recompiled.

Re-synced tolerances are absolute, float32 MJX against float64 C, each about 10x the largest
deviation of one control step (5 substeps) seen over 2000 re-synced random-action steps (two
1000-step episodes, experiments/suite_ports/humanoid_deviation.csv) and over 3 x 40 steps
from landed states, where dm_control's joint velocities reach 62 rad/s:
- velocity 0.2 (seen 2.2e-2 rad/s, median 2.6e-5: the float32 Newton solve of stiff contacts,
  solref 0.015 s and solimp width 3 mm, and of soft joint limits, solimplimit 0-0.99 over
  0.01 rad; largest in steps with many contacts or where contacts and limits come and go);
- joint_angles 2e-3 rad (seen 1.7e-4: a velocity error integrated over 0.025 s);
- com_velocity 3e-3 m/s (seen 3.0e-4, in a 10-contact step; 1.2e-4 in the 2000);
- extremities 2e-4 m (seen 1.6e-5); torso_vertical 2e-4 (seen 2.0e-5); head_height 3e-5 m
  (seen 2.8e-6);
- reward 5e-6 (seen 5.0e-7: random actions keep the humanoid off its feet, so rewards and
  their errors are small; ``test_reward_and_observation_are_dm_controls`` checks the reward's
  formula on standing states);
- the post-step sensors: ``SENSOR_TOL``.
Left out of "seen": one step in the 2000 where a contact's distance was within float32
rounding of 0 in a substep, so that only one of the two made the contact (velocity 0.75
rad/s, joint angles 1.3e-3). This module's episodes have none (measured: velocity 5.3e-4 in
``test_resynced_steps_match_dm_control``); a platform whose rounding put one there would fail
in velocity first. The free rollout's horizon (the first step any observation entry is off by
more than 0.1) is printed, not asserted: 44 steps here, 27 from a reset in the 200-step
deviation run.

Module wall time with a cold compilation cache: 1 min 29 s at load 0.2-1.3 on the 2-core
machine (the Rig's compile about 60 s of it); 1 min 54 s to 3 min 40 s when other jobs kept
the load at 6-7 (earlier versions of the port; the compile is most of it).
"""

import sys
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL
from dm_control.suite.utils import randomizers
from mujoco.mjx._src import collision_driver

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import humanoid
from tests.port_checks import (
  Rig,
  assert_model_is_dm_controls,
  assert_same_distribution,
  dm_flat,
  free_rollout_horizon,
  resynced_deviation,
)

# One worker runs this module in order: test_one_compilation counts the compilations of the
# tests before it.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_humanoid")]

TASK_NAMES = ("stand", "walk", "run")
RESYNC_STEPS = 40
FREE_STEPS = 80
FREE_LEVEL = 0.1  # free-rollout horizon: first step any observation entry is off by more

RESYNC_TOL = {
  "joint_angles": 2e-3,
  "head_height": 3e-5,
  "extremities": 2e-4,
  "torso_vertical": 2e-4,
  "com_velocity": 3e-3,
  "velocity": 0.2,
  "reward": 5e-6,
}


# The post-step state's sensors (none observed but subtreelinvel, which is com_velocity), about
# 10x the largest re-synced deviation seen over the same 2000 steps and over 3 x 40 steps from
# landed states (this test's kind; seen; largest reading): subtreelinvel (3.0e-4 m/s; 4.5),
# accelerometer (1.8e-2 m/s^2; 129), velocimeter (3.1e-4 m/s; 4.1), gyro (4.1e-3 rad/s; 12),
# force (2.3 N, in a step with 10 contacts; 1.9e3), torque (0.79 N m; 358), touch (1.0 N;
# 2.9e3): float32 contact forces, as for the velocities.
SENSOR_TOL = {
  mujoco.mjtSensor.mjSENS_SUBTREELINVEL: 3e-3,
  mujoco.mjtSensor.mjSENS_ACCELEROMETER: 0.2,
  mujoco.mjtSensor.mjSENS_VELOCIMETER: 3e-3,
  mujoco.mjtSensor.mjSENS_GYRO: 4e-2,
  mujoco.mjtSensor.mjSENS_FORCE: 25.0,
  mujoco.mjtSensor.mjSENS_TORQUE: 8.0,
  mujoco.mjtSensor.mjSENS_TOUCH: 10.0,
}
SENSOR_STEPS = 20


def split_parts(obs):
  """dm_control's observation parts, in its order."""
  obs = np.asarray(obs)
  sizes = {
    "joint_angles": 21,
    "head_height": 1,
    "extremities": 12,
    "torso_vertical": 3,
    "com_velocity": 3,
    "velocity": 27,
  }
  parts, start = {}, 0
  for name, size in sizes.items():
    parts[name] = obs[..., start : start + size]
    start += size
  assert start == obs.shape[-1] == 67
  return parts


def host_data(physics):
  """The fields the port's observation and reward read, from a dm_control physics."""
  d = physics.data
  return SimpleNamespace(
    qpos=d.qpos.copy(),
    qvel=d.qvel.copy(),
    xpos=d.xpos.copy(),
    xmat=d.xmat.reshape(-1, 3, 3).copy(),
    sensordata=d.sensordata.copy(),
    ctrl=d.ctrl.copy(),
  )


@pytest.fixture(scope="module")
def rig():
  return Rig("humanoid_walk")


def test_registry_and_sizes():
  for task in TASK_NAMES:
    name = f"humanoid_{task}"
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (67, 21) == ports.PORTS[name][2:4]
    assert ports.PORTS[name][:2] == ("humanoid", task)
  port = load_task("humanoid_run")
  assert isinstance(port, humanoid.Humanoid)
  assert (port.observation_size, port.action_size) == (67, 21)
  assert port.mjx_model.impl.value == "jax" and port.n_substeps == 5 and port.dt == 0.025


@pytest.mark.parametrize("task", TASK_NAMES)
def test_vendored_model_is_dm_controls(task):
  env = suite.load("humanoid", task, task_kwargs={"random": 0})
  env.reset()  # the task could edit the model in initialize_episode (the humanoid does not)
  assert_model_is_dm_controls(load_task(f"humanoid_{task}").mj_model, env.physics.model.ptr)


def test_rejection_test_is_mujocos():
  """The reset's penetration test (``pair_distances``, host arrays, float64) against MuJoCo's
  collision pass on dm_control's own draws: the candidate pairs are MJX's, each distance is
  ``mj_geomDistance``'s, and "some distance <= 0" is exactly dm_control's ``ncon > 0``, pair
  for pair."""
  port = load_task("humanoid_walk")
  m = port.mj_model
  pairs = humanoid.candidate_pairs(m)
  assert set(pairs) == {(g1, g2) for g1, g2, _ in collision_driver.geom_pairs(m)}
  order = port.pairs
  assert sorted(map(tuple, order)) == sorted(pairs)
  physics = suite.load("humanoid", "walk").physics
  rng = np.random.RandomState(4)
  rejected = 0
  for i in range(300):
    randomizers.randomize_limited_and_rotational_joints(physics, rng)
    physics.after_reset()
    d = physics.data
    dist = port.pair_distances(d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy())
    assert isinstance(dist, np.ndarray)
    if i < 40:
      ref = [
        mujoco.mj_geomDistance(physics.model.ptr, d.ptr, int(a), int(b), 10.0, None)
        for a, b in order
      ]
      np.testing.assert_allclose(dist, ref, atol=1e-9)
    contacts = {tuple(sorted((c.geom1, c.geom2))) for c in d.contact[: d.ncon]}
    touching = {tuple(sorted(map(int, p))) for p, x in zip(order, dist, strict=True) if x <= 0}
    assert touching == contacts
    rejected += d.ncon > 0
  print(f"dm_control's draws rejected: {rejected}/300")
  assert 30 < rejected < 150  # both outcomes were tested (dm_control's rate is about 25%)


def _perturbed_states(physics, rng, speed):
  """Standing-like states where every reward factor is informative: qpos0 (standing) with
  jittered hinges, a random height and tilt, a random horizontal root velocity around the
  task's speed and a random command; then dm_control's ``forward``."""
  with physics.reset_context():
    d = physics.data
    d.qpos[2] = rng.uniform(0.9, 1.6)
    tilt = rng.uniform(-0.6, 0.6, 3)
    d.qpos[3:7] = np.r_[1.0, tilt] / np.linalg.norm(np.r_[1.0, tilt])
    d.qpos[7:] += rng.uniform(-0.2, 0.2, 21)
    d.qvel[:2] = rng.uniform(-2, 2, 2) * max(speed, 1.0)
    d.qvel[3:] = rng.normal(0, 0.5, 24)
    d.ctrl[:] = rng.uniform(-1, 1, 21)
  physics.forward()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_reward_and_observation_are_dm_controls(task):
  """Each task's reward and observation on dm_control states (host arrays, no compilation):
  30 steps of a random-action episode (a falling humanoid: stand and move near 0) and 30
  perturbed standing states (every factor between 0 and 1)."""
  port = load_task(f"humanoid_{task}")
  env = suite.load("humanoid", task, task_kwargs={"random": 7})
  env.reset()
  rng = np.random.RandomState(7)
  speed = {"stand": 0.0, "walk": humanoid.WALK_SPEED, "run": humanoid.RUN_SPEED}[task]
  rewards = []
  for i in range(60):
    if i < 30:
      ts = env.step(rng.uniform(-1, 1, 21))
      reward, obs = ts.reward, dm_flat(ts.observation)
    else:
      _perturbed_states(env.physics, rng, speed)
      reward = env.task.get_reward(env.physics)
      obs = dm_flat(env.task.get_observation(env.physics))
    host = host_data(env.physics)
    np.testing.assert_allclose(float(port.reward(host)), reward, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(port.observation(host)), obs, rtol=1e-6, atol=1e-6)
    rewards.append(reward)
  rewards = np.array(rewards)
  print(
    f"{task}: rewards of the perturbed states {rewards[30:].min():.3f}..{rewards[30:].max():.3f}"
  )
  assert rewards[30:].max() > 0.3 and np.ptp(rewards[30:]) > 0.2  # the check saw real rewards


def test_reset_distribution_is_dm_controls(rig):
  """300 of the wrapper's fresh resets against 300 of dm_control's, per qpos and qvel
  coordinate; every port reset is penetration-free (its clearance, and MuJoCo's collision
  pass at its qpos); the observation at 8 of them equals dm_control's at the same state."""
  resets = rig.resets(300)
  ours_q = np.stack([p.pipeline_state.qpos for p in resets]).astype(np.float64)
  ours_v = np.stack([p.pipeline_state.qvel for p in resets]).astype(np.float64)
  env = suite.load("humanoid", "walk", task_kwargs={"random": 5000})
  theirs_q, theirs_v = [], []
  for _ in range(300):
    env.reset()
    theirs_q.append(env.physics.data.qpos.copy())
    theirs_v.append(env.physics.data.qvel.copy())
  names = [f"qpos[{i}]" for i in range(28)] + [f"qvel[{i}]" for i in range(27)]
  p = assert_same_distribution(
    np.hstack([ours_q, ours_v]), np.hstack([np.stack(theirs_q), np.stack(theirs_v)]), names
  )
  print("reset qpos/qvel, smallest Holm p:", p)
  clearance = np.array([float(r.info["reset_clearance"]) for r in resets])
  print(f"reset clearance: min {clearance.min():.2e} m, all > 0: {(clearance > 0).all()}")
  assert (clearance > 0).all()
  physics = env.physics
  for i, r in enumerate(resets):
    with physics.reset_context():
      physics.data.qpos[:] = r.pipeline_state.qpos
    assert physics.data.ncon == 0
    np.testing.assert_allclose(np.linalg.norm(r.pipeline_state.qpos[3:7]), 1, atol=1e-6)
    assert not r.pipeline_state.qvel.any() and not r.pipeline_state.qacc_warmstart.any()
    if i < 8:
      dm_obs = dm_flat(env.task.get_observation(physics))
      np.testing.assert_allclose(r.obs, dm_obs, atol=1e-5)


def _dm_envs(seeds, steps=0, rng=None):
  envs = [suite.load("humanoid", "walk", task_kwargs={"random": s}) for s in seeds]
  for env in envs:
    env.reset()
    for _ in range(steps):
      env.step(rng.uniform(-1, 1, 21))
  return envs


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step (5 substeps) of both, the same
  command; two random-action episodes from reset (falling, landing, lying: contacts from
  about step 10)."""
  envs = _dm_envs([10, 11])
  worst = resynced_deviation(rig, envs, split_parts, RESYNC_STEPS, np.random.RandomState(1))
  print("re-synced largest deviations:", {k: f"{v:.2e}" for k, v in worst.items()})
  print("contacts at the end:", [e.physics.data.ncon for e in envs])
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_resynced_sensors_match_dm_control(rig):
  """The post-step state's sensordata, every sensor type, against dm_control's after the same
  step from the same state: position/velocity sensors of the post-step state, acceleration
  sensors (accelerometer, force, torque, touch) of the last substep (one substep stale or
  fresh would be off by far more). Two landed episodes (dm_control's after 20 random steps),
  20 re-synced steps each."""
  rng = np.random.RandomState(3)
  envs = _dm_envs([12, 13], steps=20, rng=rng)
  m = rig.port.mj_model
  columns = {
    t: np.concatenate(
      [m.sensor_adr[i] + np.arange(m.sensor_dim[i]) for i in np.flatnonzero(m.sensor_type == t)]
    )
    for t in SENSOR_TOL
  }
  assert sum(map(len, columns.values())) == m.nsensordata  # every sensor is checked
  worst, touched = dict.fromkeys(SENSOR_TOL, 0.0), 0
  state = rig.state
  for _ in range(SENSOR_STEPS):
    actions = rng.uniform(-1, 1, (2, 21))
    state, _, _ = rig(rig.set_physics(state, [e.physics for e in envs]), actions)
    for e, c in zip(envs, rig.dm_command(actions), strict=True):
      e.step(c)
    ours = np.asarray(state.pipeline.pipeline_state.sensordata)
    theirs = np.stack([e.physics.data.sensordata for e in envs])
    for t, cols in columns.items():
      worst[t] = max(worst[t], float(np.abs(ours[:, cols] - theirs[:, cols]).max()))
    touched += int((theirs[:, columns[mujoco.mjtSensor.mjSENS_TOUCH]] > 0).sum())
  rig.state = state
  print("re-synced sensors, largest deviations:", {t.name: f"{v:.1e}" for t, v in worst.items()})
  assert touched > 20  # contacts pressed on touch sites in many of the checked steps
  for t, tol in SENSOR_TOL.items():
    assert worst[t] <= tol, (t.name, worst[t], tol)


def test_free_rollout_horizon(rig):
  """Both run freely from one identical, landed state (dm_control's after 30 random steps);
  the horizon is printed, not asserted (contacts make the trajectories chaotic)."""
  rng = np.random.RandomState(2)
  envs = _dm_envs([20, 21], steps=30, rng=rng)
  horizon, curve = free_rollout_horizon(rig, envs, FREE_STEPS, FREE_LEVEL, rng)
  print(f"free rollout: first step off by > {FREE_LEVEL}: {horizon} of {FREE_STEPS}")
  print("largest |obs difference| per step:", " ".join(f"{c:.1e}" for c in curve))


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
