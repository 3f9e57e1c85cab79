"""tapjax's MJX port of Meta-World's reach-v3 (``metaworld_reach``) against Meta-World itself.

Meta-World 3.1.1 pins mujoco==3.3.0 and cannot share tapjax's venv, so its own env runs in the
metaworld venv (``make metaworld-venv``, which ``make test`` builds; CI installs it from the
package index) through tests/scripts/metaworld_reach_reference.py, once per session: 6 episodes of
100 steps (uniform random actions, and Meta-World's scripted reach policy with noise, so that
successes occur) from its own resets, the state before every step, what each step returned, 300
fresh resets and the model's arrays. A missing metaworld venv fails the module (no skip).

The port's side is the step the trainer runs, ``tapjax.envs.make_env("metaworld_reach").step``
under ``jit`` and ``vmap`` (one compilation): every step is re-synced (the port set to Meta-World's
exact pre-step state: qpos, qvel, mocap pose, solver warm start, previous frame, goal), then one
env step of both with the same action. Tolerances are absolute, float32 MJX against float64 C,
about 10x the largest deviation measured (experiments/metaworld_reach/deviation.py and its CSV;
PORT_NOTES.md has the table).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tapjax import envs, ports
from tapjax.envs import TASKS, load_task, make_env, task_spec
from tapjax.errors import TapjaxError
from tapjax.evaluate import make_evaluate
from tapjax.ports import metaworld_reach as mw
from tests.port_checks import assert_same_distribution

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("port_metaworld")]

ROOT = Path(__file__).parents[1]
SCRIPT = ROOT / "tests" / "scripts" / "metaworld_reach_reference.py"
METAWORLD_PYTHON = Path(
  os.environ.get("TAPJAX_METAWORLD_PYTHON", ROOT / ".venv-metaworld" / "bin" / "python")
)
TASK = "metaworld_reach"
BATCH = 50  # env states per compiled call

# Observation parts (cur 18 = hand 3, gripper 1, obj pos 3, obj quat 4, padding 7; prev 18; goal).
PARTS = {
  "hand": slice(0, 3),
  "gripper": slice(3, 4),
  "obj_pos": slice(4, 7),
  "obj_quat": slice(7, 11),
  "padding": slice(11, 18),
  "prev_frame": slice(18, 36),
  "goal": slice(36, 39),
}
# About 10x the largest deviation over 2,000 re-synced steps (experiments/metaworld_reach/
# deviation.csv, from `deviation.py --episodes 20`): hand 2.6e-6, gripper 1.5e-6, object
# position 1.6e-4 (its 99th percentile 1.5e-4: an offset of the resting object, not a drift),
# object quaternion 3.1e-3, previous frame 3e-8, goal 2.9e-8, reward 8.2e-5. The hand's bound
# holds on 99% of the steps: one step of the 600 here (index 200, an episode's first step from
# the reset pose, the arm still moving) came out 7.7e-4 from Meta-World's in some compiles of
# the same step (the fresh clone's, and after an unrelated change to the wrapper's outputs) and
# 3.6e-7 in others, with the tcp within 6e-7 either way: that step is sensitive to float32
# rounding, so it gets HAND_ANY_STEP (10x 7.7e-4).
HAND_ANY_STEP = 8e-3
RESYNC_TOL = {
  "hand": 3e-5,
  "gripper": 1.5e-5,
  "obj_pos": 1.5e-3,
  "obj_quat": 3e-2,
  "padding": 0.0,
  "prev_frame": 3e-7,
  "goal": 3e-7,
  "reward": 1e-3,
}


def split_parts(obs: np.ndarray) -> dict[str, np.ndarray]:
  obs = np.asarray(obs)
  return {name: obs[..., s] for name, s in PARTS.items()}


def run_reference(out: Path, episodes: int = 6, steps: int = 100, resets: int = 300) -> dict:
  """Meta-World's own reach-v3 through the metaworld venv (module docstring)."""
  if not METAWORLD_PYTHON.exists():
    raise RuntimeError(
      f"{METAWORLD_PYTHON} is missing: run `make metaworld-venv` (Meta-World pins mujoco 3.3.0, "
      "so its ground truth runs in a venv of its own)"
    )
  cmd = [METAWORLD_PYTHON, SCRIPT, out, "--episodes", episodes, "--steps", steps]
  cmd += ["--resets", resets]
  subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT, stdout=sys.stderr)
  with np.load(out) as f:
    return dict(f)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  return run_reference(tmp_path_factory.mktemp("metaworld") / "reach.npz")


class Stepper:
  """The wrapper's step, ``jit(vmap)`` over ``BATCH`` envs, fed Meta-World's pre-step states."""

  def __init__(self):
    self.env = make_env(TASK, mw.EPISODE_LENGTH)
    self.step = envs.jit(TASK, jax.vmap(self.env.step))
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)
    self.state = jax.vmap(self.env.reset)(keys)

  def synced(self, ref: dict, idx: np.ndarray):
    """The batch state with env i at Meta-World's pre-step state ``idx[i]`` (padded by repeats)."""
    idx = np.resize(idx, BATCH)
    f32 = lambda key: jnp.asarray(ref[key][idx], jnp.float32)  # noqa: E731
    pipe = self.state.pipeline
    data = pipe.pipeline_state.replace(
      qpos=f32("pre_qpos"),
      qvel=f32("pre_qvel"),
      mocap_pos=f32("pre_mocap_pos"),
      mocap_quat=f32("pre_mocap_quat"),
      qacc_warmstart=f32("pre_qacc_warmstart"),
    )
    info = dict(pipe.info, goal=f32("pre_goal"), prev_frame=f32("pre_prev_frame"))
    pipe = pipe.replace(pipeline_state=data, info=info)
    return self.state.replace(pipeline=pipe, t=jnp.zeros_like(self.state.t))

  def resynced(self, ref: dict) -> dict[str, np.ndarray]:
    """The port's obs, reward, success, tcp distance, one step from each pre-step state."""
    n = len(ref["action"])
    out: dict[str, list] = {"obs": [], "reward": [], "success": [], "tcp_to_target": []}
    for start in range(0, n, BATCH):
      idx = np.arange(start, min(start + BATCH, n))
      actions = jnp.asarray(np.resize(ref["action"][idx], (BATCH, 4)), jnp.float32)
      state, transition, info = self.step(self.synced(ref, idx), actions)
      assert bool(info.valid.all()) and not bool(info.truncated.any())
      metrics = state.pipeline.metrics
      out["obs"].append(np.asarray(transition.obs_t)[: len(idx)])
      out["reward"].append(np.asarray(transition.r_t)[: len(idx)])
      out["success"].append(np.asarray(metrics["success"])[: len(idx)])
      out["tcp_to_target"].append(np.asarray(metrics["tcp_to_target"])[: len(idx)])
    return {k: np.concatenate(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def stepper():
  return Stepper()


def deviations(ref: dict, ours: dict) -> dict[str, np.ndarray]:
  """Per step, the largest absolute deviation of each observation part and of the reward."""
  theirs, mine = split_parts(ref["obs"]), split_parts(ours["obs"])
  dev = {k: np.abs(mine[k] - theirs[k]).max(-1) for k in PARTS}
  dev["reward"] = np.abs(ours["reward"] - ref["reward"])
  dev["tcp_to_target"] = np.abs(ours["tcp_to_target"] - ref["tcp_to_target"])
  return dev


def test_registry_and_sizes():
  spec = TASKS[TASK]
  assert spec.source == "tapjax" and spec.playground_name == TASK
  port = ports.PORTS[TASK]
  assert (spec.obs_dim, spec.action_dim) == (39, 4) == (port.obs_dim, port.action_dim)
  assert dict(spec.compiler_options) == {"xla_cpu_use_fusion_emitters": False}
  assert (spec.episode_length, spec.max_reward) == (500, 10.0)  # max_path_length; 10 * tolerance
  port = load_task(TASK)
  assert isinstance(port, mw.MetaWorldReach)
  assert (port.observation_size, port.action_size) == (39, 4)
  assert port.n_substeps == mw.FRAME_SKIP == 5 and port.dt == 0.0125
  assert port.mjx_model.impl.value == "jax"


def test_unported_metaworld_task_is_a_one_line_error():
  with pytest.raises(TapjaxError) as err:
    task_spec("metaworld_push")
  message = str(err.value)
  assert "\n" not in message and "not ported" in message and "metaworld_reach" in message


def test_model_is_metaworlds(reference):
  """The vendored model with the weld edit equals Meta-World's env's model (mujoco 3.3.0 there,
  4 here: eq_data has 11 fields there, 12 here, the first 11 are compared; the mesh geoms'
  frames and sizes, which the compiler derives from the meshes, differ by up to 2.2e-7 between
  the versions; the goal site is where Meta-World's last reset put it)."""
  ours = load_task(TASK).mj_model
  for key, theirs in reference.items():
    if key.startswith("model_"):
      field = key[len("model_") :]
      value = np.array(getattr(ours, field))
      if field == "eq_data":
        value = value[:, : theirs.shape[1]]
      if field == "site_pos":
        goal = ours.site("goal").id
        value, theirs = np.delete(value, goal, 0), np.delete(theirs, goal, 0)
      if field in ("geom_size", "geom_pos", "geom_quat"):
        np.testing.assert_allclose(value, theirs, atol=2e-6, rtol=0, err_msg=field)
      else:
        np.testing.assert_array_equal(value, theirs, err_msg=field)
    elif key.startswith("opt_"):
      field = key[len("opt_") :]
      assert getattr(ours.opt, field) == theirs, field
  g = ours.geom("objGeom").id  # the observed geom frame is the object's body frame
  assert not ours.geom_pos[g].any() and (ours.geom_quat[g] == (1, 0, 0, 0)).all()


def test_quat_from_matrix_is_scipys():
  """The observation's object quaternion: scipy's from_matrix/as_quat, branch and sign, for
  random rotations and for each branch's neighbourhood (near 180-degree turns, identity)."""
  rng = np.random.RandomState(0)
  rots = [Rotation.random(500, random_state=1)]
  for axis in np.eye(3):
    rots.append(Rotation.from_rotvec((np.pi - 1e-3 * rng.rand(50, 1)) * axis))
  rots.append(Rotation.from_rotvec(1e-3 * rng.randn(50, 3)))
  mats = np.concatenate([r.as_matrix() for r in rots])
  expected = Rotation.from_matrix(mats).as_quat()
  np.testing.assert_allclose(np.asarray(mw.quat_from_matrix(mats)), expected, atol=1e-6)


def test_resets_match_metaworld(reference):
  """The arm's reset state (``_reset_hand``, computed with native MuJoCo 4 here) against
  Meta-World's (MuJoCo 3.3.0), the observation at reset for Meta-World's object and goal, and
  the object/goal distribution: 300 of the port's draws against 300 of Meta-World's resets."""
  port = load_task(TASK)
  arm = slice(0, 9)
  theirs = reference["reset_qpos"]
  assert np.ptp(theirs[:, arm], axis=0).max() == 0  # deterministic in Meta-World
  arm_dev = np.abs(port._reset_qpos[arm] - theirs[0, arm]).max()
  print("reset arm qpos, largest deviation from Meta-World's:", arm_dev)
  assert arm_dev < 1e-6
  for i in range(5):
    obj, goal = reference["reset_qpos"][i, 9:12], reference["reset_goal"][i]
    data = port.reset_data(jnp.asarray(obj, jnp.float32))
    frame = np.asarray(port.frame(data))
    ours = np.concatenate([frame, frame, goal])
    np.testing.assert_allclose(ours, reference["reset_obs"][i], atol=1e-5)
  keys = jax.random.split(jax.random.PRNGKey(3), 300)
  obj, goal = envs.jit(TASK, jax.vmap(port.sample_obj_goal))(keys)
  ours = np.concatenate([np.asarray(obj), np.asarray(goal)], 1)
  theirs = np.concatenate([reference["reset_qpos"][:, 9:12], reference["reset_goal"]], 1)
  names = ["obj_x", "obj_y", "obj_z", "goal_x", "goal_y", "goal_z"]
  p = assert_same_distribution(ours, theirs, names)
  print("reset object/goal, smallest Holm p:", p)
  gap = np.linalg.norm(ours[:, :2] - ours[:, 3:5], axis=1)
  assert gap.min() >= mw.MIN_OBJ_GOAL_XY


def test_resynced_steps_match_metaworld(reference, stepper):
  """Each of Meta-World's 600 steps from its exact pre-step state: observation parts, reward and
  success within the tolerances; success may differ only within 1e-4 of the 0.05 threshold."""
  ours = stepper.resynced(reference)
  dev = deviations(reference, ours)
  worst = {k: float(v.max()) for k, v in dev.items()}
  print("re-synced largest deviations:", worst)
  for part, tol in RESYNC_TOL.items():
    if part == "hand":
      assert np.quantile(dev[part], 0.99) <= tol, (part, np.quantile(dev[part], 0.99), tol)
      assert worst[part] <= HAND_ANY_STEP, (part, worst[part], HAND_ANY_STEP)
    else:
      assert worst[part] <= tol, (part, worst[part], tol)
  differ = ours["success"] != reference["success"]
  near = np.abs(reference["tcp_to_target"] - mw.TARGET_RADIUS) < 1e-4
  assert not (differ & ~near).any()
  assert reference["success"].sum() >= 20  # the scripted episodes reach their goals
  assert reference["success"].sum() < len(reference["success"])
  # The return range plots and reports use (tasks.return_range) holds Meta-World's rewards,
  # which reach near its top where the goal is reached.
  assert 0 <= reference["reward"].min() and reference["reward"].max() <= TASKS[TASK].max_reward
  assert reference["reward"].max() > 0.9 * TASKS[TASK].max_reward


def test_one_compilation(reference, stepper):
  n = len(reference["action"])
  head = {k: v[:BATCH] if v.ndim and len(v) == n else v for k, v in reference.items()}
  stepper.resynced(head)
  assert stepper.step._cache_size() == 1


def _pushing_rollout(model, steps: int = 300) -> tuple[np.ndarray, int]:
  """Native MuJoCo: from Meta-World's reset, the gripper driven down onto the object and across
  it, opening and closing (Meta-World's action map): qpos and qvel per env step, largest ncon."""
  data = mujoco.MjData(model)
  with np.load(mw.RESET_STATE) as r:
    for f in ("qpos", "qvel", "mocap_pos", "mocap_quat", "qacc_warmstart"):
      getattr(data, f)[:] = r[f]
  data.qpos[9:12], data.qvel[9:15] = (0.0, 0.65, 0.02), 0
  rng, out, ncon = np.random.RandomState(0), [], 0
  targets = [(0.0, 0.65, 0.05), (0.05, 0.7, 0.05), (-0.05, 0.6, 0.06)]
  sites = [model.site(s).id for s in ("rightEndEffector", "leftEndEffector")]
  for t in range(steps):
    tcp = data.site_xpos[sites].mean(0)
    a = np.clip((np.asarray(targets[(t // 100) % 3]) - tcp) * 30 + 0.3 * rng.randn(3), -1, 1)
    mocap = data.mocap_pos[0] + a * mw.ACTION_SCALE
    data.mocap_pos[0] = np.clip(mocap, mw.MOCAP_LOW, mw.MOCAP_HIGH)
    data.mocap_quat[0] = mw.MOCAP_QUAT
    grip = 1.0 if t % 60 < 30 else -1.0
    data.ctrl[:] = (grip, -grip)
    mujoco.mj_step(model, data, nstep=mw.FRAME_SKIP)
    ncon = max(ncon, data.ncon)
    out.append(np.r_[data.qpos, data.qvel])
  return np.stack(out), ncon


def test_mjx_copy_pairs_are_mujocos():
  """The MJX copy's contact set in native MuJoCo (the cylinder kept, the explicit gripper-object
  pairs with MuJoCo's own mixed margin): bit-identical to Meta-World's model over 300 steps of
  the gripper pushing the object (so the switched-off pairs stayed apart and the explicit pairs'
  parameters are MuJoCo's mixing). With the margin 0 that MJX needs there, the trajectory parts
  once the gripper touches the object (printed)."""
  theirs, n_theirs = _pushing_rollout(mw.metaworld_model())
  assert np.abs(theirs[:, 9:12] - theirs[0, 9:12]).max() > 0.05  # the object was pushed
  ours, n_ours = _pushing_rollout(mw.mjx_source_model(pair_margin=None, prism=False))
  np.testing.assert_array_equal(ours, theirs)
  assert n_ours == n_theirs > 4
  margin0, _ = _pushing_rollout(mw.mjx_source_model(pair_margin=0.0, prism=False))
  print("gripper-object margin 0 (C): largest qpos/qvel deviation", np.abs(margin0 - theirs).max())


def test_mocap_box_keeps_the_switched_off_pairs_apart():
  """The bounds behind the switched-off pairs: native MuJoCo driving the mocap to every corner and
  edge-middle of its box, then oscillating it at the box's far edge (full speed, periods of 1 to
  13 steps, fingers opening and closing) and random drives biased toward the back wall: the
  gripper's boxes stay within |x| < 0.6 and y > 0.3 (side walls at |x| >= 0.68, front wall
  y <= 0.22) and its mesh above z 0.07 (table top 0, object top 0.04 standing). It prints how
  near the mesh comes to the back wall: it reaches it, so that pair stays on."""
  model = mw.metaworld_model()
  model.geom_contype[model.geom("objGeom").id] = 0  # the object is not what bounds the arm
  data = mujoco.MjData(model)
  with np.load(mw.RESET_STATE) as r:
    for f in ("qpos", "qvel", "mocap_pos", "mocap_quat", "qacc_warmstart"):
      getattr(data, f)[:] = r[f]
  mujoco.mj_forward(model, data)
  hand = model.body("right_hand").id
  is_mesh = model.geom_type == mujoco.mjtGeom.mjGEOM_MESH
  (mesh_geom,) = np.flatnonzero((model.geom_bodyid == hand) & is_mesh)  # eGripperBase
  mesh = model.geom_dataid[mesh_geom]
  adr, num = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
  verts = model.mesh_vert[adr : adr + num]
  walls = np.flatnonzero(model.geom_bodyid == model.body("RetainingWall").id)
  back = walls[np.argmax(data.geom_xpos[walls, 1])]
  boxes = [model.geom(n).id for n in mw.GRIPPER_GEOMS]
  signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
  lo, hi = mw.MOCAP_LOW, mw.MOCAP_HIGH
  bounds = dict(box_x=0.0, box_y=1.0, mesh_z=1.0, wall=1.0)

  def step(delta, grip):
    data.mocap_pos[0] = np.clip(data.mocap_pos[0] + delta, lo, hi)
    data.mocap_quat[0] = mw.MOCAP_QUAT
    data.ctrl[:] = (grip, -grip)
    mujoco.mj_step(model, data, nstep=mw.FRAME_SKIP)
    world = data.geom_xpos[mesh_geom] + verts @ data.geom_xmat[mesh_geom].reshape(3, 3).T
    bounds["mesh_z"] = min(bounds["mesh_z"], world[:, 2].min())
    wall = mujoco.mj_geomDistance(model, data, mesh_geom, back, 0.1, None)
    bounds["wall"] = min(bounds["wall"], wall)
    for g in boxes:
      corners = (signs * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T
      corners += data.geom_xpos[g]
      bounds["box_x"] = max(bounds["box_x"], np.abs(corners[:, 0]).max())
      bounds["box_y"] = min(bounds["box_y"], corners[:, 1].min())

  targets = [np.where(np.asarray(s) < 0, lo, hi) for s in signs] + [(lo + hi) / 2]
  for target in targets:
    for t in range(150):
      step(
        np.clip(target - data.mocap_pos[0], -mw.ACTION_SCALE, mw.ACTION_SCALE),
        1 if t % 100 < 50 else -1,
      )
  for x in (-1, 0, 1):  # at the far edge, low: the mesh's nearest to the wall
    for period in (1, 5, 13):
      for _ in range(80):
        step(np.array([x, 1, -1]) * mw.ACTION_SCALE, 1)
      for t in range(120):
        y = 1 if (t // period) % 2 == 0 else -1
        step(np.array([x, y, -1]) * mw.ACTION_SCALE, (-1) ** (t // 7))
  rng = np.random.default_rng(0)
  for _ in range(1000):  # random, biased toward the back wall
    a = np.r_[rng.uniform(-1, 1), rng.uniform(-0.2, 1), rng.uniform(-1, 1)]
    step(a * mw.ACTION_SCALE, rng.uniform(-1, 1))
  print(
    f"gripper boxes |x| <= {bounds['box_x']:.3f}, y >= {bounds['box_y']:.3f}; gripper mesh "
    f"z >= {bounds['mesh_z']:.3f}, >= {bounds['wall']:.4f} from the back wall"
  )
  assert bounds["box_x"] < 0.6 and bounds["box_y"] > 0.3 and bounds["mesh_z"] > 0.07


def test_gripper_hull_is_within_its_bound_of_the_full_hull():
  """The MJX copy's coarser hull of the gripper mesh (``GRIPPER_HULL_VERTICES`` vertices, MuJoCo's
  ``maxhullvert``): the mesh and its frame are Meta-World's, the hull's vertices are vertices of
  the mesh, and in 20,000 random directions its support lies inside the full hull's and within
  1.2 mm of it, so a contact with the back wall starts at most that much later."""

  def mesh_and_hull(model):
    mesh = model.mesh("eGripperBase").id
    adr, numvert = model.mesh_graphadr[mesh], model.mesh_graph[model.mesh_graphadr[mesh]]
    hull_ids = model.mesh_graph[adr + 2 + numvert : adr + 2 + 2 * numvert]
    verts = model.mesh_vert[model.mesh_vertadr[mesh] :][: model.mesh_vertnum[mesh]]
    (geom,) = np.flatnonzero(model.geom_dataid == mesh)
    frame = np.r_[model.geom_pos[geom], model.geom_quat[geom]]
    return verts, frame, verts[hull_ids]

  verts, frame, full = mesh_and_hull(mw.metaworld_model())
  our_verts, our_frame, coarse = mesh_and_hull(mw.mjx_source_model())
  np.testing.assert_array_equal(our_verts, verts)
  np.testing.assert_array_equal(our_frame, frame)
  assert len(coarse) == mw.GRIPPER_HULL_VERTICES < len(full)
  assert np.abs(coarse[:, None] - verts[None]).max(-1).min(1).max() == 0  # mesh vertices
  directions = np.random.default_rng(0).normal(size=(20_000, 3))
  directions /= np.linalg.norm(directions, axis=1, keepdims=True)
  gap = (directions @ full.T).max(1) - (directions @ coarse.T).max(1)
  print(f"coarse hull's support inside the full one's by at most {1e3 * gap.max():.2f} mm")
  assert gap.min() > -1e-6 and gap.max() < 1.2e-3


def test_evaluation_reports_success_for_a_task_with_a_success_test():
  """evals.csv and ``tapjax eval`` give Meta-World's success beside the return; the Control
  Suite's tasks have none (traced only: the compiled step is the stepper's)."""
  for task, has_success in ((TASK, True), ("cartpole_balance", False)):
    env = make_env(task, episode_length=5)
    zero = jnp.zeros(env.action_dim)
    scores = jax.eval_shape(make_evaluate(env, lambda p, o, a=zero: a, 3), None, 0)
    assert ("success" in scores) == has_success, task
    assert scores["return"].shape == (3,)
    if has_success:
      assert scores["success"].shape == (3,) and scores["success"].dtype == jnp.bool_


def test_render_draws_a_frame_of_a_state(stepper):
  """``render`` (for ``tapjax eval --video``) draws Meta-World's own model at a state's pose."""
  state = jax.tree.map(lambda x: x[0], stepper.state.pipeline)
  (frame,) = load_task(TASK).render([state], height=48, width=64)
  assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
