"""MJX port of DeepMind Control Suite's ``finger_spin``, ``finger_turn_easy`` and
``finger_turn_hard``.

A reimplementation of dm_control 1.0.52's ``suite/finger.py`` (Apache-2.0, the dm_control
Authors) for its ``Spin`` and ``Turn`` tasks, on its own model (``xmls/finger_{spin,turn_easy,
turn_hard}.xml``, vendored by experiments/suite_ports/vendor_finger.py). What matches dm_control,
and how (tests/test_port_finger.py checks each point against dm_control itself):

- Physics: dm_control's model and options unchanged (timestep 0.01 s, Euler with implicit
  damping, elliptic friction cones, Newton solver, 200 iterations, 50 line-search iterations,
  tolerance 1e-8, gravity disabled); MJX (``impl="jax"``) supports all of them (Playground's
  port changed them to 0.005 s, implicitfast, pyramidal cones, 2 iterations). A control step is
  2 substeps (0.02 s); 1000 control steps per episode in dm_control (20 s), applied by tapjax's
  wrapper as a truncation. The port never terminates (``done`` is 0).
- Model changes dm_control's tasks make at reset: ``Spin`` sets the hinge's damping to 0.03
  and makes the target and tip sites transparent, ``Turn`` sets the target site's radius (0.07
  easy, 0.03 hard). They are the same in every episode, so they are in the vendored files. The
  one per-episode change, ``Turn``'s target position (a site of the world body), is
  ``State.info["target_pos"]`` (world x, z): the observation and reward read it from there
  (MJX's ``target`` framepos sensor would read the model's placeholder position, so the port
  never uses that sensor), and ``prepare_render`` moves the site there before a frame.
- Collisions, pruned in the MJX model only: MJX allocates a contact slot (three constraint
  rows with elliptic cones) and runs a collision test for every candidate geom pair in every
  substep, whether it touches or not. Of the 15 candidate pairs (30 contact slots) that
  MuJoCo's filters leave, 13 can never touch (``planar_distance_bound``: every joint is a
  hinge about y, so each geom stays within its reach of its root joint's axis in the x-z
  plane: the ground is 0.029 m below the lowest the fingertip gets, the fingertip 0.009 m
  from the spinner's decoration at the closest, the rest farther). The MJX model is built
  from a copy of DeepMind's with contype = conaffinity = 0 for the four geoms all of whose
  pairs are among them (ground, proximal capsule, both decoration cylinders), which leaves the
  two fingertip-capsule pairs (2 slots). MuJoCo makes a contact only at distance <= margin
  (0), so nothing it would compute is removed: the deviation run's 2 x 1000 re-synced and
  free steps gave the same maxima to every printed digit before and after, and the step is
  ~5x faster (10 envs, 305 -> 1,641 env steps/s, same load). ``mj_model`` and the vendored
  file stay DeepMind's.
- Actions: the trainer's ``[-1, 1]`` is both actuators' ctrlrange (the identity).
- Observation, dm_control's dict flattened in its order: position (proximal and distal joint
  angles, then the tip's x, z relative to the spinner's: the ``tip`` minus ``spinner`` framepos
  sensors), velocity (the three jointvel sensors: proximal, distal, hinge), touch (``log1p`` of
  the ``touchtop`` and ``touchbottom`` touch sensors): 9 for spin; the turn tasks add
  target_position (the target's x, z relative to the spinner's) and dist_to_target (the tip's
  distance to the target minus the target's radius): 12. All from MJX's own sensors (MJX has
  touch sensors, with MuJoCo's ray test of each contact against the site's ellipsoid) except
  the target's position, which is the episode's ``target_pos``.
- Post-step state: ``base.physics_step`` (n x ``mjx.step``, then the position/velocity
  quantities recomputed at the new state, as dm_control's closing mj_step1 leaves them). The
  touch sensors are acceleration-stage sensors: like dm_control's, they keep the contact forces
  of the last substep's constraint solve.
- Reward: dm_control's, which uses no ``tolerance`` here: spin 1 where the hinge velocity
  sensor is at most -15 rad/s, else 0; turn 1 where dist_to_target <= 0, else 0.
- Initial state: dm_control's ``_set_random_joint_angles``: proximal and distal angles uniform
  in their joint ranges (+-110 deg), the hinge (unlimited) uniform in [-pi, pi), zero velocity,
  drawn again while anything touches (``ncon > 0`` after ``mj_forward``). Turn first draws the
  target angle uniform in [-pi, pi) and puts the target on the circle of radius 0.13 (the
  ``cap1`` geom's size summed) around the hinge's anchor. In the port the draws are
  ``JOINT_TRIES`` = 10 candidates at once (vectorised), of which the first contact-free one is
  taken: the first accepted of independent draws, so the distribution is dm_control's. A
  candidate is contact-free when neither fingertip-cap1 nor fingertip-cap2 capsule pair
  touches (closed-form segment distance minus the radii, on MJX's kinematics): the only
  geom pairs that can ever touch here (above). The test checks the closed form against native
  MuJoCo's ncon on 2,000 of dm_control's own draws, and that every contact MuJoCo made there
  was of these pairs.
  dm_control rejects 9.6% of draws (measured: 1,910 of 20,000, both pairs equally often), so
  all 10 candidates touch with probability 0.096^10 = 6e-11 per reset; then the port takes
  the candidate that penetrates least (dm_control would keep drawing, up to 1,000 times).
  dm_control's closing ``mj_forward`` is not run: at a contact-free state at rest with gravity
  disabled nothing acts (no contact, no active joint limit, the hinge's frictionloss holds at
  zero velocity, damping is zero at zero velocity), so qacc is 0 and the touch sensors read 0,
  as ``make_data`` leaves them; positions and the position/velocity sensors are computed
  (``sync_pos_vel``). Skipping the collision pass and constraint solve matters because tapjax's
  wrapper computes a fresh reset every env step. dm_control's reset state also has zero
  ``qacc_warmstart``, as ``make_data``.

Where MJX differs from MuJoCo (measured, tests/test_port_finger.py and
experiments/suite_ports/finger_deviation.csv, 2 x 1000 random-action turn_easy steps, each
from dm_control's exact state):
- Float32 (MJX) against float64 (C): without contact a control step deviates by under 1e-6
  rad/s; with a contact, by up to ~3e-4 rad/s (the float32 solve of a stiff contact).
- Capsule-capsule contacts (the fingertip against the spinner's two capsules, the only
  contacts this model makes): MJX's segment closest-point routine regularises its divisions
  by adding 1e-6 (a squared length, m^2), which for the 3.1 cm fingertip segment (9.6e-4 m^2)
  moves the contact point by ~1e-3 of the segment: the contact normal is up to ~2e-4 rad off
  MuJoCo's (same penetration depth to 1e-9 m), the normal force ~1e-3 off (relative), and a
  control step's velocities up to 2.0e-3 rad/s off (vs 3.4e-4 with exact closest points,
  measured by swapping MJX's routine in an ad-hoc run; the port keeps MJX's own collision).
  MJX makes one contact per capsule pair, MuJoCo up to two for near-parallel capsules; in
  5,000 random configurations MuJoCo never made two for one pair here.
Run freely from one identical state, the two stay within ~1e-6 until a contact; the first
deviation above 1e-3 (any observation coordinate) came at step 143 in finger_deviation.csv's
episodes and at step 15 in the test's contact-rich ones, after which the damped fingers brought
it back to ~3e-5.
"""

from __future__ import annotations

import copy
import itertools
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from tapjax.ports.base import XML_DIR, DmControlEnv, sync_pos_vel

CONTROL_TIMESTEP = 0.02  # dm_control's _CONTROL_TIMESTEP, s
SPIN_VELOCITY = 15.0  # rad/s: spinning faster than this (clockwise, negative) earns 1
EASY_TARGET_SIZE = 0.07  # dm_control's _EASY_TARGET_SIZE, m
HARD_TARGET_SIZE = 0.03  # dm_control's _HARD_TARGET_SIZE, m
JOINT_TRIES = 10  # candidates per reset for a contact-free joint configuration
CONTACT_PAIRS = (("fingertip", "cap1"), ("fingertip", "cap2"))  # the only pairs that can touch


def segment_distance(p1: Any, q1: Any, p2: Any, q2: Any) -> jax.Array:
  """Distance between segments p1-q1 and p2-q2 (points [..., 3], neither degenerate), by
  minimising over both segments' parameters (clamped to [0, 1]) in closed form."""
  d1, d2, r = q1 - p1, q2 - p2, p1 - p2
  a = jnp.sum(d1 * d1, -1)
  e = jnp.sum(d2 * d2, -1)
  b = jnp.sum(d1 * d2, -1)
  c = jnp.sum(d1 * r, -1)
  f = jnp.sum(d2 * r, -1)
  denom = a * e - b * b  # >= 0; 0 for parallel segments, where any s is a minimiser
  s = jnp.where(denom > 1e-12 * a * e, jnp.clip((b * f - c * e) / denom, 0, 1), 0.0)
  t = (b * s + f) / e
  s = jnp.where(t < 0, jnp.clip(-c / a, 0, 1), jnp.where(t > 1, jnp.clip((b - c) / a, 0, 1), s))
  t = jnp.clip(t, 0, 1)
  gap = p1 + d1 * s[..., None] - (p2 + d2 * t[..., None])
  return jnp.linalg.norm(gap, axis=-1)


def collision_candidates(m: mujoco.MjModel) -> list[tuple[int, int]]:
  """The geom pairs MuJoCo's collision filters leave (contype/conaffinity, not the same body,
  not parent and child), as (geom1, geom2) with geom1 < geom2."""
  if m.npair or m.nexclude:
    raise NotImplementedError("explicit contact pairs and excludes are not handled")
  weld = m.body_weldid
  pairs = []
  for g1, g2 in itertools.combinations(range(m.ngeom), 2):
    if not (
      m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]
    ):
      continue
    b1, b2 = weld[m.geom_bodyid[g1]], weld[m.geom_bodyid[g2]]
    parent1, parent2 = weld[m.body_parentid[b1]], weld[m.body_parentid[b2]]
    if b1 == b2 or (b1 and b2 and (b1 == parent2 or b2 == parent1)):
      continue
    pairs.append((g1, g2))
  return pairs


def planar_distance_bound(m: mujoco.MjModel, g1: int, g2: int) -> float:
  """A lower bound on the distance between geoms ``g1`` and ``g2`` over every joint
  configuration of a model whose joints are all hinges about the y axis (the finger's): each
  moving geom stays within its reach (in the x-z plane) of its root joint's axis, so two geoms
  on different roots are at least the anchors' x-z distance minus both reaches apart, and a
  geom at least its anchor's height minus its reach above a horizontal ground plane. -inf
  where neither applies (two geoms of one subtree, other static geoms)."""
  if not (np.abs(m.jnt_axis[:, [0, 2]]).max() == 0 and (m.body_quat[1:] == [1, 0, 0, 0]).all()):
    raise NotImplementedError("the bound is for hinges about y on unrotated bodies")

  def root_and_reach(g: int) -> tuple[int, float]:
    body = m.geom_bodyid[g]
    root = m.body_rootid[body]
    reach = 0.0
    while body != root:  # the chain of body offsets below the root
      reach += float(np.linalg.norm(m.body_pos[body][[0, 2]]))
      body = m.body_parentid[body]
    if root:
      reach += float(np.linalg.norm(m.jnt_pos[m.body_jntadr[root]][[0, 2]]))
    axis = np.zeros(9)
    mujoco.mju_quat2Mat(axis, m.geom_quat[g])
    axis_xz = float(np.linalg.norm(axis.reshape(3, 3)[[0, 2], 2]))
    r, h = m.geom_size[g, 0], m.geom_size[g, 1]
    extent = {
      mujoco.mjtGeom.mjGEOM_SPHERE: r,
      mujoco.mjtGeom.mjGEOM_CAPSULE: r + h * axis_xz,
      mujoco.mjtGeom.mjGEOM_CYLINDER: r + h * axis_xz,
    }.get(mujoco.mjtGeom(m.geom_type[g]), m.geom_rbound[g])
    return root, reach + float(np.linalg.norm(m.geom_pos[g][[0, 2]])) + float(extent)

  def anchor(root: int) -> np.ndarray:
    return m.body_pos[root] + m.jnt_pos[m.body_jntadr[root]]

  (root1, reach1), (root2, reach2) = root_and_reach(g1), root_and_reach(g2)
  if root1 and root2 and root1 != root2:
    return float(np.linalg.norm((anchor(root1) - anchor(root2))[[0, 2]])) - reach1 - reach2
  for ground, (root, reach) in ((g1, (root2, reach2)), (g2, (root1, reach1))):
    horizontal = (m.geom_quat[ground] == [1, 0, 0, 0]).all()
    if m.geom_bodyid[ground] == 0 and m.geom_type[ground] == mujoco.mjtGeom.mjGEOM_PLANE:
      if root and horizontal:
        return float(anchor(root)[2] - m.geom_pos[ground][2]) - reach
  return -np.inf


class Finger(DmControlEnv):
  """dm_control's finger ``Spin`` task (``target_radius=None``) or ``Turn`` task in MJX."""

  def __init__(self, xml_name: str, target_radius: float | None):
    super().__init__(XML_DIR / xml_name, CONTROL_TIMESTEP)
    self._turn = target_radius is not None
    m = self._mj_model

    def cols(name: str) -> np.ndarray:
      s = m.sensor(name).id
      return m.sensor_adr[s] + np.arange(m.sensor_dim[s])

    self._joint_pos = np.concatenate([cols("proximal"), cols("distal")])  # [2]
    vels = ("proximal_velocity", "distal_velocity", "hinge_velocity")
    self._joint_vel = np.concatenate([cols(n) for n in vels])  # [3]
    self._hinge_vel = int(cols("hinge_velocity")[0])
    self._tip = cols("tip")[[0, 2]]  # x, z columns of the framepos sensors
    self._spinner = cols("spinner")[[0, 2]]
    self._touch = np.concatenate([cols("touchtop"), cols("touchbottom")])  # [2]
    self._target_site = m.site("target").id
    if self._turn:
      if m.site_size[self._target_site, 0] != target_radius:
        raise ValueError(f"{xml_name}'s target radius is not {target_radius}")
      self._target_size = float(target_radius)
    self._init_reset_geometry()

  def place(self, device: jax.Device | None) -> None:
    """``base.DmControlEnv.place`` on the collision-pruned copy of the model
    (``mjx_source_model``): MJX allocates a contact, three constraint rows (elliptic cone) and
    a collision test per candidate geom pair in every substep, used or not, and 28 of this
    model's 30 can never touch."""
    self._mjx_source = self.mjx_source_model()
    self._mjx_model = mjx.put_model(self._mjx_source, impl="jax", device=device)
    no_act = self._mjx_model.opt.disableflags | mjx.DisableBit.ACTUATION
    self._mjx_model_no_act = self._mjx_model.replace(
      opt=self._mjx_model.opt.replace(disableflags=no_act)
    )

  def mjx_source_model(self) -> mujoco.MjModel:
    """DeepMind's model with collisions switched off (contype = conaffinity = 0) for every geom
    whose every candidate pair provably never touches (``planar_distance_bound`` > margin): the
    ground, the proximal capsule and both decoration cylinders. Contacts are made only at
    distance <= margin (0 here), so this removes nothing MuJoCo would compute; the candidate
    pairs left are exactly ``CONTACT_PAIRS`` (checked)."""
    m = self._mj_model
    candidates = collision_candidates(m)
    margin = lambda pair: float(m.geom_margin[list(pair)].max())  # noqa: E731  MuJoCo's, 0 here
    possible = {pair for pair in candidates if planar_distance_bound(m, *pair) <= margin(pair)}
    names = {tuple(sorted((m.geom(a).id, m.geom(b).id))) for a, b in CONTACT_PAIRS}
    if possible != names:
      raise NotImplementedError(f"unexpected contact pairs {possible}")
    keep = {g for pair in possible for g in pair}
    pruned = copy.copy(m)
    for g in set(itertools.chain(*candidates)) - keep:
      pruned.geom_contype[g] = pruned.geom_conaffinity[g] = 0
    if set(collision_candidates(pruned)) != possible:
      raise AssertionError("pruning removed a pair that can touch")
    return pruned

  def make_data(self, qpos: jax.Array, qvel: jax.Array | None = None) -> mjx.Data:
    """``base.DmControlEnv.make_data`` for the pruned MJX model (its contact arrays)."""
    data = mjx.make_data(self._mjx_source, impl="jax")
    data = data.replace(qpos=jnp.asarray(qpos, data.qpos.dtype))
    if qvel is not None:
      data = data.replace(qvel=jnp.asarray(qvel, data.qvel.dtype))
    return data

  def _init_reset_geometry(self) -> None:
    """The random joint angles' ranges, the target's circle and the capsule pairs to test."""
    m = self._mj_model
    if not (m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE).all() or m.nq != m.njnt:
      raise NotImplementedError("finger's reset draws hinge angles only")
    # randomizers.randomize_limited_and_rotational_joints: limited hinges uniform in their
    # range, unlimited ones uniform in [-pi, pi].
    low = np.where(m.jnt_limited, m.jnt_range[:, 0], -np.pi)
    high = np.where(m.jnt_limited, m.jnt_range[:, 1], np.pi)
    self._qpos_low, self._qpos_high = low.astype(np.float32), high.astype(np.float32)
    self._qpos_adr = m.jnt_qposadr.copy()
    # Turn.initialize_episode: the target on the circle of radius sum(geom_size['cap1']) around
    # the hinge's anchor (its xanchor, constant: the spinner hangs from the world body).
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    self._hinge_anchor = d.xanchor[m.joint("hinge").id][[0, 2]].astype(np.float32)
    self._target_circle = float(m.geom_size[m.geom("cap1").id].sum())
    pairs = np.array([[m.geom(a).id, m.geom(b).id] for a, b in CONTACT_PAIRS])
    if not (m.geom_type[pairs] == mujoco.mjtGeom.mjGEOM_CAPSULE).all():
      raise NotImplementedError("the contact test is for capsule pairs")
    if (m.geom_margin[pairs] != 0).any() or (m.geom_gap[pairs] != 0).any():
      raise NotImplementedError("the contact test assumes zero margins")
    self._pairs = pairs  # [P, 2]
    self._pair_radii = m.geom_size[pairs, 0].sum(-1).astype(np.float32)  # [P]
    self._pair_half = m.geom_size[pairs, 1].astype(np.float32)  # [P, 2] half-lengths

  # -- reset ---------------------------------------------------------------------------------

  def clearance(self, geom_xpos: Any, geom_xmat: Any) -> jax.Array:
    """The smallest surface distance over ``CONTACT_PAIRS`` (negative: penetrating), from geom
    frames (``[..., ngeom, 3]`` and ``[..., ngeom, 3, 3]``; mjx.Data's or host arrays)."""
    xpos = jnp.asarray(geom_xpos)[..., self._pairs, :]  # [..., P, 2, 3]
    axis = jnp.asarray(geom_xmat)[..., self._pairs, :, :][..., 2]  # [..., P, 2, 3] the z axes
    half = self._pair_half[..., None] * axis
    start, end = xpos - half, xpos + half
    dist = segment_distance(start[..., 0, :], end[..., 0, :], start[..., 1, :], end[..., 1, :])
    return jnp.min(dist - self._pair_radii, axis=-1)

  def random_joint_angles(self, rng: jax.Array) -> jax.Array:
    """dm_control's ``_set_random_joint_angles``: qpos [nq] of the first contact-free of
    ``JOINT_TRIES`` independent draws (if none is, the one penetrating least)."""
    u = jax.random.uniform(rng, (JOINT_TRIES, self._mj_model.njnt))
    angles = self._qpos_low + u * (self._qpos_high - self._qpos_low)
    qpos = jnp.zeros((JOINT_TRIES, self._mj_model.nq)).at[:, self._qpos_adr].set(angles)
    blank = self.make_data(jnp.zeros(self._mj_model.nq))
    frames = jax.vmap(lambda q: mjx.kinematics(self.mjx_model, blank.replace(qpos=q)))(qpos)
    gap = self.clearance(frames.geom_xpos, frames.geom_xmat)  # [JOINT_TRIES]
    free = gap > 0
    pick = jnp.where(free.any(), jnp.argmax(free), jnp.argmax(gap))
    return qpos[pick]

  def reset(self, rng: jax.Array) -> State:
    k_target, k_joints = jax.random.split(rng)
    info = {}
    if self._turn:
      angle = jax.random.uniform(k_target, (), minval=-jnp.pi, maxval=jnp.pi)
      offset = self._target_circle * jnp.stack([jnp.sin(angle), jnp.cos(angle)])
      info["target_pos"] = self._hinge_anchor + offset
    data = self.make_data(self.random_joint_angles(k_joints))
    # dm_control's closing mj_forward (actuation disabled) at this contact-free rest state
    # leaves qacc and the touch sensors 0, as make_data does (module docstring).
    data = sync_pos_vel(self.mjx_model, data)
    obs = self.observation(data, info)
    return State(data, obs, jnp.zeros(()), jnp.zeros(()), {}, info)

  # -- step ----------------------------------------------------------------------------------

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    obs = self.observation(data, state.info)
    reward = self.reward(data, state.info)
    return State(data, obs, reward, jnp.zeros(()), {}, state.info)

  def _parts(self, data: Any, info: dict) -> dict[str, jax.Array]:
    s = jnp.asarray(data.sensordata)
    spinner = s[..., self._spinner]
    tip = s[..., self._tip] - spinner
    parts = {
      "position": jnp.concatenate([s[..., self._joint_pos], tip], -1),
      "velocity": s[..., self._joint_vel],
      "touch": jnp.log1p(s[..., self._touch]),
    }
    if self._turn:
      target = jnp.asarray(info["target_pos"]) - spinner
      dist = jnp.linalg.norm(target - tip, axis=-1, keepdims=True) - self._target_size
      parts |= {"target_position": target, "dist_to_target": dist}
    return parts

  def observation(self, data: Any, info: dict) -> jax.Array:
    """dm_control's flattened observation from ``data.sensordata`` (mjx.Data's or a host
    array) and, for turn, ``info["target_pos"]``."""
    return jnp.concatenate(list(self._parts(data, info).values()), -1)

  def reward(self, data: Any, info: dict) -> jax.Array:
    """dm_control's ``get_reward`` from ``data.sensordata`` (mjx.Data's or a host array) and,
    for turn, ``info["target_pos"]``: spin 1 where the hinge velocity <= -15 rad/s, turn 1
    where the tip is inside the target sphere (dist_to_target <= 0); else 0."""
    if self._turn:
      hit = self._parts(data, info)["dist_to_target"][..., 0] <= 0
    else:
      hit = jnp.asarray(data.sensordata)[..., self._hinge_vel] <= -SPIN_VELOCITY
    return hit.astype(jnp.float32)

  # -- rendering -----------------------------------------------------------------------------

  def prepare_render(self, model: mujoco.MjModel, state: State) -> None:
    """Turn: moves the target site to the episode's target (dm_control sets its site_pos)."""
    if self._turn:
      model.site_pos[self._target_site, [0, 2]] = np.asarray(state.info["target_pos"])


def spin() -> Finger:
  """``finger_spin``: dm_control's ``finger.spin()``."""
  return Finger("finger_spin.xml", None)


def turn_easy() -> Finger:
  """``finger_turn_easy``: dm_control's ``finger.turn_easy()`` (target radius 0.07)."""
  return Finger("finger_turn_easy.xml", EASY_TARGET_SIZE)


def turn_hard() -> Finger:
  """``finger_turn_hard``: dm_control's ``finger.turn_hard()`` (target radius 0.03)."""
  return Finger("finger_turn_hard.xml", HARD_TARGET_SIZE)
