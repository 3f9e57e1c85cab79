"""Playground's MJX ports vs DeepMind's dm_control, task by task (issue 18).

For every task of the TAP paper's 8 environments that both Playground (as tapjax loads it) and
dm_control have, this measures: physics and control timestep, episode length, nq/nv/nu, actuator
ctrlrange, integrator and solver settings, the other mjOption fields that differ, total body
mass, model arrays that differ, observation size and layout, the spread of reset states, and
the reward at identical states:

* ``dr_same_state``: dm_control steps from a state reached by random actions; its post-step
  state (qpos, qvel, qacc_warmstart, target) is written into MJX data, ``mjx.forward`` runs,
  and Playground's own reward function is evaluated there with the same action. This isolates
  the reward function (and the observation, for the layout match).
* ``dr_one_step``: the pre-step state is written into MJX and Playground's ``env.step`` takes the
  same action; this adds the dynamics (timestep, solver, integrator, float32) of one step.

Randomised targets (finger_turn_*, fish_swim) are dm_control's: in dm_control they live in the
model (a site / geom position), in Playground in a mocap body, whose position is set so the
target lands where dm_control put it.

Run (from the repository root): ``bash experiments/playground_vs_dmc/run.sh``. Writes
``table.csv`` and ``table.md`` beside this file; stdout is the log. One jit per task (reset,
forward, step, reward and observation of all sampled states, vmapped together).
"""

from __future__ import annotations

import collections
import csv
import os
import pathlib
import sys
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from mujoco import mjx  # noqa: E402

from tapjax import envs  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
DOMAINS = ("cartpole", "quadruped", "fish", "hopper", "finger", "walker", "dog", "humanoid")
N_EPISODES = 4  # dm_control episodes (different seeds, so different targets)
SAMPLE_STEPS = (5, 30, 55, 80, 105)  # the states sampled in each episode: 4 x 5 = 20
N_RESETS = 20

# Model arrays compared element-wise (where both models have the same count).
MODEL_FIELDS = (
  "body_mass",
  "body_inertia",
  "body_pos",
  "body_quat",
  "jnt_type",
  "jnt_range",
  "jnt_stiffness",
  "dof_damping",
  "dof_armature",
  "dof_frictionloss",
  "geom_type",
  "geom_size",
  "geom_pos",
  "geom_friction",
  "geom_contype",
  "geom_conaffinity",
  "geom_condim",
  "geom_solref",
  "geom_solimp",
  "geom_margin",
  "geom_priority",
  "actuator_gear",
  "actuator_gainprm",
  "actuator_biasprm",
  "actuator_dyntype",
  "actuator_gaintype",
  "actuator_biastype",
  "sensor_type",
)
COUNTS = ("nbody", "njnt", "ngeom", "nsite", "nmocap", "nsensor", "npair", "nexclude", "neq")
OPT_OWN_COLUMNS = ("timestep", "integrator", "solver", "iterations", "ls_iterations")


def _enum(enum_type, value: int, prefix: str) -> str:
  return enum_type(int(value)).name.removeprefix(prefix)


def _flags(value: int, enum_type, prefix: str) -> set[str]:
  return {
    name.removeprefix(prefix).lower()
    for name, bit in enum_type.__members__.items()
    if name.startswith(prefix) and int(value) & int(bit)
  }


def opt_summary(m: mujoco.MjModel) -> dict[str, str]:
  o = m.opt
  return {
    "integrator": _enum(mujoco.mjtIntegrator, o.integrator, "mjINT_"),
    "solver": f"{_enum(mujoco.mjtSolver, o.solver, 'mjSOL_')} {o.iterations}/{o.ls_iterations}",
  }


FLAG_FIELDS = {
  "disableflags": ("disable", mujoco.mjtDisableBit, "mjDSBL_"),
  "enableflags": ("enable", mujoco.mjtEnableBit, "mjENBL_"),
}


def opt_diffs(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
  """mjOption fields (besides the ones with their own column) that differ, as 'name a/b'."""
  out = []
  names = [n for n in dir(a.opt) if not n.startswith("_") and n not in OPT_OWN_COLUMNS]
  for n in names:
    va, vb = getattr(a.opt, n), getattr(b.opt, n)
    if callable(va):
      continue
    if n in FLAG_FIELDS:  # "disable +eulerdamp": b sets a flag that a does not
      word, bits, prefix = FLAG_FIELDS[n]
      fa, fb = _flags(va, bits, prefix), _flags(vb, bits, prefix)
      if fa != fb:
        changes = [f"-{f}" for f in sorted(fa - fb)] + [f"+{f}" for f in sorted(fb - fa)]
        out.append(f"{word} {' '.join(changes)}")
      continue
    if n == "cone":
      va = _enum(mujoco.mjtCone, va, "mjCONE_")
      vb = _enum(mujoco.mjtCone, vb, "mjCONE_")
    if not np.array_equal(np.asarray(va), np.asarray(vb)):
      out.append(f"{n} {_fmt(va)}/{_fmt(vb)}")
  return out


def _fmt(v) -> str:
  if isinstance(v, str):
    return v
  arr = np.atleast_1d(np.asarray(v, dtype=float))
  s = ",".join(f"{x:.4g}" for x in arr)
  return s if arr.size == 1 else f"[{s}]"


_OBJ = {
  "body": mujoco.mjtObj.mjOBJ_BODY,
  "jnt": mujoco.mjtObj.mjOBJ_JOINT,
  "dof": mujoco.mjtObj.mjOBJ_JOINT,  # a dof is named by its joint (and its index in it)
  "geom": mujoco.mjtObj.mjOBJ_GEOM,
  "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
  "sensor": mujoco.mjtObj.mjOBJ_SENSOR,
}


def _row_names(m: mujoco.MjModel, obj: str) -> list[str]:
  if obj == "dof":
    names, seen = [], collections.Counter()
    for j in m.dof_jntid:
      n = mujoco.mj_id2name(m, _OBJ["dof"], j) or f"#{j}"
      names.append(f"{n}.{seen[n]}" if m.jnt_type[j] in (0, 1) else n)  # free, ball: several
      seen[n] += 1
    return names
  count = {"body": m.nbody, "jnt": m.njnt, "geom": m.ngeom, "actuator": m.nu, "sensor": m.nsensor}
  return [mujoco.mj_id2name(m, _OBJ[obj], i) or f"#{i}" for i in range(count[obj])]


def model_diffs(a: mujoco.MjModel, b: mujoco.MjModel) -> tuple[list[str], list[str]]:
  """(short, detailed) lists of counts and model arrays that differ between a and b.

  Rows are matched by name (a dof by its joint's), so an object added to one model (e.g. a
  mocap target body) does not shift the comparison; objects in only one model are listed.
  """
  short, detail = [], []
  for c in COUNTS:
    if getattr(a, c) != getattr(b, c):
      short.append(f"{c} {getattr(a, c)}/{getattr(b, c)}")
  for obj in ("body", "jnt", "geom", "actuator", "sensor"):
    na, nb = _row_names(a, obj), _row_names(b, obj)
    only_a, only_b = sorted(set(na) - set(nb)), sorted(set(nb) - set(na))
    if only_a or only_b:
      detail.append(f"{obj} only in dm_control: {only_a}; only in Playground: {only_b}")
  for f in MODEL_FIELDS:
    obj = f.split("_")[0]
    na, nb = _row_names(a, obj), _row_names(b, obj)
    ib = {n: i for i, n in enumerate(nb)}
    common = [(i, ib[n], n) for i, n in enumerate(na) if n in ib]
    va, vb = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
    bad = [
      (i, j, n)
      for i, j, n in common
      if va[i].shape != vb[j].shape or not np.allclose(va[i], vb[j], rtol=1e-6, atol=1e-9)
    ]
    if not bad:
      continue
    short.append(f"{f}({len(bad)})")
    for i, j, n in bad[:6]:
      detail.append(f"{f}[{n}]: {_fmt(va[i])} / {_fmt(vb[j])}")
    if len(bad) > 6:
      detail.append(f"{f}: ... {len(bad) - 6} more")
  return short, detail


def _named_id(m: mujoco.MjModel, kind: str, name: str) -> int:
  return mujoco.mj_name2id(
    m, {"site": mujoco.mjtObj.mjOBJ_SITE, "geom": mujoco.mjtObj.mjOBJ_GEOM}[kind], name
  )


def target_mocap(dm_physics, pg_model: mujoco.MjModel) -> np.ndarray:
  """Playground mocap_pos [nmocap, 3] that puts its target where dm_control's target is."""
  mocap = np.zeros((pg_model.nmocap, 3))
  if pg_model.nmocap == 0:
    return mocap
  for b in np.nonzero(pg_model.body_mocapid >= 0)[0]:
    mocap[pg_model.body_mocapid[b]] = pg_model.body_pos[b]
  body = mujoco.mj_name2id(pg_model, mujoco.mjtObj.mjOBJ_BODY, "target")
  mid = pg_model.body_mocapid[body]
  dm = dm_physics.model.ptr, dm_physics.data.ptr
  for kind in ("site", "geom"):
    i_pg, i_dm = _named_id(pg_model, kind, "target"), _named_id(dm[0], kind, "target")
    if i_pg >= 0 and i_dm >= 0:
      local = getattr(pg_model, f"{kind}_pos")[i_pg]  # the target body's quat is identity
      mocap[mid] = getattr(dm[1], f"{kind}_xpos")[i_dm] - local
      return mocap
  raise RuntimeError("no target site or geom in both models")


def capture(physics, pg_model) -> dict[str, np.ndarray]:
  d = physics.data.ptr
  return {
    "qpos": d.qpos.copy(),
    "qvel": d.qvel.copy(),
    "warm": d.qacc_warmstart.copy(),
    "mocap": target_mocap(physics, pg_model),
    "ncon": np.array(d.ncon),
  }


# Target speeds of the move tasks (dm_control's constants), for perturb().
_SPEED = {
  "hopper_hop": 2.0,
  "walker_walk": 1.0,
  "walker_run": 8.0,
  "humanoid_walk": 1.0,
  "humanoid_run": 10.0,
}


def perturb(task: str, physics, rng: np.random.Generator) -> None:
  """Moves a pre-step state to where the task's reward is often far from 0.

  Random actions almost never earn these rewards (a fallen hopper, walker or humanoid scores
  about 0), so half the sampled states are nudged: cartpole near upright; finger_spin's spinner
  at a large negative velocity; finger_turn's target (a model site in dm_control) within 0 to 2
  target radii of the fingertip; hopper, walker, humanoid to the model's standing pose (qpos0,
  joints jittered) with a forward speed around the task's target. fish_swim is left alone.
  """
  m, d = physics.model.ptr, physics.data.ptr
  domain = task.split("_", 1)[0]
  if domain == "cartpole":
    d.qpos[0] = rng.uniform(-0.3, 0.3)
    d.qpos[1:] = rng.normal(0.0, 0.05, size=m.nq - 1)
  elif task == "finger_spin":
    d.qvel[m.jnt_dofadr[m.joint("hinge").id]] = rng.uniform(-25.0, -5.0)
  elif task.startswith("finger_turn"):
    site = m.site("target").id
    angle = rng.uniform(0, 2 * np.pi)
    offset = rng.uniform(0, 2) * m.site_size[site, 0]
    m.site_pos[site, [0, 2]] = d.site_xpos[m.site("tip").id, [0, 2]] + offset * np.array(
      [np.cos(angle), np.sin(angle)]
    )
  elif domain in ("hopper", "walker", "humanoid"):
    first = 7 if domain == "humanoid" else 3  # the free joint / the planar root stay as built
    d.qpos[:] = m.qpos0
    d.qpos[first:] += rng.normal(0.0, 0.05, size=m.nq - first)
    d.qvel[:] = rng.normal(0.0, 0.1, size=m.nv)
    speed = _SPEED.get(task, 0.5)
    d.qvel[0] = rng.uniform(0.0, 2.0 * speed)


def dm_samples(task: str, pg_model) -> dict:
  """Random-action rollouts in dm_control; the pre/post states, actions, rewards, observations.

  ``reward_step``/``post_step`` are what dm_control's step returned; ``post``, ``reward`` and
  ``obs`` are the state and dm_control's task functions there after ``physics.forward()``.
  The odd samples' pre-step states are moved by ``perturb`` first.
  """
  domain, dm_task = task.split("_", 1)
  pre, post_step, post, actions, r_step, rewards, obs = [], [], [], [], [], [], []
  for ep in range(N_EPISODES):
    env = suite.load(domain, dm_task, task_kwargs={"random": 1000 + ep})
    rng = np.random.default_rng(ep)
    spec = env.action_spec()
    env.reset()
    for t in range(max(SAMPLE_STEPS) + 1):
      a = rng.uniform(spec.minimum, spec.maximum).astype(np.float32)
      sampled = t in SAMPLE_STEPS
      if sampled:
        if SAMPLE_STEPS.index(t) % 2:
          perturb(task, env.physics, rng)
          env.physics.forward()
        pre.append(capture(env.physics, pg_model))
      ts = env.step(a)
      if sampled:
        r_step.append(float(ts.reward))
        post_step.append(capture(env.physics, pg_model))
        # Recompute everything at the post state, as mjx.forward does on the Playground side
        # (dm_control's step leaves acceleration-stage sensors such as touch one substep old).
        env.physics.forward()
        post.append(capture(env.physics, pg_model))
        actions.append(a)
        rewards.append(float(env.task.get_reward(env.physics)))
        observation = env.task.get_observation(env.physics)
        obs.append({k: np.asarray(v, dtype=float).ravel() for k, v in observation.items()})
  stack = lambda states: {k: np.stack([s[k] for s in states]) for k in states[0]}  # noqa: E731
  return {
    "pre": stack(pre),
    "post_step": stack(post_step),
    "post": stack(post),
    "action": np.stack(actions),
    "reward_step": np.array(r_step),
    "reward": np.array(rewards),
    "obs": obs,
  }


def native_step_qpos(env, s: dict) -> np.ndarray:
  """C MuJoCo (float64) on Playground's own mj_model from the same pre-states: [n, nq]."""
  m = env.mj_model
  d = mujoco.MjData(m)
  out = []
  for i, a in enumerate(s["action"]):
    mujoco.mj_resetData(m, d)
    d.qpos[:], d.qvel[:] = s["pre"]["qpos"][i], s["pre"]["qvel"][i]
    d.qacc_warmstart[:] = s["pre"]["warm"][i]
    d.mocap_pos[:] = s["pre"]["mocap"][i]
    d.ctrl[:] = a
    mujoco.mj_step(m, d, env.n_substeps)
    out.append(d.qpos.copy())
  return np.stack(out)


def dm_reset_qpos(domain: str, task: str) -> np.ndarray:
  out = []
  for i in range(N_RESETS):
    env = suite.load(domain, task, task_kwargs={"random": 2000 + i})
    env.reset()
    out.append(env.physics.data.qpos.copy())
  return np.stack(out)


def playground_measure(env, s: dict) -> dict[str, np.ndarray]:
  """All Playground-side numbers of one task, in one jitted, vmapped call."""

  def one(key, pre, post, action):
    st0 = env.reset(key)

    def put(st, x):
      data = st.data.replace(
        qpos=jnp.asarray(x["qpos"], jnp.float32),
        qvel=jnp.asarray(x["qvel"], jnp.float32),
        qacc_warmstart=jnp.asarray(x["warm"], jnp.float32),
        mocap_pos=jnp.asarray(x["mocap"], jnp.float32),
      )
      return mjx.forward(env.mjx_model, data)

    st1 = env.step(st0.replace(data=put(st0, pre)), action)
    # The same post-step state with kinematics and sensors recomputed at it (mjx.step leaves
    # them at the state before its last integration).
    data_fwd = mjx.forward(env.mjx_model, st1.data)
    r_fwd = env._get_reward(data_fwd, action, st0.info, dict(st0.metrics))
    obs_fwd = env._get_obs(data_fwd, st0.info)
    data_post = put(st0, post)
    r_same = env._get_reward(data_post, action, st0.info, dict(st0.metrics))
    obs_same = env._get_obs(data_post, st0.info)
    return {
      "reset_qpos": st0.data.qpos,
      "r_step": st1.reward,
      "obs_step": st1.obs,
      "r_fwd": r_fwd,
      "obs_fwd": obs_fwd,
      "qpos_step": st1.data.qpos,
      "r_same": r_same,
      "obs_same": obs_same,
    }

  n = len(s["action"])
  keys = jax.random.split(jax.random.PRNGKey(0), n)
  assert n == N_RESETS
  out = jax.jit(jax.vmap(one))(keys, s["pre"], s["post"], jnp.asarray(s["action"]))
  return jax.tree.map(np.asarray, out)


def match_layout(dm_obs: list[dict], pg_obs: np.ndarray) -> tuple[str, list[str]]:
  """Where each dm_control observation key sits in Playground's vector, and how closely.

  A key matches at an offset when, at every sampled state, |pg - dm| <= 1e-3 (1 + |dm|).
  """
  keys = list(dm_obs[0])
  d = pg_obs.shape[1]
  expected, pos, found, detail, worst = 0, [], [], [], []
  for k in keys:
    block = np.stack([o[k] for o in dm_obs])
    n = block.shape[1]
    errs = [
      np.max(np.abs(pg_obs[:, o : o + n] - block) / (1 + np.abs(block))) for o in range(d - n + 1)
    ]
    ok = [o for o, e in enumerate(errs) if e <= 1e-3]
    best = expected if expected in ok else (ok[0] if ok else int(np.argmin(errs)) if errs else -1)
    err = errs[best] if errs else float("inf")
    zero = bool(np.all(block == 0))
    detail.append(
      f"{k}[{n}] -> pg[{best}:{best + n}] max rel err {err:.2g}"
      + (" (dm value 0 at every sampled state)" if zero else "")
      + ("" if ok else " NO MATCH")
    )
    if not ok and errs:
      per_state = np.max(np.abs(pg_obs[:, best : best + n] - block) / (1 + np.abs(block)), axis=1)
      for i in np.argsort(-per_state)[:3]:
        detail.append(f"  state {i}: dm {_fmt(block[i])} pg {_fmt(pg_obs[i, best : best + n])}")
    pos.append((best if ok else None, k))
    worst.append(err)
    found.append(bool(ok))
    expected += n
  notes = [f"{k} differs ({e:.2g})" for (p, k), e in zip(pos, worst, strict=True) if p is None]
  order = [k for p, k in sorted((p, k) for p, k in pos if p is not None)]
  if order != [k for p, k in pos if p is not None]:
    notes.append("order " + ",".join(order))
  if expected != d:
    notes.append(f"size {expected}/{d}")
  return ("=" if not notes else "; ".join(notes)), detail


def eq_or(a, b, fmt=str) -> str:
  return "=" if a == b else f"{fmt(a)} / {fmt(b)}"


def compare_task(task: str) -> dict[str, str]:
  domain, dm_task = task.split("_", 1)
  t0 = time.perf_counter()
  env = envs.load_task(envs.PLAYGROUND_PREFIX + task)
  dm_env = suite.load(domain, dm_task, task_kwargs={"random": 0})
  dm_env.reset()  # tasks may change the model here (e.g. finger_spin's hinge damping)
  phys = dm_env.physics
  mdm, mpg = phys.model.ptr, env.mj_model

  row: dict[str, str] = {"task": task}
  row["physics_dt"] = eq_or(float(phys.timestep()), float(env.sim_dt), _fmt)
  row["control_dt"] = eq_or(float(dm_env.control_timestep()), float(env.dt), _fmt)
  n_sub_dm = round(dm_env.control_timestep() / phys.timestep())
  row["substeps"] = eq_or(n_sub_dm, env.n_substeps)
  steps_dm = int(dm_env._step_limit)  # time_limit / control_timestep
  row["episode_steps"] = eq_or(steps_dm, int(env._config.episode_length))
  row["nq/nv/nu"] = eq_or(
    (mdm.nq, mdm.nv, mdm.nu), (mpg.nq, mpg.nv, mpg.nu), lambda t: "/".join(map(str, t))
  )
  row["ctrlrange"] = (
    "="
    if mdm.nu == mpg.nu and np.array_equal(mdm.actuator_ctrlrange, mpg.actuator_ctrlrange)
    else "differs"
  )
  od, op = opt_summary(mdm), opt_summary(mpg)
  row["integrator"] = eq_or(od["integrator"], op["integrator"])
  row["solver iter/ls"] = eq_or(od["solver"], op["solver"])
  odiff = opt_diffs(mdm, mpg)
  row["other options"] = "; ".join(odiff) or "="
  # Mocap bodies (Playground's targets) are fixed in space: their mass has no effect.
  mass = tuple(float(np.sum(m.body_mass[m.body_mocapid < 0])) for m in (mdm, mpg))
  row["total mass"] = "=" if np.isclose(*mass, rtol=1e-6) else f"{mass[0]:.4g} / {mass[1]:.4g}"
  mshort, mdetail = model_diffs(mdm, mpg)
  row["model arrays"] = "; ".join(mshort) or "="
  obs_dm = int(sum(np.prod(s.shape) for s in dm_env.observation_spec().values()))
  row["obs size"] = eq_or(obs_dm, int(env.observation_size))

  s = dm_samples(task, mpg)
  pg = playground_measure(env, s)
  layout, ldetail = match_layout(s["obs"], pg["obs_same"])
  row["obs layout"] = layout
  reset_dm = dm_reset_qpos(domain, dm_task)
  row["reset qpos std"] = (
    f"{np.mean(np.std(reset_dm, axis=0)):.3f} / {np.mean(np.std(pg['reset_qpos'], axis=0)):.3f}"
  )
  dr_same = np.abs(pg["r_same"] - s["reward"])
  dr_step = np.abs(pg["r_step"] - s["reward_step"])
  row["dr_same_state"] = f"{dr_same.max():.1e}"
  row["dr_one_step"] = f"{dr_step.max():.1e}"
  row["dr_stale"] = f"{np.abs(pg['r_step'] - pg['r_fwd']).max():.1e}"
  row["dobs_stale"] = f"{np.abs(pg['obs_step'] - pg['obs_fwd']).max():.1e}"
  row["dqpos_one_step"] = f"{np.abs(pg['qpos_step'] - s['post_step']['qpos']).max():.1e}"
  q_c = native_step_qpos(env, s)
  row["dqpos_C_pg_model"] = f"{np.abs(q_c - s['post_step']['qpos']).max():.1e}"
  row["dm r>0"] = f"{int(np.sum(s['reward'] > 0))}/{len(s['reward'])}"

  pg_name = envs.task_spec(envs.PLAYGROUND_PREFIX + task).playground_name
  print(f"== {task}  (dm_control {domain}/{dm_task}, Playground {pg_name})")
  for k, v in row.items():
    if k != "task":
      print(f"  {k:16s} {v}")
  print(f"  dm obs keys      {[(k, v.size) for k, v in s['obs'][0].items()]}")
  for line in ldetail:
    print(f"    obs {line}")
  for line in mdetail:
    print(f"    model {line}")
  r4 = lambda x: np.round(np.asarray(x, dtype=float), 4).tolist()  # noqa: E731
  print(f"  dm r, post state {r4(s['reward'])}")
  print(f"  pg r, same state {r4(pg['r_same'])}")
  print(f"  dm r, step       {r4(s['reward_step'])}")
  print(f"  pg r, step       {r4(pg['r_step'])}")
  dq_mjx = np.abs(pg["qpos_step"] - s["post_step"]["qpos"]).max(axis=1)
  dq_c = np.abs(q_c - s["post_step"]["qpos"]).max(axis=1)
  print(f"  dm contacts, pre {s['pre']['ncon'].tolist()}")
  print(f"  dqpos MJX        {[f'{x:.0e}' for x in dq_mjx]}")
  print(f"  dqpos C pg model {[f'{x:.0e}' for x in dq_c]}")
  stale = np.abs(pg["obs_step"] - pg["obs_fwd"]).max(axis=0)
  print(f"  pg obs entries stale after step (|d| > 1e-6): {np.nonzero(stale > 1e-6)[0].tolist()}")
  print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
  return row


def tasks() -> list[str]:
  """The paper's environments' tasks in both; quadruped is left out (being ported to tapjax)."""
  dm = {f"{d}_{t}" for d, t in suite.ALL_TASKS}
  pg = [
    t.removeprefix(envs.PLAYGROUND_PREFIX)
    for t, s in envs.TASKS.items()
    if s.source == "playground"
  ]
  both = [t for t in pg if t.split("_", 1)[0] in DOMAINS and t in dm]
  both = [t for t in both if not t.startswith("quadruped_")]
  return sorted(both)


def write_tables(rows: list[dict[str, str]]) -> None:
  cols = list(rows[0])
  with open(HERE / "table.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=cols)
    w.writeheader()
    w.writerows(rows)
  esc = lambda s: s.replace("|", "\\|")  # noqa: E731
  lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
  lines += ["| " + " | ".join(esc(r[c]) for c in cols) + " |" for r in rows]
  (HERE / "table.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str]) -> None:
  jax.config.update("jax_compilation_cache_dir", "/tmp/tapjax_pvd_jax_cache")
  selected = argv or tasks()
  print(
    f"jax {jax.__version__}, mujoco {mujoco.__version__}, "
    f"dm_control {_version('dm_control')}, playground {_version('playground')}"
  )
  print(f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
  print("each cell: '=' where dm_control and Playground agree, else 'dm_control / Playground'")
  print(f"tasks in both ({len(selected)}): {', '.join(selected)}", flush=True)
  rows = [compare_task(t) for t in selected]
  if not argv:
    write_tables(rows)


def _version(dist: str) -> str:
  from importlib import metadata

  return metadata.version(dist)


if __name__ == "__main__":
  main(sys.argv[1:])
