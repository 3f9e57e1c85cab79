"""MJX port of Meta-World's ``reach-v3`` (Sawyer arm, mocap end-effector control): the task
``metaworld_reach``.

A reimplementation of Meta-World 3.1.1's ``SawyerReachEnvV3`` and the parts of ``SawyerXYZEnv`` /
``SawyerMocapBase`` it runs (MIT, the Meta-World Team; PyPI ``metaworld``), on Meta-World's own
model (``xmls/metaworld_reach.xml`` and ``xmls/metaworld/``, vendored by
experiments/suite_ports/vendor_metaworld_reach.py). Checked against Meta-World itself, in a venv of
its own (it pins mujoco 3.3.0), by tests/test_port_metaworld.py. Notes and measurements:
experiments/metaworld_reach/PORT_NOTES.md. What matches Meta-World, and how:

- Settings: the goal is observable (``_partially_observable=False``, as Meta-World's single-task
  benchmark ``MT1`` sets it) and a fresh goal and object position are drawn at every reset
  (``_freeze_rand_vec=False``): the distribution ``MT1``'s 50 pre-drawn goals are drawn from.
- Physics: Meta-World's model and options (0.0025 s, Euler, Newton 50/50, tolerance 1e-10,
  elliptic cone), 5 substeps per env step (``frame_skip``; 0.0125 s), 500 steps per episode
  (``max_path_length``: the task's own length, ``PortSpec.episode_length``, which
  ``--episode-length`` defaults to).
  ``mj_model`` is Meta-World's model with the weld edit its constructor makes
  (``reset_mocap_welds``: eq_data anchor 0, relpose (-1, 0, 0, 0), torquescale 5).
- The MJX copy differs where MJX 3.17's JAX backend refuses the model: it has no cylinder-box or
  cylinder-mesh collisions (the object, a cylinder, rests on the table's box and can be touched
  by the gripper's boxes and mesh), so the object's collision geom is a 16-sided prism of the
  cylinder's radius and height (a convex mesh; its body's mass and inertia are explicit in the
  model, so unchanged); MJX also refuses a margin on mesh pairs, so the four gripper-pad/claw vs
  object pairs are explicit pairs with MuJoCo's mixed parameters and margin 0 (MuJoCo: 0.001).
  Pairs that cannot touch within the mocap box are off (the floor, the front and side walls, the
  gripper's mesh vs the table and the object, finger vs finger): 15 of MuJoCo's 45 remain, the
  rest as MuJoCo's (box-box with the claws' 1 mm margin). In native MuJoCo, with the cylinder
  and MuJoCo's margin kept, this contact set is bit-identical to Meta-World's over 300 steps of
  the gripper pushing the object; with margin 0 the trajectory parts once the gripper touches
  the object (contacts are chaotic), and that is the one physical change MJX forces besides the
  prism. One change is for speed: the gripper mesh's collision hull (its pair with the back wall,
  which the arm can reach) has 128 of its 883 vertices (MuJoCo's ``maxhullvert``), within 1.03 mm
  of the full hull in every direction (the test bounds it by 1.2 mm); with the full hull that pair
  was half of a physics step.
- Action (4, [-1, 1]): ``set_xyz_action``: mocap += clip(a[:3], -1, 1) * 0.01, clipped to the
  mocap box (-0.5, 0.4, 0.05)..(0.5, 1, 0.5), mocap quat (1, 0, 1, 0); ctrl = (a[3], -a[3]) on the
  two finger position actuators (clamped to ctrlrange by MJX as by MuJoCo).
- Step: 5 x ``mjx.step``, then kinematics (Meta-World's closing ``mj_forward``; the observation and
  reward read only positions).
- Observation (39): (hand xpos, gripper opening ``clip(|claw_r - claw_l| / 0.1, 0, 1)``, object
  xpos, object quaternion as scipy's ``Rotation.from_matrix(...).as_quat()`` gives it (x, y, z, w,
  scipy's branch choice reproduced), 7 zeros), the previous step's 18 of them, the goal; a step's
  observation is clipped to Meta-World's observation space, the reset's is not (as Meta-World).
- Reward: ``compute_reward`` v2, 10 * tolerance(|tcp - goal|, (0, 0.05), margin |(0, 0.6, 0.2) -
  goal|, long_tail), tcp the mid-point of the two end-effector sites; success |tcp - goal| <= 0.05
  (``State.metrics["success"]``).
- Reset: Meta-World's ``_reset_hand`` (250 physics steps from mj_resetData's state, always the
  same) is deterministic, so its end state, as Meta-World (MuJoCo 3.3.0, float64) computes it, is
  vendored (``xmls/metaworld/reset_hand.npz``; the arm is still moving there, qvel up to 1.6,
  and MuJoCo 4's C would end 7.5e-3 rad away); each reset then draws the object's xyz ~
  U((-0.1, 0.6, 0.02), (0.1, 0.7, 0.02))
  and the goal ~ U((-0.1, 0.8, 0.05), (0.1, 0.9, 0.3)), redrawn (``lax.while_loop``, exact) while
  their xy are closer than 0.15, puts the object there at rest, and the previous frame is the
  current one.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from tapjax.ports.base import XML_DIR, DmControlEnv

XML = XML_DIR / "metaworld_reach.xml"
RESET_STATE = XML_DIR / "metaworld" / "reset_hand.npz"  # vendored: Meta-World's _reset_hand end
FRAME_SKIP = 5
TIMESTEP = 0.0025
CONTROL_TIMESTEP = FRAME_SKIP * TIMESTEP
EPISODE_LENGTH = 500  # Meta-World's max_path_length
ACTION_SCALE = 0.01
MOCAP_LOW = np.array([-0.5, 0.40, 0.05])  # reach-v3's hand_low = mocap_low
MOCAP_HIGH = np.array([0.5, 1.0, 0.5])
MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0])
HAND_INIT_POS = np.array([0.0, 0.6, 0.2])
HAND_SPACE_LOW = np.array([-0.525, 0.348, -0.0525])  # SawyerXYZEnv._HAND_SPACE
HAND_SPACE_HIGH = np.array([0.525, 1.025, 0.7])
OBJ_LOW, OBJ_HIGH = np.array([-0.1, 0.6, 0.02]), np.array([0.1, 0.7, 0.02])
GOAL_LOW, GOAL_HIGH = np.array([-0.1, 0.8, 0.05]), np.array([0.1, 0.9, 0.3])
MIN_OBJ_GOAL_XY = 0.15  # reset_model redraws while |obj_xy - goal_xy| < 0.15
TARGET_RADIUS = 0.05
RESET_HAND_STEPS = 50
WELD_EQ_DATA = np.array([0, 0, 0, 0, 0, 0, -1, 0, 0, 0, 5.0])  # reset_mocap_welds, 11 fields
PRISM_SIDES = 16
# The gripper mesh's convex hull in the MJX copy (MuJoCo's ``maxhullvert``; its full hull has 883
# vertices): tests/test_port_metaworld.py bounds how far inside the full hull it lies.
GRIPPER_HULL_VERTICES = 128
GRIPPER_GEOMS = ("rightclaw_it", "rightpad_geom", "leftclaw_it", "leftpad_geom")
OBS_DIM, ACTION_DIM = 39, 4


def metaworld_model() -> mujoco.MjModel:
  """Meta-World's reach-v3 model as its env holds it: the vendored XML with the weld edit."""
  model = mujoco.MjModel.from_xml_path(XML.as_posix())
  _edit_weld(model)
  return model


def _edit_weld(model: mujoco.MjModel) -> None:
  for i in range(model.neq):
    if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
      model.eq_data[i, : len(WELD_EQ_DATA)] = WELD_EQ_DATA


def mixed_contact_params(m: mujoco.MjModel, g1: int, g2: int) -> dict[str, Any]:
  """MuJoCo's parameters of a dynamic contact between geoms ``g1`` and ``g2`` (equal priorities):
  condim and friction the max, solref and solimp mixed by solmix, margin and gap the max."""
  assert m.geom_priority[g1] == m.geom_priority[g2]
  s1, s2 = m.geom_solmix[g1], m.geom_solmix[g2]
  mix = 0.5 if s1 < mujoco.mjMINVAL and s2 < mujoco.mjMINVAL else s1 / (s1 + s2)
  f = np.maximum(m.geom_friction[g1], m.geom_friction[g2])
  r1, r2 = m.geom_solref[g1], m.geom_solref[g2]
  assert (r1 > 0).all() and (r2 > 0).all()  # standard solref: mixed
  return {
    "condim": int(max(m.geom_condim[g1], m.geom_condim[g2])),
    "friction": [f[0], f[0], f[1], f[2], f[2]],
    "solref": list(mix * r1 + (1 - mix) * r2),
    "solimp": list(mix * m.geom_solimp[g1] + (1 - mix) * m.geom_solimp[g2]),
    "margin": float(max(m.geom_margin[g1], m.geom_margin[g2])),
    "gap": float(max(m.geom_gap[g1], m.geom_gap[g2])),
  }


def mjx_source_model(pair_margin: float | None = 0.0, prism: bool = True) -> mujoco.MjModel:
  """The model MJX runs (module docstring): the object's cylinder as a prism, and the gripper-
  object pairs explicit with ``pair_margin`` (None: MuJoCo's mixed margin). ``prism=False``
  keeps the cylinder (native MuJoCo only: tests use it to check the explicit pairs)."""
  theirs = metaworld_model()
  spec = mujoco.MjSpec.from_file(XML.as_posix())
  obj = spec.geom("objGeom")
  if prism:
    radius, half_height = theirs.geom_size[theirs.geom("objGeom").id][:2]
    angle = np.arange(PRISM_SIDES) * 2 * np.pi / PRISM_SIDES
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1)
    verts = np.concatenate(
      [
        np.c_[ring, np.full(PRISM_SIDES, -half_height)],
        np.c_[ring, np.full(PRISM_SIDES, half_height)],
      ]
    )
    mesh = spec.add_mesh()
    mesh.name = "obj_prism"
    mesh.uservert = verts.ravel().tolist()
    obj.type = mujoco.mjtGeom.mjGEOM_MESH
    obj.meshname = "obj_prism"
  # Pairs that cannot touch in reach-v3 (the mocap box keeps the gripper within |x| <= 0.56,
  # y >= 0.33, z >= 0.08 for its mesh; tests/test_port_metaworld.py sweeps the box's corners):
  # the floor (0.9 m below the table top), the front and side walls, and the gripper's mesh vs
  # the table and the object. Off in the MJX copy: they are most of its collision cost.
  spec.geom("floor").contype = spec.geom("floor").conaffinity = 0
  for wall in spec.body("RetainingWall").geoms:
    if wall.pos[1] < 0 or abs(wall.pos[0]) > 0.5:  # the front (y 0.21) and side (x +-0.69) walls
      wall.conaffinity = 0
  for other in ("tablelink", "obj"):
    spec.add_exclude(bodyname1="right_hand", bodyname2=other)
  # Its one pair left, vs the back wall, can touch (the test's drives reach it), so it stays on
  # with a coarser hull: with all 883 vertices that pair was half of a physics step's time.
  spec.mesh("eGripperBase").maxhullvert = GRIPPER_HULL_VERTICES
  # The two fingers' boxes: their slide ranges keep them >= 18 mm apart (margins 2 mm).
  for right in ("rightclaw", "rightpad"):
    for left in ("leftclaw", "leftpad"):
      spec.add_exclude(bodyname1=right, bodyname2=left)
  g_obj = theirs.geom("objGeom").id
  for name in GRIPPER_GEOMS:
    g = theirs.geom(name).id
    spec.add_exclude(
      bodyname1=theirs.body(theirs.geom_bodyid[g]).name,
      bodyname2=theirs.body(theirs.geom_bodyid[g_obj]).name,
    )
    params = mixed_contact_params(theirs, g, g_obj)
    if pair_margin is not None:
      params["margin"] = pair_margin
    pair = spec.add_pair(geomname1=name, geomname2="objGeom")
    pair.condim = params["condim"]
    pair.friction = params["friction"]
    pair.solref = params["solref"]
    pair.solimp = params["solimp"]
    pair.margin = params["margin"]
    pair.gap = params["gap"]
  model = spec.compile()
  _edit_weld(model)
  return model


def reset_hand_state(model: mujoco.MjModel) -> mujoco.MjData:
  """Meta-World's ``_reset_hand`` from mj_resetData's state, in native MuJoCo (float64): 50 x
  (mocap at the hand's initial position, ctrl (-1, 1), 5 mj_step, mj_rnePostConstraint). Not
  what the port starts from: the arm is still moving at its end, and MuJoCo 4's C ends 7.5e-3 rad
  from Meta-World's MuJoCo 3.3.0, so the port starts from Meta-World's own end state
  (``RESET_STATE``, vendored); this is kept to measure that (tests)."""
  data = mujoco.MjData(model)
  mocap = model.body_mocapid[model.body("mocap").id]
  for _ in range(RESET_HAND_STEPS):
    data.mocap_pos[mocap] = HAND_INIT_POS
    data.mocap_quat[mocap] = MOCAP_QUAT
    data.ctrl[:] = (-1.0, 1.0)
    mujoco.mj_step(model, data, nstep=FRAME_SKIP)
    mujoco.mj_rnePostConstraint(model, data)
  return data


def quat_from_matrix(mat: jax.Array) -> jax.Array:
  """scipy's ``Rotation.from_matrix(mat).as_quat()`` (x, y, z, w) for a rotation matrix [3, 3]:
  its branch on the largest of (m00, m11, m22, trace), then normalised."""
  mat = jnp.asarray(mat)
  diag = jnp.diagonal(mat, axis1=-2, axis2=-1)
  trace = diag.sum(-1)
  choice = jnp.argmax(jnp.concatenate([diag, trace[..., None]], -1), -1)

  def branch(i):
    j, k = (i + 1) % 3, (i + 2) % 3
    q = [None] * 4
    q[i] = 1 - trace + 2 * mat[..., i, i]
    q[j] = mat[..., j, i] + mat[..., i, j]
    q[k] = mat[..., k, i] + mat[..., i, k]
    q[3] = mat[..., k, j] - mat[..., j, k]
    return jnp.stack(q, -1)

  from_trace = jnp.stack(
    [
      mat[..., 2, 1] - mat[..., 1, 2],
      mat[..., 0, 2] - mat[..., 2, 0],
      mat[..., 1, 0] - mat[..., 0, 1],
      1 + trace,
    ],
    -1,
  )
  candidates = jnp.stack([branch(0), branch(1), branch(2), from_trace], -2)  # [..., 4, 4]
  q = jnp.take_along_axis(candidates, choice[..., None, None], -2)[..., 0, :]
  return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


class MetaWorldReach(DmControlEnv):
  """Meta-World's reach-v3 (goal observable, a fresh goal per episode) in MJX."""

  def __init__(self):
    super().__init__(XML, CONTROL_TIMESTEP)
    m = self._mj_model
    self._hand = m.body("hand").id
    self._claws = (m.body("rightclaw").id, m.body("leftclaw").id)
    self._obj = m.body("obj").id
    self._tcp_sites = (m.site("rightEndEffector").id, m.site("leftEndEffector").id)
    self._mocap = int(m.body_mocapid[m.body("mocap").id])
    self._obj_qpos = int(m.jnt_qposadr[m.joint("objjoint").id])
    self._obj_dof = int(m.jnt_dofadr[m.joint("objjoint").id])
    with np.load(RESET_STATE) as reset:  # Meta-World's own _reset_hand end state
      self._reset_qpos = np.array(reset["qpos"])
      self._reset_qvel = np.array(reset["qvel"])
      self._reset_warmstart = np.array(reset["qacc_warmstart"])
      self._reset_ctrl = np.array(reset["ctrl"])
      self._reset_mocap_pos = np.array(reset["mocap_pos"])
      self._reset_mocap_quat = np.array(reset["mocap_quat"])
    self._obs_low = np.r_[HAND_SPACE_LOW, -1.0, np.full(14, -np.inf)]
    self._obs_high = np.r_[HAND_SPACE_HIGH, 1.0, np.full(14, np.inf)]

  def place(self, device: jax.Device | None) -> None:
    """The MJX copy (``mjx_source_model``) on ``device``; ``mj_model`` is Meta-World's."""
    _edit_weld(self._mj_model)
    self._mjx_source = mjx_source_model()
    self._mjx_model = mjx.put_model(self._mjx_source, impl="jax", device=device)
    self._mjx_model_no_act = self._mjx_model

  @property
  def mjx_source(self) -> mujoco.MjModel:
    return self._mjx_source

  @property
  def action_size(self) -> int:
    return ACTION_DIM

  # -- Meta-World's SawyerReachEnvV3 -----------------------------------------------------------

  def sample_obj_goal(self, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """reset_model's rand vec: object xyz and goal xyz, redrawn while their xy are < 0.15 apart."""
    low, high = np.r_[OBJ_LOW, GOAL_LOW], np.r_[OBJ_HIGH, GOAL_HIGH]

    def draw(key):
      return jax.random.uniform(key, (6,), minval=low, maxval=high)

    def too_close(carry):
      vec = carry[1]
      return jnp.linalg.norm(vec[:2] - vec[3:5]) < MIN_OBJ_GOAL_XY

    def redraw(carry):
      key, _ = carry
      key, sub = jax.random.split(key)
      return key, draw(sub)

    key, sub = jax.random.split(rng)
    _, vec = jax.lax.while_loop(too_close, redraw, (key, draw(sub)))
    return vec[:3], vec[3:]

  def reset_data(self, obj_pos: jax.Array) -> mjx.Data:
    """``_reset_hand``'s end state with the object at ``obj_pos`` at rest (``_set_obj_xyz``)."""
    qpos = jnp.asarray(self._reset_qpos, jnp.float32)
    qpos = qpos.at[self._obj_qpos : self._obj_qpos + 3].set(obj_pos)
    qvel = jnp.asarray(self._reset_qvel, jnp.float32).at[self._obj_dof : self._obj_dof + 6].set(0)
    data = mjx.make_data(self._mjx_source, impl="jax")
    data = data.replace(
      qpos=qpos,
      qvel=qvel,
      qacc_warmstart=jnp.asarray(self._reset_warmstart, data.qacc_warmstart.dtype),
      ctrl=jnp.asarray(self._reset_ctrl, data.ctrl.dtype),
      mocap_pos=jnp.asarray(self._reset_mocap_pos, data.mocap_pos.dtype),
      mocap_quat=jnp.asarray(self._reset_mocap_quat, data.mocap_quat.dtype),
    )
    return mjx.kinematics(self._mjx_model, data)

  def reset(self, rng: jax.Array) -> State:
    obj_pos, goal = self.sample_obj_goal(rng)
    data = self.reset_data(obj_pos)
    frame = self.frame(data)
    info = {"goal": goal, "prev_frame": frame}
    obs = jnp.concatenate([frame, frame, goal])  # the reset observation is not clipped
    metrics = self._metrics(data, goal)
    return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    data = state.pipeline_state
    a = jnp.clip(action[:3], -1, 1)
    mocap = jnp.clip(data.mocap_pos[self._mocap] + a * ACTION_SCALE, MOCAP_LOW, MOCAP_HIGH)
    data = data.replace(
      mocap_pos=data.mocap_pos.at[self._mocap].set(mocap),
      mocap_quat=data.mocap_quat.at[self._mocap].set(jnp.asarray(MOCAP_QUAT, jnp.float32)),
      ctrl=jnp.stack([action[3], -action[3]]).astype(data.ctrl.dtype),
    )

    def substep(d, _):
      return mjx.step(self._mjx_model, d), None

    data, _ = jax.lax.scan(substep, data, None, length=FRAME_SKIP)
    data = mjx.kinematics(self._mjx_model, data)
    goal = state.info["goal"]
    frame = self.frame(data)
    obs = self.clip_obs(jnp.concatenate([frame, state.info["prev_frame"], goal]))
    metrics = self._metrics(data, goal)
    reward = 10 * metrics["in_place"]
    info = dict(state.info, prev_frame=frame)
    return State(data, obs, reward, jnp.zeros(()), metrics, info)

  # -- observation and reward, from mjx.Data or host arrays ------------------------------------

  def frame(self, data: Any) -> jax.Array:
    """``_get_curr_obs_combined_no_goal`` (18) from ``xpos`` [..., nbody, 3] and ``xmat``
    [..., nbody, 3, 3] (the object's geom frame is its body's: geom pos 0, quat identity)."""
    xpos, xmat = jnp.asarray(data.xpos), jnp.asarray(data.xmat)
    hand = xpos[..., self._hand, :]
    right, left = xpos[..., self._claws[0], :], xpos[..., self._claws[1], :]
    gripper = jnp.clip(jnp.linalg.norm(right - left, axis=-1, keepdims=True) / 0.1, 0.0, 1.0)
    obj_pos = xpos[..., self._obj, :]
    obj_quat = quat_from_matrix(xmat[..., self._obj, :, :])
    pad = jnp.zeros(hand.shape[:-1] + (7,), hand.dtype)
    return jnp.concatenate([hand, gripper, obj_pos, obj_quat, pad], -1)

  def clip_obs(self, obs: jax.Array) -> jax.Array:
    """A step's observation clipped to Meta-World's observation space (goal: its goal space)."""
    low = np.r_[self._obs_low, self._obs_low, GOAL_LOW]
    high = np.r_[self._obs_high, self._obs_high, GOAL_HIGH]
    return jnp.clip(obs, low, high)

  def tcp(self, data: Any) -> jax.Array:
    site = jnp.asarray(data.site_xpos)
    return (site[..., self._tcp_sites[0], :] + site[..., self._tcp_sites[1], :]) / 2

  def _metrics(self, data: Any, goal: jax.Array) -> dict[str, jax.Array]:
    """compute_reward v2's terms and evaluate_state's success, from ``site_xpos``."""
    distance = jnp.linalg.norm(self.tcp(data) - goal, axis=-1)
    margin = jnp.linalg.norm(HAND_INIT_POS - goal, axis=-1)
    x = (distance - TARGET_RADIUS) / margin * np.sqrt(1 / 0.1 - 1)  # long_tail, value 0.1 at 1
    in_place = jnp.where(distance <= TARGET_RADIUS, 1.0, 1 / (x * x + 1))
    return {
      "in_place": in_place,
      "tcp_to_target": distance,
      "success": (distance <= TARGET_RADIUS).astype(jnp.float32),
    }

  def reward(self, data: Any, goal: Any) -> jax.Array:
    return 10 * self._metrics(data, jnp.asarray(goal))["in_place"]

  def prepare_render(self, model: mujoco.MjModel, state: State) -> None:
    """The goal site at this episode's goal (Meta-World sets ``model.site("goal").pos``)."""
    model.site_pos[model.site("goal").id] = np.asarray(state.info["goal"])

  def render_model(self) -> mujoco.MjModel:
    """Meta-World's own model (with its weld edit), which the frames are rendered on."""
    return metaworld_model()


def reach() -> MetaWorldReach:
  """``metaworld_reach``: Meta-World's ``reach-v3`` (goal observable, a fresh goal per episode)."""
  return MetaWorldReach()
