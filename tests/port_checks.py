"""The three checks of a tapjax port against DeepMind's own dm_control, shared by the
tests/test_port_<environment>.py modules.

Each module builds one ``Rig`` for one task of its environment: the very step the trainer
runs, ``tapjax.envs.make_env(task).step`` under ``jit`` and ``vmap`` over ``N_ENVS`` envs,
compiled once and used for every check (``Rig.compilations`` proves it). A step at the time
limit returns the wrapper's fresh random initial state (the port's own ``reset``), which is
how the reset checks get theirs. The checks:

1. initial-state distribution: a few hundred of the port's resets against as many of
   dm_control's, per coordinate of qpos and qvel, a two-sample Kolmogorov-Smirnov test with
   Holm's correction over the coordinates (``assert_same_distribution``);
2. re-synced steps: the port set to dm_control's exact state, then one control step of both
   with the same command, over random-action episodes; largest deviation per observation part
   and of the reward (``resynced_deviation``), asserted against the module's tolerances;
3. a free rollout from one identical state, never re-synced: the number of steps until the
   observation first deviates by more than a level is reported, not asserted
   (``free_rollout_horizon``).
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from tapjax.envs import load_task, make_env

N_ENVS = 2

# Fields whose values must equal dm_control's model exactly (the vendored XML is DeepMind's).
MODEL_SIZES = ("nq", "nv", "nu", "na", "ngeom", "nbody", "nsensor", "neq", "ntendon", "nsite")
MODEL_FIELDS = (
  "opt.timestep",
  "opt.iterations",
  "opt.ls_iterations",
  "opt.tolerance",
  "opt.ls_tolerance",
  "opt.solver",
  "opt.cone",
  "opt.integrator",
  "opt.disableflags",
  "opt.enableflags",
  "opt.gravity",
  "opt.density",
  "opt.viscosity",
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
  "jnt_stiffness",
  "dof_damping",
  "dof_armature",
  "dof_frictionloss",
  "actuator_ctrlrange",
  "actuator_gainprm",
  "actuator_biasprm",
  "actuator_dynprm",
  "actuator_gear",
  "tendon_solref_lim",
  "eq_solref",
  "sensor_type",
  "sensor_objid",
)


def assert_model_is_dm_controls(ours, theirs, skip: tuple[str, ...] = ()) -> None:
  """``ours`` (an ``MjModel``) equals dm_control's ``theirs`` (``physics.model.ptr``) in every
  size and in every field of ``MODEL_FIELDS`` but ``skip`` (each skip said why in the port)."""
  for field in MODEL_SIZES:
    assert getattr(ours, field) == getattr(theirs, field), field
  for field in MODEL_FIELDS:
    if field in skip:
      continue
    obj_o, obj_t = ours, theirs
    for part in field.split("."):
      obj_o, obj_t = getattr(obj_o, part), getattr(obj_t, part)
    np.testing.assert_array_equal(obj_o, obj_t, err_msg=field)


def dm_flat(observation) -> np.ndarray:
  """dm_control's observation dict flattened in its order (what the port returns)."""
  return np.concatenate([np.ravel(v) for v in observation.values()])


class Rig:
  """The wrapper's compiled step for ``N_ENVS`` envs of ``task``, and ways to feed it
  dm_control's states."""

  def __init__(self, task: str):
    self.task = task
    self.env = make_env(task)
    self.port = load_task(task)
    self.step = jax.jit(jax.vmap(self.env.step))
    keys = jax.random.split(jax.random.PRNGKey(0), N_ENVS)
    # A placeholder of the right shapes at the time limit: its step is discarded and the
    # wrapper returns fresh initial states.
    shapes = jax.eval_shape(jax.vmap(self.env.reset), keys)
    placeholder = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    self.state = placeholder.replace(key=keys)

  def __call__(self, state, actions):
    return self.step(state, jnp.asarray(actions, jnp.float32))

  @property
  def compilations(self) -> int:
    return self.step._cache_size()

  def fresh(self, state):
    """``N_ENVS`` fresh initial states from the wrapper: one step at the time limit."""
    at_limit = state.replace(t=jnp.full((N_ENVS,), self.env.episode_length - 1, jnp.int32))
    new_state, _, _ = self(at_limit, np.zeros((N_ENVS, self.env.action_dim)))
    assert int(new_state.t.max()) == 0
    return new_state

  def resets(self, n: int) -> list:
    """``n`` (a multiple of ``N_ENVS``) fresh initial states, one pipeline state (host arrays)
    each."""
    out, state = [], self.state
    for _ in range(n // N_ENVS):
      state = self.fresh(state)
      host = jax.tree.map(np.asarray, state.pipeline)
      out += [jax.tree.map(lambda x, i=i: x[i], host) for i in range(N_ENVS)]
    self.state = state
    return out

  def set_physics(self, state, physics: list, info: dict | None = None):
    """``state`` with each env's physics set to a dm_control physics' exact state (qpos, qvel,
    act and the solver's warm start), step counter 0; ``info`` (arrays [N_ENVS, ...]) replaces
    those entries of the port's per-episode ``State.info`` (a target, say)."""

    def get(name):
      return jnp.asarray(np.stack([getattr(p.data, name) for p in physics]), jnp.float32)

    data = state.pipeline.pipeline_state.replace(
      qpos=get("qpos"), qvel=get("qvel"), act=get("act"), qacc_warmstart=get("qacc_warmstart")
    )
    pipeline = state.pipeline.replace(pipeline_state=data)
    if info:
      new_info = dict(pipeline.info)
      for k, v in info.items():
        assert k in new_info, (k, sorted(new_info))
        new_info[k] = jnp.asarray(v, new_info[k].dtype).reshape(new_info[k].shape)
      pipeline = pipeline.replace(info=new_info)
    return state.replace(pipeline=pipeline, t=jnp.zeros_like(state.t))

  def dm_command(self, actions: np.ndarray) -> np.ndarray:
    """dm_control's command for the trainer's [-1, 1] actions [N_ENVS, nu]."""
    return np.stack([self.port.dm_control_action(a) for a in actions])


Split = Callable[[np.ndarray], dict[str, np.ndarray]]
"""Observations [..., obs_dim] -> {part name: [..., part size]}, dm_control's parts."""


def worst_deviation(split: Split, obs, reward, timesteps) -> dict[str, float]:
  dm_obs = np.stack([dm_flat(ts.observation) for ts in timesteps])
  ours, theirs = split(np.asarray(obs)), split(dm_obs)
  worst = {k: float(np.abs(ours[k] - theirs[k]).max()) for k in ours}
  worst["reward"] = float(np.abs(np.asarray(reward) - [ts.reward for ts in timesteps]).max())
  return worst


def resynced_deviation(
  rig: Rig,
  dm_envs: list,
  split: Split,
  steps: int,
  rng: np.random.RandomState,
  info: Callable[[list], dict] | None = None,
) -> dict[str, float]:
  """Largest deviation per observation part and of the reward over ``steps`` control steps,
  each from dm_control's exact state (``info(dm_envs)``: the per-episode task state to copy),
  uniform random actions; ``dm_envs`` (``N_ENVS`` of them) are already reset."""
  worst: dict[str, float] = {}
  state = rig.state
  for _ in range(steps):
    actions = rng.uniform(-1, 1, (N_ENVS, rig.env.action_dim))
    synced = rig.set_physics(state, [e.physics for e in dm_envs], info and info(dm_envs))
    state, transition, step_info = rig(synced, actions)
    assert bool(step_info.valid.all()) and not bool(step_info.truncated.any())
    timesteps = [e.step(c) for e, c in zip(dm_envs, rig.dm_command(actions), strict=True)]
    for k, v in worst_deviation(split, transition.obs_t, transition.r_t, timesteps).items():
      worst[k] = max(worst.get(k, 0.0), v)
  rig.state = state
  return worst


def free_rollout_horizon(
  rig: Rig,
  dm_envs: list,
  steps: int,
  level: float,
  rng: np.random.RandomState,
  info: Callable[[list], dict] | None = None,
) -> tuple[int, list[float]]:
  """Both stepped ``steps`` times from dm_control's current state, never re-synced: the first
  step at which any observation coordinate of any env deviates by more than ``level``
  (``steps`` if none did), and the largest deviation at each step. Also checks the wrapper's
  run: valid steps, finite observations, the step counter."""
  state = rig.set_physics(rig.state, [e.physics for e in dm_envs], info and info(dm_envs))
  horizon, curve = steps, []
  for t in range(steps):
    actions = rng.uniform(-1, 1, (N_ENVS, rig.env.action_dim))
    state, transition, step_info = rig(state, actions)
    assert bool(step_info.valid.all()) and bool(jnp.isfinite(transition.obs_t).all())
    assert (np.asarray(state.t) == t + 1).all()
    timesteps = [e.step(c) for e, c in zip(dm_envs, rig.dm_command(actions), strict=True)]
    dm_obs = np.stack([dm_flat(ts.observation) for ts in timesteps])
    curve.append(float(np.abs(np.asarray(transition.obs_t) - dm_obs).max()))
    if curve[-1] > level and horizon == steps:
      horizon = t
  return horizon, curve


def assert_same_distribution(
  ours: np.ndarray, theirs: np.ndarray, names: list[str], alpha: float = 1e-3
) -> float:
  """Two-sample Kolmogorov-Smirnov test per column of ``ours`` [n, k] vs ``theirs`` [m, k];
  fails if any column's Holm-corrected p-value is below ``alpha``. Columns constant in both
  samples must be equal. Returns the smallest Holm-corrected p-value."""
  assert ours.shape[1] == theirs.shape[1] == len(names)
  p_values, tested = [], []
  for j, name in enumerate(names):
    a, b = ours[:, j], theirs[:, j]
    if np.ptp(a) == 0 and np.ptp(b) == 0:
      np.testing.assert_allclose(a[0], b[0], atol=1e-6, err_msg=name)
      continue
    p_values.append(stats.ks_2samp(a, b).pvalue)
    tested.append(name)
  if not p_values:
    return 1.0
  order = np.argsort(p_values)
  k = len(p_values)
  holm = np.maximum.accumulate([min(1.0, (k - r) * p_values[i]) for r, i in enumerate(order)])
  failed = [(tested[i], float(h)) for i, h in zip(order, holm, strict=True) if h < alpha]
  assert not failed, f"reset distributions differ (Holm p < {alpha}): {failed}"
  return float(holm.min())


def assert_resets_match(port_resets: list, dm_env, n: int) -> tuple[float, float]:
  """The port's fresh resets (pipeline states) against ``n`` of ``dm_env``'s (a
  ``suite.load``ed env, reset here), per coordinate of qpos then qvel, by
  ``assert_same_distribution``; returns (its smallest Holm p, the smallest unadjusted KS p
  over the coordinates that vary). Coordinates are named by joint (models of 1-dof joints)."""
  ours = np.stack([np.r_[s.pipeline_state.qpos, s.pipeline_state.qvel] for s in port_resets])
  theirs = []
  for _ in range(n):
    dm_env.reset()
    theirs.append(np.r_[dm_env.physics.data.qpos, dm_env.physics.data.qvel])
  m = dm_env.physics.model
  joints = [m.joint(j).name for j in range(m.njnt)]
  names = [f"qpos[{j}]" for j in joints] + [f"qvel[{j}]" for j in joints]
  theirs = np.stack(theirs)
  p = assert_same_distribution(ours, theirs, names)
  raw = min(stats.ks_2samp(a, b).pvalue for a, b in zip(ours.T, theirs.T, strict=True) if np.ptp(a))
  return p, raw


# Shared by the planar ports' checks (walker, hopper): every task's reward per step.


def host_data(data, i: int) -> SimpleNamespace:
  """Env ``i`` of a batched ``mjx.Data`` as host arrays, the fields the rewards read."""
  fields = ("qpos", "qvel", "xpos", "xipos", "xmat", "sensordata", "ctrl")
  return SimpleNamespace(**{f: np.asarray(getattr(data, f))[i] for f in fields})


def resynced_all_tasks(rig, dm_envs, split, steps, rng, rewards, restart=None):
  """``resynced_deviation`` with every task's reward, step by step:
  ``rewards`` maps a task name to (the port's ``reward_terms``, dm_control's task
  ``get_reward``), evaluated on the port's and on dm_control's post-step state; ``restart(t,
  dm_envs)``, if given, may set dm_control's states before step t. Returns the
  largest deviation over the envs of each step, per observation part and per task reward
  (``reward/<task>``), arrays [steps], and per task the number of env-steps where dm_control's
  reward was nonzero."""
  per_step: dict[str, list[float]] = {}
  nonzero = dict.fromkeys(rewards, 0)
  state = rig.state
  for t in range(steps):
    if restart is not None:
      restart(t, dm_envs)
    actions = rng.uniform(-1, 1, (N_ENVS, rig.env.action_dim))
    synced = rig.set_physics(state, [e.physics for e in dm_envs])
    state, transition, info = rig(synced, actions)
    assert bool(info.valid.all()) and not bool(info.truncated.any())
    timesteps = [e.step(c) for e, c in zip(dm_envs, rig.dm_command(actions), strict=True)]
    step_worst = worst_deviation(split, transition.obs_t, transition.r_t, timesteps)
    step_worst.pop("reward")
    data = state.pipeline.pipeline_state
    for name, (ours, theirs) in rewards.items():
      devs = []
      for i, env in enumerate(dm_envs):
        reward = theirs(env.physics)
        devs.append(abs(float(ours(host_data(data, i))[0]) - reward))
        nonzero[name] += int(reward > 0)
      step_worst[f"reward/{name}"] = max(devs)
    for k, v in step_worst.items():
      per_step.setdefault(k, []).append(v)
  rig.state = state
  return {k: np.asarray(v) for k, v in per_step.items()}, nonzero


def assert_within(per_step, tol_max, tol_p90) -> None:
  """Each part's largest and 90th-percentile per-step deviation within its tolerances."""
  for part in tol_max:
    worst, p90 = per_step[part].max(), np.percentile(per_step[part], 90)
    assert worst <= tol_max[part], (part, "largest", worst, tol_max[part])
    assert p90 <= tol_p90[part], (part, "90th percentile", p90, tol_p90[part])


def summary(per_step) -> str:
  return ", ".join(
    f"{k}: max {v.max():.2g} (step {v.argmax()}) p90 {np.percentile(v, 90):.2g}"
    for k, v in per_step.items()
  )


def dm_reset_obs(env, qpos) -> np.ndarray:
  """dm_control's initial observation at ``qpos`` (its reset_context: mj_resetData, qpos, then
  ``after_reset``'s mj_forward with actuation disabled)."""
  with env.physics.reset_context():
    env.physics.data.qpos[:] = qpos
  return dm_flat(env.task.get_observation(env.physics))
