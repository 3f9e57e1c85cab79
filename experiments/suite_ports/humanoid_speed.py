"""10-env steps/s of tapjax's humanoid_walk against Playground's, and where the time goes.

    .venv/bin/python experiments/suite_ports/humanoid_speed.py     # humanoid_speed.csv

Each row is one compiled call that runs 10 envs for 100 steps in one ``lax.scan`` at a zero
action (the humanoid falls from its initial pose and lies on the floor, so contacts are active
in most steps), after a first (compiling) call. This shared machine's speed drifts by tens of
percent within minutes, so the calls are interleaved: ``ROUNDS`` rounds of one call of each
row, the order rotated by one each round (``tapjax.bench.time_rounds``), and each row's median
(and range) over the rounds is reported. The committed humanoid_speed.csv was timed before the
rotation, in one fixed order every round. Rows:

- ``tapjax_env``: ``jit(vmap(make_env("humanoid_walk").step))``, the trainer's step (a fresh
  reset is drawn at every step and selected where an episode ends);
- ``playground_env``: the same for ``playground/humanoid_walk`` (Playground's port: 4 Newton
  iterations, no eulerdamp, 16 contact candidates instead of 161, no touch/force sensors);
- ``port_step``: the port's own ``step`` alone (no reset draw);
- ``port_reset``: the port's ``reset`` alone (8 tries of kinematics + the closed-form
  clearance), one per env and step;
- ``port_step_mjx_touch``: ``port_step`` with MJX's own touch sensors (``mjx.sensor_acc``)
  instead of ``Humanoid.touch_sensors``;
- ``port_step_scan_linesearch``: that, and MJX's line search as it is (a 50-step
  ``lax.scan``), i.e. without ``humanoid.line_search_as_while_loop``;
- ``port_step_before``: that, and every sensor in every substep, as ``mjx.step`` computes
  them: the port before its three speed-ups, none of which changes the physics.

Env steps/s = 10 envs x 100 steps / seconds per call. After the rounds, the final states of
the ``port_step*`` rows (100 chaotic steps from the same start) are compared: qpos and qvel
must be equal bit for bit (printed, and a ``same_as_port_step`` column); the largest sensordata
difference is printed too (the touch sums are in another order).
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

ROOT = Path(__file__).parents[2]
jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache" / "humanoid_dev"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import jax.numpy as jnp  # noqa: E402
from mujoco import mjx  # noqa: E402

from tapjax import bench  # noqa: E402
from tapjax.envs import make_env  # noqa: E402
from tapjax.ports import humanoid  # noqa: E402
from tapjax.ports.base import sync_pos_vel  # noqa: E402

OUT = Path(__file__).with_name("humanoid_speed.csv")
ENVS, STEPS, ROUNDS = 10, 100, 7


class MjxTouch(humanoid.Humanoid):
  """The port with MJX's own touch sensors."""

  def acceleration_sensors(self, d):
    return mjx.sensor_acc(self.mjx_model, d)


class ScanLineSearch(MjxTouch):
  """... and MJX's own (scanned) line search."""

  def forward(self, m, d):
    original = humanoid.line_search_as_while_loop
    humanoid.line_search_as_while_loop = _unchanged
    try:
      return super().forward(m, d)
    finally:
      humanoid.line_search_as_while_loop = original


class Before(ScanLineSearch):
  """... and every sensor computed in every substep (``mjx.step``'s way)."""

  def physics_step(self, data, ctrl):
    data = data.replace(ctrl=ctrl)

    def substep(d, _):
      d = self.forward(self.mjx_model, d)
      d = mjx.sensor_acc(self.mjx_model, d)
      return mjx.euler(self.mjx_model, d), None

    data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
    return sync_pos_vel(self.mjx_model, data)


class _unchanged:  # a do-nothing context manager factory
  def __enter__(self):
    return None

  def __exit__(self, *exc):
    return False


def scanned(step_fn, state):
  """A blocking call: ``STEPS`` of ``step_fn`` from ``state`` in one jit; returns the end."""
  fn = jax.jit(lambda s: jax.lax.scan(lambda s, _: (step_fn(s), None), s, None, length=STEPS)[0])
  return lambda: jax.block_until_ready(fn(state))


def calls():
  keys = jax.random.split(jax.random.PRNGKey(0), ENVS)
  out = {}
  for name, task in (
    ("tapjax_env", "humanoid_walk"),
    ("playground_env", "playground/humanoid_walk"),
  ):
    env = make_env(task)
    action = jnp.zeros((ENVS, env.action_dim))
    state = jax.jit(jax.vmap(env.reset))(keys)
    out[name] = scanned(lambda s, env=env, a=action: jax.vmap(env.step)(s, a)[0], state)
  port = humanoid.walk()
  start = jax.jit(jax.vmap(port.reset))(keys)
  action = jnp.zeros((ENVS, port.action_size))
  for name, variant in (
    ("port_step", port),
    ("port_step_mjx_touch", MjxTouch(humanoid.WALK_SPEED)),
    ("port_step_scan_linesearch", ScanLineSearch(humanoid.WALK_SPEED)),
    ("port_step_before", Before(humanoid.WALK_SPEED)),
  ):
    out[name] = scanned(lambda s, p=variant, a=action: jax.vmap(p.step)(s, a), start)

  def resets(carry):  # a fresh reset per env and step, from fresh keys
    k, total = carry
    k = jax.vmap(lambda x: jax.random.split(x)[0])(k)
    return k, total + jnp.sum(jax.vmap(port.reset)(k).obs)

  out["port_reset"] = scanned(resets, (keys, jnp.zeros(())))
  return out


def main() -> None:
  rows, compiled, ends = [], {}, {}
  for name, call in calls().items():
    t0 = time.perf_counter()
    ends[name] = call()
    compiled[name] = call
    rows.append({"round": 0, "row": name, "compile_s": f"{time.perf_counter() - t0:.1f}"})
    print(rows[-1], flush=True)
  for name, seconds in bench.time_rounds(compiled, ROUNDS).items():
    rate = bench.spread([ENVS * STEPS / t for t in seconds])
    row = {"round": f"median of {ROUNDS}", "row": name, "steps_per_s": f"{rate['median']:.1f}"}
    row["min"], row["max"] = f"{rate['min']:.1f}", f"{rate['max']:.1f}"
    row["load_1min"] = f"{os.getloadavg()[0]:.1f}"  # other jobs on this shared machine
    rows.append(row)
    print(row, flush=True)
  ref = ends["port_step"].pipeline_state
  for name in ("port_step_mjx_touch", "port_step_scan_linesearch", "port_step_before"):
    other = ends[name].pipeline_state
    same = all(bool((getattr(ref, f) == getattr(other, f)).all()) for f in ("qpos", "qvel"))
    dq = float(jnp.abs(ref.qvel - other.qvel).max())
    ds = float(jnp.abs(ref.sensordata - other.sensordata).max())
    print(
      f"{name}: qpos, qvel after {STEPS} steps equal to port_step's: {same} ({dq}); "
      f"sensordata within {ds:.2e}"
    )
    rows.append({"round": "end", "row": name, "same_as_port_step": same})
  fields = ["round", "row", "compile_s", "steps_per_s", "min", "max", "load_1min"]
  fields.append("same_as_port_step")
  with OUT.open("w", newline="") as f:
    writer = csv.DictWriter(f, fields)
    writer.writeheader()
    writer.writerows(rows)
  print(f"wrote {OUT}")


if __name__ == "__main__":
  main()
