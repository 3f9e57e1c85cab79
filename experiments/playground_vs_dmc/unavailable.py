"""Why dm_control's dog and fish_upright tasks are not available in MJX (impl="jax").

For each task: dm_control's own model (after a reset, so task-time model edits are in) is
given to ``mujoco.mjx.put_model(model, impl="jax")`` and the exception is recorded verbatim.
``put_model`` stops at its first unsupported feature, so the script also lists every blocker it
can find (all candidate geom pairs without an MJX collision function, unsupported enums and
options), retries ``put_model`` on a diagnostic copy with all collisions filtered out (every
geom's contype/conaffinity 0) to see what fails next, and counts, in dm_control's own native
simulation under random actions, the contacts that involve an unsupported pair (whether such
a collision happens at all). Where a model loads, a few jitted ``mjx.step`` calls run and are
compared with native MuJoCo on the same model.

Run from the repository root: ``.venv/bin/python experiments/playground_vs_dmc/unavailable.py``
(its stdout is ``unavailable.txt``). The last line is a Python dict literal, task -> reason.
"""

from __future__ import annotations

import collections
import copy
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from mujoco import mjx  # noqa: E402
from mujoco.mjx._src import collision_driver  # noqa: E402

TASKS = ("dog_stand", "dog_walk", "dog_trot", "dog_run", "dog_fetch", "fish_upright")
CONTACT_STEPS = 300  # control steps of random actions for the contact count


def _geom_type(t) -> str:
  return mujoco.mjtGeom(int(t)).name.removeprefix("mjGEOM_").lower()


def try_put(m: mujoco.MjModel) -> str | None:
  """None if MJX accepts the model, else 'ExceptionType: message' exactly as MJX raised it."""
  try:
    mjx.put_model(m, impl="jax")
  except Exception as e:  # noqa: BLE001  recording whatever MJX raises is the point
    return f"{type(e).__name__}: {e}"
  return None


def unsupported_pairs(m: mujoco.MjModel) -> dict[tuple[str, str], list[tuple[int, int]]]:
  """Candidate geom pairs (MJX's own enumeration) whose type pair has no collision function."""
  out = collections.defaultdict(list)
  for g1, g2, _ in collision_driver.geom_pairs(m):
    t1, t2 = m.geom_type[[g1, g2]]
    if not collision_driver.has_collision_fn(t1, t2):
      out[(_geom_type(t1), _geom_type(t2))].append((int(g1), int(g2)))
  return out


def other_blockers(m: mujoco.MjModel) -> list[str]:
  out = []
  checks = (
    ("actuator_biastype", mjx.BiasType, mujoco.mjtBias),
    ("actuator_dyntype", mjx.DynType, mujoco.mjtDyn),
    ("actuator_gaintype", mjx.GainType, mujoco.mjtGain),
    ("actuator_trntype", mjx.TrnType, mujoco.mjtTrn),
    ("eq_type", mjx.EqType, mujoco.mjtEq),
    ("sensor_type", mjx.SensorType, mujoco.mjtSensor),
    ("wrap_type", mjx.WrapType, mujoco.mjtWrap),
  )
  for field, ours, theirs in checks:
    missing = {int(v) for v in getattr(m, field)} - {int(v) for v in ours}
    if missing:
      out.append(f"{field}: {[theirs(v).name for v in sorted(missing)]} not in MJX")
  if m.opt.noslip_iterations:
    out.append(
      f"opt.noslip_iterations={m.opt.noslip_iterations}: MJX (jax) has no noslip solver; "
      "put_model accepts it and the noslip pass is silently absent"
    )
  return out


def filtered(m: mujoco.MjModel) -> mujoco.MjModel:
  """A copy with every geom's contype and conaffinity 0: no collisions at all."""
  mc = copy.deepcopy(m)
  mc.geom_contype[:] = 0
  mc.geom_conaffinity[:] = 0
  return mc


def count_contacts(task: str, bad: dict) -> tuple[int, int, int, collections.Counter]:
  """(steps, all contacts, contacts of unsupported pairs, those by geom names), native."""
  domain, name = task.split("_", 1)
  env = suite.load(domain, name, task_kwargs={"random": 0})
  rng = np.random.default_rng(0)
  spec = env.action_spec()
  env.reset()
  pairs = {frozenset(p) for v in bad.values() for p in v}
  m, d = env.physics.model.ptr, env.physics.data.ptr
  total, hits, names = 0, 0, collections.Counter()
  for _ in range(CONTACT_STEPS):
    env.step(rng.uniform(spec.minimum, spec.maximum))
    total += d.ncon
    for c in d.contact[: d.ncon]:
      if frozenset((int(c.geom1), int(c.geom2))) in pairs:
        hits += 1
        names[f"{m.geom(c.geom1).name}-{m.geom(c.geom2).name}"] += 1
  return CONTACT_STEPS, total, hits, names


def step_check(env, m: mujoco.MjModel, n: int = 5) -> str:
  """n jitted mjx.step calls on m from dm_control's reset state vs native MuJoCo on m."""
  d = mujoco.MjData(m)
  src = env.physics.data.ptr
  d.qpos[:], d.qvel[:] = src.qpos, src.qvel
  rng = np.random.default_rng(0)
  ctrl = rng.uniform(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
  d.ctrl[:] = ctrl
  mx = mjx.put_model(m, impl="jax")
  dx = mjx.put_data(m, d, impl="jax")
  step = jax.jit(mjx.step)
  t0 = time.perf_counter()
  for _ in range(n):
    dx = step(mx, dx)
  jax.block_until_ready(dx)
  wall = time.perf_counter() - t0
  mujoco.mj_step(m, d, n)
  dq = float(np.max(np.abs(np.asarray(dx.qpos) - d.qpos)))
  finite = bool(np.isfinite(np.asarray(dx.qpos)).all())
  return (
    f"{n} jitted mjx.step calls ran ({wall:.1f} s incl. compile), finite={finite}, "
    f"max |qpos - C MuJoCo| = {dq:.1e}"
  )


def same_native(task: str, steps: int = 200) -> float:
  """Max |qpos| difference of native rollouts (random actions): original vs filtered model."""
  domain, name = task.split("_", 1)
  out = []
  for filt in (False, True):
    env = suite.load(domain, name, task_kwargs={"random": 0})
    env.reset()
    if filt:
      env.physics.model.ptr.geom_contype[:] = 0
      env.physics.model.ptr.geom_conaffinity[:] = 0
    rng = np.random.default_rng(0)
    spec = env.action_spec()
    traj = []
    for _ in range(steps):
      env.step(rng.uniform(spec.minimum, spec.maximum))
      traj.append(env.physics.data.qpos.copy())
    out.append(np.stack(traj))
  return float(np.max(np.abs(out[0] - out[1])))


def main() -> None:
  print(f"mujoco {mujoco.__version__} (mjx impl='jax'), jax {jax.__version__}")
  print(f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
  reasons = {}
  for task in TASKS:
    domain, name = task.split("_", 1)
    env = suite.load(domain, name, task_kwargs={"random": 0})
    env.reset()
    m = env.physics.model.ptr
    o = m.opt
    print(f"== {task}")
    print(
      f"  nq {m.nq} nv {m.nv} nu {m.nu} nbody {m.nbody} ngeom {m.ngeom} nmesh {m.nmesh}; "
      f"integrator {mujoco.mjtIntegrator(o.integrator).name} cone {mujoco.mjtCone(o.cone).name} "
      f"solver {mujoco.mjtSolver(o.solver).name} {o.iterations}/{o.ls_iterations} "
      f"noslip {o.noslip_iterations}; constraint disabled: "
      f"{bool(o.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)}"
    )
    err = try_put(m)
    print(f"  mjx.put_model(impl='jax'): {err or 'loads'}")
    reasons[task] = err or "loads"
    n_pairs = sum(1 for _ in collision_driver.geom_pairs(m))
    bad = unsupported_pairs(m)
    print(f"  candidate collision pairs: {n_pairs}; without an MJX collision function:")
    for (t1, t2), pairs in sorted(bad.items()):
      geoms = sorted({m.geom(g).name for p in pairs for g in p if _geom_type(m.geom_type[g]) == t1})
      others = sorted(
        {m.geom(g).name for p in pairs for g in p if _geom_type(m.geom_type[g]) == t2}
      )
      print(f"    ({t1}, {t2}): {len(pairs)} pairs; {t1}s {geoms}; {t2}s {others}")
    for line in other_blockers(m):
      print(f"  also: {line}")
    err2 = try_put(filtered(m))
    print(f"  diagnostic, all collisions filtered out: put_model {err2 or 'loads'}")
    steps, total, hits, names = count_contacts(task, bad)
    print(
      f"  native dm_control, {steps} random-action control steps: {total} contacts after the "
      f"steps, {hits} of them of unsupported pairs {dict(names.most_common(8))}"
    )
    if err is None:
      print(f"  {step_check(env, m)}")
    elif err2 is None and bool(o.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT):
      # Constraints are disabled, so contacts exert no force: filtering should change nothing.
      dq = same_native(task)
      print(f"  native rollout, original vs filtered model: max |qpos diff| = {dq:.1e}")
      print(f"  filtered model: {step_check(env, filtered(m))}")
  print("reasons =", repr(reasons))


if __name__ == "__main__":
  main()
