"""tapjax's MJX finger ports against DeepMind's own dm_control (native MuJoCo, float64).

Every MJX check runs through ONE compiled function: the very step the trainer runs,
``tapjax.envs.make_env("finger_turn_easy").step``, under ``jit`` and ``vmap`` over 2 envs
(tests/port_checks.py's ``Rig``; its time-limit reset supplies the port's fresh resets).
``finger_turn_easy`` is the compiled one because it has everything: the physics shared by the
three tasks (spin differs only in the hinge's damping, checked in its model), the
per-episode target and the 12-part observation. The other tasks' observations and rewards are
checked on dm_control states with host arrays (no compilation). ``test_one_compilation``
proves nothing recompiled. The MJX model's collision pruning (tapjax/ports/finger.py) is
checked against native MuJoCo's geom distances on dm_control's random configurations, and
the re-synced steps run through the pruned model.

Tolerances are absolute, float32 MJX against float64 C MuJoCo, about 10x the largest deviation
seen over 2 x 1000 random-action steps of turn_easy re-synced before every step
(experiments/suite_ports/finger_deviation.py, finger_deviation.csv; the test re-syncs 2 x 80):
- velocity 2e-2 rad/s (seen 2.0e-3; velocities reach 11 rad/s in those episodes, 50 in
  others): a step in which the fingertip touches the spinner. MJX's capsule-capsule contact
  puts the contact normal up to ~2e-4 rad off MuJoCo's (its segment closest-point routine adds
  1e-6 m^2 to a squared length of 9.6e-4 m^2, the 3.1 cm fingertip's), which changes the normal
  force by ~1e-3 relative; with exact closest points the same steps deviate by at most 3.4e-4
  (float32 solve of a stiff contact, solimp width 1 cm). Without contact: under 1e-6;
- position 2e-4 (seen 2.1e-5): joint angles and the tip's x, z, a velocity error integrated
  over the 0.02 s step;
- touch 2e-3 (seen 1.9e-4): log1p of normal forces of up to 324 N, i.e. a relative error of
  the solve's normal force; MJX's touch sensor itself is MuJoCo's (the same contact, the same
  ray test against the site ellipsoids; 48 of the 1000 steps touch);
- target_position 3e-7 (seen 3.0e-8): the episode's target (copied from dm_control) minus the
  spinner's position, float32 rounding only;
- dist_to_target 2e-5 (seen 2.1e-6): a distance from the spinner's tip, so the tip's error;
- reward 0 (seen 0): a 0/1 indicator of dist_to_target <= 0, equal unless the tip is within
  ~1e-5 of the target's surface. Env 0's target is put next to its tip and env 1's opposite
  it, so that both values occur (the spinner turns little under random actions).
The free rollout's horizon is the first step at which any observation coordinate deviates by
more than ``FREE_LEVEL``; it is printed, not asserted (143 steps in finger_deviation.csv).
"""

import sys
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control import suite  # after tests/conftest.py imported tapjax, which sets MUJOCO_GL
from dm_control.suite import finger as dm_finger
from dm_control.suite.utils import randomizers

from tapjax import ports
from tapjax.envs import TASKS, load_task
from tapjax.ports import finger
from tests.port_checks import (
  Rig,
  assert_model_is_dm_controls,
  assert_same_distribution,
  dm_flat,
  free_rollout_horizon,
  resynced_deviation,
)

# One worker runs this module in order: test_one_compilation counts the compilations of the
# tests before it, which under load distribution could run on the other worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_finger")]

TASK_NAMES = ("spin", "turn_easy", "turn_hard")
SIZES = {"spin": (9, 2), "turn_easy": (12, 2), "turn_hard": (12, 2)}
RESYNC_STEPS = 80
FREE_STEPS = 100
FREE_LEVEL = 1e-3

RESYNC_TOL = {
  "position": 2e-4,
  "velocity": 2e-2,
  "touch": 2e-3,
  "target_position": 3e-7,
  "dist_to_target": 2e-5,
  "reward": 0.0,
}


def split_parts(obs):
  """dm_control's observation parts (spin: the first three)."""
  obs = np.asarray(obs)
  parts = {"position": obs[..., 0:4], "velocity": obs[..., 4:7], "touch": obs[..., 7:9]}
  if obs.shape[-1] == 12:
    parts |= {"target_position": obs[..., 9:11], "dist_to_target": obs[..., 11:12]}
  return parts


def target_info(envs) -> dict:
  """The turn tasks' per-episode state, as the port keeps it: the target site's world x, z."""
  targets = [e.physics.named.model.site_pos["target", ["x", "z"]] for e in envs]
  return {"target_pos": np.stack(targets)}


@pytest.fixture(scope="module")
def rig():
  return Rig("finger_turn_easy")


def test_registry_and_sizes():
  for task in TASK_NAMES:
    name = f"finger_{task}"
    spec = TASKS[name]
    assert spec.source == "tapjax" and spec.playground_name == name
    assert (spec.obs_dim, spec.action_dim) == SIZES[task] == ports.PORTS[name][2:4]
    port = load_task(name)
    assert isinstance(port, finger.Finger)
    assert (port.observation_size, port.action_size) == SIZES[task]
    assert port.mjx_model.impl.value == "jax" and port.n_substeps == 2 and port.dt == 0.02
  assert dm_finger._CONTROL_TIMESTEP == finger.CONTROL_TIMESTEP
  assert dm_finger._SPIN_VELOCITY == finger.SPIN_VELOCITY
  assert dm_finger._EASY_TARGET_SIZE == finger.EASY_TARGET_SIZE
  assert dm_finger._HARD_TARGET_SIZE == finger.HARD_TARGET_SIZE


@pytest.mark.parametrize("task", TASK_NAMES)
def test_vendored_model_is_dm_controls(task):
  """The model as dm_control's task leaves it after a reset; also the sites its tasks change
  (site_pos: all but the turn target's, which is per episode and lives in State.info)."""
  env = suite.load("finger", task, task_kwargs={"random": 0})
  env.reset()
  theirs, ours = env.physics.model.ptr, load_task(f"finger_{task}").mj_model
  assert_model_is_dm_controls(ours, theirs)
  for field in ("site_size", "site_rgba", "site_type", "site_bodyid", "dof_frictionloss"):
    np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field), err_msg=field)
  moved = [ours.site("target").id] if task != "spin" else []
  keep = np.setdiff1d(np.arange(ours.nsite), moved)
  np.testing.assert_array_equal(ours.site_pos[keep], theirs.site_pos[keep])
  assert ours.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and ours.opt.iterations == 200


def test_contact_test_and_pruning_are_mujocos():
  """On 2,000 of dm_control's own draws (randomize_limited_and_rotational_joints, then
  mj_forward): the reset's closed-form contact test against native MuJoCo's ncon; every
  contact MuJoCo makes is of ``CONTACT_PAIRS``; every other candidate pair's distance
  (mj_geomDistance) is at least its ``planar_distance_bound`` > 0, the bound the MJX model's
  pruning rests on; and dm_control's rejection rate (9.6% measured on 20,000)."""
  port = load_task("finger_spin")
  physics = suite.load("finger", "spin", task_kwargs={"random": 0}).physics
  m = physics.model.ptr
  kept = {tuple(sorted((m.geom(a).id, m.geom(b).id))) for a, b in finger.CONTACT_PAIRS}
  assert set(finger.collision_candidates(port._mjx_source)) == kept
  pruned = [pair for pair in finger.collision_candidates(m) if pair not in kept]
  assert len(pruned) == 13
  bounds = np.array([finger.planar_distance_bound(m, *pair) for pair in pruned])
  assert (bounds > 0).all()
  rng, fromto = np.random.RandomState(7), np.zeros(6)
  xpos, xmat, ncon, closest = [], [], [], np.full(len(pruned), np.inf)
  for _ in range(2000):
    with physics.reset_context():
      randomizers.randomize_limited_and_rotational_joints(physics, rng)
    d = physics.data
    xpos.append(d.geom_xpos.copy())
    xmat.append(d.geom_xmat.reshape(-1, 3, 3).copy())
    ncon.append(d.ncon)
    assert {tuple(sorted(c.geom)) for c in d.contact[: d.ncon]} <= kept
    dist = [mujoco.mj_geomDistance(m, d.ptr, g1, g2, 1.0, fromto) for g1, g2 in pruned]
    closest = np.minimum(closest, dist)
  assert (closest >= bounds - 1e-9).all(), (closest, bounds)
  print("pruned pairs: closest seen / bound (m):", np.round(closest, 3), np.round(bounds, 3))
  clearance = np.asarray(port.clearance(np.stack(xpos), np.stack(xmat)))
  touching = np.array(ncon) > 0
  print(f"dm_control rejects {touching.mean():.3f} of draws; bound {finger.JOINT_TRIES} tries")
  assert 0.05 < touching.mean() < 0.15
  np.testing.assert_array_equal(clearance <= 0, touching)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_observation_and_reward_are_dm_controls(task):
  """The port's observation and reward (host arrays, no compilation) on dm_control states of a
  random-action episode, perturbed every 10 steps so that both reward values occur: spin's
  hinge velocity set to a uniform draw in [-30, 30] rad/s, turn's target put near the tip."""
  port = load_task(f"finger_{task}")
  env = suite.load("finger", task, task_kwargs={"random": 3})
  env.reset()
  physics, rng = env.physics, np.random.RandomState(3)
  rewards, touched = [], False
  for t in range(120):
    if t % 10 == 5:
      if task == "spin":
        physics.named.data.qvel["hinge"] = rng.uniform(-30, 30)
      else:
        tip = physics.named.data.site_xpos["tip", ["x", "z"]]
        radius = physics.named.model.site_size["target", 0]
        physics.named.model.site_pos["target", ["x", "z"]] = tip + rng.uniform(-1, 1, 2) * radius
    ts = env.step(rng.uniform(-1, 1, 2))
    info = target_info([env]) if task != "spin" else {}
    info = {k: v[0] for k, v in info.items()}
    data = SimpleNamespace(sensordata=physics.data.sensordata.copy())
    np.testing.assert_allclose(port.observation(data, info), dm_flat(ts.observation), atol=2e-6)
    assert float(port.reward(data, info)) == ts.reward, t
    rewards.append(ts.reward)
    touched |= bool(ts.observation["touch"].any())
  assert set(rewards) == {0.0, 1.0}, rewards
  assert touched


def test_prepare_render_moves_the_target():
  """A frame of a turn state draws the episode's target where dm_control's model has it."""
  port = load_task("finger_turn_hard")
  model = mujoco.MjModel.from_xml_path(port.xml_path)
  state = SimpleNamespace(info={"target_pos": np.array([0.31, 0.45])})
  port.prepare_render(model, state)
  np.testing.assert_array_equal(model.site_pos[model.site("target").id], [0.31, 0, 0.45])


def test_reset_distribution_is_dm_controls(rig):
  """300 of the port's resets against 300 of dm_control's: qpos, qvel and the target (x, z),
  per coordinate (KS, Holm); and 8 of them are contact-free states whose observation is
  dm_control's at that state."""
  resets = rig.resets(300)
  ours = np.stack(
    [
      np.concatenate([r.pipeline_state.qpos, r.pipeline_state.qvel, r.info["target_pos"]])
      for r in resets
    ]
  )
  env = suite.load("finger", "turn_easy", task_kwargs={"random": 5000})
  theirs = []
  for _ in range(300):
    env.reset()
    d = env.physics.data
    target = env.physics.named.model.site_pos["target", ["x", "z"]]
    theirs.append(np.concatenate([d.qpos, d.qvel, target]))
  names = [f"qpos[{i}]" for i in range(3)] + [f"qvel[{i}]" for i in range(3)]
  names += ["target_x", "target_z"]
  p = assert_same_distribution(ours, np.stack(theirs), names)
  print("reset qpos, qvel, target: smallest Holm p:", p)
  physics, task = env.physics, env.task
  for pipeline in resets[:8]:
    with physics.reset_context():
      physics.data.qpos[:] = pipeline.pipeline_state.qpos
      physics.named.model.site_pos["target", ["x", "z"]] = pipeline.info["target_pos"]
    assert physics.data.ncon == 0
    assert not physics.data.qacc.any()
    assert not physics.named.data.sensordata[["touchtop", "touchbottom"]].any()
    dm_obs = dm_flat(task.get_observation(physics))
    np.testing.assert_allclose(pipeline.obs, dm_obs, atol=1e-6)


def _dm_envs(seeds):
  envs = [suite.load("finger", "turn_easy", task_kwargs={"random": s}) for s in seeds]
  for env in envs:
    env.reset()
  return envs


def _target_from_tip(env, angle: float) -> None:
  """Moves ``env``'s target along its circle to ``angle`` rad from the spinner's tip (0.3:
  inside the easy target, 2 x 0.13 sin(0.15) = 0.039 m < 0.07 m; pi: opposite the tip)."""
  physics = env.physics
  centre = physics.named.data.xpos["spinner", ["x", "z"]]
  tip = physics.named.data.site_xpos["tip", ["x", "z"]] - centre
  a = np.arctan2(tip[0], tip[1]) + angle
  radius = physics.named.model.geom_size["cap1"].sum()
  physics.named.model.site_pos["target", ["x", "z"]] = centre + radius * np.array(
    [np.sin(a), np.cos(a)]
  )


def test_resynced_steps_match_dm_control(rig):
  """Each step from dm_control's exact state and target: one control step of both, same
  command. The seeds are episodes in which the fingertip often touches the spinner (contacts
  are rare under random actions: 1 to 4 of 80 steps for most seeds); env 0's target is next to
  its tip and env 1's opposite it, so that both reward values occur."""
  envs = _dm_envs([45, 3])
  _target_from_tip(envs[0], 0.3)
  _target_from_tip(envs[1], np.pi)
  rewards, contacts = [], []

  def info(dm_envs):  # called before each step, on dm_control's state then
    rewards.extend(e.task.get_reward(e.physics) for e in dm_envs)
    contacts.extend(e.physics.data.ncon > 0 for e in dm_envs)
    return target_info(dm_envs)

  worst = resynced_deviation(rig, envs, split_parts, RESYNC_STEPS, np.random.RandomState(1), info)
  print(f"re-synced largest deviations: {worst}; dm_control's rewards {sorted(set(rewards))}, ")
  print(f"steps from a state in contact: {sum(contacts)} of {len(contacts)}")
  assert set(rewards) == {0.0, 1.0} and sum(contacts) >= 10
  for part, tol in RESYNC_TOL.items():
    assert worst[part] <= tol, (part, worst[part], tol)


def test_free_rollout_horizon(rig):
  """Both from one identical state (dm_control's after a reset), never re-synced: the step at
  which the observation first deviates by more than FREE_LEVEL (printed, not asserted).
  Seeds of episodes with frequent contacts, as above."""
  envs = _dm_envs([1, 64])
  horizon, curve = free_rollout_horizon(
    rig, envs, FREE_STEPS, FREE_LEVEL, np.random.RandomState(1), target_info
  )
  print(f"free rollout: first step above {FREE_LEVEL}: {horizon} of {FREE_STEPS}")
  print("largest deviation every 10 steps:", [f"{c:.1e}" for c in curve[::10]])


def test_one_compilation(rig):
  """Every call above (fresh resets, re-synced and free steps) reused one compilation."""
  assert rig.compilations == 1
