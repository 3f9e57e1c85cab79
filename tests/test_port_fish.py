"""tapjax's MJX fish ports against DeepMind's own dm_control (native MuJoCo, float64).

Every check that steps MJX runs through ONE compiled function: the very step the trainer runs,
``tapjax.envs.make_env("fish_swim").step``, under ``jit`` and ``vmap`` over 2 envs, which also
yields fresh resets (a step at the time limit returns the wrapper's fresh initial state, the
port's own ``reset``). ``fish_upright`` shares swim's model, physics and reset (but for the
target) and is checked on dm_control's own states with host arrays (observation and reward),
so it needs no second compilation; ``test_one_compilation`` proves nothing recompiled.

Tolerances are absolute, float32 MJX against float64 C, each about 10x the largest deviation
seen in one re-synced step over a 1000-step (40 s) random-action episode of each task
(experiments/suite_ports/fish_deviation.py, fish_deviation.csv). The fish has no contacts and no
constraints, only smooth forces (springs, damping, position actuators, the inertia-box fluid
drag, which MJX implements as MuJoCo does), so every deviation is float32 rounding:
- joint angles 6e-6 rad (seen 6.4e-7): a velocity error integrated over 0.04 s;
- upright 3e-6 (seen 3.1e-7) and target 2e-6 m (seen 1.9e-7): rounding of the torso and mouth
  frames (a rotation matrix entry, a distance of ~0.5 m);
- root linear velocity 2e-7 m/s (seen 2.1e-8): the torso moves slowly (~0.1 m/s);
- root angular velocity 1.5e-5 rad/s (seen 1.5e-6) and joint velocities 1e-4 rad/s (seen
  1.1e-5): velocities reach 12 rad/s, and each substep's acceleration comes from inverting a
  mass matrix with fin inertias of ~1e-8 kg m^2 (accelerations of ~6e3 rad/s^2 cancelling
  across substeps), so a relative float32 error of ~1e-6 of the velocity;
- reward 3e-7 (swim, seen 3.2e-8): (7 in_target + is_upright) / 8, where in_target is ~0 away
  from the target, so about upright's error / 16; upright's reward (seen 3.4e-7 over the
  upright episode) is checked on host arrays at 1e-6, jnp's float32 rounding of a float64
  state.
The free rollout stays close too (over 1000 steps the largest deviation was 1.2e-5, joint
velocities): no contact makes or breaks, and damping and drag make the dynamics contracting.
"""

import copy
import sys

import jax
import mujoco
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import fish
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
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_fish")]

SIZES = {"fish_upright": (21, 5), "fish_swim": (24, 5)}
RESYNC_STEPS = 60
FREE_STEPS = 40
FREE_LEVEL = 1e-4  # 10x the largest re-synced joint-velocity deviation seen
N_RESETS = 300

RESYNC_TOL = {
  "joint_angles": 6e-6,
  "upright": 3e-6,
  "target": 2e-6,
  "root_linvel": 2e-7,
  "root_angvel": 1.5e-5,
  "joint_vel": 1e-4,
  "reward": 3e-7,
}

# What differs between the vendored model and dm_control's (besides the per-episode target):
# collision filtering and what MuJoCo derives from it (per-body filter bits, the collision
# bounding-volume hierarchy, built from collidable geoms only, its sizes and so the size of the
# model's buffer).
COLLISION_FIELDS = {
  "nbvh",
  "nbvhstatic",
  "nbuffer",
  "geom_contype",
  "geom_conaffinity",
  "body_contype",
  "body_conaffinity",
  "body_bvhadr",
  "body_bvhnum",
  "bvh_aabb",
  "bvh_child",
  "bvh_depth",
  "bvh_nodeid",
}


def split_parts(obs, swim: bool = True):
  """dm_control's observation parts, its velocity (qvel) split into root linear, root angular
  and joint velocities (their scales differ)."""
  obs = np.asarray(obs)
  out = {"joint_angles": obs[..., :7], "upright": obs[..., 7:8]}
  rest = obs[..., 8:]
  if swim:
    out["target"], rest = rest[..., :3], rest[..., 3:]
  out |= {"root_linvel": rest[..., :3], "root_angvel": rest[..., 3:6], "joint_vel": rest[..., 6:]}
  return out


def dm_targets(envs):
  return {"target": np.stack([e.physics.named.model.geom_pos["target"] for e in envs])}


def _dm_envs(task, seeds):
  envs = [suite.load("fish", task, task_kwargs={"random": s}) for s in seeds]
  for env in envs:
    env.reset()
  return envs


@pytest.fixture(scope="module")
def rig():
  return Rig("fish_swim")


def test_registry_and_sizes():
  for name, (obs_dim, action_dim) in SIZES.items():
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == (obs_dim, action_dim) == ports.PORTS[name][2:4]
    port = load_task(name)
    assert isinstance(port, fish.Fish) and port.swim == (name == "fish_swim")
    assert (port.observation_size, port.action_size) == (obs_dim, action_dim)  # traced only
    assert port.mjx_model.impl.value == "jax" and port.n_substeps == 10 and port.dt == 0.04


@pytest.mark.parametrize("task", ["upright", "swim"])
def test_vendored_model_is_dm_controls(task):
  """The harness's field list, then every array of the model and its options: equal but for
  collision filtering (COLLISION_FIELDS) and the target row that the task itself edits."""
  env = suite.load("fish", task, task_kwargs={"random": 0})
  env.reset()
  theirs = env.physics.model.ptr
  ours = load_task(f"fish_{task}").mj_model
  assert_model_is_dm_controls(ours, theirs, skip=("geom_pos",) if task == "swim" else ())
  target = ours.geom("target").id
  rows = np.arange(ours.ngeom) != target
  np.testing.assert_array_equal(ours.geom_pos[rows], theirs.geom_pos[rows])
  differ = set()
  for obj_o, obj_t, prefix in ((ours, theirs, ""), (ours.opt, theirs.opt, "opt.")):
    for name in dir(obj_t):
      value = getattr(obj_t, name)
      if name.startswith("_") or not isinstance(value, np.ndarray | float | int):
        continue
      if not np.array_equal(getattr(obj_o, name), value):
        differ.add(prefix + name)
  task_edit = {"swim": "geom_pos", "upright": "geom_rgba"}[task]  # target position / alpha
  assert differ == COLLISION_FIELDS | {task_edit}, differ ^ (COLLISION_FIELDS | {task_edit})
  assert (theirs.geom_contype == 1).all() and not ours.geom_contype.any()
  assert not ours.geom_conaffinity.any()


def test_collision_filter_changes_no_physics():
  """dm_control's fish disables constraints, so MuJoCo collides nothing: from a state with the
  torso half in the ground (13 contacts were constraints on), native MuJoCo on dm_control's
  model and on the vendored one stays bit-identical, with no contact, over 500 random steps."""
  theirs = suite.load("fish", "swim").physics.model.ptr
  ours = load_task("fish_swim").mj_model
  d_t, d_o = mujoco.MjData(theirs), mujoco.MjData(ours)
  for d in (d_t, d_o):
    d.qpos[2] = 0.0
    d.qvel[:] = 0.3
  enabled = copy.deepcopy(theirs)
  enabled.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
  d_e = copy.deepcopy(d_t)
  mujoco.mj_forward(enabled, d_e)
  assert d_e.ncon > 0  # the geometry does overlap: only the flag keeps contacts out
  rng = np.random.default_rng(0)
  for _ in range(500):
    d_t.ctrl[:] = d_o.ctrl[:] = rng.uniform(-1, 1, theirs.nu)
    mujoco.mj_step(theirs, d_t)
    mujoco.mj_step(ours, d_o)
    assert d_t.ncon == 0 and d_o.ncon == 0
  np.testing.assert_array_equal(d_o.qpos, d_t.qpos)
  np.testing.assert_array_equal(d_o.qvel, d_t.qvel)


@pytest.mark.parametrize("task", ["upright", "swim"])
def test_observation_and_reward_on_dm_states(task):
  """The port's observation and reward on dm_control's own states (host arrays, no compile)."""
  port = load_task(f"fish_{task}")
  (env,) = _dm_envs(task, [3])
  rng = np.random.RandomState(3)
  for _ in range(40):
    ts = env.step(rng.uniform(-1, 1, 5))
    data = env.physics.data
    target = env.physics.named.model.geom_pos["target"]
    obs = port.observation(data.qpos, data.qvel, data, target)
    np.testing.assert_allclose(obs, dm_flat(ts.observation), rtol=0, atol=1e-12)
    np.testing.assert_allclose(float(port.reward(data, target)), ts.reward, rtol=0, atol=1e-6)


def test_reset_distribution_is_dm_controls(rig):
  """300 of the wrapper's fresh resets against 300 of dm_control's, per coordinate of qpos,
  qvel and the target; each reset's observation equals dm_control's at the same state."""
  ours = rig.resets(N_RESETS)
  env = suite.load("fish", "swim", task_kwargs={"random": 5000})
  theirs = {"qpos": [], "qvel": [], "target": []}
  for _ in range(N_RESETS):
    env.reset()
    theirs["qpos"].append(env.physics.data.qpos.copy())
    theirs["qvel"].append(env.physics.data.qvel.copy())
    theirs["target"].append(env.physics.named.model.geom_pos["target"].copy())
  a = np.concatenate(
    [
      np.stack([p.pipeline_state.qpos for p in ours]),
      np.stack([p.pipeline_state.qvel for p in ours]),
      np.stack([p.info["target"] for p in ours]),
    ],
    axis=1,
  )
  b = np.concatenate([np.stack(theirs[k]) for k in ("qpos", "qvel", "target")], axis=1)
  names = [f"qpos[{i}]" for i in range(14)] + [f"qvel[{i}]" for i in range(13)] + ["tx", "ty", "tz"]
  p = assert_same_distribution(a, b, names)
  print("reset qpos/qvel/target, smallest Holm p:", p)
  physics = env.physics
  upright = load_task("fish_upright")
  up_task = suite.load("fish", "upright").task
  for pipeline in ours[:8]:
    qpos = pipeline.pipeline_state.qpos.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(qpos[3:7]), 1, atol=1e-6)
    with physics.reset_context():  # dm_control's initialize_episode with these draws
      physics.data.qpos[:] = qpos
      physics.named.model.geom_pos["target"] = pipeline.info["target"]
    np.testing.assert_allclose(pipeline.obs, dm_flat(env.task.get_observation(physics)), atol=1e-6)
    # Upright's reset is swim's without the target: its observation at this state.
    data = physics.data
    ours_up = upright.observation(data.qpos, data.qvel, data, None)
    np.testing.assert_allclose(ours_up, dm_flat(up_task.get_observation(physics)), atol=1e-12)
    np.testing.assert_allclose(ours_up, np.delete(pipeline.obs, [8, 9, 10]), atol=1e-6)


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state and target: one control step of both."""
  worst = resynced_deviation(
    rig,
    _dm_envs("swim", [10, 11]),
    split_parts,
    RESYNC_STEPS,
    np.random.RandomState(1),
    info=dm_targets,
  )
  print("re-synced largest deviations:", worst)
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_free_rollout_horizon(rig):
  """40 steps of both from one identical state (dm_control's after 20 random steps), never
  re-synced: the first step at which the observation deviates by more than 1e-4 (printed;
  40 means never)."""
  envs = _dm_envs("swim", [20, 21])
  rng = np.random.RandomState(2)
  for env in envs:
    for _ in range(20):
      env.step(rng.uniform(-1, 1, 5))
  horizon, curve = free_rollout_horizon(rig, envs, FREE_STEPS, FREE_LEVEL, rng, info=dm_targets)
  print(f"free rollout: horizon {horizon} of {FREE_STEPS} at {FREE_LEVEL}; worst {max(curve):.1e}")


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  jax.block_until_ready(rig.state)
  assert rig.compilations == 1
