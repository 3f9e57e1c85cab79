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
from dm_control.utils import rewards as dm_rewards
from mujoco_playground._src import reward as playground_reward

from tapjax import ports
from tapjax.envs import TASKS, load_playground, make_env
from tapjax.ports import quadruped

# One worker runs this module in order: test_one_compilation counts the compilations of the
# tests before it, which under load distribution could run on the other worker.
pytestmark = pytest.mark.xdist_group("ports")

N_ENVS = 2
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


def dm_flat(observation):
  return np.concatenate([np.ravel(v) for v in observation.values()])


class Rig:
  """The wrapper's compiled step for 2 envs, and ways to feed it dm_control's states."""

  def __init__(self):
    self.env = make_env("quadruped_walk")
    self.port = load_playground("quadruped_walk")
    self.step = jax.jit(jax.vmap(self.env.step))
    keys = jax.random.split(jax.random.PRNGKey(0), N_ENVS)
    # A placeholder of the right shapes at the time limit: its step is discarded and the
    # wrapper returns fresh initial states.
    shapes = jax.eval_shape(jax.vmap(self.env.reset), keys)
    placeholder = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    self.state = placeholder.replace(key=keys)
    self.low, self.high = self.port.mj_model.actuator_ctrlrange.T

  def __call__(self, state, actions):
    return self.step(state, jnp.asarray(actions, jnp.float32))

  def fresh(self, state):
    """Two fresh initial states from the wrapper: one step at the time limit."""
    at_limit = state.replace(t=jnp.full((N_ENVS,), self.env.episode_length - 1, jnp.int32))
    new_state, _, info = self(at_limit, np.zeros((N_ENVS, 12)))
    assert int(new_state.t.max()) == 0
    return new_state

  def set_physics(self, state, physics):
    """``state`` with each env's physics set to a dm_control physics' exact state."""
    get = lambda name: jnp.asarray(np.stack([getattr(p.data, name) for p in physics]), jnp.float32)
    data = state.pipeline.data.replace(
      qpos=get("qpos"), qvel=get("qvel"), act=get("act"), qacc_warmstart=get("qacc_warmstart")
    )
    return state.replace(pipeline=state.pipeline.replace(data=data), t=jnp.zeros_like(state.t))

  def dm_control(self, actions):
    """The dm_control command for the trainer's [-1, 1] actions: the port's affine map."""
    return self.low + (np.asarray(actions, np.float64) + 1) / 2 * (self.high - self.low)


@pytest.fixture(scope="module")
def rig():
  return Rig()


def test_registry_and_sizes():
  for name in ("quadruped_walk", "quadruped_run"):
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (78, 12) == ports.PORTS[name][2:]
  assert {s.source for n, s in TASKS.items() if n not in ports.PORTS} == {"playground"}
  port = load_playground("quadruped_run")
  assert isinstance(port, quadruped.Quadruped)
  assert (port.observation_size, port.action_size) == (78, 12)
  assert port.mjx_model.impl.value == "jax" and port.n_substeps == 4


@pytest.mark.parametrize("task", ["walk", "run"])
def test_vendored_model_is_dm_controls(task):
  theirs = suite.load("quadruped", task).physics.model.ptr
  ours = load_playground(f"quadruped_{task}").mj_model
  for field in ("nq", "nv", "nu", "na", "ngeom", "nbody", "nsensor", "neq", "ntendon"):
    assert getattr(ours, field) == getattr(theirs, field), field
  for field in (
    "opt.timestep",
    "opt.iterations",
    "opt.ls_iterations",
    "opt.tolerance",
    "opt.solver",
    "opt.cone",
    "opt.integrator",
    "qpos0",
    "body_mass",
    "body_inertia",
    "body_pos",
    "body_quat",
    "geom_type",
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_friction",
    "geom_solref",
    "geom_solimp",
    "geom_condim",
    "geom_margin",
    "jnt_range",
    "dof_damping",
    "dof_armature",
    "actuator_ctrlrange",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_dynprm",
    "tendon_solref_lim",
    "eq_solref",
    "sensor_type",
    "sensor_objid",
  ):
    obj_o, obj_t = ours, theirs
    for part in field.split("."):
      obj_o, obj_t = getattr(obj_o, part), getattr(obj_t, part)
    np.testing.assert_array_equal(obj_o, obj_t, err_msg=field)


def test_tolerance_is_dm_controls():
  x = np.linspace(-12, 12, 2001)
  for bounds, margin, value_at_margin in (((1, np.inf), 2, 0), ((0.5, np.inf), 0.5, 0.5)):
    ours = playground_reward.tolerance(
      jnp.asarray(x), bounds, margin, sigmoid="linear", value_at_margin=value_at_margin
    )
    theirs = dm_rewards.tolerance(
      x, bounds, margin, sigmoid="linear", value_at_margin=value_at_margin
    )
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_run_reward_is_dm_controls():
  """The run port's reward on dm_control run states (host arrays, no compilation)."""
  port = load_playground("quadruped_run")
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
  port = load_playground("quadruped_walk")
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
  state = rig.state
  for _ in range(4):
    state = rig.fresh(state)
    for i in range(N_ENVS):
      pipeline = jax.tree.map(lambda x, i=i: np.asarray(x[i]), state.pipeline)
      quat = pipeline.data.qpos[3:7].astype(np.float64)
      np.testing.assert_allclose(np.linalg.norm(quat), 1, atol=1e-6)
      with physics.reset_context():  # dm_control's Move.initialize_episode at this orientation
        dm_quadruped._find_non_contacting_height(physics, quat)
      assert physics.data.ncon == 0
      np.testing.assert_allclose(pipeline.data.qpos, physics.data.qpos, atol=1e-6)
      dm_obs = dm_flat(dm_quadruped._common_observations(physics))
      np.testing.assert_allclose(pipeline.obs, dm_obs, atol=1e-4)
  rig.state = state


def _dm_envs(seeds):
  envs = [suite.load("quadruped", "walk", task_kwargs={"random": s}) for s in seeds]
  return envs, [e.reset() for e in envs]


def _max_deviation(obs, reward, timesteps):
  dm_obs = np.stack([dm_flat(ts.observation) for ts in timesteps])
  ours, theirs = split_parts(obs), split_parts(dm_obs)
  worst = {k: float(np.abs(ours[k] - theirs[k]).max()) for k in ours}
  worst["reward"] = float(np.abs(np.asarray(reward) - [ts.reward for ts in timesteps]).max())
  return worst


def _step_both(rig, state, envs, actions, worst):
  """One control step of the port (from ``state``) and of each dm_control env, same command;
  ``worst`` updated with this step's largest deviation per part."""
  state, transition, info = rig(state, actions)
  timesteps = [e.step(c) for e, c in zip(envs, rig.dm_control(actions), strict=True)]
  step_worst = _max_deviation(transition.obs_t, transition.r_t, timesteps)
  return state, transition, info, {k: max(worst[k], step_worst[k]) for k in worst}


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step of both, same command."""
  envs, _ = _dm_envs([10, 11])
  rng = np.random.RandomState(1)
  worst = dict.fromkeys(RESYNC_TOL, 0.0)
  state = rig.state
  for _ in range(RESYNC_STEPS):
    actions = rng.uniform(-1, 1, (N_ENVS, 12))
    synced = rig.set_physics(state, [e.physics for e in envs])
    state, _, info, worst = _step_both(rig, synced, envs, actions, worst)
    assert bool(info.valid.all()) and not bool(info.truncated.any())
  print("re-synced largest deviations:", worst)
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)
  rig.state = state


def test_free_rollout_stays_close(rig):
  """15 steps of both from one identical start, never re-synced; also the wrapper's run:
  finite observations, valid steps, the step counter. The start is dm_control's state after
  50 random steps, when the quadruped has landed (from a reset it would fall for ~0.4 s)."""
  envs, _ = _dm_envs([20, 21])
  rng = np.random.RandomState(2)
  for env in envs:
    for _ in range(50):
      env.step(rig.dm_control(rng.uniform(-1, 1, 12)))
  state = rig.set_physics(rig.state, [e.physics for e in envs])
  worst = dict.fromkeys(FREE_TOL, 0.0)
  for t in range(FREE_STEPS):
    actions = rng.uniform(-1, 1, (N_ENVS, 12))
    state, transition, info, worst = _step_both(rig, state, envs, actions, worst)
    assert bool(info.valid.all()) and bool(jnp.isfinite(transition.obs_t).all())
    assert (np.asarray(state.t) == t + 1).all()
  print("free-running largest deviations:", worst)
  for part, tol in FREE_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.step._cache_size() == 1
