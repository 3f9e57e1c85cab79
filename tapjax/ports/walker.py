"""MJX port of DeepMind Control Suite's ``walker_stand``, ``walker_walk`` and ``walker_run``.

A reimplementation of dm_control 1.0.52's ``suite/walker.py`` (Apache-2.0, the dm_control
Authors) on its own model (``xmls/walker.xml``, vendored by
experiments/suite_ports/vendor_planar.py; no task edits the model). It also holds what the
planar hopper shares (``PlanarEnv``: dm_control's ``randomize_limited_and_rotational_joints``
reset and the step), imported by tapjax/ports/hopper.py. What matches dm_control, and how:

- Physics: dm_control's model and options unchanged (timestep 0.0025 s, Euler with implicit
  joint damping, Newton solver, 100 iterations, 50 line-search iterations, tolerance 1e-8,
  pyramidal cones); a control step is 10 substeps (0.025 s); 1000 control steps per episode in
  dm_control (25 s), applied by tapjax's wrapper as a truncation. The port never terminates.
- Actions: the six motors' ctrlrange is [-1, 1], so the trainer's action is dm_control's.
- Observation (24): dm_control's dict flattened in its order: orientations (the xx and xz
  entries of the 7 bodies' xmat, body by body, 14), height (the torso body's world z, xpos,
  1: not its upright cosine), velocity (qvel, 9). From mjx.Data's kinematics.
- Post-step state: dm_control's ``Physics.step`` ends with mj_step1, so kinematics and the
  subtreelinvel sensor are those of the state after the last substep; the base's
  ``physics_step`` recomputes them after ``mjx.step`` (``base.sync_pos_vel``).
- Reward: ``(3 standing + upright) / 4`` with standing the gaussian tolerance of the torso
  height (bounds [1.2, inf), margin 0.6) and upright ``(1 + xmat_zz) / 2``; walk (1 m/s) and run
  (8 m/s) multiply it by ``(5 move + 1) / 6``, move the linear tolerance of the torso subtree's
  x velocity (MJX's subtreelinvel sensor) with margin speed / 2, value 0.5 at the margin.
  ``tapjax.ports.rewards.tolerance`` is dm_control's ``rewards.tolerance``.
- Initial state: dm_control's ``randomize_limited_and_rotational_joints``: every limited hinge
  uniform in its range, the unlimited root hinge (rooty) uniform in [-pi, pi], the root slides
  (unlimited) at qpos0; zero velocity. dm_control does NOT reject penetrating starts for the
  planar walkers (no ``ncon`` loop in ``initialize_episode``; of 4000 of its walker resets,
  1.9 % start with a foot in the floor), so neither does the port: those starts are kept, and
  the first step's contact solve pushes them apart in both. (No rejection bound therefore.)
  The reset computes only the kinematics the observation reads (xmat, xpos; velocities are 0),
  not dm_control's closing ``mj_forward`` (collisions, constraint solve, accelerations): the
  walker's observation reads no acceleration-stage quantity and ``mjx.step`` recomputes all of
  them from qpos/qvel at the next step, so nothing the trainer sees changes, and the reset (which
  tapjax's wrapper computes every env step) costs no collision pass or solve. ``qacc`` and the
  contacts of the reset's ``mjx.Data`` are therefore left at ``make_data``'s zeros; its
  ``qacc_warmstart`` is 0 as in dm_control (mj_forward does not set it). The reset's reward is
  0 (dm_control's first time step has none).
- MJX features: everything these models use is implemented in MJX (capsule-plane and
  capsule-capsule collisions, Newton with implicit damping, joint limits, the subtreelinvel and
  touch sensors); nothing is replaced.

Deviations from dm_control (float32 MJX against float64 C) are measured by
tests/test_port_walker.py, whose docstring gives them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from tapjax.ports.base import XML_DIR, DmControlEnv
from tapjax.ports.rewards import tolerance

CONTROL_TIMESTEP = 0.025  # dm_control's walker _CONTROL_TIMESTEP, s
STAND_HEIGHT = 1.2  # torso height above which the standing reward is 1, m (_STAND_HEIGHT)
WALK_SPEED = 1.0  # m/s (_WALK_SPEED)
RUN_SPEED = 8.0  # m/s (_RUN_SPEED)

_J = mujoco.mjtJoint


class PlanarEnv(DmControlEnv):
  """What dm_control's planar hopper and walker share: the reset of
  ``randomizers.randomize_limited_and_rotational_joints`` and a step of the base's physics, the
  task's observation and reward. A subclass writes ``observation(data)``,
  ``reward_terms(data) -> (reward, metrics)`` and, where its initial observation needs more than
  kinematics, ``initial_data(data)``."""

  def __init__(self, xml_path: Path, control_timestep: float):
    super().__init__(xml_path, control_timestep)
    m = self._mj_model
    if m.nmocap or m.na or m.neq:
      raise NotImplementedError("PlanarEnv: mocap bodies, activations or equalities")
    # randomize_limited_and_rotational_joints, joint by joint: limited hinges and slides
    # uniform in their range, unlimited hinges in [-pi, pi], unlimited slides untouched.
    # Ball and free joints (quaternion draws) do not occur in these models.
    if not np.isin(m.jnt_type, [_J.mjJNT_HINGE, _J.mjJNT_SLIDE]).all():
      raise NotImplementedError("PlanarEnv: only hinge and slide joints are randomised")
    limited = m.jnt_limited.astype(bool)
    hinge = m.jnt_type == _J.mjJNT_HINGE
    drawn = limited | hinge
    low = np.where(limited, m.jnt_range[:, 0], -np.pi)
    high = np.where(limited, m.jnt_range[:, 1], np.pi)
    self._rand_qpos = m.jnt_qposadr[drawn]  # [k]
    self._rand_low = low[drawn].astype(np.float32)  # [k]
    self._rand_high = high[drawn].astype(np.float32)  # [k]

  def random_qpos(self, rng: jax.Array) -> jax.Array:
    """dm_control's ``randomize_limited_and_rotational_joints`` from qpos0 (mj_resetData):
    each drawn joint uniform in [low, high). Returns qpos [nq] float32."""
    u = jax.random.uniform(rng, self._rand_low.shape)
    qpos = jnp.asarray(self._mj_model.qpos0, jnp.float32)
    return qpos.at[self._rand_qpos].set(self._rand_low + u * (self._rand_high - self._rand_low))

  def initial_data(self, data: mjx.Data) -> mjx.Data:
    """What of dm_control's closing ``mj_forward`` the initial observation needs (the
    subclass's docstring says what and why); here the kinematics only."""
    return mjx.kinematics(self.mjx_model, data)

  def reset(self, rng: jax.Array) -> State:
    return self.reset_to(self.random_qpos(rng))

  def reset_to(self, qpos: jax.Array) -> State:
    """The initial state of dm_control's ``initialize_episode`` at ``qpos``, at rest."""
    data = self.initial_data(self.make_data(qpos))
    _, metrics = self.reward_terms(data)
    obs = self.observation(data)
    return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, {})

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    reward, metrics = self.reward_terms(data)
    obs = self.observation(data)
    return State(data, obs, reward, jnp.zeros(()), metrics, state.info)

  def observation(self, data: Any) -> jax.Array:
    raise NotImplementedError

  def reward_terms(self, data: Any) -> tuple[jax.Array, dict[str, jax.Array]]:
    raise NotImplementedError


class Walker(PlanarEnv):
  """dm_control's ``PlanarWalker`` task (stand: move speed 0; walk; run) in MJX."""

  def __init__(self, move_speed: float):
    super().__init__(XML_DIR / "walker.xml", CONTROL_TIMESTEP)
    self._move_speed = move_speed
    m = self._mj_model
    self._torso = m.body("torso").id
    self._subtreelinvel_x = int(m.sensor("torso_subtreelinvel").adr[0])

  def observation(self, data: Any) -> jax.Array:
    """orientations, height, velocity (dm_control's ``get_observation``) from ``data.xmat``
    ([nbody, 3, 3] or [nbody, 9]), ``data.xpos`` and ``data.qvel`` (mjx.Data or host arrays)."""
    xmat = jnp.reshape(jnp.asarray(data.xmat), (-1, 3, 3))
    orientations = xmat[1:, 0][:, jnp.array([0, 2])].reshape(-1)
    height = jnp.asarray(data.xpos)[self._torso, 2][None]
    return jnp.concatenate([orientations, height, jnp.asarray(data.qvel)])

  def reward_terms(self, data: Any) -> tuple[jax.Array, dict[str, jax.Array]]:
    """dm_control's ``PlanarWalker.get_reward`` and its terms, from ``data.xpos``,
    ``data.xmat`` and ``data.sensordata`` (mjx.Data or host arrays)."""
    xmat = jnp.reshape(jnp.asarray(data.xmat), (-1, 3, 3))
    standing = tolerance(
      jnp.asarray(data.xpos)[self._torso, 2],
      bounds=(STAND_HEIGHT, float("inf")),
      margin=STAND_HEIGHT / 2,
    )
    upright = (1 + xmat[self._torso, 2, 2]) / 2
    stand_reward = (3 * standing + upright) / 4
    metrics = {"reward/standing": standing, "reward/upright": upright}
    if self._move_speed == 0:
      return stand_reward, metrics
    move = tolerance(
      jnp.asarray(data.sensordata)[self._subtreelinvel_x],
      bounds=(self._move_speed, float("inf")),
      margin=self._move_speed / 2,
      value_at_margin=0.5,
      sigmoid="linear",
    )
    return stand_reward * (5 * move + 1) / 6, metrics | {"reward/move": move}


def stand() -> Walker:
  """``walker_stand``: dm_control's ``walker.stand()``."""
  return Walker(0.0)


def walk() -> Walker:
  """``walker_walk``: dm_control's ``walker.walk()`` (1 m/s)."""
  return Walker(WALK_SPEED)


def run() -> Walker:
  """``walker_run``: dm_control's ``walker.run()`` (8 m/s)."""
  return Walker(RUN_SPEED)
