"""MJX port of DeepMind Control Suite's ``quadruped_walk`` and ``quadruped_run``.

A reimplementation of dm_control 1.0.52's ``suite/quadruped.py`` (Apache-2.0, the dm_control
Authors) for the ``Move`` tasks, on its own model (``xmls/quadruped_{walk,run}.xml``, vendored by
experiments/quadruped_port/vendor_xml.py). What matches dm_control, and how:

- Physics: dm_control's model and options unchanged (timestep 0.005 s, Newton solver, 100
  iterations, 50 line-search iterations, tolerance 1e-8, Euler with implicit damping); a
  control step is 4 substeps (0.02 s); 1000 control steps per episode in dm_control (20 s),
  applied by tapjax's wrapper as a truncation. The port never terminates (``done`` is 0).
- Actions: the trainer's ``[-1, 1]`` is mapped affinely onto each actuator's ctrlrange
  (yaw [-1, 1], lift [-1, 1.1], extend [-0.8, 0.8]), which is dm_control's action spec.
- Observation (78): dm_control's dict flattened in its order: egocentric_state (16 hinge
  angles, 16 hinge velocities, 12 actuator activations), torso_velocity (velocimeter, 3),
  torso_upright (1), imu (accelerometer 3 then gyro 3, model order), force_torque (arcsinh of
  the 4 toe force then the 4 toe torque sensors, 24). All from MJX's own sensors.
- Post-step state: dm_control's ``Physics.step`` is mj_step2, (n - 1) mj_step, mj_step1, so
  position and velocity quantities (xmat, velocimeter, gyro) are those of the state after the
  last substep, while acceleration sensors (accelerometer, force, torque) keep the values of
  the last substep's mj_step2, i.e. of the state before its integration. ``mjx.step`` is
  forward-then-integrate: its acceleration sensors are already dm_control's, its position and
  velocity quantities are one substep stale. So after the substeps this port recomputes
  kinematics, com, com velocities and the position/velocity sensors (``base.sync_pos_vel``), and
  keeps the acceleration sensors as they are.
- Reward: upright tolerance times move-speed tolerance (walk 0.5 m/s, run 5 m/s) with
  ``tapjax.ports.rewards.tolerance``, dm_control's ``rewards.tolerance`` in JAX.
- Initial state: a uniformly random orientation (a normalised 4-D Gaussian, as dm_control
  draws it), hinges at the reference pose (qpos0), zero velocity and activation, at the lowest
  height on dm_control's 1 cm grid at which nothing touches (``_find_non_contacting_height``
  raises z by 0.01 from 0 until ncon == 0). Instead of its loop of collision passes this port
  computes the height in closed form (``nonpenetrating_height``), and the free-fall
  accelerations of dm_control's closing ``mj_forward`` too (``reset_to_orientation``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from tapjax.ports.base import XML_DIR, DmControlEnv, quat_to_mat, sensor_columns, sync_pos_vel
from tapjax.ports.rewards import tolerance

WALK_SPEED = 0.5  # m/s above which the move reward is 1 (dm_control's _WALK_SPEED)
RUN_SPEED = 5.0  # dm_control's _RUN_SPEED
HEIGHT_GRID = 0.01  # dm_control's search step for a non-contacting height, m
CONTROL_TIMESTEP = 0.02  # dm_control's _CONTROL_TIMESTEP, s

_T = mujoco.mjtSensor


class Quadruped(DmControlEnv):
  """dm_control's quadruped ``Move`` task (walk or run) in MJX."""

  def __init__(self, desired_speed: float, xml_name: str):
    super().__init__(XML_DIR / xml_name, CONTROL_TIMESTEP)
    self._desired_speed = desired_speed
    self._post_init()

  def _post_init(self) -> None:
    m = self._mj_model
    self._torso_id = m.body("torso").id
    hinges = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    self._hinge_qpos = m.jnt_qposadr[hinges]  # [16]
    self._hinge_qvel = m.jnt_dofadr[hinges]  # [16]
    self._velocimeter = sensor_columns(m, _T.mjSENS_VELOCIMETER)  # [3]
    self._imu = sensor_columns(m, _T.mjSENS_GYRO, _T.mjSENS_ACCELEROMETER)  # [6]
    self._force_torque = sensor_columns(m, _T.mjSENS_FORCE, _T.mjSENS_TORQUE)  # [24]
    self._init_height_geometry()

  def _init_height_geometry(self) -> None:
    """Each floor-colliding geom's frame in the root body's frame at the reference pose."""
    m = self._mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[:7] = 0, 0, 0, 1, 0, 0, 0  # root at the origin, identity orientation
    mujoco.mj_kinematics(m, d)
    floor = m.geom("floor").id
    collides = (m.geom_contype & m.geom_conaffinity[floor]) | (
      m.geom_contype[floor] & m.geom_conaffinity
    )
    geoms = np.flatnonzero((collides != 0) & (np.arange(m.ngeom) != floor))
    supported = {
      mujoco.mjtGeom.mjGEOM_SPHERE,
      mujoco.mjtGeom.mjGEOM_CAPSULE,
      mujoco.mjtGeom.mjGEOM_ELLIPSOID,
      mujoco.mjtGeom.mjGEOM_CYLINDER,
      mujoco.mjtGeom.mjGEOM_BOX,
    }
    if not set(m.geom_type[geoms]) <= {int(t) for t in supported}:
      raise NotImplementedError("nonpenetrating_height: a geom type without a support function")
    self._geom_type = m.geom_type[geoms]  # [G], static
    self._geom_pos = d.geom_xpos[geoms].astype(np.float32)  # [G, 3]
    self._geom_mat = d.geom_xmat[geoms].reshape(-1, 3, 3).astype(np.float32)  # [G, 3, 3]
    self._geom_size = m.geom_size[geoms].astype(np.float32)  # [G, 3]
    # ncon counts every contact within the margin, also those the gap leaves inactive.
    margin = np.maximum(m.geom_margin[geoms], m.geom_margin[floor])
    self._geom_margin = margin.astype(np.float32)  # [G]

  def nonpenetrating_height(self, quat: jax.Array) -> jax.Array:
    """dm_control's ``_find_non_contacting_height`` for orientation ``quat`` [4], in closed form.

    The floor is a plane at z = 0 and the legs sit at the reference pose, so geom g at root
    height z is at distance ``z - e_g(R)`` from the floor, where ``e_g`` is how far the geom
    reaches below the root along -z: its centre's depth plus its support function along -z
    (sphere r; capsule |a_z| h + r; ellipsoid |diag(s) R_g^T e_z|; cylinder |a_z| h +
    r sqrt(1 - a_z^2); box sum |R_g^T e_z| s, with a the geom's axis). MuJoCo makes a contact
    where the distance is at most the margin (``dist > margin`` means none), so the search's
    answer is the first grid point k * 0.01 above ``max_g (e_g + margin_g)``. Contacts
    between the robot's own geoms do not change with z: at the reference pose there are
    none (tests/test_ports.py checks ncon == 0 at this height, against dm_control's search).
    Returns z [] float32.
    """
    rot = quat_to_mat(quat)
    centre_z = self._geom_pos @ rot[2]  # [G] world z of each geom centre, root at z = 0
    axes_z = jnp.einsum("j,gjk->gk", rot[2], self._geom_mat)  # [G, 3] z of each geom axis
    r, h = self._geom_size[:, 0], self._geom_size[:, 1]
    a_z = jnp.abs(axes_z[:, 2])
    reach = {
      mujoco.mjtGeom.mjGEOM_SPHERE: r,
      mujoco.mjtGeom.mjGEOM_CAPSULE: a_z * h + r,
      mujoco.mjtGeom.mjGEOM_ELLIPSOID: jnp.linalg.norm(axes_z * self._geom_size, axis=-1),
      mujoco.mjtGeom.mjGEOM_CYLINDER: a_z * h + r * jnp.sqrt(jnp.maximum(1 - a_z**2, 0)),
      mujoco.mjtGeom.mjGEOM_BOX: jnp.sum(jnp.abs(axes_z) * self._geom_size, axis=-1),
    }
    support = jnp.zeros_like(r)
    for geom_type, value in reach.items():
      support = jnp.where(self._geom_type == int(geom_type), value, support)
    need = jnp.max(support - centre_z + self._geom_margin)  # no contact iff z > need
    steps = jnp.maximum(jnp.floor(need / HEIGHT_GRID) + 1, 0)
    return steps * HEIGHT_GRID

  def reset(self, rng: jax.Array) -> State:
    quat = jax.random.normal(rng, (4,))
    return self.reset_to_orientation(quat / jnp.linalg.norm(quat))

  def reset_to_orientation(self, quat: jax.Array) -> State:
    """The initial state dm_control's ``Move.initialize_episode`` builds for ``quat`` [4]."""
    qpos = jnp.asarray(self._mj_model.qpos0, jnp.float32)
    qpos = qpos.at[2].set(self.nonpenetrating_height(quat)).at[3:7].set(quat)
    data = self.make_data(qpos)
    # dm_control ends its reset with mj_forward, actuation disabled (Physics.after_reset). Here
    # that state is at rest, in the air (nothing within the margin of anything), with no
    # constraint violated (hinges at 0 inside their limits, tendon couplings at length 0):
    # every body falls freely at g, so qacc is g on the root's linear dofs and 0 elsewhere,
    # the accelerometer (a - g) and the toe force/torque sensors read 0, as make_data left
    # them. Positions and the velocity sensors (0 at rest) are computed; skipping the collision
    # pass and the constraint solve saves their compilation and run in every env step
    # (tapjax draws a fresh reset each step). tests/test_ports.py checks the observation
    # against dm_control's.
    data = sync_pos_vel(self.mjx_model, data)
    data = data.replace(qacc=data.qacc.at[:3].set(self.mjx_model.opt.gravity))
    up, move = self.reward_terms(data)
    metrics = {"reward/upright": up, "reward/move": move}
    return State(data, self._get_obs(data), jnp.zeros(()), jnp.zeros(()), metrics, {})

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    up, move = self.reward_terms(data)
    metrics = {"reward/upright": up, "reward/move": move}
    obs = self._get_obs(data)
    return State(data, obs, up * move, jnp.zeros(()), metrics, state.info)

  def _get_obs(self, data: mjx.Data) -> jax.Array:
    return jnp.concatenate(
      [
        data.qpos[self._hinge_qpos],
        data.qvel[self._hinge_qvel],
        data.act,
        data.sensordata[self._velocimeter],
        data.xmat[self._torso_id, 2, 2][None],
        data.sensordata[self._imu],
        jnp.arcsinh(data.sensordata[self._force_torque]),
      ]
    )

  def reward_terms(self, data: Any) -> tuple[jax.Array, jax.Array]:
    """dm_control's ``_upright_reward`` (deviation 0) and ``Move``'s move reward, whose
    product is the reward, from ``data.xmat`` and ``data.sensordata`` (of mjx.Data or host
    arrays)."""
    upright = tolerance(
      data.xmat[self._torso_id, 2, 2],
      bounds=(1.0, float("inf")),
      sigmoid="linear",
      margin=2.0,
      value_at_margin=0,
    )
    move = tolerance(
      data.sensordata[self._velocimeter[0]],
      bounds=(self._desired_speed, float("inf")),
      margin=self._desired_speed,
      value_at_margin=0.5,
      sigmoid="linear",
    )
    return upright, move


def walk() -> Quadruped:
  """``quadruped_walk``: dm_control's ``quadruped.walk()`` (floor 10 m, 0.5 m/s)."""
  return Quadruped(WALK_SPEED, "quadruped_walk.xml")


def run() -> Quadruped:
  """``quadruped_run``: dm_control's ``quadruped.run()`` (floor 100 m, 5 m/s)."""
  return Quadruped(RUN_SPEED, "quadruped_run.xml")
