"""MJX port of DeepMind Control Suite's ``hopper_stand`` and ``hopper_hop``.

A reimplementation of dm_control 1.0.52's ``suite/hopper.py`` (Apache-2.0, the dm_control
Authors) on its own model (``xmls/hopper.xml``, vendored by
experiments/suite_ports/vendor_planar.py; neither task edits the model). The reset and the step
are the planar walkers' (``tapjax.ports.walker.PlanarEnv``). What matches dm_control, and how:

- Physics: dm_control's model and options unchanged (timestep 0.005 s, Euler with implicit
  joint damping, Newton solver, 100 iterations, 50 line-search iterations, tolerance 1e-8,
  pyramidal cones; the robot's capsules collide with each other and the floor); a control step
  is 4 substeps (0.02 s); 1000 control steps per episode in dm_control (20 s), applied by
  tapjax's wrapper as a truncation. The port never terminates.
- Actions: the four motors' ctrlrange is [-1, 1], so the trainer's action is dm_control's.
- Observation (15): dm_control's dict flattened in its order: position (qpos without rootx, 6),
  velocity (qvel, 7), touch (log1p of the touch_toe then the touch_heel sensor, 2). The touch
  sensors are MJX's own (``mjx.sensor_acc``: the normal forces of the active contacts of the
  foot whose force ray from the contact point hits the site's sphere, as MuJoCo's mj_sensorAcc;
  checked against dm_control's by the tests, re-synced and at reset). MJX's capsule-capsule
  collision makes one contact, as MuJoCo's did in every pair over 1000 dm_control steps.
- Post-step state: dm_control's ``Physics.step`` is mj_step2, (n - 1) mj_step, mj_step1, so
  kinematics and the subtreelinvel sensor are at the state after the last substep while the
  touch sensors keep the last substep's mj_step2 values (contact forces of the state before its
  integration). ``mjx.step`` is forward then integrate: its touch values are already
  dm_control's; the base's ``physics_step`` recomputes the position/velocity quantities
  (``base.sync_pos_vel``) and leaves touch as it is.
- Reward: standing is 1 where the torso's centre of mass is 0.6 to 2 m above the foot's (xipos z
  difference, ``tolerance`` with margin 0: an indicator); hop multiplies it by the linear
  tolerance of the torso subtree's x velocity (subtreelinvel sensor; bounds [2, inf), margin 1,
  value 0.5 at the margin); stand by ``(small_control + 4) / 5``, small_control the mean over the
  4 motors of the quadratic tolerance of ``ctrl`` (bounds [0, 0], margin 1, value 0 at the
  margin). ``tapjax.ports.rewards.tolerance`` is dm_control's ``rewards.tolerance``.
- Initial state: dm_control's ``randomize_limited_and_rotational_joints`` (``PlanarEnv``): the
  four limited hinges uniform in their ranges, rooty uniform in [-pi, pi], rootx and rootz at 0
  (the torso 1 m up); zero velocity. No penetration rejection, as in dm_control, which has none
  here: of 4000 of its resets 14.2 % start with a self-contact (thigh or calf in the torso or
  nose) and 0.12 % with the toe in the floor (the ankle is up to 0.9 m below the torso and the
  foot tilts 45 deg); the first step's contact solve pushes them apart in both.
- The reset's closing ``mj_forward`` (actuation disabled, ``base.after_reset``) is computed in
  full, collisions and constraint solve included: the touch observation reads contact forces,
  and the resets with the toe in the floor start with touch_toe > 0 (log1p up to 6.2;
  tests/test_port_hopper.py checks two such resets of the port against dm_control). It is the
  expensive part of the reset, which tapjax's wrapper computes every env step: measured
  interleaved (10 envs, this 2-core machine at load ~8), the wrapper's step ran at 267-277
  env-steps/s with it and 357-410 with kinematics only (``mjx.kinematics``, which would read
  touch 0 at those 0.12 % of starts and change nothing else), and compiled ~40 s slower.
  A cheaper exact variant was looked for and not found: the floor can be reached at reset (a
  forward without the floor's collision pairs would be 334 env-steps/s but wrong there), and
  under ``vmap`` a ``cond`` on "any contact" computes both branches.

Deviations from dm_control (float32 MJX against float64 C) are measured by
tests/test_port_hopper.py, whose docstring gives them.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from mujoco import mjx

from tapjax.ports.base import XML_DIR
from tapjax.ports.rewards import tolerance
from tapjax.ports.walker import PlanarEnv

CONTROL_TIMESTEP = 0.02  # dm_control's hopper _CONTROL_TIMESTEP, s
STAND_HEIGHT = 0.6  # torso-over-foot height above which standing is 1, m (_STAND_HEIGHT)
MAX_HEIGHT = 2.0  # upper bound of standing's tolerance, m
HOP_SPEED = 2.0  # m/s above which the hop reward is 1 (_HOP_SPEED)


class Hopper(PlanarEnv):
  """dm_control's ``Hopper`` task (stand, or hop with ``hopping``) in MJX."""

  def __init__(self, hopping: bool):
    super().__init__(XML_DIR / "hopper.xml", CONTROL_TIMESTEP)
    self._hopping = hopping
    m = self._mj_model
    self._torso = m.body("torso").id
    self._foot = m.body("foot").id
    self._subtreelinvel_x = int(m.sensor("torso_subtreelinvel").adr[0])
    self._touch = jnp.array([m.sensor("touch_toe").adr[0], m.sensor("touch_heel").adr[0]])

  def initial_data(self, data: mjx.Data) -> mjx.Data:
    """dm_control's ``Physics.after_reset`` in full (mj_forward, actuation disabled), for the
    touch sensors of a start with the foot pressed into the robot."""
    return self.after_reset(data)

  def observation(self, data: Any) -> jax.Array:
    """position, velocity, touch (dm_control's ``get_observation``) from ``data.qpos``,
    ``data.qvel`` and ``data.sensordata`` (mjx.Data or host arrays)."""
    qpos, qvel = jnp.asarray(data.qpos), jnp.asarray(data.qvel)
    touch = jnp.log1p(jnp.asarray(data.sensordata)[self._touch])
    return jnp.concatenate([qpos[1:], qvel, touch])

  def reward_terms(self, data: Any) -> tuple[jax.Array, dict[str, jax.Array]]:
    """dm_control's ``Hopper.get_reward`` and its terms, from ``data.xipos``,
    ``data.sensordata`` and ``data.ctrl`` (mjx.Data or host arrays)."""
    xipos = jnp.asarray(data.xipos)
    height = xipos[self._torso, 2] - xipos[self._foot, 2]
    standing = tolerance(height, (STAND_HEIGHT, MAX_HEIGHT))
    if self._hopping:
      hopping = tolerance(
        jnp.asarray(data.sensordata)[self._subtreelinvel_x],
        bounds=(HOP_SPEED, float("inf")),
        margin=HOP_SPEED / 2,
        value_at_margin=0.5,
        sigmoid="linear",
      )
      return standing * hopping, {"reward/standing": standing, "reward/hopping": hopping}
    small_control = tolerance(
      jnp.asarray(data.ctrl), margin=1, value_at_margin=0, sigmoid="quadratic"
    ).mean()
    small_control = (small_control + 4) / 5
    metrics = {"reward/standing": standing, "reward/small_control": small_control}
    return standing * small_control, metrics


def stand() -> Hopper:
  """``hopper_stand``: dm_control's ``hopper.stand()``."""
  return Hopper(hopping=False)


def hop() -> Hopper:
  """``hopper_hop``: dm_control's ``hopper.hop()`` (2 m/s)."""
  return Hopper(hopping=True)
