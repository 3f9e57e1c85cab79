"""MJX port of DeepMind Control Suite's ``humanoid_stand``, ``humanoid_walk`` and ``humanoid_run``.

A reimplementation of dm_control 1.0.52's ``suite/humanoid.py`` (Apache-2.0, the dm_control
Authors) on its own model (``xmls/humanoid.xml``, vendored unchanged by
experiments/suite_ports/vendor_humanoid.py; no task edits the model). What matches dm_control,
and how (numbers measured against dm_control itself, tests/test_port_humanoid.py and
experiments/suite_ports/humanoid_deviation.py):

- Physics: dm_control's model and options unchanged (timestep 0.005 s, Euler with implicit
  damping, Newton, 100 iterations, 50 line-search iterations, tolerance 1e-8, pyramidal cones,
  all 161 candidate contact pairs: floor and self-contacts, 34 sensors); a control step is 5
  substeps (0.025 s); 1000 control steps per episode in dm_control (25 s), applied by tapjax's
  wrapper as a truncation. The port never terminates (``done`` is 0).
- Actions: every motor's ctrlrange is [-1, 1], so the trainer's action is dm_control's command.
- Observation (67): dm_control's dict flattened in its order: joint_angles (qpos[7:], 21),
  head_height (head body z), extremities (left hand, left foot, right hand, right foot
  positions relative to the torso, in the torso's frame, 12), torso_vertical (torso xmat row
  z, 3), com_velocity (the ``torso_subtreelinvel`` sensor, MJX's own, 3), velocity (qvel, 27).
- Post-step state: dm_control's ``Physics.step`` is mj_step2, (n - 1) mj_step, mj_step1, so
  positions and the velocity sensors (com_velocity among them) are those of the state after the
  last substep, the acceleration sensors those of the last substep's mj_step2. As
  ``base.DmControlEnv.physics_step`` this port recomputes kinematics, com quantities and the
  position/velocity sensors after the substeps (``sync_pos_vel``); it computes the
  acceleration sensors (accelerometer, force, torque, 18 touch sensors; none is observed) in
  the last substep only, where dm_control's state takes them from (``physics_step``). Same
  qpos, qvel and warm start as ``mjx.step`` bit for bit; the sensors within 1.4e-4 of it
  (float32 rounding of force sensors of hundreds of N).
- Contacts: MJX 3.17 orients a plane-capsule contact's friction pyramid by the capsule's axis
  only when that axis is within 60 degrees of the floor, and otherwise by the floor's y axis;
  MuJoCo C (4.0.1, what dm_control runs) always by the capsule's axis (a steep foot, shin or
  arm on the floor). With MJX's frames, at least 12 of 400 re-synced control steps had joint
  velocities off by more than 0.5 rad/s (up to 1.45), and MJX's qacc was off by up to 25% in
  such substeps even in float64. ``capsule_contact_frames`` sets C's frames (the one change
  to MJX's physics): over 2000 re-synced steps the largest deviation is then 0.02 rad/s but
  for one float32 event (below), and at those substeps float64 MJX's qacc equals C's to 1e-11
  (3 states, qacc of 1.3e3-5.6e3 rad/s^2) or 7.7e-3 of 1.7e3 (5e-6 relative): MJX
  regularises the closest points of two capsules (a 1e-6 added to sin^2 of their angle),
  which moves self-contact points slightly (their Jacobian rows were off by up to 8e-5); not
  changed. MJX also makes one contact for exactly parallel capsules where C makes two
  (measure zero).
- Reward: dm_control's ``Humanoid.get_reward`` with ``tapjax.ports.rewards.tolerance``:
  small_control ((4 + mean quadratic tolerance of the command) / 5) x standing (head above 1.4 m,
  gaussian margin 0.35) x upright (torso zz above 0.9, linear margin 1.9) x, for stand, the
  mean gaussian tolerance of the com's horizontal velocity (margin 2), else
  (5 move + 1) / 6 with move the linear tolerance of the com's horizontal speed above 1 m/s
  (walk) or 10 m/s (run), margin the speed. ``reward_terms`` also takes host arrays.
- Initial state: dm_control's ``initialize_episode`` draws
  ``randomize_limited_and_rotational_joints`` (hinges uniform in their ranges, the root's
  quaternion ``rand(4)`` normalised, the root at qpos0's (0, 0, 1.5)) until its
  ``after_reset`` finds no contact (``ncon == 0``), then ``mj_forward`` with actuation
  disabled. Measured over 30,000 dm_control resets: 25.5% of draws are rejected (mean 1.34
  draws, at most 8). This port draws ``RESET_TRIES`` = 8 poses at once (vectorised), runs
  ``mjx.kinematics`` on each, and takes the first whose every candidate geom pair has a
  positive distance (``pair_distances``: closed-form plane/sphere/capsule distances, equal to
  MuJoCo's ``mj_geomDistance`` and giving ``ncon > 0`` pair for pair on dm_control's draws:
  test). All 8 rejected happens with probability 0.255^8 = 1.8e-5 per reset; then the pose
  with the largest clearance (least penetration) is taken, and ``State.info
  ["reset_clearance"]`` (the chosen pose's smallest pair distance, m) is <= 0, so such resets
  can be counted. What dm_control's closing ``mj_forward`` adds is computed only where the
  observation or the next step reads it: kinematics (and com positions) at the chosen pose;
  qvel is 0, so the velocity sensors read 0, as computed; the warm start is 0 as in dm_control
  (mj_resetData). Skipped, because tapjax's wrapper draws a fresh reset every env step and
  nothing reads them before the next step's forward recomputes them: qacc, forces, contacts
  and the constraint rows, the acceleration sensors.
- Float32 (MJX) against float64 (C): one re-synced control step is dm_control's to 2e-2 rad/s
  in joint velocities (median 2.6e-5) except where a contact's distance lies within float32
  rounding of 0 in some substep, so that one of them makes the contact and the other not (1
  step in 2000: 0.75 rad/s). Run freely the two stay within 0.1 for 27-44 steps (0.7-1.1 s),
  then part (contacts make the dynamics chaotic).
- Speed (experiments/suite_ports/humanoid_speed.py: 10 envs, 100 steps per call, medians of
  7 interleaved rounds at load 1.4 on the 2-core CPU): tapjax's env 237 env steps/s,
  Playground's humanoid_walk 900 (3.8x faster; 2.6-6.2x over the rounds' ranges); the port's
  step alone 235, its reset alone 7,100 resets/s (3% of a step). Where the time went (10 envs,
  one substep, before the cuts): the Newton solve 14.4 of 18.6 ms, MJX's touch sensors 9.4 ms,
  kinematics to constraint rows 3 ms. Three cuts, none changing qpos or qvel by a bit:
  acceleration sensors only in the last substep (1.33x), the line search as a while loop
  (``line_search_as_while_loop``, 1.69x), touch sensors on each site's body's contacts only
  (``touch_sensors``, 1.23x): 85 -> 235 steps/s. The remaining gap is dm_control's physics,
  which Playground changed: 161 contact candidates and 303 constraint rows (Playground's: 16),
  Newton to tolerance 1e-8 (4 iterations), implicit damping (off).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from mujoco import mjx
from mujoco.mjx._src import ray as _mjx_ray
from mujoco.mjx._src import solver as _mjx_solver

from tapjax.ports.base import XML_DIR, DmControlEnv, sync_pos_vel
from tapjax.ports.rewards import tolerance

STAND_HEIGHT = 1.4  # head height above which the stand reward is 1 (dm_control's _STAND_HEIGHT)
WALK_SPEED = 1.0  # dm_control's _WALK_SPEED, m/s
RUN_SPEED = 10.0  # dm_control's _RUN_SPEED, m/s
CONTROL_TIMESTEP = 0.025  # dm_control's _CONTROL_TIMESTEP, s (5 substeps of 0.005 s)
RESET_TRIES = 8  # poses drawn per reset; see ``Humanoid.reset``

_G = mujoco.mjtGeom
# The subtrees whose bodies' positions dm_control's ``extremities`` reads, in its order.
EXTREMITIES = ("left_hand", "left_foot", "right_hand", "right_foot")


def candidate_pairs(m: mujoco.MjModel) -> list[tuple[int, int]]:
  """The geom pairs MuJoCo's collision pass tests (``mj_collision`` without ``<pair>`` or
  ``<exclude>``): contype/conaffinity compatible, on bodies not welded together, and not a
  parent-child pair unless one is the world (the ``filterparent`` rule); plane-plane never.
  Returned with the lower geom type first (plane < sphere < capsule)."""
  if m.npair or m.nexclude:
    raise NotImplementedError("candidate_pairs: explicit <pair> or <exclude> elements")
  filterparent = not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
  weld, parent = m.body_weldid, m.body_parentid
  pairs = []
  for g1 in range(m.ngeom):
    for g2 in range(g1 + 1, m.ngeom):
      if not (
        m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]
      ):
        continue
      w1, w2 = weld[m.geom_bodyid[g1]], weld[m.geom_bodyid[g2]]
      if w1 == w2:
        continue
      if filterparent and w1 and w2 and (w1 == weld[parent[w2]] or w2 == weld[parent[w1]]):
        continue
      t1, t2 = m.geom_type[g1], m.geom_type[g2]
      if t1 == t2 == _G.mjGEOM_PLANE:
        continue
      pairs.append((g1, g2) if t1 <= t2 else (g2, g1))
  return pairs


def _while_loop(cond_fun, body_fun, init_val, max_iter):
  """``body_fun`` applied while ``cond_fun`` holds, at most ``max_iter`` times: what MJX's
  ``solver._while_loop_scan`` computes, as a ``lax.while_loop`` instead of a ``lax.scan`` of
  ``lax.cond``."""

  def cond(carry):
    return (carry[1] < max_iter) & cond_fun(carry[0])

  def body(carry):
    return body_fun(carry[0]), carry[1] + 1

  return jax.lax.while_loop(cond, body, (init_val, 0))[0]


@contextlib.contextmanager
def line_search_as_while_loop() -> Iterator[None]:
  """While tracing in this context, MJX's Newton line search stops when it has converged.

  MJX (3.17, ``solver._linesearch``) runs the line search as a ``lax.scan`` of
  ``ls_iterations`` (50 here) steps, each a ``lax.cond`` that does nothing once the search has
  converged, so that it can be reverse-differentiated. Under ``vmap`` (tapjax's envs) a
  ``lax.cond`` on a batched predicate becomes a select that computes both branches, so all 50
  steps (3 cost evaluations over the 303 constraint rows each) are computed in every Newton
  iteration. A ``lax.while_loop`` computes the same iterations and stops when every env's
  search has converged: the same results bit for bit (experiments/suite_ports/
  humanoid_speed.py compares 100-step rollouts), the physics step about 1.7x faster; not
  reverse-differentiable (nothing here differentiates the physics). If a later MJX has no
  ``_while_loop_scan`` this does nothing."""
  original = getattr(_mjx_solver, "_while_loop_scan", None)
  if original is None:
    yield
    return
  _mjx_solver._while_loop_scan = _while_loop
  try:
    yield
  finally:
    _mjx_solver._while_loop_scan = original


def _xp(x: Any) -> Any:
  """numpy for host arrays (tests check dm_control's states without compiling), else jax."""
  return np if isinstance(x, np.ndarray) else jnp


def _segment_distance(c1, a1, h1, c2, a2, h2):
  """Distance between segments ``c + t a``, ``|t| <= h`` (unit axes ``a``), batched over the
  leading axis: the exact closest points of two segments (clamp one parameter, solve the
  other, re-clamp), which also handles parallel segments (there any s is closest)."""
  xp = _xp(c1)
  p1, d1 = c1 - h1[:, None] * a1, 2 * h1[:, None] * a1
  p2, d2 = c2 - h2[:, None] * a2, 2 * h2[:, None] * a2
  r = p1 - p2
  a, e = xp.sum(d1 * d1, -1), xp.sum(d2 * d2, -1)
  b, c, f = xp.sum(d1 * d2, -1), xp.sum(d1 * r, -1), xp.sum(d2 * r, -1)
  denom = a * e - b * b
  parallel = denom <= 1e-12 * a * e
  s = xp.where(parallel, 0.0, xp.clip((b * f - c * e) / xp.where(parallel, 1.0, denom), 0, 1))
  t = (b * s + f) / e
  s = xp.where(t < 0, xp.clip(-c / a, 0, 1), xp.where(t > 1, xp.clip((b - c) / a, 0, 1), s))
  t = xp.clip(t, 0, 1)
  gap = p1 + s[:, None] * d1 - p2 - t[:, None] * d2
  return xp.linalg.norm(gap, axis=-1)


def _point_segment_distance(p, c, a, h):
  xp = _xp(p)
  t = xp.clip(xp.sum((p - c) * a, -1), -h, h)
  return xp.linalg.norm(p - c - t[:, None] * a, axis=-1)


class Humanoid(DmControlEnv):
  """dm_control's ``Humanoid`` task (stand: ``move_speed`` 0; walk 1 m/s; run 10 m/s) in MJX."""

  def __init__(self, move_speed: float, reset_tries: int = RESET_TRIES):
    super().__init__(XML_DIR / "humanoid.xml", CONTROL_TIMESTEP)
    self._move_speed = float(move_speed)
    self._reset_tries = int(reset_tries)
    m = self._mj_model
    self._torso_id = m.body("torso").id
    self._head_id = m.body("head").id
    self._extremity_ids = np.array([m.body(name).id for name in EXTREMITIES])
    adr = m.sensor("torso_subtreelinvel").adr[0]
    self._com_vel = np.arange(adr, adr + 3)
    # randomize_limited_and_rotational_joints: every joint here but the free root is a limited
    # hinge (uniform in its range); the root's quaternion is rand(4) normalised, its position
    # stays at qpos0's.
    hinges = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    free = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if len(hinges) + len(free) != m.njnt or len(free) != 1 or not m.jnt_limited[hinges].all():
      raise NotImplementedError("the humanoid's reset expects one free joint and limited hinges")
    if m.jnt_limited[free].any():
      raise NotImplementedError("a limited free joint")
    self._hinge_qpos = m.jnt_qposadr[hinges]
    self._hinge_low, self._hinge_high = m.jnt_range[hinges].T.astype(np.float32)
    self._root_qpos = int(m.jnt_qposadr[free[0]])
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
      raise NotImplementedError("physics_step integrates with mjx.euler")
    self._init_pairs()
    self._init_touch()

  def place(self, device: jax.Device | None) -> None:
    super().place(device)
    no_sensor = self._mjx_model.opt.disableflags | mjx.DisableBit.SENSOR
    self._mjx_model_no_sensor = self._mjx_model.replace(
      opt=self._mjx_model.opt.replace(disableflags=no_sensor)
    )
    # sensor_acc of this model leaves the touch sensors alone (``touch_sensors`` computes them)
    touch = self._mj_model.sensor_type == mujoco.mjtSensor.mjSENS_TOUCH
    stage = np.where(touch, mujoco.mjtStage.mjSTAGE_NONE, self._mj_model.sensor_needstage)
    self._mjx_model_no_touch = self._mjx_model.replace(sensor_needstage=stage)

  def physics_step(self, data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
    """dm_control's control step: ``n_sub_steps`` MuJoCo steps at ``ctrl``, then mj_step1's
    position and velocity quantities (``sync_pos_vel``), as ``base.DmControlEnv.physics_step``
    but with this port's substep (``forward`` with the plane-capsule contact frames of MuJoCo
    C, then ``mjx.euler``) and the acceleration sensors computed in the last substep only:
    dm_control's returned state holds the position and velocity sensors of the post-step state
    (``sync_pos_vel`` recomputes them) and the acceleration sensors (accelerometer, force,
    torque, touch) of the last substep's mj_step2, so the other substeps' readings are never
    seen. The last substep runs ``acceleration_sensors`` under a ``lax.cond`` on the
    unbatched substep index, so the others skip it at run time. Sensors feed nothing back into
    the dynamics: qpos and qvel are bit for bit those of n ``mjx.step`` (with this port's
    frames), experiments/suite_ports/humanoid_speed.py."""
    data = data.replace(ctrl=ctrl)
    last = np.arange(self._n_sub_steps) == self._n_sub_steps - 1

    def substep(d, is_last):
      d = self.forward(self._mjx_model_no_sensor, d)
      d = jax.lax.cond(is_last, self.acceleration_sensors, lambda d: d, d)
      return mjx.euler(self._mjx_model, d), None

    data, _ = jax.lax.scan(substep, data, last)
    return sync_pos_vel(self._mjx_model, data)

  def forward(self, m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.forward`` (``fwd_position``, the position sensors, ``fwd_velocity``, the velocity
    sensors, ``fwd_actuation``, ``fwd_acceleration``, ``solve``; the acceleration sensors are
    ``physics_step``'s business) with one change to the physics, MuJoCo C's frames for
    plane-capsule contacts (``capsule_contact_frames``), between the collision pass and the
    constraint rows, and one to its speed only (``line_search_as_while_loop``)."""
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.camlight(m, d)
    d = mjx.tendon(m, d)
    d = mjx.crb(m, d)
    d = mjx.tendon_armature(m, d)
    d = mjx.factor_m(m, d)
    d = mjx.collision(m, d)
    d = self.capsule_contact_frames(d)
    d = mjx.make_constraint(m, d)
    d = mjx.transmission(m, d)
    d = mjx.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    d = mjx.sensor_vel(m, d)
    d = mjx.fwd_actuation(m, d)
    d = mjx.fwd_acceleration(m, d)
    with line_search_as_while_loop():
      return mjx.solve(m, d)

  def capsule_contact_frames(self, d: mjx.Data) -> mjx.Data:
    """MuJoCo C's contact frame for plane-capsule contacts: the normal, then the capsule's axis
    made orthogonal to it (``mjc_PlaneCapsule`` sets the axis as the contact's tangent and
    ``mju_makeFrame`` orthogonalises it), whatever the capsule's tilt. MJX 3.17's
    ``plane_capsule`` uses the projected axis only where its length is at least 0.5 (the
    capsule within 60 degrees of the plane) and else the plane's default tangent (0, 1, 0), so
    a steep foot, shin or arm on the floor gets a friction pyramid rotated about the normal
    (measured: qacc off by up to 25% in such substeps). Where the axis is within 1e-6 of the
    normal (a measure-zero case where C normalises a rounding residual) MJX's frame stays."""
    contact = d._impl.contact
    types = jnp.asarray(self._mj_model.geom_type)
    # contact.geom is a constant of the collision driver (every candidate pair, its order)
    capsule = (types[contact.geom[:, 0]] == int(_G.mjGEOM_PLANE)) & (
      types[contact.geom[:, 1]] == int(_G.mjGEOM_CAPSULE)
    )
    normal = contact.frame[:, 0]
    axis = d.geom_xmat[contact.geom[:, 1]][:, :, 2]
    tangent = axis - normal * jnp.sum(normal * axis, -1, keepdims=True)
    length = jnp.linalg.norm(tangent, axis=-1, keepdims=True)
    use = capsule[:, None] & (length > 1e-6)
    tangent = jnp.where(use, tangent / jnp.maximum(length, 1e-6), contact.frame[:, 1])
    bitangent = jnp.where(use, jnp.cross(normal, tangent), contact.frame[:, 2])
    frame = jnp.stack([normal, tangent, bitangent], axis=1)
    return d.tree_replace({"_impl.contact.frame": frame})

  def acceleration_sensors(self, d: mjx.Data) -> mjx.Data:
    """``mjx.sensor_acc``: the accelerometer, force and torque sensors by MJX, the touch sensors
    by ``touch_sensors``."""
    return self.touch_sensors(mjx.sensor_acc(self._mjx_model_no_touch, d))

  def touch_sensors(self, d: mjx.Data) -> mjx.Data:
    """The touch sensors as ``mjx.sensor_acc`` computes them (each sums the normal force of the
    contacts of its site's body whose normal ray, from the contact point, enters the site), on
    the (site, contact) pairs where the contact involves the site's body only: 391 of MJX's
    18 x 177 (the candidate contacts are a static list, ``_init_touch``). Equal to MJX's to
    1.2e-4 N (float32 sums in another order) and to MuJoCo C's to 0.04 N of 2e3 at the same
    states; MJX's touch sensors were 90% of ``sensor_acc``'s time (9.4 of 10.5 ms for 10
    envs; this one 0.9 ms in all) and about 20% of a control step."""
    contact = d._impl.contact
    c = self._touch_contact
    rows = self._touch_rows  # [P, 4] the contact's efc rows (repeated where it has fewer)
    normal_force = jnp.sum(d._impl.efc_force[rows] * self._touch_row_mask, -1)
    ray = contact.frame[c, 0] * jnp.sign(normal_force)[:, None] * self._touch_flip[:, None]
    site = self._touch_site
    pnt = jnp.einsum("pij,pi->pj", d.site_xmat[site], contact.pos[c] - d.site_xpos[site])
    vec = jnp.einsum("pij,pi->pj", d.site_xmat[site], ray)
    hit = jnp.zeros(len(c), bool)
    for site_type, sel in self._touch_types.items():
      size = jnp.asarray(self._mj_model.site_size[site[sel]], d.site_xpos.dtype)
      dist = jax.vmap(lambda s, p, v, t=site_type: _mjx_ray.ray_geom(s, p, v, t))(
        size, pnt[sel], vec[sel]
      )
      hit = hit.at[sel].set(jnp.where(jnp.isinf(dist), 0, dist) > 0)
    value = jnp.zeros(len(self._touch_adr)).at[self._touch_sensor].add(hit * normal_force)
    return d.replace(sensordata=d.sensordata.at[self._touch_adr].set(value))

  def _init_touch(self) -> None:
    """The (touch sensor, contact) pairs where the contact involves the sensor site's body.
    MJX's contacts are every candidate pair in a fixed order; the geoms of each come from one
    collision pass, jitted (the output depends on constants only, so it compiles to them)."""
    m = self._mj_model
    d0 = mjx.make_data(m, impl="jax")
    geom = np.asarray(jax.jit(lambda d: mjx.collision(self.mjx_model, d)._impl.contact.geom)(d0))
    dim = np.asarray(d0._impl.contact.dim)
    efc_address = np.asarray(d0._impl.contact.efc_address)
    if (
      m.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL
      or (m.sensor_cutoff[m.sensor_type == mujoco.mjtSensor.mjSENS_TOUCH] != 0).any()
    ):
      raise NotImplementedError("touch_sensors: pyramidal cones and no cutoff only")
    touch = np.flatnonzero(m.sensor_type == mujoco.mjtSensor.mjSENS_TOUCH)
    conbody = m.geom_bodyid[geom]  # [ncon, 2]
    sensor, contact, flip = [], [], []
    for j, sensor_id in enumerate(touch):
      body = m.site_bodyid[m.sensor_objid[sensor_id]]
      for c in np.flatnonzero((conbody == body).any(axis=1)):
        sensor.append(j)
        contact.append(c)
        flip.append(-1.0 if conbody[c, 1] == body else 1.0)
    contact = np.array(contact)
    nrows = np.where(dim[contact] == 1, 1, 2 * (dim[contact] - 1))  # pyramid edges
    offsets = np.minimum(np.arange(4)[None], nrows[:, None] - 1)
    self._touch_rows = efc_address[contact, None] + offsets
    self._touch_row_mask = (np.arange(4)[None] < nrows[:, None]).astype(np.float32)
    self._touch_sensor = np.array(sensor)
    self._touch_contact = contact
    self._touch_flip = np.array(flip, np.float32)
    self._touch_site = m.sensor_objid[touch][self._touch_sensor]
    self._touch_adr = m.sensor_adr[touch]
    site_types = m.site_type[self._touch_site]
    self._touch_types = {int(t): np.flatnonzero(site_types == t) for t in np.unique(site_types)}

  def _init_pairs(self) -> None:
    m = self._mj_model
    pairs = np.array(candidate_pairs(m))
    types = m.geom_type[pairs]
    plane = _G.mjGEOM_PLANE
    sphere = _G.mjGEOM_SPHERE
    capsule = _G.mjGEOM_CAPSULE
    known = [(plane, sphere), (plane, capsule), (sphere, sphere), (sphere, capsule)]
    known.append((capsule, capsule))
    groups = {}
    for kind in known:
      sel = (types[:, 0] == kind[0]) & (types[:, 1] == kind[1])
      groups[kind] = pairs[sel]
    if sum(len(v) for v in groups.values()) != len(pairs):
      raise NotImplementedError("clearance: a geom type other than plane, sphere, capsule")
    if (m.geom_margin[pairs] != 0).any() or (m.geom_gap[pairs] != 0).any():
      raise NotImplementedError("clearance: geom margins (ncon would count contacts within them)")
    self._pairs = {k: v for k, v in groups.items() if len(v)}

  # -- dm_control's initialize_episode ---------------------------------------------------------

  @property
  def pairs(self) -> np.ndarray:
    """The candidate geom pairs [P, 2] in ``pair_distances``' order."""
    return np.concatenate(list(self._pairs.values()))

  def pair_distances(self, geom_xpos: Any, geom_xmat: Any) -> Any:
    """Signed distance of every candidate geom pair (negative: penetrating), from geom frames
    ``geom_xpos`` [ngeom, 3], ``geom_xmat`` [ngeom, 3, 3] (mjx.Data or host arrays), in the
    order of ``pairs``. MuJoCo makes a contact iff a pair's distance is at most
    its margin (0 here), so ``ncon > 0`` iff the smallest is <= 0."""
    xp = _xp(geom_xpos)
    size = self._mj_model.geom_size.astype(np.float64 if xp is np else np.float32)
    out = []
    for (t1, t2), pairs in self._pairs.items():
      g1, g2 = pairs[:, 0], pairs[:, 1]
      c1, c2 = geom_xpos[g1], geom_xpos[g2]
      a1, a2 = geom_xmat[g1][..., :, 2], geom_xmat[g2][..., :, 2]
      r1, r2 = size[g1, 0], size[g2, 0]
      h1, h2 = size[g1, 1], size[g2, 1]
      if t1 == _G.mjGEOM_PLANE:  # the plane's normal is its z axis; planes are infinite
        height = xp.sum((c2 - c1) * a1, -1)
        if t2 == _G.mjGEOM_CAPSULE:  # the lower of the two end spheres
          height = height - h2 * xp.abs(xp.sum(a2 * a1, -1))
        out.append(height - r2)
      elif (t1, t2) == (_G.mjGEOM_SPHERE, _G.mjGEOM_SPHERE):
        out.append(xp.linalg.norm(c1 - c2, axis=-1) - r1 - r2)
      elif t1 == _G.mjGEOM_SPHERE:
        out.append(_point_segment_distance(c1, c2, a2, h2) - r1 - r2)
      else:
        out.append(_segment_distance(c1, a1, h1, c2, a2, h2) - r1 - r2)
    return xp.concatenate(out)

  def draw_poses(self, rng: jax.Array, n: int) -> jax.Array:
    """``n`` draws of dm_control's ``randomize_limited_and_rotational_joints`` [n, nq]: hinges
    uniform in their ranges, the root's quaternion ``rand(4)`` normalised (dm_control's
    comment: "this should be random.randn"; positive components only), its position qpos0's."""
    k_quat, k_hinge = jax.random.split(rng)
    quat = jax.random.uniform(k_quat, (n, 4))
    quat = quat / jnp.linalg.norm(quat, axis=-1, keepdims=True)
    hinge = jax.random.uniform(
      k_hinge, (n, len(self._hinge_qpos)), minval=self._hinge_low, maxval=self._hinge_high
    )
    qpos = jnp.tile(jnp.asarray(self._mj_model.qpos0, jnp.float32), (n, 1))
    qpos = qpos.at[:, self._root_qpos + 3 : self._root_qpos + 7].set(quat)
    return qpos.at[:, self._hinge_qpos].set(hinge)

  def reset(self, rng: jax.Array) -> State:
    qpos = self.draw_poses(rng, self._reset_tries)
    base = self.make_data(qpos[0])

    def pose(q):
      d = mjx.kinematics(self.mjx_model, base.replace(qpos=q))
      return d, jnp.min(self.pair_distances(d.geom_xpos, d.geom_xmat))

    tries, clearance = jax.vmap(pose)(qpos)
    free = clearance > 0
    pick = jnp.where(free.any(), jnp.argmax(free), jnp.argmax(clearance))
    data = jax.tree.map(lambda x: x[pick], tries)
    data = mjx.com_pos(self.mjx_model, data)
    obs = self._get_obs(data)
    metrics = {"reward/stand": jnp.zeros(()), "reward/small_control": jnp.zeros(())}
    metrics["reward/move"] = jnp.zeros(())
    info = {"reset_clearance": clearance[pick]}
    return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    data = self.physics_step(state.pipeline_state, self.ctrl_from_action(action))
    terms = self.reward_terms(data)
    reward = terms["small_control"] * terms["stand"] * terms["move"]
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    info = dict(state.info)
    return State(data, self._get_obs(data), reward, jnp.zeros(()), metrics, info)

  # -- dm_control's get_observation and get_reward ---------------------------------------------

  def _get_obs(self, data: Any) -> jax.Array:
    return self.observation(data)

  def observation(self, data: Any) -> jax.Array:
    """dm_control's observation flattened in its order (joint_angles 21, head_height 1,
    extremities 12, torso_vertical 3, com_velocity 3, velocity 27), from ``qpos``, ``qvel``,
    ``xpos``, ``xmat`` [nbody, 3, 3] and ``sensordata`` of mjx.Data or host arrays."""
    torso_mat = data.xmat[self._torso_id]
    torso_to_limb = data.xpos[self._extremity_ids] - data.xpos[self._torso_id]
    return jnp.concatenate(
      [
        data.qpos[7:],
        data.xpos[self._head_id, 2:3],
        (torso_to_limb @ torso_mat).reshape(-1),
        torso_mat[2],
        data.sensordata[self._com_vel],
        data.qvel,
      ]
    )

  def reward_terms(self, data: Any) -> dict[str, jax.Array]:
    """dm_control's ``Humanoid.get_reward`` factors, whose product is the reward: stand
    (standing x upright), small_control ((4 + mean quadratic tolerance of ctrl) / 5) and move
    (stand task: dont_move; else (5 move + 1) / 6), from ``xpos``, ``xmat`` [nbody, 3, 3],
    ``sensordata`` and ``ctrl`` of mjx.Data or host arrays."""
    standing = tolerance(
      data.xpos[self._head_id, 2], bounds=(STAND_HEIGHT, float("inf")), margin=STAND_HEIGHT / 4
    )
    upright = tolerance(
      data.xmat[self._torso_id, 2, 2],
      bounds=(0.9, float("inf")),
      sigmoid="linear",
      margin=1.9,
      value_at_margin=0,
    )
    small_control = tolerance(data.ctrl, margin=1, value_at_margin=0, sigmoid="quadratic").mean()
    small_control = (4 + small_control) / 5
    com_velocity = data.sensordata[self._com_vel]
    if self._move_speed == 0:
      move = tolerance(com_velocity[:2], margin=2).mean()
    else:
      speed = jnp.linalg.norm(com_velocity[:2])
      move = tolerance(
        speed,
        bounds=(self._move_speed, float("inf")),
        margin=self._move_speed,
        value_at_margin=0,
        sigmoid="linear",
      )
      move = (5 * move + 1) / 6
    return {"stand": standing * upright, "small_control": small_control, "move": move}

  def reward(self, data: Any) -> jax.Array:
    terms = self.reward_terms(data)
    return terms["small_control"] * terms["stand"] * terms["move"]


def stand() -> Humanoid:
  """``humanoid_stand``: dm_control's ``humanoid.stand()`` (move_speed 0)."""
  return Humanoid(0.0)


def walk() -> Humanoid:
  """``humanoid_walk``: dm_control's ``humanoid.walk()`` (1 m/s)."""
  return Humanoid(WALK_SPEED)


def run() -> Humanoid:
  """``humanoid_run``: dm_control's ``humanoid.run()`` (10 m/s)."""
  return Humanoid(RUN_SPEED)
