"""The base of tapjax's MJX Control Suite: a dm_control task as a brax ``envs.Env`` on MJX.

Why brax's ``Env`` and not Playground's ``MjxEnv``: Playground's JAX line ends with 0.2
(Playground 1.0 is a PyTorch rewrite), while brax is maintained, is one of tapjax's declared
dependencies, and its ``Env``/``State`` are the interface brax's own trainers and wrappers
(``brax.envs.wrappers``, ``brax.training``) speak, so a tapjax task can also be trained by
them. brax's ``PipelineEnv`` is not used: its mjx pipeline steps with ``mjx.step`` only, which
leaves positions and sensors one substep stale (dm_control's step ends with mj_step1, see
``physics_step``), and it builds its model through brax's own MJCF loader, where these tasks
need DeepMind's model byte for byte. What this module adds is small: the model, dm_control's
control step, its post-reset ``mj_forward``, the action map and rendering.

A task subclasses ``DmControlEnv`` and writes ``reset`` and ``step`` in dm_control's terms
(``initialize_episode``, ``get_observation``, ``get_reward``), one module per dm_control
environment (tapjax/ports/<env>.py), each registered in ``tapjax.ports.PORTS``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

XML_DIR = Path(__file__).parent / "xmls"


def sync_pos_vel(m: mjx.Model, d: mjx.Data) -> mjx.Data:
  """What dm_control's closing mj_step1 leaves current and ``mjx.step`` leaves stale.

  Kinematics (xpos, xmat, site and geom frames), com quantities, body velocities and the
  position and velocity sensors at the post-step qpos/qvel. Contacts, constraint forces and
  acceleration-stage sensors (touch, accelerometer, force, torque) are not recomputed:
  dm_control's observation reads those of the last mj_step2, which is what ``mjx.step`` left.
  """
  d = mjx.kinematics(m, d)
  d = mjx.com_pos(m, d)
  d = mjx.com_vel(m, d)
  d = mjx.sensor_pos(m, d)
  return mjx.sensor_vel(m, d)


def quat_to_mat(quat: jax.Array) -> jax.Array:
  """Rotation matrix [3, 3] of a (w, x, y, z) quaternion, normalised first (as MuJoCo does)."""
  w, x, y, z = quat / jnp.linalg.norm(quat)
  return jnp.array(
    [
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
  )


def sensor_columns(m: mujoco.MjModel, *types: mujoco.mjtSensor) -> np.ndarray:
  """sensordata columns of every sensor of ``types``, in model order (dm_control selects sensors
  by type with ``np.isin``, so they come in model order)."""
  ids = np.flatnonzero(np.isin(m.sensor_type, [int(t) for t in types]))
  if not len(ids):
    return np.zeros((0,), np.int64)
  return np.concatenate([m.sensor_adr[i] + np.arange(m.sensor_dim[i]) for i in ids])


class DmControlEnv(Env):
  """One dm_control task on MJX (``impl="jax"``): brax's ``Env`` with dm_control's step.

  ``State.pipeline_state`` is the ``mjx.Data``; ``info`` holds what a task draws per episode
  (a target, say); ``done`` is always 0 (the Control Suite has no terminal states: its time
  limit is applied by ``tapjax.envs.make_env`` as a truncation).
  """

  def __init__(self, xml_path: Path, control_timestep: float):
    self._xml_path = Path(xml_path)
    self._mj_model = mujoco.MjModel.from_xml_path(self._xml_path.as_posix())
    self.place(None)
    ratio = control_timestep / self._mj_model.opt.timestep
    n_sub_steps = round(ratio)
    if abs(ratio - n_sub_steps) > 1e-6:  # dm_control's control.Environment refuses this too
      raise ValueError(
        f"control timestep {control_timestep} is not a multiple of the physics timestep "
        f"{self._mj_model.opt.timestep}"
      )
    self._control_timestep = control_timestep
    self._n_sub_steps = n_sub_steps
    self._ctrl_low, self._ctrl_high = self._mj_model.actuator_ctrlrange.T.astype(np.float32)

  def place(self, device: jax.Device | None) -> None:
    """Puts the MJX model on ``device`` (None: JAX's default device). In a multi-process job
    ``mjx.put_model``'s default is process 0's device, so each process places its own."""
    self._mjx_model = mjx.put_model(self._mj_model, impl="jax", device=device)
    # dm_control's Physics.after_reset: mj_forward with actuation disabled.
    no_act = self._mjx_model.opt.disableflags | mjx.DisableBit.ACTUATION
    self._mjx_model_no_act = self._mjx_model.replace(
      opt=self._mjx_model.opt.replace(disableflags=no_act)
    )

  # -- dm_control's physics, in MJX ------------------------------------------------------------

  def physics_step(self, data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
    """dm_control's ``control.Environment.step`` physics: ``n_sub_steps`` MuJoCo steps at
    ``ctrl``, then mj_step1 (``Physics.step``: mj_step2, n - 1 mj_step, mj_step1 with Euler or
    implicit integrators; n mj_step and mj_step1 with RK4). ``mjx.step`` is forward then
    integrate, i.e. mj_step, so this is ``n_sub_steps`` of it and ``sync_pos_vel``."""
    data = data.replace(ctrl=ctrl)

    def substep(d, _):
      return mjx.step(self._mjx_model, d), None

    data, _ = jax.lax.scan(substep, data, None, length=self._n_sub_steps)
    return sync_pos_vel(self._mjx_model, data)

  def after_reset(self, data: mjx.Data) -> mjx.Data:
    """dm_control's ``Physics.after_reset``: ``mj_forward`` with actuation disabled (collisions,
    the constraint solve and every sensor at the reset state)."""
    return mjx.forward(self._mjx_model_no_act, data)

  def make_data(self, qpos: jax.Array, qvel: jax.Array | None = None) -> mjx.Data:
    """A fresh ``mjx.Data`` (dm_control's ``Physics.reset``: mj_resetData) at ``qpos``/``qvel``."""
    data = mjx.make_data(self._mj_model, impl="jax")
    data = data.replace(qpos=jnp.asarray(qpos, data.qpos.dtype))
    if qvel is not None:
      data = data.replace(qvel=jnp.asarray(qvel, data.qvel.dtype))
    return data

  def ctrl_from_action(self, action: jax.Array) -> jax.Array:
    """The trainer's ``[-1, 1]`` action mapped affinely onto each actuator's ctrlrange, which is
    dm_control's action spec (the identity where the range is [-1, 1])."""
    return self._ctrl_low + (action + 1) * 0.5 * (self._ctrl_high - self._ctrl_low)

  def dm_control_action(self, action: np.ndarray) -> np.ndarray:
    """The dm_control command for the trainer's ``[-1, 1]`` ``action`` (host arrays, tests)."""
    low, high = self._mj_model.actuator_ctrlrange.T
    return low + (np.asarray(action, np.float64) + 1) / 2 * (high - low)

  # -- brax's Env ------------------------------------------------------------------------------

  def reset(self, rng: jax.Array) -> State:
    raise NotImplementedError

  def step(self, state: State, action: jax.Array) -> State:
    raise NotImplementedError

  @property
  def observation_size(self) -> int:
    shape = jax.eval_shape(self.reset, jax.ShapeDtypeStruct((2,), jnp.uint32)).obs.shape
    return int(shape[-1])

  @property
  def action_size(self) -> int:
    return int(self._mj_model.nu)

  @property
  def backend(self) -> str:
    return "mjx"

  # -- what tapjax's trainer, evaluation and video use -----------------------------------------

  @property
  def dt(self) -> float:
    """The control timestep, s."""
    return self._control_timestep

  @property
  def n_substeps(self) -> int:
    return self._n_sub_steps

  @property
  def xml_path(self) -> str:
    return self._xml_path.as_posix()

  @property
  def mj_model(self) -> mujoco.MjModel:
    return self._mj_model

  @property
  def mjx_model(self) -> mjx.Model:
    return self._mjx_model

  def render_model(self) -> mujoco.MjModel:
    """The native model frames are rendered on: by default the task's XML."""
    return mujoco.MjModel.from_xml_path(self.xml_path)

  def prepare_render(self, model: mujoco.MjModel, state: State) -> None:
    """Sets what a task draws per episode into ``model`` before a frame (e.g. a target's
    position); by default nothing."""

  def render(
    self,
    trajectory: list[State],
    height: int = 240,
    width: int = 320,
    camera: str | int | None = None,
  ) -> list[np.ndarray]:
    """RGB frames [height, width, 3] uint8 of ``trajectory`` (states of one env), rendered by
    native MuJoCo at each state's qpos/qvel (and mocap pose)."""
    model = self.render_model()
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height=height, width=width) as renderer:
      for state in trajectory:
        self.prepare_render(model, state)
        d: Any = state.pipeline_state
        data.qpos[:], data.qvel[:] = np.asarray(d.qpos), np.asarray(d.qvel)
        if model.na:
          data.act[:] = np.asarray(d.act)
        if model.nmocap:
          data.mocap_pos[:], data.mocap_quat[:] = np.asarray(d.mocap_pos), np.asarray(d.mocap_quat)
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=-1 if camera is None else camera)
        frames.append(renderer.render())
    return frames
