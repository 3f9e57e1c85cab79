"""tapjax's MJX cartpole ports against DeepMind's own dm_control (native MuJoCo, float64).

One compiled function serves every check: the step the trainer runs,
``tapjax.envs.make_env("cartpole_balance").step`` under ``jit`` and ``vmap`` over 2 envs (its
time-limit reset supplies the fresh initial states). The four tasks share the model, the
dynamics, the observation and (balance with swingup, and the two sparse ones) the reward;
they differ in ``initialize_episode`` and in smooth vs sparse reward. So the re-synced steps
run the balance rig from dm_control balance AND swingup states, and the other tasks' rewards,
observations and initial-state draws are checked without compiling (host arrays, eager JAX).

Tolerances are absolute, float32 MJX against float64 C, each about 10x the largest deviation
seen in experiments/suite_ports/cartpole_deviation.py (.csv): 8000 re-synced steps of 4
random-action episodes of 1000 steps (balance and swingup starts), and 1600 re-synced steps
of 40 episodes driving the cart into a slider limit at 1 to 6 m/s. Off the slider limits
(``RESYNC_TOL``, 4293 steps):
- cart position 1e-6 (seen 1.2e-7: the float32 ulp of |x| <= 1.8 is 1.2e-7);
- pole cos and sin (xmat zz, xz) 5e-6 while |hinge angle| < 8 rad (seen 4.5e-7 in 3101
  steps; the test's episodes are checked to stay there). The angle is unbounded (it grows as
  the pole spins) and float32, so the error is about half its ulp: 9.4e-7 below 16 rad, 1.8e-6
  below 32, 2.9e-6 beyond (dm_control's is float64);
- cart velocity 5e-6 (seen 4.6e-7), pole angular velocity 1e-5 (seen 9.0e-7);
- reward 1e-5 (seen 7.1e-7; the smooth reward is smooth in those coordinates).
While the slider-limit constraint acts (``LIMIT_TOL``, 1307 steps): cart velocity 1e-5 (seen
1.3e-6), pole angular velocity 5e-3 (seen 6.5e-4, growing about linearly with the impact
speed: 6.4e-5 at 1 m/s, 1.8e-4 at 2, 3.5e-4 at 4, 6.5e-4 at 6; random actions hit at most at
1.4 m/s), reward 5e-4 (seen 4.5e-5: the small-velocity factor's slope times the pole
velocity's error), pole cos/sin 3e-5 (seen 2.6e-6 with |angle| < 8: the pole velocity's error
integrated over the step), the rest as above. There MJX's float32 Newton solver stops after one
iteration in some RK4 stages where MuJoCo takes a second (that iteration's cost decrease,
about 1e-6, is below float32's resolution of the cost), leaving the stage's pole acceleration
up to about 0.04 rad/s^2 off; the cart's acceleration and the limit force agree to float32
precision, and MJX run in float64 matches C's stage accelerations to 1e-8 on the same states.
For scale, with Euler instead of RK4 (Playground's choice) the same re-synced steps deviate by
up to 1e-3 in cos/sin, 2.7e-3 in cart and 1.2e-2 in pole velocity off the limits (0.25 and 0.35
at them). The free rollout's horizon is printed, not asserted: over 1000 random-action steps
the free port stayed within 1e-4 of dm_control for 424 to 1000 steps and within 1e-3 for 870
to 1000 (the csv). Freshness of the post-step xmat: with RK4, a stale xmat (MJX's after
``mjx.step``, that of the last RK4 stage's positions, without ``sync_pos_vel``) is only
about 1e-5 off, so the cos/sin tolerances are bounded by the angle range, and
``test_observation_is_post_step`` also checks xmat against the returned hinge angle (1e-6,
seen 9.6e-8). Mutants run once by hand: that stale xmat fails all three (re-synced cos/sin
1.3e-5 off the limits, 1.6e-3 at them, 3.0e-6 against the returned angle); Euler fails both
re-synced checks (cart position 4.9e-4).
"""

import copy
import sys
from types import SimpleNamespace

import jax
import mujoco
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import cartpole
from tests.port_checks import (
  Rig,
  assert_model_is_dm_controls,
  assert_same_distribution,
  dm_flat,
  free_rollout_horizon,
  resynced_deviation,
)

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_cartpole")]

TASK_NAMES = ("balance", "balance_sparse", "swingup", "swingup_sparse")
RESYNC_STEPS = 100  # per env, off the slider limits
LIMIT_STEPS = 40  # per env, from a state moving fast into a slider limit
FREE_STEPS = 400
FREE_LEVEL = 1e-4
N_RESETS = 300

RESYNC_TOL = {
  "cart_position": 1e-6,
  "pole_cos": 5e-6,  # while |hinge angle| < MAX_ANGLE
  "pole_sin": 5e-6,
  "cart_velocity": 5e-6,
  "pole_velocity": 1e-5,
  "reward": 1e-5,
}
LIMIT_TOL = RESYNC_TOL | {
  "pole_cos": 3e-5,
  "pole_sin": 3e-5,
  "cart_velocity": 1e-5,
  "pole_velocity": 5e-3,
  "reward": 5e-4,
}
MAX_ANGLE = 8.0  # rad: the cos/sin tolerances hold for |hinge angle| below it


def split_parts(obs):
  """dm_control's ``position`` (x, cos, sin) and ``velocity`` (cart, pole), by coordinate."""
  obs = np.asarray(obs)
  names = ("cart_position", "pole_cos", "pole_sin", "cart_velocity", "pole_velocity")
  return {name: obs[..., i] for i, name in enumerate(names)}


class Watched:
  """A dm_control env that counts the steps with the slider limit's constraint active before or
  after (mj_step1 builds the rows of the state it leaves) and the largest |hinge angle|."""

  def __init__(self, env):
    self.env, self.limit_steps, self.max_angle = env, 0, 0.0

  @property
  def physics(self):
    return self.env.physics

  def step(self, action):
    before = self.env.physics.data.nefc > 0
    ts = self.env.step(action)
    self.limit_steps += int(before or self.env.physics.data.nefc > 0)
    self.max_angle = max(self.max_angle, abs(self.env.physics.data.qpos[1]))
    return ts


def _dm_env(task, seed):
  env = suite.load("cartpole", task, task_kwargs={"random": seed})
  env.reset()
  return env


def _stacked(datas):
  """Host data of many states, each field stacked along a leading axis."""
  return SimpleNamespace(**{k: np.stack([vars(d)[k] for d in datas]) for k in vars(datas[0])})


@pytest.fixture(scope="module")
def rig():
  return Rig("cartpole_balance")


def test_registry_and_sizes():
  for task in TASK_NAMES:
    name = f"cartpole_{task}"
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (5, 1) == ports.PORTS[name][2:4]
    port = load_task(name)
    assert isinstance(port, cartpole.Cartpole)
    assert (port.swing_up, port.sparse) == ("swingup" in task, "sparse" in task)
    assert (port.observation_size, port.action_size) == (5, 1)
    assert port.n_substeps == 1 and port.dt == 0.01
    assert port.mjx_model.impl.value == "jax"


@pytest.mark.parametrize("task", TASK_NAMES)
def test_vendored_model_is_dm_controls(task):
  """DeepMind's model field by field (mj_model keeps even the energy flag), and the MJX copy's
  options are dm_control's but for the energy flag MJX refuses."""
  theirs = _dm_env(task, 0).physics.model.ptr
  port = load_task(f"cartpole_{task}")
  assert_model_is_dm_controls(port.mj_model, theirs)
  opt = port.mjx_model.opt
  assert opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 == theirs.opt.integrator
  energy = int(mujoco.mjtEnableBit.mjENBL_ENERGY)
  assert int(opt.enableflags) == theirs.opt.enableflags & ~energy
  assert int(opt.disableflags) == theirs.opt.disableflags  # contacts off, as in the model
  assert (opt.iterations, opt.ls_iterations, opt.solver) == (
    theirs.opt.iterations,
    theirs.opt.ls_iterations,
    theirs.opt.solver,
  )
  for field in ("timestep", "tolerance", "ls_tolerance", "gravity"):  # float32 in MJX
    np.testing.assert_array_equal(
      getattr(opt, field), np.float32(getattr(theirs.opt, field)), err_msg=field
    )


def test_energy_flag_does_not_change_the_dynamics():
  """Native MuJoCo with and without the energy flag, across slider-limit hits: bit-identical
  trajectories, so clearing it on the MJX copy changes nothing dm_control's tasks read."""
  model = copy.copy(load_task("cartpole_balance").mj_model)  # a copy: the cached port's stays
  assert model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_ENERGY
  trajectories, energies = [], []
  for flags in (model.opt.enableflags, 0):
    model.opt.enableflags = flags
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = (1.5, 3.0), (2.5, -1.0)
    rng, out, limit = np.random.RandomState(0), [], 0
    for _ in range(300):
      data.ctrl[:] = rng.uniform(-1, 1, 1)
      mujoco.mj_step(model, data)
      limit += data.nefc > 0
      out.append(np.concatenate([data.qpos, data.qvel, data.qacc]))
    assert limit > 0  # the limit's constraint was active in some steps
    trajectories.append(np.stack(out))
    energies.append(data.energy.copy())
  np.testing.assert_array_equal(trajectories[0], trajectories[1])
  assert energies[0].any() and not energies[1].any()  # the flag fills data.energy, nothing else


def test_rewards_and_observations_are_dm_controls():
  """All four tasks' rewards and the observation on dm_control states (host arrays, eager, no
  compilation): random-action episodes from a balance and a swingup start, every state scored
  by each of the four dm_control tasks and by each port."""
  dm_tasks = {task: _dm_env(task, 0).task for task in TASK_NAMES}
  rng = np.random.RandomState(3)
  datas, dm_obs, dm_rewards = [], [], {task: [] for task in TASK_NAMES}
  for start, seed in (("balance", 30), ("swingup", 31)):
    env = _dm_env(start, seed)
    for _ in range(300):
      ts = env.step(rng.uniform(-1, 1, 1))
      datas.append(cartpole.host_data(env.physics))
      dm_obs.append(dm_flat(ts.observation))
      for task, dm_task in dm_tasks.items():
        dm_rewards[task].append(dm_task.get_reward(env.physics))
  host = _stacked(datas)
  for task in TASK_NAMES:
    port = load_task(f"cartpole_{task}")
    theirs = np.asarray(dm_rewards[task])
    np.testing.assert_allclose(port.reward(host), theirs, atol=1e-6, err_msg=task)
    np.testing.assert_allclose(port.get_obs(host), np.stack(dm_obs), atol=1e-6, err_msg=task)
    if port.sparse:  # both outcomes occur, so a wrong bound would show
      assert set(np.unique(theirs)) == {0.0, 1.0}, task
    else:
      assert np.ptp(theirs) > 0.5, task


def test_resets_are_dm_controls(rig):
  """8 of the wrapper's fresh resets: the observation (from the port's kinematics) equals
  dm_control's at the same state, after its reset_context (mj_forward)."""
  env = _dm_env("balance", 0)
  pole = rig.port.mj_model.body("pole_1").id
  for pipeline in rig.resets(8):
    data = pipeline.pipeline_state
    with env.physics.reset_context():
      env.physics.data.qpos[:] = data.qpos
      env.physics.data.qvel[:] = data.qvel
    dm_obs = dm_flat(env.task.get_observation(env.physics))
    np.testing.assert_allclose(pipeline.obs, dm_obs, atol=1e-6)
    np.testing.assert_allclose(data.xmat[pole].ravel(), env.physics.data.xmat[pole], atol=1e-6)
    assert float(pipeline.reward) == 0 and not data.ctrl.any()


def _dm_initial_states(task):
  env = suite.load("cartpole", task, task_kwargs={"random": 5000})
  out = []
  for _ in range(N_RESETS):
    env.reset()
    out.append(np.concatenate([env.physics.data.qpos, env.physics.data.qvel]))
  return np.stack(out)


NAMES = ["qpos[slider]", "qpos[hinge]", "qvel[slider]", "qvel[hinge]"]


def test_reset_distribution_is_dm_controls(rig):
  """Balance: 300 of the wrapper's fresh resets against 300 of dm_control's, per coordinate of
  qpos and qvel. Swingup: the swingup port's draws (``initial_qpos_qvel``, eager vmap, no
  compilation) against dm_control's swingup resets."""
  ours = np.stack(
    [np.concatenate([p.pipeline_state.qpos, p.pipeline_state.qvel]) for p in rig.resets(N_RESETS)]
  )
  p_balance = assert_same_distribution(ours, _dm_initial_states("balance"), NAMES)
  print("balance reset qpos/qvel, smallest Holm p:", p_balance)
  assert np.abs(ours[:, 0]).max() <= 0.1 and np.abs(ours[:, 1]).max() <= 0.034

  port = load_task("cartpole_swingup")
  keys = jax.random.split(jax.random.PRNGKey(7), N_RESETS)
  qpos, qvel = jax.vmap(port.initial_qpos_qvel)(keys)
  ours = np.concatenate([np.asarray(qpos), np.asarray(qvel)], axis=1)
  p_swingup = assert_same_distribution(ours, _dm_initial_states("swingup"), NAMES)
  print("swingup reset qpos/qvel, smallest Holm p:", p_swingup)


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state: one control step of both, same command, from a
  balance and a swingup start (balance's and swingup's smooth rewards are one function)."""
  envs = [Watched(_dm_env("balance", 10)), Watched(_dm_env("swingup", 11))]
  worst = resynced_deviation(rig, envs, split_parts, RESYNC_STEPS, np.random.RandomState(1))
  print("re-synced largest deviations:", worst)
  assert all(e.limit_steps == 0 for e in envs)  # these episodes stay off the slider limits
  assert all(e.max_angle < MAX_ANGLE for e in envs)
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_resynced_steps_at_the_slider_limits(rig):
  """As above, from states moving fast into each slider limit: the steps where the limit's
  constraint (solref 0.08) acts, through MJX's Newton solver."""
  envs = []
  for seed, x, v in ((12, 1.55, 2.5), (13, -1.6, -3.0)):
    env = _dm_env("swingup", seed)
    with env.physics.reset_context():
      env.physics.data.qpos[0], env.physics.data.qvel[0] = x, v
    envs.append(Watched(env))
  worst = resynced_deviation(rig, envs, split_parts, LIMIT_STEPS, np.random.RandomState(4))
  print("re-synced at the limits, largest deviations:", worst, [e.limit_steps for e in envs])
  assert all(e.limit_steps >= 5 for e in envs) and all(e.max_angle < MAX_ANGLE for e in envs)
  for part, tol in LIMIT_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_observation_is_post_step(rig):
  """The wrapper's step returns dm_control's post-step state: the observation and the reward
  are those of the returned qpos/qvel (and the command), the pole's xmat that of the returned
  hinge angle, not the last RK4 stage's (about 1e-5 off); 60 steps from dm_control states."""
  envs = [_dm_env("swingup", 40), _dm_env("balance", 41)]
  state = rig.set_physics(rig.state, [e.physics for e in envs])
  rng, port = np.random.RandomState(6), rig.port
  seen = {k: [] for k in ("qpos", "qvel", "xmat", "ctrl", "obs", "reward")}
  for _ in range(60):
    actions = rng.uniform(-1, 1, (2, 1))
    state, transition, _ = rig(state, actions)
    data = state.pipeline.pipeline_state
    for k, v in (("qpos", data.qpos), ("qvel", data.qvel), ("xmat", data.xmat), ("ctrl", actions)):
      seen[k].append(np.asarray(v))
    seen["obs"].append(np.asarray(transition.obs_t))
    seen["reward"].append(np.asarray(transition.r_t))
  seen = {k: np.stack(v) for k, v in seen.items()}  # [60, 2, ...]
  angle = seen["qpos"][..., 1].astype(np.float64)
  obs = seen["obs"]
  np.testing.assert_array_equal(obs[..., 0], seen["qpos"][..., 0])
  np.testing.assert_array_equal(obs[..., 3:], seen["qvel"])
  worst = float(np.abs(obs[..., 1:3] - np.stack([np.cos(angle), np.sin(angle)], -1)).max())
  host = SimpleNamespace(**{k: seen[k] for k in ("qpos", "qvel", "xmat", "ctrl")})
  np.testing.assert_allclose(seen["reward"], port.reward(host), atol=1e-7)
  print("post-step cos/sin against the returned angle, largest deviation:", worst)
  assert worst < 1e-6


def test_free_rollout_horizon(rig):
  """Both run freely from one identical state (dm_control's balance and swingup resets),
  never re-synced: the step at which the observation first deviates by more than 1e-4 is
  printed, not asserted (the harness checks valid steps, finite observations, the counter)."""
  envs = [_dm_env("balance", 20), _dm_env("swingup", 21)]
  horizon, curve = free_rollout_horizon(rig, envs, FREE_STEPS, FREE_LEVEL, np.random.RandomState(5))
  print(
    f"free rollout: first step above {FREE_LEVEL:g}: {horizon} of {FREE_STEPS};",
    f"largest deviation at steps 10/100/last: {curve[9]:.1e} {curve[99]:.1e} {curve[-1]:.1e}",
  )


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
