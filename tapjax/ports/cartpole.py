"""MJX port of DeepMind Control Suite's cartpole: ``balance``, ``balance_sparse``, ``swingup``
and ``swingup_sparse``.

A reimplementation of dm_control 1.0.52's ``suite/cartpole.py`` (Apache-2.0, the dm_control
Authors) for its single-pole tasks (``num_poles=1``; ``two_poles``/``three_poles`` are not
ported), on its own model (``xmls/cartpole.xml``, vendored by
experiments/suite_ports/vendor_cartpole.py). What matches dm_control, and how:

- Physics: dm_control's model and options (timestep 0.01 s, RK4, contacts disabled, Newton,
  100 iterations, 50 line-search iterations, tolerance 1e-8); ``mj_model`` is DeepMind's
  model unchanged (tests/test_port_cartpole.py compares it field by field). One change, on the
  MJX copy only: MJX refuses the model's ``energy`` enable flag (``mjx.put_model`` raises
  ``NotImplementedError``), so it is cleared there. The flag only makes MuJoCo fill
  ``data.energy``, which no cartpole task reads and nothing in the dynamics uses (the test
  steps native MuJoCo with and without it, across a slider-limit hit: bit-identical).
- Integrator: ``mjx.step`` (impl jax) integrates this model with its RK4 (``rungekutta4``:
  the classic 4-stage tableau, one ``forward`` per stage, the solver warm-started from
  ``qacc_warmstart`` in each, which is then set to the last stage's ``qacc``, as MuJoCo's
  ``mj_RungeKutta``/``mj_advance``). MuJoCo's RK4 skips sensors in its inner stages; this
  model has none. Playground's port integrates with Euler: from dm_control's states one Euler
  step is up to 2.7e-3 m/s (cart) and 1.2e-2 rad/s (pole) off in velocity, 0.25 and 0.35 at
  a slider limit (experiments/suite_ports/cartpole_deviation.py), far above the re-synced
  tolerances here.
- Control step: 1 substep (dm_control's ``control.Environment`` default ``n_sub_steps=1``),
  0.01 s; 1000 steps per episode (dm_control's 10 s), applied by tapjax's wrapper as a
  truncation. The port never terminates (``done`` is 0).
- Post-step state: dm_control's ``Physics.step`` with RK4 is ``mj_step`` then ``mj_step1``, so
  ``xmat`` (the observation's pole angle) is at the post-step qpos; ``base.physics_step``
  (``mjx.step`` then ``sync_pos_vel``) is the same. Without the sync, MJX's xmat would be that
  of the last RK4 stage's positions, about 1e-5 off in cos/sin (1.6e-3 at a slider limit); the
  test checks xmat against the returned angle to 1e-6.
- Actions: the trainer's ``[-1, 1]`` is the ctrlrange itself ([-1, 1], gear 10), passed on
  unclipped as dm_control passes its action to ``data.ctrl`` (MuJoCo and MJX clamp the force,
  the reward reads the command).
- Observation (5): dm_control's ``position`` (cart position ``qpos[0]``, the pole body's
  ``xmat`` zz then xz, i.e. cos and sin of the pole angle) then ``velocity`` (``qvel``, 2),
  read from ``mjx.Data`` (the model has no sensors).
- Reward: dm_control's ``_get_reward`` with ``tapjax.ports.rewards.tolerance``. Smooth:
  ``(cos + 1) / 2`` x ``(1 + tolerance(x, margin=2)) / 2`` x ``(4 + tolerance(ctrl, margin=1,
  value_at_margin=0, quadratic)) / 5`` x ``(1 + tolerance(pole angular velocity, margin=5)) /
  2``. Sparse: ``tolerance(x, (-0.25, 0.25)) * tolerance(cos, (0.995, 1))``. ``reward_terms``
  also takes host arrays (tests check all four tasks on dm_control's states).
- Initial state (``initialize_episode``): balance: slider ~ U(-0.1, 0.1), hinge ~
  U(-0.034, 0.034); swingup: slider ~ 0.01 N(0, 1), hinge ~ pi + 0.01 N(0, 1); both: qvel ~
  0.01 N(0, 1) per dof. The same distributions with JAX's PRNG (not the same draws). No
  rejection: the model has no contacts. dm_control then runs ``mj_forward`` with actuation
  disabled (``Physics.after_reset``); the port computes only kinematics (``xmat`` for the
  observation). Skipped, because nothing reads them before the next step's ``mjx.step``
  recomputes them from qpos/qvel: com quantities, the slider-limit constraint and ``qacc``
  (``qacc_warmstart`` is 0 in both, as mj_resetData leaves it). Reset runs in every env step
  (tapjax's wrapper draws a fresh one each step), so this keeps it to one kinematics pass.
- Float32 (MJX) against float64 (native MuJoCo), one control step from dm_control's exact
  state (experiments/suite_ports/cartpole_deviation.py; tolerances in
  tests/test_port_cartpole.py): cart position 1.2e-7, pole cos/sin up to 2.9e-6 (half an ulp
  of the float32 hinge angle, which grows without bound as the pole spins; 4.5e-7 while
  |angle| < 8 rad), cart velocity 4.6e-7, pole velocity 9e-7, reward 7e-7.
- Where MJX deviates: while the slider's limit constraint acts (the only constraint; solref
  0.08), MJX's float32 Newton solver stops after one iteration in some RK4 stages where
  MuJoCo's takes two (the second's cost decrease, about 1e-6, is below float32's resolution
  of the cost, so MJX's improvement test ends the loop). The stage's cart acceleration and
  limit force are right; its pole acceleration is up to about 0.04 rad/s^2 off, so one step's
  pole velocity is off by 6e-5 (impact at 1 m/s) to 6.5e-4 rad/s (6 m/s), the reward by up to
  4.5e-5. MJX in float64 matches C there (stage accelerations to 1e-8); the nearest in
  float32 is MJX's solver as it is, with dm_control's options, and that is what the port uses.
- Speed: RK4 is four ``forward`` passes per step, each with dm_control's Newton solve (up to
  100 iterations, 50 line-search) for the slider-limit row, where Playground's cartpole takes
  one Euler pass and one iteration. 10 envs, 1000 steps in a ``lax.scan``, interleaved with
  Playground's port on this 2-core CPU at load 8-10: 3.9k-4.8k env steps/s, 0.20-0.25x
  Playground's 19k-23k (``tapjax.bench.suite_physics``, three runs). Most of it is MJX's
  solver loops, run in every stage although the limit is rarely active: the same RK4 step
  without the limit row ran about 7x faster, with 1 iteration about 3x (not dm_control's
  task, measured only to locate the cost).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from tapjax.ports.base import XML_DIR, DmControlEnv
from tapjax.ports.rewards import tolerance

CONTROL_TIMESTEP = 0.01  # = the physics timestep: dm_control's n_sub_steps defaults to 1
CART_RANGE = (-0.25, 0.25)  # dm_control's Balance._CART_RANGE
ANGLE_COSINE_RANGE = (0.995, 1.0)  # dm_control's Balance._ANGLE_COSINE_RANGE
BALANCE_SLIDER = 0.1  # balance: slider ~ U(-0.1, 0.1)
BALANCE_HINGE = 0.034  # balance: hinge ~ U(-0.034, 0.034)
SWINGUP_STD = 0.01  # swingup: slider ~ 0.01 N, hinge ~ pi + 0.01 N
VELOCITY_STD = 0.01  # both: qvel ~ 0.01 N

_ENERGY = int(mujoco.mjtEnableBit.mjENBL_ENERGY)


class Cartpole(DmControlEnv):
  """dm_control's single-pole cartpole ``Balance`` task (balance or swing-up start, smooth or
  sparse reward) in MJX."""

  def __init__(self, swing_up: bool, sparse: bool):
    self._swing_up = swing_up
    self._sparse = sparse
    super().__init__(XML_DIR / "cartpole.xml", CONTROL_TIMESTEP)
    m = self._mj_model
    if m.nq != 2 or m.nv != 2 or m.nu != 1:
      raise ValueError("the cartpole port is for dm_control's single-pole model")
    self._slider = int(m.jnt_qposadr[m.joint("slider").id])
    self._hinge_dof = int(m.jnt_dofadr[m.joint("hinge_1").id])
    self._pole = m.body("pole_1").id

  def place(self, device: jax.Device | None) -> None:
    """``base.DmControlEnv.place`` with the energy flag cleared on the MJX copy only (MJX
    refuses it; it does not enter the dynamics). ``mj_model`` keeps DeepMind's flags."""
    flags = self._mj_model.opt.enableflags
    self._mj_model.opt.enableflags = flags & ~_ENERGY
    try:
      super().place(device)
    finally:
      self._mj_model.opt.enableflags = flags

  @property
  def swing_up(self) -> bool:
    return self._swing_up

  @property
  def sparse(self) -> bool:
    return self._sparse

  # -- dm_control's Balance task ---------------------------------------------------------------

  def initial_qpos_qvel(self, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """dm_control's ``initialize_episode`` draws: qpos [2], qvel [2] (float32)."""
    k_pos, k_vel = jax.random.split(rng)
    if self._swing_up:
      qpos = jnp.array([0.0, jnp.pi]) + SWINGUP_STD * jax.random.normal(k_pos, (2,))
    else:
      bound = jnp.array([BALANCE_SLIDER, BALANCE_HINGE])
      qpos = jax.random.uniform(k_pos, (2,), minval=-bound, maxval=bound)
    qvel = VELOCITY_STD * jax.random.normal(k_vel, (2,))
    return qpos, qvel

  def reset(self, rng: jax.Array) -> State:
    qpos, qvel = self.initial_qpos_qvel(rng)
    data = mjx.kinematics(self.mjx_model, self.make_data(qpos, qvel))
    terms = self.reward_terms(data)  # ctrl is 0, as after dm_control's mj_resetData
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    return State(data, self.get_obs(data), jnp.zeros(()), jnp.zeros(()), metrics, {})

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    terms = self.reward_terms(data)
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    reward = jnp.prod(jnp.stack(list(terms.values())), axis=0)
    return State(data, self.get_obs(data), reward, jnp.zeros(()), metrics, state.info)

  def get_obs(self, data: Any) -> jax.Array:
    """dm_control's observation, flattened: cart position, pole xmat zz and xz, qvel [..., 5].
    From ``mjx.Data`` or host arrays (``qpos``, ``qvel``, ``xmat`` [..., nbody, 3, 3]; leading
    axes, e.g. the steps of a dm_control episode, are kept)."""
    xmat = jnp.asarray(data.xmat)[..., self._pole, :, :]
    qpos = jnp.asarray(data.qpos)
    return jnp.concatenate(
      [
        qpos[..., self._slider : self._slider + 1],
        xmat[..., 2, 2:3],
        xmat[..., 0, 2:3],
        jnp.asarray(data.qvel),
      ],
      axis=-1,
    )

  def reward_terms(self, data: Any) -> dict[str, jax.Array]:
    """dm_control's ``Balance._get_reward`` as factors whose product is the reward, from
    ``data.qpos``, ``data.qvel``, ``data.xmat`` [..., nbody, 3, 3] and ``data.ctrl`` (of
    mjx.Data or host arrays, with any leading axes)."""
    cart = jnp.asarray(data.qpos)[..., self._slider]
    cosine = jnp.asarray(data.xmat)[..., self._pole, 2, 2]
    if self._sparse:
      return {
        "cart_in_bounds": tolerance(cart, CART_RANGE),
        "angle_in_bounds": tolerance(cosine, ANGLE_COSINE_RANGE),
      }
    ctrl = jnp.asarray(data.ctrl)[..., 0]
    small_control = tolerance(ctrl, margin=1, value_at_margin=0, sigmoid="quadratic")
    small_velocity = tolerance(jnp.asarray(data.qvel)[..., self._hinge_dof], margin=5)
    return {
      "upright": (cosine + 1) / 2,
      "centered": (1 + tolerance(cart, margin=2)) / 2,
      "small_control": (4 + small_control) / 5,
      "small_velocity": (1 + small_velocity) / 2,
    }

  def reward(self, data: Any) -> jax.Array:
    """dm_control's reward (the product of ``reward_terms``)."""
    return jnp.prod(jnp.stack(list(self.reward_terms(data).values())), axis=0)


def host_data(physics: Any) -> SimpleNamespace:
  """The fields ``get_obs`` and ``reward_terms`` read, copied from a dm_control physics
  (tests; ``xmat`` reshaped to [nbody, 3, 3] as in mjx.Data)."""
  d = physics.data
  return SimpleNamespace(
    qpos=np.array(d.qpos),
    qvel=np.array(d.qvel),
    ctrl=np.array(d.ctrl),
    xmat=np.array(d.xmat).reshape(-1, 3, 3),
  )


def balance() -> Cartpole:
  """``cartpole_balance``: dm_control's ``cartpole.balance()``."""
  return Cartpole(swing_up=False, sparse=False)


def balance_sparse() -> Cartpole:
  """``cartpole_balance_sparse``: dm_control's ``cartpole.balance_sparse()``."""
  return Cartpole(swing_up=False, sparse=True)


def swingup() -> Cartpole:
  """``cartpole_swingup``: dm_control's ``cartpole.swingup()``."""
  return Cartpole(swing_up=True, sparse=False)


def swingup_sparse() -> Cartpole:
  """``cartpole_swingup_sparse``: dm_control's ``cartpole.swingup_sparse()``."""
  return Cartpole(swing_up=True, sparse=True)
