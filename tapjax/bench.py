"""``tapjax bench``: throughput of physics, updates and the whole training step, one task.

    tapjax bench --task humanoid_walk   # or: make bench (its default TASK)

Prints a table and writes ``benchmarks/<task>.json`` and ``benchmarks/<task>.md``:

* physics only: env steps/s of the MJX task with 10 envs (``--full``: also 1 env, and the
  task's own bare ``step`` beside tapjax's env, which also draws a fresh reset state every
  step); ``tapjax bench --suites`` instead times every task of tapjax's own suite beside
  Playground's port of it, interleaved, and writes OUT/suites.{json,md};
* update only: TD3 / D4PG updates/s, Base / TAP-Self, float32 / bfloat16 matmuls
  (``--matmul-dtypes``), 10 seeds (``--full``: and 1), of the
  trainer's own ``update_step`` (sampling, the bound shaping method, the agent's update) on a
  full replay buffer; a method that needs a prior gets ``--prior RUN_DIR``'s or a random
  initialisation of the same networks, and its row says which;
* end to end: seed-steps/s of ``train_chunk`` (one env step + one critic update per seed, actor
  every ``policy_freq``), compile time and peak RSS, each in its own process so its RSS is its
  own, with the paper's 1e6-transition buffers;
* the update's matmul GFLOP/s (``update_flops``: every ``dot_general`` in the jaxpr of that
  same ``update_step``, so exactly the passes it runs) as a fraction of the large-GEMM rate of
  its own matmul dtype (2048^3, float32 or bfloat16 inputs with float32 accumulation),
  measured in the same run: the median of one measurement before each section and one at the
  end, since a single timing swings by half on this machine;
* scaling: seed-steps/s (members x env steps per second) of one config's seeds, of a 2x2
  ``--sweep`` grid of them (4x the members, one jitted call) and of that grid sharded over
  ``--scaling-devices`` devices (on CPU forced XLA host devices on the same cores, so the row
  measures the overhead of sharding, beside the grid on 1 of those host devices).

Timings are medians of repeated calls after a warm-up call. Compile time is the ahead-of-time
lowering and compilation of ``train_chunk`` (done before the buffers are allocated, as ``run``
does); init time is ``init``'s first call (its compile plus allocating the buffers). The
persistent compilation cache is off here, so compile times are cold.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tapjax.config import ALGOS, MATMUL_DTYPES, METHODS, TrainConfig, resolve
from tapjax.errors import TapjaxError

# ----------------------------------------------------------------------------- FLOP counts


def jaxpr_matmul_flops(jaxpr: Any) -> float:
  """Matmul FLOPs (2 per multiply-accumulate) of every ``dot_general`` in ``jaxpr`` and the
  jaxprs inside it (jit, custom derivatives, a scan body times its length; of a ``cond``'s
  branches the costliest). Elementwise work is left out."""
  from jax.extend import core as jex_core

  total = 0.0
  for eqn in jaxpr.eqns:
    if eqn.primitive.name == "dot_general":
      (contract, _), _ = eqn.params["dimension_numbers"]
      lhs = eqn.invars[0].aval.shape
      out = eqn.outvars[0].aval.shape
      total += 2.0 * math.prod(out) * math.prod(lhs[i] for i in contract)
      continue
    subs = [s.jaxpr if hasattr(s, "jaxpr") else s for s in jex_core.jaxprs_in_params(eqn.params)]
    costs = [jaxpr_matmul_flops(s) for s in subs]
    if not costs:
      continue
    if eqn.primitive.name == "cond":
      total += max(costs)
    else:
      total += sum(costs) * eqn.params.get("length", 1)
  return total


def update_flops(trainer: Any, prior_params: Any = None) -> float:
  """Matmul FLOPs of one ``trainer.update_step`` per seed, counted in its jaxpr (so every
  network pass the step really runs, shaping included, and nothing it does not): the actor
  step amortised over ``policy_freq`` (the mean of a step with and without it). Count a
  bfloat16 trainer on its float32 twin: it runs the same matmuls, but its jaxpr also holds
  gradient matmuls that XLA drops unused (its custom VJP returns both of a layer's)."""
  import jax

  from tapjax import replay as replay_lib
  from tapjax import sweep

  config = trainer.config
  hp = jax.tree.map(lambda x: x[0], sweep.hparams(config, 1))
  one = None if prior_params is None else jax.tree.map(lambda x: x[0], prior_params)
  ts = jax.eval_shape(trainer.init, np.int32(0), one)
  columns = tuple(c.name for c in trainer.method.columns)
  stage = replay_lib.stage_init(
    config.chunk_steps, trainer.env.obs_dim, trainer.env.action_dim, columns
  )
  key = jax.ShapeDtypeStruct((2,), np.uint32)

  def count(update_actor: bool) -> float:
    def step(ts, hp, buf, st, k1, k2):
      return trainer.update_step(ts, hp, buf, st, k1, k2, update_actor)

    return jaxpr_matmul_flops(jax.make_jaxpr(step)(ts, hp, ts.replay, stage, key, key).jaxpr)

  d = config.policy_freq
  return (count(True) + (d - 1) * count(False)) / d


# ----------------------------------------------------------------------------- timing


def _median_time(fn, reps: int) -> tuple[float, float]:
  """(first call seconds, median of ``reps`` later calls); ``fn`` blocks until done."""
  t0 = time.perf_counter()
  fn()
  first = time.perf_counter() - t0
  times = []
  for _ in range(reps):
    t0 = time.perf_counter()
    fn()
    times.append(time.perf_counter() - t0)
  return first, float(np.median(times))


def gemm_rate(dtype: str = "float32", n: int = 2048, reps: int = 5) -> float:
  """GFLOP/s of an n x n x n matmul with ``dtype`` inputs and float32 accumulation and
  result (as the networks' ``matmul_dtype`` runs them), all cores."""
  import jax
  import jax.numpy as jnp

  x = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32).astype(dtype)
  f = jax.jit(lambda x: jax.lax.dot(x, x, preferred_element_type=jnp.float32))
  _, t = _median_time(lambda: f(x).block_until_ready(), reps)
  return 2.0 * n**3 / t / 1e9


def _physics_call(task: str, num_envs: int, steps: int, bare: bool = False) -> Any:
  """A compiled call (blocking) that steps ``num_envs`` envs of ``task`` ``steps`` times in one
  ``lax.scan`` at a zero action: tapjax's env (it also draws a fresh reset state every step),
  or if ``bare`` the task's own ``step``. Compiled here, by a first call."""
  import jax
  import jax.numpy as jnp

  from tapjax.envs import load_task, make_env

  env = make_env(task)
  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  action = jnp.zeros((num_envs, env.action_dim))
  if bare:
    inner = load_task(task)
    step_fn, state = jax.vmap(inner.step), jax.jit(jax.vmap(inner.reset))(keys)
  else:
    step_fn, state = (lambda s, a: jax.vmap(env.step)(s, a)[0]), jax.jit(jax.vmap(env.reset))(keys)

  def body(s, _):
    return step_fn(s, action), None

  fn = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[0])
  call = lambda: jax.block_until_ready(fn(state))  # noqa: E731
  call()
  return call


def physics(
  task: str, num_envs: int, steps: int = 200, reps: int = 3, bare: bool = True
) -> dict[str, float]:
  """Env steps/s of ``num_envs`` envs stepped ``steps`` times under one jit: tapjax's env and,
  if ``bare``, the task's own bare step (no fresh reset draw; its compile costs about a minute
  at humanoid sizes)."""
  result = {
    "tapjax_env": num_envs * steps / _median_time(_physics_call(task, num_envs, steps), reps)[1]
  }
  if bare:
    call = _physics_call(task, num_envs, steps, bare=True)
    result["bare_step"] = num_envs * steps / _median_time(call, reps)[1]
  return result


def suite_physics(
  tasks: list[str], num_envs: int = 10, steps: int = 200, reps: int = 3
) -> list[dict[str, Any]]:
  """Env steps/s of each of ``tasks`` (tapjax's own ports) beside Playground's port of it, with
  ``num_envs`` envs through tapjax's env (fresh reset draws included), interleaved: after
  both compile, ``reps`` rounds of (ours, Playground's), so a drift of the machine's speed
  moves both alike. Each row: the median and range of each, and their ratio (ours /
  Playground's) as the median and range of the ratios within a round."""
  from tapjax.envs import PLAYGROUND_PREFIX, TASKS

  rows = []
  for task in tasks:
    theirs = PLAYGROUND_PREFIX + task
    calls = {"tapjax": _physics_call(task, num_envs, steps)}
    if theirs in TASKS:
      calls["playground"] = _physics_call(theirs, num_envs, steps)
    rates: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(reps):
      for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        rates[name].append(num_envs * steps / (time.perf_counter() - t0))
    row: dict[str, Any] = {"task": task, "envs": num_envs, "steps": steps, "reps": reps}
    for name, r in rates.items():
      row[name] = {"median": float(np.median(r)), "min": min(r), "max": max(r)}
    if "playground" in rates:
      ratios = [a / b for a, b in zip(rates["tapjax"], rates["playground"], strict=True)]
      row["ratio"] = {"median": float(np.median(ratios)), "min": min(ratios), "max": max(ratios)}
    rows.append(row)
    print(json.dumps(row), flush=True)
  return rows


def suite_table(rows: list[dict[str, Any]], header: str) -> str:
  """Markdown table of ``suite_physics`` rows."""
  lines = [
    header,
    "",
    "| task | tapjax env-steps/s | Playground env-steps/s | tapjax / Playground |",
    "|---|---:|---:|---:|",
  ]
  for r in rows:
    cells = []
    for key in ("tapjax", "playground", "ratio"):
      v = r.get(key)
      fmt = "{:.2f}" if key == "ratio" else "{:,.0f}"
      cells.append(
        "(no port)"
        if v is None
        else f"{fmt.format(v['median'])} ({fmt.format(v['min'])}-{fmt.format(v['max'])})"
      )
    lines.append(f"| {r['task']} | " + " | ".join(cells) + " |")
  return "\n".join(lines) + "\n"


def _suites_main(args: argparse.Namespace, argv: list[str] | None) -> dict[str, Any]:
  """``tapjax bench --suites``: ``suite_physics`` over the tasks given (all of tapjax's own)."""
  import platform

  import jax

  from tapjax.envs import TASKS

  ours = sorted(t for t, spec in TASKS.items() if spec.source == "tapjax")
  unknown = sorted(set(args.suites) - set(ours))
  if unknown:
    raise TapjaxError(
      f"--suites {' '.join(unknown)}: not a task of tapjax's own suite; valid: {', '.join(ours)}"
    )
  outputs = [Path(args.out) / f"suites.{ext}" for ext in ("json", "md")]
  existing = [str(p) for p in outputs if p.exists()]
  if existing and not args.overwrite:
    raise TapjaxError(
      f"{' and '.join(existing)} already exist; pass --overwrite to replace them, or another --out"
    )
  t0 = time.perf_counter()
  rows = suite_physics(args.suites or ours, 10, args.physics_steps, reps=3)
  command = "tapjax bench " + " ".join(argv if argv is not None else sys.argv[1:])
  machine = f"{platform.processor() or platform.machine()}, {jax.default_backend()}, " + (
    f"{len(__import__('os').sched_getaffinity(0))} cores"
  )
  result = {"command": command, "machine": machine, "date": time.strftime("%Y-%m-%d")}
  result |= {"rows": rows, "wall_s": time.perf_counter() - t0}
  header = (
    f"# tapjax bench --suites: physics env-steps/s, 10 envs, tapjax's env (a fresh reset draw "
    f"every step)\n\n`{command}` on {machine}, {result['date']}, {result['wall_s']:.0f} s. Each "
    "cell: median (min-max) of 3 timed calls of a 10-env x "
    f"{args.physics_steps}-step scan, ours and Playground's interleaved; the ratio is the "
    "median (min-max) of the 3 within-round ratios."
  )
  outputs[0].parent.mkdir(parents=True, exist_ok=True)
  outputs[0].write_text(json.dumps(result, indent=2) + "\n")
  outputs[1].write_text(suite_table(rows, header))
  print(outputs[1].read_text())
  return result


def bench_prior(config: TrainConfig, prior_dir: str | None) -> tuple[Any, str]:
  """The prior a method that needs one is timed with: ``prior_dir``'s (as a run loads it), or
  target networks of this config at a random initialisation (the same passes; HuRL then
  uses them as its h). Returns (prior or None, what it is)."""
  from tapjax import shaping
  from tapjax.priors import random_prior

  if not shaping.get(config.shaping).needs_prior:
    return None, ""
  if prior_dir is not None:
    return shaping.load_prior(dataclasses.replace(config, prior=prior_dir)), f"prior {prior_dir}"
  return random_prior(config), "prior: random init"


def updates(
  config: TrainConfig, seeds: int, n: int = 20, reps: int = 3, prior: Any = None
) -> dict[str, float]:
  """Updates/s per seed-update of the trainer's own ``update_step``, ``n`` per jitted call
  (actor every ``policy_freq``), on a full buffer of ``config.batch_size * 64`` random rows
  (extra columns uniform in [0, 100], the range of DMC returns)."""
  import jax
  import jax.numpy as jnp

  from tapjax import replay as replay_lib
  from tapjax import sweep
  from tapjax.trainer import make_trainer

  rows = config.batch_size * 64
  config = dataclasses.replace(
    resolve(config), seeds=seeds, steps=rows, buffer_size=rows, start_steps=0
  )
  if prior is not None and config.seeds != len(prior.prior_seeds):
    raise ValueError("the prior must have one slice per benchmarked seed")
  trainer = make_trainer(config, prior)
  prior_params = None if prior is None else prior.params
  o, a = trainer.env.obs_dim, trainer.env.action_dim
  columns = tuple(c.name for c in trainer.method.columns)

  def init(seed, prior_params):
    ts = trainer.init(seed, prior_params)
    # Random rows in the run's layout (compact: one long segment, obs_t = the next row's).
    fill = jax.random.uniform(jax.random.PRNGKey(seed + 1000), (rows, 2 * o + a + 1 + len(columns)))
    buf = ts.replay.replace(
      obs_tm1=fill[:, :o],
      a_tm1=fill[:, o : o + a] * 2 - 1,
      r_t=fill[:, o + a],
      discount_t=jnp.ones(rows),
      size=jnp.asarray(rows, jnp.int32),
      extras={c: 100.0 * fill[:, 2 * o + a + 1 + j] for j, c in enumerate(columns)},
    )
    if config.compact_replay:
      buf = buf.replace(tail=fill[0, o + a + 1 : 2 * o + a + 1])
    else:
      buf = buf.replace(obs_t=fill[:, o + a + 1 : 2 * o + a + 1])
    return ts.replace(replay=buf)

  stage = replay_lib.stage_init(1, o, a, columns)  # nothing staged: count 0

  def run_updates(ts, hp):
    buffer = ts.replay

    def period(carry, _):
      ts, key = carry
      for j in range(config.policy_freq):
        key, k_sample, k_update = jax.random.split(key, 3)
        last = j == config.policy_freq - 1
        agent, _ = trainer.update_step(ts, hp, buffer, stage, k_sample, k_update, last)
        ts = ts.replace(agent=agent)
      return (ts, key), None

    carry = (ts.replace(replay=None), ts.key)
    (ts, key), _ = jax.lax.scan(period, carry, None, length=n // config.policy_freq)
    return ts.replace(replay=buffer, key=key)

  seeds_arr = np.arange(seeds, dtype=np.int32)
  states = jax.jit(jax.vmap(init))(seeds_arr, prior_params)
  f = jax.jit(jax.vmap(run_updates), donate_argnums=0)
  hp = sweep.hparams(config, seeds)
  box = [states]

  def call():
    box[0] = jax.block_until_ready(f(box[0], hp))

  _, t = _median_time(call, reps)
  per_s = seeds * n / t
  if config.matmul_dtype != "float32":  # the same matmuls; see update_flops
    trainer = make_trainer(dataclasses.replace(config, matmul_dtype="float32"), prior)
  flops = update_flops(trainer, prior_params)
  return {"updates_per_s": per_s, "gflop_per_update": flops / 1e9, "gflops": per_s * flops / 1e9}


def end_to_end(
  config: TrainConfig, chunks: int = 2, prior_dir: str | None = None
) -> dict[str, Any]:
  """``train_chunk`` throughput of ``config``'s members (its sweep's grid points x seeds,
  sharded over ``config.devices``; start_steps 0: every step updates)."""
  import jax

  from tapjax import parallel, sweep
  from tapjax.trainer import compile_trainer, make_trainer, release_freed_memory

  config = resolve(config)
  prior, _ = bench_prior(config, prior_dir)
  seeds, hp = sweep.member_seeds(config), sweep.hparams(config)
  prior_params = None if prior is None else sweep.per_member(prior.params, config)
  mesh = parallel.make_mesh(config.devices, len(seeds))
  compiled = compile_trainer(make_trainer(config, prior), mesh)
  # Compiled ahead of time, before the buffers exist, as ``tapjax.train.run`` does.
  t0 = time.perf_counter()
  abstract = jax.eval_shape(compiled.init, seeds, prior_params)
  train_chunk = compiled.train_chunk.lower(abstract, hp).compile()
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  init = compiled.init.lower(seeds, prior_params).compile()
  release_freed_memory()
  box = [jax.block_until_ready(init(seeds, prior_params))]
  init_s = time.perf_counter() - t0

  def call():
    box[0], m = train_chunk(box[0], hp)
    jax.block_until_ready(box[0])
    box.append(m)

  _, t = _median_time(call, chunks)
  return {
    "members": len(seeds),
    "devices": 1 if mesh is None else mesh.size,
    "seed_steps_per_s": len(seeds) * config.chunk_steps / t,
    "compile_s": compile_s,
    "init_s": init_s,
    "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    "critic_loss_finite": bool(np.isfinite(np.asarray(box[-1]["critic_loss"])).all()),
  }


# ----------------------------------------------------------------------------- driver


def _e2e_subprocess(
  config: TrainConfig, chunks: int, prior_dir: str | None, cpu_devices: int = 0
) -> dict[str, Any]:
  """Runs ``end_to_end`` in a fresh process, so compile time is cold and RSS is its own;
  ``cpu_devices`` > 0 splits the CPU into that many XLA host devices there."""
  import os

  cmd = [sys.executable, "-m", "tapjax.bench", "--_e2e", config.to_json(), "--chunks", str(chunks)]
  if prior_dir is not None:
    cmd += ["--prior", prior_dir]
  env = dict(os.environ)
  if cpu_devices:
    flag = f"--xla_force_host_platform_device_count={cpu_devices}"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flag}".strip()
  proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
  if proc.returncode:
    raise RuntimeError(f"end-to-end benchmark failed:\n{proc.stderr[-2000:]}")
  return json.loads(proc.stdout.strip().splitlines()[-1])


def _vs_float32(row: dict[str, Any], rows: list[dict[str, Any]], key: str) -> str:
  """``row[key]`` over that of its float32 sibling (same algo, shaping, seeds) in ``rows``."""
  same = ("algo", "shaping", "seeds")
  for other in rows:
    if other["matmul_dtype"] == "float32" and all(other[k] == row[k] for k in same):
      return f"{row[key] / other[key]:.2f}"
  return "-"


def _table(result: dict[str, Any]) -> str:
  r = result
  lines = [
    f"# tapjax bench: {r['task']} (obs {r['obs_dim']}, action {r['action_dim']})",
    "",
    f"Command: `{r['command']}`  ",
    f"Machine: {r['machine']}; date {r['date']}; replay {r['replay_bytes_per_transition']} "
    f"bytes per transition ({r['replay_bytes_per_transition'] * 1e6 / 2**30:.2f} GiB per seed "
    "at 1e6).  ",
    "Large-GEMM rate (2048^3, float32 accumulation; median of the measurements listed, one "
    "before each section and one at the end): "
    + "; ".join(
      f"{dt} inputs {r['gemm_gflops'][dt]:.1f} GFLOP/s ("
      + ", ".join(f"{g:.0f}" for g in r["gemm_samples"][dt])
      + ")"
      for dt in r["gemm_gflops"]
    )
    + ".",
    "",
    "| physics only | envs | env steps/s |",
    "|---|---:|---:|",
  ]
  for p in r["physics"]:
    lines.append(f"| tapjax env (step + fresh reset state) | {p['envs']} | {p['tapjax_env']:.0f} |")
    if "bare_step" in p:
      lines.append(f"| the task's own step alone | {p['envs']} | {p['bare_step']:.0f} |")
  lines += [
    "",
    "| update only | matmul | seeds | updates/s | x float32 | GFLOP/update | matmul GFLOP/s "
    "| of its GEMM rate |",
    "|---|---|---:|---:|---:|---:|---:|---:|",
  ]
  for u in r["updates"]:
    label = f"{u['algo']} {u['shaping']}" + (f" ({u['prior']})" if u.get("prior") else "")
    lines.append(
      f"| {label} | {u['matmul_dtype']} | {u['seeds']} | {u['updates_per_s']:.1f} | "
      f"{_vs_float32(u, r['updates'], 'updates_per_s')} | {u['gflop_per_update']:.3f} | "
      f"{u['gflops']:.1f} | {u['gflops'] / r['gemm_gflops'][u['matmul_dtype']]:.2f} |"
    )
  lines += [
    "",
    "| end to end | matmul | seeds | seed-steps/s | x float32 | compile s | init s | peak RSS GiB "
    "| buffer |",
    "|---|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for e in r["end_to_end"]:
    lines.append(
      f"| {e['algo']} {e['shaping']} | {e['matmul_dtype']} | {e['seeds']} | "
      f"{e['seed_steps_per_s']:.1f} | {_vs_float32(e, r['end_to_end'], 'seed_steps_per_s')} | "
      f"{e['compile_s']:.1f} | {e['init_s']:.1f} | {e['peak_rss_gib']:.2f} | "
      f"{e['buffer_size']:.0e} |"
    )
  if r.get("scaling"):
    one = r["scaling"][0]["seed_steps_per_s"]
    lines += [
      "",
      "| scaling: td3 tap-self, float32 | members | devices | seed-steps/s | x one config | "
      "compile s | peak RSS GiB | buffer |",
      "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for e in r["scaling"]:
      lines.append(
        f"| {e['row']} | {e['members']} | {e['devices']} | {e['seed_steps_per_s']:.1f} | "
        f"{e['seed_steps_per_s'] / one:.2f} | {e['compile_s']:.1f} | {e['peak_rss_gib']:.2f} | "
        f"{e['buffer_size']:.0e} |"
      )
  if "section_s" in r:
    parts = ", ".join(f"{k} {v:.0f} s" for k, v in r["section_s"].items())
    lines += ["", f"Benchmark wall time {r['wall_s']:.0f} s ({parts})."]
  return "\n".join(lines) + "\n"


def _validated(config: TrainConfig, args: argparse.Namespace) -> TrainConfig:
  """``config`` resolved and checked as a run of it would be (for a method that needs a
  prior, with ``--prior`` or the random one standing in for it)."""
  from tapjax import shaping
  from tapjax.config import validate

  config = resolve(config)
  needs = shaping.get(config.shaping).needs_prior
  validate(dataclasses.replace(config, prior=(args.prior or "<random init>") if needs else None))
  return config


def main(argv: list[str] | None = None) -> dict[str, Any]:
  parser = argparse.ArgumentParser(prog="tapjax bench", description=__doc__.split("\n\n")[0])
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument(
    "--full",
    action="store_true",
    help="also the 1-env/1-seed rows, Playground's bare step and D4PG end to end (about 3x the "
    "default's time)",
  )
  parser.add_argument(
    "--seeds", type=int, nargs="+", default=None, help="default: 10 (--full: 1 10)"
  )
  parser.add_argument(
    "--algos", nargs="+", default=["td3", "d4pg"], choices=ALGOS, help="update-only algos"
  )
  parser.add_argument("--shapings", nargs="+", default=["base", "tap-self"], choices=list(METHODS))
  parser.add_argument(
    "--matmul-dtypes",
    nargs="+",
    default=list(MATMUL_DTYPES),
    choices=MATMUL_DTYPES,
    help="each update-only and end-to-end row runs in each of these (default: both)",
  )
  parser.add_argument(
    "--e2e",
    nargs="+",
    default=None,
    help="end-to-end runs as algo:shaping:seeds, each in every --matmul-dtypes; default "
    "td3:base:10 td3:tap-self:10 (--full adds td3:base:1 d4pg:base:10 d4pg:tap-self:10)",
  )
  parser.add_argument("--chunk-steps", type=int, default=100, help="env steps per timed call")
  parser.add_argument("--chunks", type=int, default=2, help="timed calls after the first")
  parser.add_argument("--buffer-size", type=int, default=1_000_000)
  parser.add_argument("--updates", type=int, default=20, help="updates per timed call")
  parser.add_argument("--physics-steps", type=int, default=200)
  parser.add_argument(
    "--out",
    default="runs/bench",
    help="writes OUT/TASK.json and OUT/TASK.md (the committed ones: --out benchmarks --overwrite)",
  )
  parser.add_argument(
    "--overwrite", action="store_true", help="allow replacing an existing OUT/TASK.{json,md}"
  )
  parser.add_argument(
    "--prior",
    default=None,
    help="RUN_DIR whose saved target networks shape the methods that need a prior (tap-same, "
    "tap-cross, hurl); default: target networks at a random initialisation (the same passes)",
  )
  parser.add_argument(
    "--scaling-seeds",
    type=int,
    default=2,
    help="scaling rows (td3 tap-self, float32): this many seeds as one config, as a 2x2 grid "
    "(--sweep critic_lr=1e-3,3e-4 --sweep shaping_scale=0,1) and that grid sharded over "
    "--scaling-devices; 0 skips them",
  )
  parser.add_argument(
    "--scaling-devices",
    type=int,
    default=2,
    help="devices of the sharded scaling row: on CPU, XLA host devices forced in its process "
    "(the same cores: it measures sharding's overhead, not a gain), else local devices",
  )
  parser.add_argument("--scaling-buffer", type=int, default=100_000, help="per member")
  parser.add_argument(
    "--suites",
    nargs="*",
    default=None,
    metavar="TASK",
    help="only physics: env-steps/s (10 envs) of these tasks of tapjax's own suite (none "
    "given: all) beside Playground's port of each, interleaved; writes OUT/suites.{json,md}",
  )
  parser.add_argument("--_e2e", default=None, help=argparse.SUPPRESS)
  args = parser.parse_args(argv)
  if args.seeds is None:
    args.seeds = [1, 10] if args.full else [10]
  if args.e2e is None:
    args.e2e = ["td3:base:10", "td3:tap-self:10"]
    if args.full:
      args.e2e += ["td3:base:1", "d4pg:base:10", "d4pg:tap-self:10"]

  from tapjax.envs import file_safe

  if args.suites is not None:
    return _suites_main(args, argv)
  name = file_safe(args.task)
  outputs = [Path(args.out) / f"{name}.{ext}" for ext in ("json", "md")]
  existing = [str(p) for p in outputs if p.exists()]
  if existing and not args.overwrite and args._e2e is None:  # checked before any timing
    raise TapjaxError(
      f"{' and '.join(existing)} already exist; pass --overwrite to replace them, or another --out"
    )
  if args._e2e is not None:  # child process of _e2e_subprocess
    config = TrainConfig.from_dict(json.loads(args._e2e))
    print(json.dumps(end_to_end(config, args.chunks, args.prior)))
    return {}

  import platform

  import jax

  from tapjax import replay as replay_lib
  from tapjax.envs import task_spec

  spec = task_spec(args.task)
  base = TrainConfig(task=args.task, progress=False)
  result: dict[str, Any] = {
    "task": args.task,
    "obs_dim": spec.obs_dim,
    "action_dim": spec.action_dim,
    "command": "tapjax bench " + " ".join(argv if argv is not None else sys.argv[1:]),
    "machine": f"{platform.processor() or platform.machine()}, {jax.device_count()} "
    f"{jax.default_backend()} device(s), {len(__import__('os').sched_getaffinity(0))} cores",
    "date": time.strftime("%Y-%m-%d"),
    "replay_bytes_per_transition": replay_lib.bytes_per_transition(
      spec.obs_dim, spec.action_dim, base.compact_replay
    ),
  }
  t_all = time.perf_counter()
  section_s = result["section_s"] = {}
  gemm_samples = result["gemm_samples"] = {dt: [] for dt in args.matmul_dtypes}

  @contextlib.contextmanager
  def section(name):  # wall seconds of each section, so a slow benchmark says where its time went
    t0 = time.perf_counter()
    yield
    section_s[name] = round(section_s.get(name, 0.0) + time.perf_counter() - t0, 1)

  def gemm():  # one sample per dtype before each section and at the end; the table: medians
    with section("gemm"):
      for dt, samples in gemm_samples.items():
        samples.append(gemm_rate(dt))
    last = {dt: round(v[-1], 1) for dt, v in gemm_samples.items()}
    print("large GEMM GFLOP/s:", last, flush=True)

  gemm()
  result["physics"] = []
  with section("physics"):
    for n in args.seeds:
      p = physics(args.task, n, args.physics_steps, bare=args.full)
      result["physics"].append({"envs": n, **p})
      print(f"physics, {n} envs: {p}", flush=True)

  gemm()
  result["updates"] = []
  with section("updates"):
    for algo in args.algos:
      for shaping in args.shapings:
        for n in args.seeds:
          for dt in args.matmul_dtypes:
            config = dataclasses.replace(base, algo=algo, shaping=shaping, seeds=n, matmul_dtype=dt)
            config = _validated(config, args)
            prior, which = bench_prior(config, args.prior)
            u = updates(config, n, args.updates, prior=prior)
            row = {"algo": algo, "shaping": shaping, "seeds": n, "matmul_dtype": dt}
            result["updates"].append({**row, **({"prior": which} if which else {}), **u})
            print(f"update {algo} {shaping}, {n} seeds, {dt}: {u}", flush=True)

  gemm()
  result["end_to_end"] = []
  with section("end_to_end"):
    for spec_ in args.e2e:
      algo, shaping, n = spec_.split(":")
      for dt in args.matmul_dtypes:
        config = dataclasses.replace(
          base,
          algo=algo,
          shaping=shaping,
          seeds=int(n),
          steps=max(args.buffer_size, args.chunk_steps),
          start_steps=0,
          chunk_steps=args.chunk_steps,
          buffer_size=args.buffer_size,
          matmul_dtype=dt,
        )
        config = _validated(config, args)
        e = _e2e_subprocess(config, args.chunks, args.prior)
        row = {"algo": algo, "shaping": shaping, "seeds": int(n), "matmul_dtype": dt}
        result["end_to_end"].append({**row, "buffer_size": args.buffer_size, **e})
        print(f"end to end {algo} {shaping}, {n} seeds, {dt}: {e}", flush=True)
  result["scaling"] = []
  if args.scaling_seeds:
    gemm()
    with section("scaling"):
      cpu = jax.default_backend() == "cpu"
      n_dev = args.scaling_devices
      grid = ("critic_lr=1e-3,3e-4", "shaping_scale=0,1")
      rows = [("one config", (), 1, 0), ("2x2 grid", grid, 1, 0)]
      if cpu:  # the same grid in a process whose CPU is split into n_dev host devices
        rows.append((f"2x2 grid, {n_dev} host devices, run on 1", grid, 1, n_dev))
      rows.append((f"2x2 grid, sharded over {n_dev} devices", grid, n_dev, n_dev if cpu else 0))
      for label, specs, devices, cpu_devices in rows:
        config = dataclasses.replace(
          base,
          shaping="tap-self",
          seeds=args.scaling_seeds,
          sweep=specs,
          devices=devices,
          steps=max(args.scaling_buffer, args.chunk_steps),
          start_steps=0,
          chunk_steps=args.chunk_steps,
          buffer_size=args.scaling_buffer,
        )
        config = _validated(config, args)
        e = _e2e_subprocess(config, args.chunks, None, cpu_devices)
        result["scaling"].append({"row": label, "buffer_size": args.scaling_buffer, **e})
        print(f"scaling, {label}: {e}", flush=True)
  gemm()
  result["gemm_gflops"] = {dt: float(np.median(v)) for dt, v in gemm_samples.items()}
  result["wall_s"] = time.perf_counter() - t_all

  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  outputs[0].write_text(json.dumps(result, indent=2) + "\n")
  table = _table(result)
  outputs[1].write_text(table)
  print(table)
  print(f"wrote {outputs[0]} and .md; total {result['wall_s']:.0f} s")
  return result


if __name__ == "__main__":
  main()
