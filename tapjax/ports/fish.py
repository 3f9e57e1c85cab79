"""MJX port of DeepMind Control Suite's ``fish_upright`` and ``fish_swim``.

A reimplementation of dm_control 1.0.52's ``suite/fish.py`` (Apache-2.0, the dm_control
Authors) for its two tasks, ``Upright`` and ``Swim``, on its own model (``xmls/fish.xml``,
vendored by experiments/suite_ports/vendor_fish.py). What matches dm_control, and how:

- Model: DeepMind's fish.xml field by field (torso: the invisible 0.0288 kg box
  ``torso_massive``, massless ellipsoid/capsule shells; total mass 0.0345 kg), with one change:
  contype = conaffinity = 0 on every geom. The model disables constraints, so MuJoCo's
  collision stage does nothing (dm_control's fish never has a contact); MJX's collision stage
  ignores that flag and its ``put_model`` refuses the original for the one pair it cannot
  collide (tail2 ellipsoid - torso_massive box). With no pair, MJX collides nothing, as MuJoCo.
  dm_control's native physics on the vendored file is bit-identical to its own (500 random
  steps, the torso half in the ground: ncon 0 throughout; tests/test_port_fish.py).
- Physics: timestep 0.004 s, Euler with implicit joint damping, Newton 100/50, tolerance 1e-8
  (no constraint to solve), gravity and constraints disabled, ``density=5000`` and viscosity 0:
  MuJoCo's inertia-box fluid model (no geom sets ``fluidshape``, so not the ellipsoid model),
  which is how the fish swims: per body, quadratic drag on the equivalent inertia box's faces
  (force ``-rho/2 * A_i |v_i| v_i``, torque ``-rho/64 * r_i (r_j^4 + r_k^4) |w_i| w_i``). MJX
  (impl jax) implements exactly this model in its passive forces (``passive._fluid``), so it is
  MJX's own; the re-synced check measures it against MuJoCo's C. A control step is 10 substeps
  (0.04 s); an episode is 1000 control steps (40 s) in dm_control, applied by tapjax's wrapper
  as a truncation. The port never terminates (``done`` is 0).
- Actions: the 5 position actuators' ctrlrange is [-1, 1], so the trainer's action is the
  command (``ctrl_from_action`` is the identity).
- Observation: dm_control's dict flattened in its order. Upright (21): joint_angles (tail1,
  tail_twist, tail2, finright_roll, finright_pitch, finleft_roll, finleft_pitch), upright
  (torso xmat zz), velocity (all 13 qvel). Swim (24): joint_angles, upright, target (target
  minus mouth, in the mouth geom's frame), velocity. From qpos, qvel, xmat, geom_xpos and
  geom_xmat of ``mjx.Data``: at the post-step state, as dm_control's closing mj_step1 leaves
  them (``base.physics_step`` recomputes kinematics after the substeps). No sensor is observed
  (dm_control's ``torso_velocity`` is not part of either observation).
- Reward (``reward``, also on host arrays): Upright ``tolerance(upright, bounds=(1, 1),
  margin=1)`` (gaussian, 0.1 at the margin); Swim ``(7 * in_target + is_upright) / 8`` with
  ``in_target = tolerance(|mouth_to_target|, bounds=(0, r), margin=2 r)``, r = mouth radius +
  target radius = 0.045, ``is_upright = (upright + 1) / 2``.
- Initial state (``initialize_episode``): root position qpos0 (0, 0, 0.1); orientation a
  normalised 4-D standard Gaussian (uniform on rotations); each of the 7 joints uniform in
  [-0.2, 0.2]; zero velocity. Swim draws the target, which dm_control writes into the model
  (``geom_pos['target']``): x, y uniform in [-0.4, 0.4], z uniform in [0.1, 0.3]. Here it is
  ``State.info["target"]`` (world position; the target is a world-body geom, so its position is
  its geom_pos), read by the observation and reward and drawn by ``prepare_render``. It has no
  physical effect (a world geom without collisions). Upright keeps the XML's target position in
  ``info`` (unobserved) and hides it when rendering, as dm_control does (alpha 0). There are no
  contacts, so there is no penetration rejection.
- Reset cost (tapjax's wrapper computes a reset in every env step): only ``mjx.kinematics``
  at the drawn pose, which is all the initial observation reads, not dm_control's closing
  ``mj_forward`` with actuation disabled: its acceleration-stage quantities (qacc from the
  springs at the drawn joint angles, qfrc_passive, etc.) are read by no observation, and the
  next step's first ``mjx.step`` recomputes everything from qpos/qvel (there is no warm start
  to carry: no constraints). At rest the sensors (velocimeter, gyro) read 0, as ``make_data``
  leaves them; com quantities (subtree_com, cinert, cvel) stay at make_data's zeros.
- Measured against dm_control (experiments/suite_ports/fish_deviation.py, 1000-step random
  episodes of both tasks): MJX lacks nothing this model uses, so every difference is float32
  rounding. The passive force (fluid drag, springs, damping) of ``mjx.forward`` at a random
  moving state equals MuJoCo's to 1.6e-6 relative; one re-synced control step deviates at most
  1.1e-5 rad/s (joint velocities, which reach 12 rad/s), 6.4e-7 rad (joint angles), 3.1e-7
  (upright), 1.9e-7 m (target), 3.4e-7 (reward); a free rollout of 1000 steps (40 s) from
  dm_control's initial state stays within 1.2e-5 of it (no contact makes or breaks, and damping
  and drag make the dynamics contracting).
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
from tapjax.ports.rewards import tolerance

CONTROL_TIMESTEP = 0.04  # dm_control's _CONTROL_TIMESTEP, s
JOINTS = (  # dm_control's _JOINTS, the order of joint_angles
  "tail1",
  "tail_twist",
  "tail2",
  "finright_roll",
  "finright_pitch",
  "finleft_roll",
  "finleft_pitch",
)
JOINT_RANGE = 0.2  # initial joint angles uniform in [-0.2, 0.2]
TARGET_LOW = (-0.4, -0.4, 0.1)  # Swim's target position, uniform in [low, high]
TARGET_HIGH = (0.4, 0.4, 0.3)


class Fish(DmControlEnv):
  """dm_control's fish ``Upright`` (``swim=False``) or ``Swim`` task in MJX."""

  def __init__(self, swim: bool):
    super().__init__(XML_DIR / "fish.xml", CONTROL_TIMESTEP)
    self._swim = swim
    m = self._mj_model
    self._torso_id = m.body("torso").id
    self._mouth_id = m.geom("mouth").id
    self._target_id = m.geom("target").id
    self._joint_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in JOINTS])  # [7]
    self._default_target = m.geom_pos[self._target_id].astype(np.float32)  # [3]
    self._radii = float(m.geom_size[self._mouth_id, 0] + m.geom_size[self._target_id, 0])

  @property
  def swim(self) -> bool:
    return self._swim

  # -- dm_control's task -----------------------------------------------------------------------

  def reset(self, rng: jax.Array) -> State:
    k_quat, k_joints, k_target = jax.random.split(rng, 3)
    quat = jax.random.normal(k_quat, (4,))
    joints = jax.random.uniform(k_joints, (len(JOINTS),), minval=-JOINT_RANGE, maxval=JOINT_RANGE)
    if self._swim:
      target = jax.random.uniform(
        k_target, (3,), minval=jnp.array(TARGET_LOW), maxval=jnp.array(TARGET_HIGH)
      )
    else:
      target = jnp.asarray(self._default_target)
    return self.reset_to(quat / jnp.linalg.norm(quat), joints, target)

  def reset_to(self, quat: jax.Array, joints: jax.Array, target: jax.Array) -> State:
    """The initial state dm_control's ``initialize_episode`` builds for orientation ``quat``
    [4] (unit), joint angles ``joints`` [7] (``JOINTS`` order) and target position [3]."""
    qpos = jnp.asarray(self._mj_model.qpos0, jnp.float32)
    qpos = qpos.at[3:7].set(quat).at[self._joint_qpos].set(joints)
    data = mjx.kinematics(self.mjx_model, self.make_data(qpos))  # see the module docstring
    info = {"target": jnp.asarray(target, jnp.float32)}
    return State(data, self._get_obs(data, info), *self._reward_and_metrics(data, info), info)

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    obs = self._get_obs(data, state.info)
    reward, done, metrics = self._reward_and_metrics(data, state.info)
    return State(data, obs, reward, done, metrics, state.info)

  def _reward_and_metrics(self, data: mjx.Data, info: dict) -> tuple[Any, Any, dict]:
    reward = self.reward(data, info["target"])
    return reward, jnp.zeros(()), {"reward": reward}

  # -- observation and reward, on mjx.Data or host arrays --------------------------------------

  def upright(self, data: Any) -> Any:
    """dm_control's ``Physics.upright``: the torso's z axis' world z (xmat zz)."""
    return data.xmat[self._torso_id].reshape(3, 3)[2, 2]

  def mouth_to_target(self, data: Any, target: Any) -> Any:
    """dm_control's ``Physics.mouth_to_target``: target minus mouth, in the mouth's frame."""
    mouth_mat = data.geom_xmat[self._mouth_id].reshape(3, 3)
    return (target - data.geom_xpos[self._mouth_id]) @ mouth_mat

  def reward(self, data: Any, target: Any) -> Any:
    """dm_control's ``get_reward`` from ``data`` (mjx.Data, or host arrays with xmat,
    geom_xpos and geom_xmat: MuJoCo's flat [n, 9] or [n, 3, 3]) and the target position."""
    upright = self.upright(data)
    if not self._swim:
      return tolerance(upright, bounds=(1.0, 1.0), margin=1.0)
    distance = jnp.linalg.norm(self.mouth_to_target(data, target))
    in_target = tolerance(distance, bounds=(0.0, self._radii), margin=2 * self._radii)
    is_upright = 0.5 * (upright + 1)
    return (7 * in_target + is_upright) / 8

  def observation(self, qpos: Any, qvel: Any, data: Any, target: Any) -> Any:
    """dm_control's flattened observation (host arrays or JAX; ``data`` as for ``reward``)."""
    xp = jnp if isinstance(qpos, jax.Array) else np
    parts = [qpos[self._joint_qpos], xp.reshape(self.upright(data), (1,))]
    if self._swim:
      parts.append(xp.asarray(self.mouth_to_target(data, target)))
    parts.append(qvel)
    return xp.concatenate(parts)

  def _get_obs(self, data: mjx.Data, info: dict) -> jax.Array:
    return self.observation(data.qpos, data.qvel, data, info["target"])

  # -- rendering -------------------------------------------------------------------------------

  def prepare_render(self, model: mujoco.MjModel, state: State) -> None:
    """Swim: the episode's target where dm_control puts it; Upright: the target hidden, as
    dm_control's ``Upright.initialize_episode`` hides it (alpha 0)."""
    if self._swim:
      model.geom_pos[self._target_id] = np.asarray(state.info["target"])
    else:
      model.geom_rgba[self._target_id, 3] = 0


def upright() -> Fish:
  """``fish_upright``: dm_control's ``fish.upright()``."""
  return Fish(swim=False)


def swim() -> Fish:
  """``fish_swim``: dm_control's ``fish.swim()``."""
  return Fish(swim=True)
