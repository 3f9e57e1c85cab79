"""``tapjax bench``: throughput of physics, updates and the whole training step, one task.

    tapjax bench --task humanoid_walk   # or: make bench (its default TASK)

Prints a table and writes ``benchmarks/<task>.json`` and ``benchmarks/<task>.md``.

**Method: interleaved rounds.** This machine's speed drifts by a third within minutes (its
large-GEMM rate went 186, 213, 217, 163 GFLOP/s in one run), so rows timed one after another
compare the machine's moments, not the code. Every section therefore compiles all its programs
first (``--compile-threads`` at a time, default one after another), then times
``--rounds`` interleaved rounds: each round calls every row's program once, in an order rotated
by one each round (A B C, B C A, C A B, ...), each call a second or a few. A row's figure is the
median over the rounds, with its min-max; a ratio of two rows is the median of their per-round
ratios (two calls of one round, seconds apart, so a drift between rounds cancels), with the
min-max of those, and is printed "not resolved" when its spread, half that min-max range, is at
least its distance from 1 (``ratio_of_rounds``). The large-GEMM rate of each matmul dtype is
sampled before the first round and after every round of every section (per round, not per
row: per row would multiply its cost, given in the table's last line, by the rows of a round):
the table gives how far it moved, and an update row's fraction of it uses, in each round, the
mean of the two samples around that round.

The sections (the default, ``make bench``, about 10 minutes at humanoid sizes on 2 cores):

* physics only: env steps/s of the MJX task with 10 envs at uniform random actions
  (``--physics-actions zero``: at zero actions; MJX's solver iterates until it converges, so a
  step costs what the state makes it) (``--full``: also 1 env, and the task's own bare ``step``
  beside tapjax's env, which also draws a fresh reset state every step); ``tapjax bench
  --suites`` instead times every task of tapjax's own suite beside Playground's port of it,
  interleaved, and writes OUT/suites.{json,md};
* update only: TD3 updates/s, Base / TAP-Self, float32 / bfloat16 matmuls (``--matmul-dtypes``),
  10 seeds (``--full``: also D4PG, and 1 seed), of the trainer's own ``update_step`` (sampling,
  the bound shaping method, the agent's update) on a full replay buffer, all rows compiled in
  this process and timed in the same rounds; a method that needs a prior gets ``--prior
  RUN_DIR``'s or a random initialisation of the same networks, and its row says which. Each
  row's matmul GFLOP/s (``update_flops``: every ``dot_general`` in the jaxpr of that same
  ``update_step``, so exactly the passes it runs) as a fraction of the large-GEMM rate of its
  own matmul dtype (2048^3, float32 or bfloat16 inputs with float32 accumulation);
* end to end: seed-steps/s of ``train_chunk`` (one env step + one critic update per seed, actor
  every ``policy_freq``), TD3 Base and TAP-Self in both dtypes with 10 seeds (``--full``: also
  TD3 Base 1 seed, and D4PG), all of one algo in ONE child process (cold compile, and none of
  this process's memory) that compiles them all and then times interleaved rounds of their
  ``train_chunk`` calls; their replay buffers (``--buffer-size``, default 2e5 per seed, so that
  all of them fit in memory together) are smaller than the paper's 1e6;
* memory and compile: ONE config (``--memory``, default TD3 TAP-Self, 10 seeds, float32) alone
  in its own child process at the paper's 1e6 buffers (``--memory-buffer-size``): its peak RSS,
  its cold compile (lowering + XLA compile of ``train_chunk``, alone, no persistent cache) and
  the same compile again from a warm persistent cache (compiled into a fresh cache directory,
  ``jax.clear_caches()``, compiled again: what a second ``tapjax train`` of it pays);
* scaling (``--full``, or ``--scaling-seeds N``): seed-steps/s (members x env steps per second)
  of one config's seeds, of a 2x2 ``--sweep`` grid of them (4x the members, one jitted call)
  and of that grid sharded over ``--scaling-devices`` devices, interleaved in one child process
  (on CPU one with that many forced XLA host devices on the same cores, so the sharded row
  measures the overhead of sharding beside the grid on 1 of those devices).

Each executable makes one untimed call before the rounds (a first call pays one-off costs).
Compile time is the ahead-of-time lowering and compilation of the timed program (for
``train_chunk`` done before the buffers are allocated, as ``run`` does), cold: the persistent
compilation cache is off except for the memory row's warm figure. ``--compile-threads 2``
compiles two programs at a time in Python threads: XLA compiles in its own worker threads (a
cartpole train chunk: 0.18 of 39 CPU-seconds in the calling thread), so the GIL
does not serialise them, but whether it shortens the wall time on 2 cores was not measurable on
a loaded machine, so the default is 1 (each row's compile then ran alone; the end-to-end
process's compile wall time is in the table, for an A/B of the flag). Init time is ``init``'s
compile plus its first call (allocating the buffers).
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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tapjax.choices import ALGOS, MATMUL_DTYPES, SHAPINGS
from tapjax.config import TrainConfig, resolve
from tapjax.errors import TapjaxError, check_out_dir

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
  step amortised over the agent's schedule (the mean over its ``period`` of updates). Count a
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

  def count(index: int) -> float:
    def step(ts, hp, buf, st, k1, k2):
      return trainer.update_step(ts, hp, buf, st, k1, k2, index)

    return jaxpr_matmul_flops(jax.make_jaxpr(step)(ts, hp, ts.replay, stage, key, key).jaxpr)

  d = trainer.agent.period
  return sum(count(j) for j in range(d)) / d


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


_GEMMS: dict[tuple[str, int], tuple[Any, Any]] = {}  # (dtype, n) -> (executable, input)


def gemm_rate(dtype: str = "float32", n: int = 2048, reps: int = 5) -> float:
  """GFLOP/s of an n x n x n matmul with ``dtype`` inputs and float32 accumulation and
  result (as the networks' ``matmul_dtype`` runs them), all cores: the median of ``reps``
  calls after one untimed call. Compiled once per (dtype, n) and kept, so that sampling it
  between rounds costs only its calls."""
  import jax
  import jax.numpy as jnp

  if (dtype, n) not in _GEMMS:
    x = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32).astype(dtype)
    f = jax.jit(lambda x: jax.lax.dot(x, x, preferred_element_type=jnp.float32))
    _GEMMS[dtype, n] = (f.lower(x).compile(), x)
  f, x = _GEMMS[dtype, n]
  _, t = _median_time(lambda: f(x).block_until_ready(), reps)
  return 2.0 * n**3 / t / 1e9


class GemmSamples:
  """The large-GEMM rate of each matmul dtype (``gemm_rate``), sampled each time this is
  called (between rounds), kept in order in ``samples``; ``seconds`` is what sampling cost."""

  def __init__(self, dtypes: Sequence[str], reps: int = 3):
    self.samples: dict[str, list[float]] = {dt: [] for dt in dtypes}
    self.reps, self.seconds = reps, 0.0

  def __call__(self) -> None:
    t0 = time.perf_counter()
    for dt, samples in self.samples.items():
      samples.append(gemm_rate(dt, reps=self.reps))
    self.seconds += time.perf_counter() - t0

  def count(self) -> int:
    return min((len(s) for s in self.samples.values()), default=0)

  def around(self, dtype: str, start: int, r: int) -> float:
    """The mean of the samples just before and just after round ``r`` of the rounds whose
    first sample is ``samples[dtype][start]``."""
    s = self.samples[dtype]
    return (s[start + r] + s[start + r + 1]) / 2


def time_rounds(
  calls: dict[str, Callable[[], Any]], rounds: int, between: Callable[[], None] | None = None
) -> dict[str, list[float]]:
  """Seconds of each call in each of ``rounds`` interleaved rounds: every round makes each
  call once, round r in the order rotated by r (A B C, B C A, C A B, ...), so each row takes
  every place in turn and a drift of the machine's speed reaches every row alike.
  ``between`` (a GEMM sample) runs before the first round and after each one."""
  names = list(calls)
  times: dict[str, list[float]] = {name: [] for name in names}
  if between is not None:
    between()
  for r in range(rounds):
    k = r % len(names)
    for name in names[k:] + names[:k]:
      t0 = time.perf_counter()
      calls[name]()
      times[name].append(time.perf_counter() - t0)
    if between is not None:
      between()
  return times


def spread(values: Sequence[float]) -> dict[str, float]:
  """Median, min and max of a row's per-round figures."""
  return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values))}


def ratio_of_rounds(num: Sequence[float], den: Sequence[float]) -> dict[str, Any]:
  """The ratio of two rows timed in the same rounds, from their per-round rates (pass times
  the other way round): the median of the per-round ratios ``num[r] / den[r]`` (two calls
  seconds apart, so a drift of the machine between rounds cancels), their min and max, and
  ``resolved``: whether the ratio is told apart from 1, i.e. its spread, half its min-max
  range, is smaller than its distance from 1 (so a ratio of exactly 1 is never resolved; with
  2 rounds: both ratios on the same side of 1)."""
  if len(num) != len(den) or not num:
    raise ValueError(f"per-round figures of unequal or no length: {len(num)} and {len(den)}")
  ratios = [a / b for a, b in zip(num, den, strict=True)]
  median, lo, hi = float(np.median(ratios)), float(min(ratios)), float(max(ratios))
  resolved = (hi - lo) / 2 < abs(median - 1)
  return {"median": median, "min": lo, "max": hi, "rounds": len(ratios), "resolved": resolved}


def ratio_cell(ratio: dict[str, Any]) -> str:
  """``1.23 (1.10-1.31)``, or ``not resolved: 1.02 (0.95-1.10)`` (``ratio_of_rounds``)."""
  cell = f"{ratio['median']:.2f} ({ratio['min']:.2f}-{ratio['max']:.2f})"
  return cell if ratio["resolved"] else f"not resolved: {cell}"


def _cell(s: dict[str, float], fmt: str = "{:.1f}") -> str:
  return f"{fmt.format(s['median'])} ({fmt.format(s['min'])}-{fmt.format(s['max'])})"


# ----------------------------------------------------------------------------- programs


@dataclasses.dataclass
class Program:
  """One timed row of a section. ``lowers``: callables that trace its jitted functions (the
  timed one first, then helpers such as its ``init``), each returning a ``jax.stages.Lowered``;
  ``setup(executables)`` allocates its inputs and returns the blocking call that is timed
  (whose result is kept as the row's last output); ``work``: units one call does (env steps,
  seed-updates, seed-steps)."""

  lowers: list[Callable[[], Any]]
  setup: Callable[[list[Any]], Callable[[], Any]]
  work: float


def compile_all(
  programs: dict[str, Program], threads: int = 1
) -> tuple[dict[str, list[Any]], dict[str, list[float]]]:
  """Lowers every program's functions in this thread (tracing holds the GIL), then compiles
  them ``threads`` at a time (XLA compiles in its own worker threads, so the GIL does not
  serialise them), the timed functions first. Returns
  each program's executables and the seconds of each: its lowering plus its compile (the
  latter beside up to ``threads - 1`` other compiles)."""
  from concurrent.futures import ThreadPoolExecutor

  lowered, seconds = {}, {}
  for name, p in programs.items():
    for i, lower in enumerate(p.lowers):
      t0 = time.perf_counter()
      lowered[name, i] = lower()
      seconds[name, i] = time.perf_counter() - t0
  order = sorted(lowered, key=lambda k: k[1])  # every timed function before any helper

  def compile_one(key):
    t0 = time.perf_counter()
    executable = lowered[key].compile()
    return key, executable, time.perf_counter() - t0

  if threads > 1:
    with ThreadPoolExecutor(threads) as pool:
      done = list(pool.map(compile_one, order))
  else:
    done = [compile_one(k) for k in order]
  executables: dict[str, list[Any]] = {name: [None] * len(p.lowers) for name, p in programs.items()}
  secs: dict[str, list[float]] = {name: [0.0] * len(p.lowers) for name, p in programs.items()}
  for (name, i), executable, s in done:
    executables[name][i] = executable
    secs[name][i] = seconds[name, i] + s
  return executables, secs


def run_rounds(
  programs: dict[str, Program],
  executables: dict[str, list[Any]],
  rounds: int,
  gemm: GemmSamples | None = None,
) -> dict[str, dict[str, Any]]:
  """Sets every program up, makes one untimed call of each, then ``time_rounds`` of them with
  ``gemm`` sampled between rounds. Returns per program: ``rates`` (work per second in each
  round), ``setup_s``, ``first_s`` (the untimed call), ``last`` (its last call's output) and
  ``gemm_start`` (the index in ``gemm.samples`` of the sample before its first round)."""
  from tapjax.trainer import release_freed_memory

  release_freed_memory()  # the heap compiling freed, before the inputs are allocated
  calls, out = {}, {}
  for name, p in programs.items():
    t0 = time.perf_counter()
    call = p.setup(executables[name])
    out[name] = {"setup_s": time.perf_counter() - t0}

    def keep(call=call, name=name):
      out[name]["last"] = call()

    calls[name] = keep
  for name, call in calls.items():
    t0 = time.perf_counter()
    call()
    out[name]["first_s"] = time.perf_counter() - t0
  start = gemm.count() if gemm is not None else 0
  times = time_rounds(calls, rounds, gemm)
  for name, p in programs.items():
    out[name] |= {"rates": [p.work / t for t in times[name]], "gemm_start": start}
  return out


PHYSICS_ACTIONS = ("random", "zero")
"""What the physics rows step with: uniform random actions in [-1, 1] (as the random start-up
steps do; the default), or a zero action. MJX's constraint solver iterates until it converges,
so a step's cost depends on the state: at a zero action cartpole_swingup's pole hangs still and
steps 2-3x faster than cartpole_balance's falling one (experiments/physics_state_cost)."""


def physics_program(
  task: str, num_envs: int, steps: int, bare: bool = False, actions: str = "random"
) -> Program:
  """Steps ``num_envs`` envs of ``task`` ``steps`` times in one ``lax.scan``: tapjax's env (it
  also draws a fresh reset state every step), or if ``bare`` the task's own ``step``. The actions
  (``PHYSICS_ACTIONS``) are uniform in [-1, 1], drawn per step from one fixed key (the same
  actions for every task of the same action size), or zero. Its helper is the batched reset
  that makes the start state."""
  import jax
  import jax.numpy as jnp

  from tapjax.envs import jit, load_task, make_env

  if actions not in PHYSICS_ACTIONS:
    raise TapjaxError(
      f"physics actions must be one of {', '.join(PHYSICS_ACTIONS)}, got {actions!r}"
    )
  env = make_env(task)
  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  shape = (num_envs, env.action_dim)
  action_key = jax.random.PRNGKey(1)
  if bare:
    inner = load_task(task)
    step_fn, reset = jax.vmap(inner.step), jax.vmap(inner.reset)
  else:
    step_fn, reset = (lambda s, a: jax.vmap(env.step)(s, a)[0]), jax.vmap(env.reset)

  def body(s, t):
    if actions == "zero":
      action = jnp.zeros(shape)
    else:
      action = jax.random.uniform(jax.random.fold_in(action_key, t), shape, minval=-1.0, maxval=1.0)
    return step_fn(s, action), None

  run = jit(task, lambda s: jax.lax.scan(body, s, jnp.arange(steps))[0])

  def setup(executables):
    run_exe, reset_exe = executables
    state = reset_exe(keys)
    return lambda: jax.block_until_ready(run_exe(state))

  return Program(
    [lambda: run.lower(jax.eval_shape(reset, keys)), lambda: jit(task, reset).lower(keys)],
    setup,
    num_envs * steps,
  )


def _physics_call(
  task: str, num_envs: int, steps: int, bare: bool = False, actions: str = "random"
) -> Any:
  """``physics_program``'s blocking call, compiled and called once here."""
  p = physics_program(task, num_envs, steps, bare, actions)
  call = p.setup([lower().compile() for lower in p.lowers])
  call()
  return call


def physics(
  task: str,
  num_envs: int,
  steps: int = 200,
  reps: int = 3,
  bare: bool = True,
  actions: str = "random",
) -> dict[str, float]:
  """Env steps/s of ``num_envs`` envs stepped ``steps`` times under one jit: tapjax's env and,
  if ``bare``, the task's own bare step (no fresh reset draw; its compile costs about a minute
  at humanoid sizes). Each the median of ``reps`` calls, one row after the other (``tapjax
  bench`` interleaves them instead), at ``actions`` (``PHYSICS_ACTIONS``)."""
  call = _physics_call(task, num_envs, steps, actions=actions)
  result = {"tapjax_env": num_envs * steps / _median_time(call, reps)[1]}
  if bare:
    call = _physics_call(task, num_envs, steps, True, actions)
    result["bare_step"] = num_envs * steps / _median_time(call, reps)[1]
  return result


def suite_physics(
  tasks: list[str], num_envs: int = 10, steps: int = 200, reps: int = 3, actions: str = "random"
) -> list[dict[str, Any]]:
  """Env steps/s of each of ``tasks`` (tapjax's own ports) beside Playground's port of it, with
  ``num_envs`` envs through tapjax's env (fresh reset draws included), interleaved: after
  both compile, ``reps`` rounds of both (``time_rounds``: the order rotated each round), so a
  drift of the machine's speed moves both alike. Each row: the median and range of each, and
  their ratio (ours / Playground's) as the median and range of the ratios within a round."""
  from tapjax.envs import PLAYGROUND_PREFIX, TASKS

  rows = []
  for task in tasks:
    theirs = PLAYGROUND_PREFIX + task
    calls = {"tapjax": _physics_call(task, num_envs, steps, actions=actions)}
    if theirs in TASKS:
      calls["playground"] = _physics_call(theirs, num_envs, steps, actions=actions)
    rates = {k: [num_envs * steps / t for t in ts] for k, ts in time_rounds(calls, reps).items()}
    row: dict[str, Any] = {"task": task, "envs": num_envs, "steps": steps, "reps": reps}
    row |= {name: spread(r) for name, r in rates.items()}
    if "playground" in rates:
      ratios = [a / b for a, b in zip(rates["tapjax"], rates["playground"], strict=True)]
      row["ratio"] = spread(ratios)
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
  outputs = [check_out_dir(args.out) / f"suites.{ext}" for ext in ("json", "md")]
  existing = [str(p) for p in outputs if p.exists()]
  if existing and not args.overwrite:
    raise TapjaxError(
      f"{' and '.join(existing)} already exist; pass --overwrite to replace them, or another --out"
    )
  t0 = time.perf_counter()
  rows = suite_physics(args.suites or ours, 10, args.physics_steps, 3, args.physics_actions)
  command = "tapjax bench " + " ".join(argv if argv is not None else sys.argv[1:])
  machine = f"{platform.processor() or platform.machine()}, {jax.default_backend()}, " + (
    f"{len(__import__('os').sched_getaffinity(0))} cores"
  )
  result = {"command": command, "machine": machine, "date": time.strftime("%Y-%m-%d")}
  result |= {"rows": rows, "wall_s": time.perf_counter() - t0}
  header = (
    f"# tapjax bench --suites: physics env-steps/s, 10 envs, tapjax's env (a fresh reset draw "
    f"every step), {args.physics_actions} actions\n\n`{command}` on {machine}, {result['date']}, "
    f"{result['wall_s']:.0f} s. Each "
    "cell: median (min-max) of 3 timed calls of a 10-env x "
    f"{args.physics_steps}-step scan, ours and Playground's interleaved; the ratio is the "
    "median (min-max) of the 3 within-round ratios. Both ports step with the same actions, "
    "from their own reset states."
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
  from tapjax.shaping.priors import random_prior

  if not shaping.get(config.shaping).needs_prior:
    return None, ""
  if prior_dir is not None:
    return shaping.load_prior(dataclasses.replace(config, prior=prior_dir)), f"prior {prior_dir}"
  return random_prior(config), "prior: random init"


def update_program(
  config: TrainConfig, seeds: int, n: int = 20, prior: Any = None
) -> tuple[Program, float]:
  """The trainer's own ``update_step``, ``n`` per jitted call (whole periods of the agent's
  schedule: TD3's actor every ``policy_freq``), of ``seeds`` seeds on a full buffer of
  ``config.batch_size * 64`` random rows (extra columns uniform in [0, 100], the range of DMC
  returns); its helper fills the buffers. Returns it
  (work: seed-updates per call) and its matmul FLOPs per seed-update (``update_flops``)."""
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
      for j in range(trainer.agent.period):
        key, k_sample, k_update = jax.random.split(key, 3)
        agent, _ = trainer.update_step(ts, hp, buffer, stage, k_sample, k_update, j)
        ts = ts.replace(agent=agent)
      return (ts, key), None

    carry = (ts.replace(replay=None), ts.key)
    (ts, key), _ = jax.lax.scan(period, carry, None, length=n // trainer.agent.period)
    return ts.replace(replay=buffer, key=key)

  seeds_arr = np.arange(seeds, dtype=np.int32)
  hp = sweep.hparams(config, seeds)
  init_v, run_v = jax.vmap(init), jax.jit(jax.vmap(run_updates), donate_argnums=0)

  def lower_run():
    return run_v.lower(jax.eval_shape(init_v, seeds_arr, prior_params), hp)

  def setup(executables):
    run_exe, init_exe = executables
    box = [jax.block_until_ready(init_exe(seeds_arr, prior_params))]

    def call():
      box[0] = jax.block_until_ready(run_exe(box[0], hp))

    return call

  program = Program(
    [lower_run, lambda: jax.jit(init_v).lower(seeds_arr, prior_params)], setup, seeds * n
  )
  if config.matmul_dtype != "float32":  # the same matmuls; see update_flops
    trainer = make_trainer(dataclasses.replace(config, matmul_dtype="float32"), prior)
  return program, update_flops(trainer, prior_params)


def updates(
  config: TrainConfig, seeds: int, n: int = 20, reps: int = 3, prior: Any = None
) -> dict[str, float]:
  """Updates/s per seed-update of ``update_program``: the median of ``reps`` calls after a
  first one, this row alone (``tapjax bench`` interleaves its rows instead)."""
  program, flops = update_program(config, seeds, n, prior)
  call = program.setup([lower().compile() for lower in program.lowers])
  _, t = _median_time(call, reps)
  per_s = program.work / t
  return {"updates_per_s": per_s, "gflop_per_update": flops / 1e9, "gflops": per_s * flops / 1e9}


def e2e_program(
  config: TrainConfig, prior_dir: str | None = None
) -> tuple[Program, dict[str, int]]:
  """``train_chunk`` of ``config``'s members (its sweep's grid points x seeds, sharded over
  ``config.devices``; start_steps 0: every step updates); its helper is ``init``, which
  allocates the replay buffers. Each call returns the chunk's metrics. Returns it (work:
  seed-steps per call) and its members and devices."""
  import jax

  from tapjax.plan import make_plan
  from tapjax.trainer import compile_trainer

  config = resolve(config)
  plan = make_plan(config, bench_prior(config, prior_dir)[0])
  seeds, hp, prior_params, mesh = plan.seeds, plan.hp, plan.prior_params, plan.mesh()
  compiled = compile_trainer(plan.trainer, mesh)

  def lower_chunk():  # ahead of time, before the buffers exist, as ``tapjax.train.run`` does
    return compiled.train_chunk.lower(jax.eval_shape(compiled.init, seeds, prior_params), hp)

  def setup(executables):
    chunk, init = executables
    box = [jax.block_until_ready(init(seeds, prior_params))]

    def call():
      box[0], metrics = chunk(box[0], hp)
      jax.block_until_ready(box[0])
      return metrics

    return call

  program = Program(
    [lower_chunk, lambda: compiled.init.lower(seeds, prior_params)],
    setup,
    len(seeds) * config.chunk_steps,
  )
  return program, {"members": len(seeds), "devices": 1 if mesh is None else mesh.size}


def _finite(metrics: Any) -> bool:
  return bool(np.isfinite(np.asarray(metrics["critic_loss"])).all())


def _peak_rss_gib() -> float:
  return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def end_to_end(
  config: TrainConfig, chunks: int = 2, prior_dir: str | None = None, warm_cache: bool = False
) -> dict[str, Any]:
  """``e2e_program`` of ``config`` alone: compile time (cold, nothing compiling beside it),
  init time, peak RSS of this process after ``chunks`` calls after the first, and their
  median seed-steps/s. With ``warm_cache`` also ``warm_compile_s``: the same lowering and
  compile again from a warm persistent compilation cache (this process's cache directory is
  then set here, to a fresh one, so the first compile is still cold)."""
  import jax

  from tapjax.trainer import release_freed_memory

  if warm_cache:  # a fresh, empty cache directory: the first compile is still cold
    import tempfile

    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="tapjax-bench-cache-"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    compilation_cache.reset_cache()  # used from here on even if something compiled before
  program, meta = e2e_program(config, prior_dir)
  executables, seconds = compile_all({"row": program})
  (compile_s, init_compile_s), executables = seconds["row"], executables["row"]
  result: dict[str, Any] = {**meta, "compile_s": compile_s}
  if warm_cache:
    jax.clear_caches()  # the in-memory caches: the next lowering traces and compiles anew
    t0 = time.perf_counter()
    program.lowers[0]().compile()
    result["warm_compile_s"] = time.perf_counter() - t0
  release_freed_memory()
  t0 = time.perf_counter()
  call = program.setup(executables)
  result["init_s"] = init_compile_s + time.perf_counter() - t0
  out = []
  _, t = _median_time(lambda: out.append(call()), chunks)
  return result | {
    "seed_steps_per_s": program.work / t,
    "peak_rss_gib": _peak_rss_gib(),
    "critic_loss_finite": _finite(out[-1]),
  }


def end_to_end_rounds(
  configs: dict[str, TrainConfig],
  rounds: int,
  prior_dir: str | None = None,
  threads: int = 1,
  gemm_dtypes: Sequence[str] = (),
) -> dict[str, Any]:
  """Every config's ``e2e_program`` in this one process: all compiled first (``threads`` at
  a time), all buffers allocated, then ``rounds`` interleaved rounds of their ``train_chunk``
  calls with the GEMM rate of ``gemm_dtypes`` sampled between rounds. Returns ``rows`` (per
  config: members, devices, median and per-round seed-steps/s, compile and init seconds,
  whether the last critic loss was finite), the GEMM samples and this process's peak RSS
  (all the configs' buffers together)."""
  from tapjax.trainer import release_freed_memory

  programs, metas = {}, {}
  for name, config in configs.items():
    programs[name], metas[name] = e2e_program(config, prior_dir)
  t0 = time.perf_counter()
  executables, seconds = compile_all(programs, threads)
  compile_wall_s = time.perf_counter() - t0
  release_freed_memory()
  gemm = GemmSamples(gemm_dtypes)
  timed = run_rounds(programs, executables, rounds, gemm)
  rows = {}
  for name, t in timed.items():
    rows[name] = {
      **metas[name],
      "seed_steps_per_s": float(np.median(t["rates"])),
      "seed_steps_per_s_rounds": t["rates"],
      "compile_s": seconds[name][0],
      "init_s": seconds[name][1] + t["setup_s"],
      "critic_loss_finite": _finite(t["last"]),
    }
  return {
    "rows": rows,
    "gemm_samples": gemm.samples,
    "gemm_s": gemm.seconds,
    "compile_wall_s": compile_wall_s,
    "peak_rss_gib": _peak_rss_gib(),
  }


def _child(payload: dict[str, Any]) -> dict[str, Any]:
  """The work of one ``_e2e_subprocess``: ``payload["mode"]`` "rounds" (``end_to_end_rounds``
  of ``payload["configs"]``) or "memory" (``end_to_end`` of ``payload["config"]`` with the
  warm-cache compile)."""
  configs = {name: TrainConfig.from_dict(c) for name, c in payload.get("configs", {}).items()}
  if payload["mode"] == "rounds":
    return end_to_end_rounds(
      configs, payload["rounds"], payload.get("prior"), payload["threads"], payload["gemm"]
    )
  config = TrainConfig.from_dict(payload["config"])
  return end_to_end(config, payload["chunks"], payload.get("prior"), warm_cache=True)


# ----------------------------------------------------------------------------- driver


def _e2e_subprocess(payload: dict[str, Any], cpu_devices: int = 0) -> dict[str, Any]:
  """Runs ``_child(payload)`` in a fresh process, so compile time is cold and RSS is its own;
  ``cpu_devices`` > 0 splits the CPU into that many XLA host devices there. The child's
  stderr (its progress and warnings) passes through."""
  import os

  cmd = [sys.executable, "-m", "tapjax.bench", "--_e2e", json.dumps(payload)]
  env = dict(os.environ)
  if cpu_devices:
    flag = f"--xla_force_host_platform_device_count={cpu_devices}"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flag}".strip()
  proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env)
  if proc.returncode:
    raise RuntimeError(
      f"end-to-end benchmark process failed (exit {proc.returncode}; stderr above)"
    )
  return json.loads(proc.stdout.strip().splitlines()[-1])


def _label(row: dict[str, Any]) -> str:
  return f"{row['algo']} {row['shaping']}" + (f" ({row['prior']})" if row.get("prior") else "")


def _seeds(row: dict[str, Any]) -> str:
  return f"{row['seeds']} seed" + ("s" if row["seeds"] != 1 else "")


def row_ratios(rows: list[dict[str, Any]], key: str, section: str) -> list[dict[str, Any]]:
  """The comparisons within one section's rows, from their per-round ``key`` (rates): each
  non-float32 row's speed over its float32 sibling's, and each non-Base shaping's wall time
  per step over Base's (Base's rate over its), each sibling the same in everything else."""

  def sibling(row, **change):
    same = {k: row[k] for k in ("algo", "shaping", "seeds", "matmul_dtype")} | change
    return next((o for o in rows if all(o[k] == v for k, v in same.items())), None)

  out = []
  for row in rows:
    other = sibling(row, matmul_dtype="float32")
    if row["matmul_dtype"] != "float32" and other is not None:
      what = f"{row['algo']} {row['shaping']}, {_seeds(row)}: "
      what += f"{row['matmul_dtype']} speed / float32's"
      out.append({"section": section, "ratio": what, **ratio_of_rounds(row[key], other[key])})
  for row in rows:
    other = sibling(row, shaping="base")
    if row["shaping"] != "base" and other is not None:
      what = (
        f"{row['algo']} {row['matmul_dtype']}, {row['seeds']} seeds: {row['shaping']} time / base's"
      )
      out.append({"section": section, "ratio": what, **ratio_of_rounds(other[key], row[key])})
  return out


def _ratio_table(ratios: list[dict[str, Any]], title: str) -> list[str]:
  if not ratios:
    return []
  lines = ["", f"| {title} | median of per-round ratios (min-max) |", "|---|---:|"]
  return lines + [f"| {r['ratio']} | {ratio_cell(r)} |" for r in ratios]


def _gemm_line(r: dict[str, Any]) -> str:
  parts = []
  for dt, samples in r["gemm_samples"].items():
    if not samples:
      continue
    lo, hi = min(samples), max(samples)
    parts.append(
      f"{dt} inputs {lo:.0f}-{hi:.0f} GFLOP/s (median {r['gemm_gflops'][dt]:.0f}, "
      f"{len(samples)} samples; {hi / lo:.2f}x)"
    )
  return "; ".join(parts)


_PHYSICS_ROWS = (
  ("tapjax_env", "tapjax env (step + fresh reset state)"),
  ("bare_step", "the task's own step alone"),
)


def _table(result: dict[str, Any]) -> str:
  r = result
  rounds = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in r["rounds"].items())
  lines = [
    f"# tapjax bench: {r['task']} (obs {r['obs_dim']}, action {r['action_dim']})",
    "",
    f"Command: `{r['command']}`  ",
    f"Machine: {r['machine']}; date {r['date']}; replay {r['replay_bytes_per_transition']} "
    f"bytes per transition ({r['replay_bytes_per_transition'] * 1e6 / 2**30:.2f} GiB per seed "
    "at 1e6).  ",
    f"Interleaved rounds ({rounds}): each section's programs compiled first "
    f"({r['compile_threads']} at a time), then every round calls each row once, the order "
    "rotated by one each round. A cell is the median (min-max) over the rounds; a ratio the "
    'median (min-max) of the two rows\' per-round ratios, "not resolved" where half its '
    "min-max range is at least its distance from 1.  ",
    "Large-GEMM rate (2048^3, float32 accumulation), sampled before the first round and after "
    "every round of each section, so the machine's drift during the run: " + _gemm_line(r) + ".",
  ]
  if r.get("physics"):
    # Results written before the option existed stepped with zero actions.
    actions = r.get("physics_actions", "zero")
    lines += ["", f"| physics only ({actions} actions) | envs | env steps/s | compile s |"]
    lines.append("|---|---:|---:|---:|")
    for p in r["physics"]:
      for key, what in _PHYSICS_ROWS:
        if key in p:
          cell = _cell(spread(p[f"{key}_rounds"]), "{:,.0f}")
          lines.append(f"| {what} | {p['envs']} | {cell} | {p[f'{key}_compile_s']:.1f} |")
    lines += _ratio_table([x for x in r["ratios"] if x["section"] == "physics"], "ratio, physics")
  if r.get("updates"):
    lines += [
      "",
      "| update only | matmul | seeds | updates/s | GFLOP/update | matmul GFLOP/s | of its GEMM "
      "rate | compile s |",
      "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for u in r["updates"]:
      lines.append(
        f"| {_label(u)} | {u['matmul_dtype']} | {u['seeds']} | "
        f"{_cell(spread(u['updates_per_s_rounds']))} | {u['gflop_per_update']:.3f} | "
        f"{_cell(spread(u['gflops_rounds']))} | "
        f"{_cell(spread(u['gemm_fraction_rounds']), '{:.2f}')} | {u['compile_s']:.1f} |"
      )
    ratios = [x for x in r["ratios"] if x["section"] == "updates"]
    lines += _ratio_table(ratios, "ratio, update only")
  if r.get("end_to_end"):
    lines += [
      "",
      "| end to end, one process per algo | matmul | seeds | buffer | seed-steps/s | compile s "
      "| init s |",
      "|---|---|---:|---:|---:|---:|---:|",
    ]
    for e in r["end_to_end"]:
      lines.append(
        f"| {_label(e)} | {e['matmul_dtype']} | {e['seeds']} | {e['buffer_size']:.0e} | "
        f"{_cell(spread(e['seed_steps_per_s_rounds']))} | {e['compile_s']:.1f} | "
        f"{e['init_s']:.1f} |"
      )
    lines += _ratio_table(
      [x for x in r["ratios"] if x["section"] == "end_to_end"], "ratio, end to end"
    )
    lines.append("")
    for algo, p in r["end_to_end_process"].items():
      beside = ", so each row's compile ran beside another's" if r["compile_threads"] > 1 else ""
      lines.append(
        f"The {algo} process: {p['programs']} train chunks (and their inits) compiled "
        f"{r['compile_threads']} at a time in {p['compile_wall_s']:.0f} s{beside}; peak RSS "
        f"{p['peak_rss_gib']:.2f} GiB (all its buffers together).  "
      )
  m = r.get("memory")
  if m:
    lines += [
      "",
      "| memory and compile: one config alone in its own process | matmul | seeds | buffer | "
      "peak RSS GiB | compile s, cold | compile s, warm cache | init s |",
      "|---|---|---:|---:|---:|---:|---:|---:|",
      f"| {_label(m)} | {m['matmul_dtype']} | {m['seeds']} | {m['buffer_size']:.0e} | "
      f"{m['peak_rss_gib']:.2f} | {m['compile_s']:.1f} | {m['warm_compile_s']:.1f} | "
      f"{m['init_s']:.1f} |",
    ]
  if r.get("scaling"):
    lines += [
      "",
      f"| scaling: td3 tap-self, float32, one process{r['scaling_process']} | members | "
      "devices | seed-steps/s | compile s | buffer |",
      "|---|---:|---:|---:|---:|---:|",
    ]
    for e in r["scaling"]:
      lines.append(
        f"| {e['row']} | {e['members']} | {e['devices']} | "
        f"{_cell(spread(e['seed_steps_per_s_rounds']))} | {e['compile_s']:.1f} | "
        f"{e['buffer_size']:.0e} |"
      )
    lines += _ratio_table([x for x in r["ratios"] if x["section"] == "scaling"], "ratio, scaling")
  if "section_s" in r:
    parts = ", ".join(f"{k.replace('_', ' ')} {v:.0f} s" for k, v in r["section_s"].items())
    lines += [
      "",
      f"Benchmark wall time {r['wall_s']:.0f} s ({parts}; GEMM sampling {r['gemm_s']:.0f} s of "
      "it).",
    ]
  return "\n".join(lines) + "\n"


def _validated(config: TrainConfig, args: argparse.Namespace) -> TrainConfig:
  """``config`` resolved and checked as a run of it would be (for a method that needs a
  prior, with ``--prior`` or the random one standing in for it)."""
  from tapjax import shaping
  from tapjax.validation import validate

  config = resolve(config)
  needs = shaping.get(config.shaping).needs_prior
  validate(dataclasses.replace(config, prior=(args.prior or "<random init>") if needs else None))
  return config


def _run_spec(text: str, flag: str) -> tuple[str, str, int]:
  """``ALGO:SHAPING:SEEDS`` as a tuple, or a one-line error naming the flag and what is valid."""
  parts = text.split(":")
  if (
    len(parts) != 3
    or parts[0] not in ALGOS
    or parts[1] not in SHAPINGS
    or not parts[2].isdigit()
    or int(parts[2]) < 1
  ):
    raise TapjaxError(
      f"{flag} {text}: expected ALGO:SHAPING:SEEDS with ALGO one of {', '.join(ALGOS)}, SHAPING "
      f"one of {', '.join(SHAPINGS)} and SEEDS a positive integer, e.g. td3:tap-self:10"
    )
  return parts[0], parts[1], int(parts[2])


def _parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(prog="tapjax bench", description=__doc__.split("\n\n")[0])
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument(
    "--full",
    action="store_true",
    help="also the 1-env/1-seed rows, Playground's bare step, D4PG update-only and end to end, "
    "and the scaling rows (several times the default's time)",
  )
  parser.add_argument(
    "--seeds",
    type=int,
    nargs="+",
    default=None,
    help="physics envs and update-only seeds; default: 10 (--full: 1 10)",
  )
  parser.add_argument(
    "--algos",
    nargs="+",
    default=None,
    choices=ALGOS,
    help="update-only algos; default: td3 (--full: td3 d4pg)",
  )
  parser.add_argument("--shapings", nargs="+", default=["base", "tap-self"], choices=list(SHAPINGS))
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
    metavar="ALGO:SHAPING:SEEDS",
    help="end-to-end rows, each in every --matmul-dtypes, all of one algo timed in one "
    "process; default td3:base:10 td3:tap-self:10 (--full adds td3:base:1 d4pg:base:10 "
    "d4pg:tap-self:10)",
  )
  parser.add_argument(
    "--rounds",
    type=int,
    default=5,
    help="interleaved rounds of the physics and update-only rows (at least 2)",
  )
  parser.add_argument(
    "--e2e-rounds",
    type=int,
    default=3,
    help="interleaved rounds of the end-to-end and scaling rows (at least 2)",
  )
  parser.add_argument(
    "--compile-threads",
    type=int,
    default=1,
    help="programs compiled at a time in a section, in threads (default 1: one after another; "
    "whether 2 saves wall time on this machine is unmeasured)",
  )
  parser.add_argument(
    "--chunk-steps", type=int, default=50, help="env steps per timed end-to-end call"
  )
  parser.add_argument(
    "--buffer-size",
    type=int,
    default=200_000,
    help="replay buffer per seed of the timed end-to-end rows (all of an algo's rows share one "
    "process's memory; --memory-buffer-size is the paper's 1e6)",
  )
  parser.add_argument(
    "--memory",
    default="td3:tap-self:10",
    metavar="ALGO:SHAPING:SEEDS",
    help="the one config whose peak RSS and cold and warm-cache compile are measured alone in "
    "its own process, in the first --matmul-dtypes; 'none' skips it",
  )
  parser.add_argument(
    "--memory-buffer-size", type=int, default=1_000_000, help="its replay buffer per seed"
  )
  parser.add_argument(
    "--chunks", type=int, default=1, help="its timed train chunks after the first"
  )
  parser.add_argument("--updates", type=int, default=20, help="updates per timed update call")
  parser.add_argument("--physics-steps", type=int, default=200, help="env steps per timed call")
  parser.add_argument(
    "--physics-actions",
    metavar="{" + ",".join(PHYSICS_ACTIONS) + "}",
    default="random",
    help="the physics rows' actions: uniform in [-1, 1] (default) or zero; a step's cost "
    "depends on the state MJX's solver meets (experiments/physics_state_cost)",
  )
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
    default=None,
    help="scaling rows (td3 tap-self, float32), interleaved in one process: this many seeds as "
    "one config, as a 2x2 grid (--sweep critic_lr=1e-3,3e-4 --sweep shaping_scale=0,1) and "
    "that grid sharded over --scaling-devices; default 0: none (--full: 2)",
  )
  parser.add_argument(
    "--scaling-devices",
    type=int,
    default=2,
    help="devices of the sharded scaling row: on CPU, XLA host devices forced in the scaling "
    "process (the same cores: it measures sharding's overhead, not a gain), else local devices",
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
  return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
  """``tapjax bench``'s flags, the defaults that depend on ``--full`` filled in and every
  value checked (a bad one: a one-line ``TapjaxError`` naming it and what is valid)."""
  args = _parser().parse_args(argv)
  if args.seeds is None:
    args.seeds = [1, 10] if args.full else [10]
  if args.algos is None:
    args.algos = ["td3", "d4pg"] if args.full else ["td3"]
  if args.e2e is None:
    args.e2e = ["td3:base:10", "td3:tap-self:10"]
    if args.full:
      args.e2e += ["td3:base:1", "d4pg:base:10", "d4pg:tap-self:10"]
  if args.scaling_seeds is None:
    args.scaling_seeds = 2 if args.full else 0
  for flag in ("rounds", "e2e_rounds"):
    if getattr(args, flag) < 2:
      raise TapjaxError(
        f"--{flag.replace('_', '-')} {getattr(args, flag)}: needs at least 2 rounds (a spread "
        "and a ratio's range need two)"
      )
  positive = ("compile_threads", "chunk_steps", "buffer_size", "memory_buffer_size", "chunks")
  positive += ("updates", "physics_steps", "scaling_devices", "scaling_buffer")
  for flag in positive:
    if getattr(args, flag) < 1:
      raise TapjaxError(f"--{flag.replace('_', '-')} {getattr(args, flag)}: must be at least 1")
  if any(n < 1 for n in args.seeds):
    raise TapjaxError(f"--seeds {' '.join(map(str, args.seeds))}: must be positive integers")
  if args.physics_actions not in PHYSICS_ACTIONS:
    raise TapjaxError(
      f"--physics-actions {args.physics_actions}: must be one of {', '.join(PHYSICS_ACTIONS)}"
    )
  if args.scaling_seeds < 0:
    raise TapjaxError(f"--scaling-seeds {args.scaling_seeds}: must be 0 (no scaling rows) or more")
  args.e2e_specs = [_run_spec(s, "--e2e") for s in args.e2e]
  args.memory_spec = None if args.memory == "none" else _run_spec(args.memory, "--memory")
  return args


def plan(args: argparse.Namespace) -> dict[str, Any]:
  """The rows of every section of this run (``parse_args``'s ``args``), each config resolved
  and validated as a run of it would be: ``physics`` [(envs, bare)], ``updates`` and
  ``end_to_end`` [row dict with its ``config``], ``memory`` (one such row, or None) and
  ``scaling`` [(label, config)]. Nothing is timed or compiled here."""
  base = TrainConfig(task=args.task, progress=False)

  def e2e_config(algo, shaping, seeds, dt, buffer, **more):
    config = dataclasses.replace(
      base,
      algo=algo,
      shaping=shaping,
      seeds=seeds,
      steps=max(buffer, args.chunk_steps),
      start_steps=0,
      chunk_steps=args.chunk_steps,
      buffer_size=buffer,
      matmul_dtype=dt,
      **more,
    )
    return _validated(config, args)

  out: dict[str, Any] = {"physics": [(n, bare) for n in args.seeds for bare in (False, args.full)]}
  out["physics"] = list(dict.fromkeys(out["physics"]))  # (n, False) once without --full
  out["updates"], out["end_to_end"] = [], []
  for algo in args.algos:
    for shaping in args.shapings:
      for n in args.seeds:
        for dt in args.matmul_dtypes:
          row = {"algo": algo, "shaping": shaping, "seeds": n, "matmul_dtype": dt}
          config = dataclasses.replace(base, algo=algo, shaping=shaping, seeds=n, matmul_dtype=dt)
          out["updates"].append(row | {"config": _validated(config, args)})
  for algo, shaping, n in args.e2e_specs:
    for dt in args.matmul_dtypes:
      row = {"algo": algo, "shaping": shaping, "seeds": n, "matmul_dtype": dt}
      row["buffer_size"] = args.buffer_size
      out["end_to_end"].append(row | {"config": e2e_config(algo, shaping, n, dt, args.buffer_size)})
  out["memory"] = None
  if args.memory_spec is not None:
    algo, shaping, n = args.memory_spec
    dt, buffer = args.matmul_dtypes[0], args.memory_buffer_size
    out["memory"] = {"algo": algo, "shaping": shaping, "seeds": n, "matmul_dtype": dt}
    out["memory"] |= {"buffer_size": buffer, "config": e2e_config(algo, shaping, n, dt, buffer)}
  out["scaling"] = []
  if args.scaling_seeds:
    n_dev, grid = args.scaling_devices, ("critic_lr=1e-3,3e-4", "shaping_scale=0,1")
    for label, specs, devices in [
      ("one config", (), 1),
      ("2x2 grid", grid, 1),
      (f"2x2 grid, sharded over {n_dev} devices", grid, n_dev),
    ]:
      seeds, buffer = args.scaling_seeds, args.scaling_buffer
      config = e2e_config("td3", "tap-self", seeds, "float32", buffer, sweep=specs, devices=devices)
      out["scaling"].append((label, config))
  return out


@contextlib.contextmanager
def _section(result: dict[str, Any], name: str):
  """Adds the wall seconds of the block to ``result["section_s"][name]``, so a slow benchmark
  says where its time went."""
  t0 = time.perf_counter()
  yield
  section_s = result["section_s"]  # made by main, where the result's keys are ordered
  section_s[name] = round(section_s.get(name, 0.0) + time.perf_counter() - t0, 1)


def _log(what: str, row: dict[str, Any]) -> None:
  shown = {k: v for k, v in row.items() if not k.endswith("_rounds")}
  print(f"{what}: {json.dumps(shown)}", flush=True)


def _header(args: argparse.Namespace, argv: list[str] | None) -> dict[str, Any]:
  """The result's description of the task, the machine and the run's settings."""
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
    "compile_threads": args.compile_threads,
    "physics_actions": args.physics_actions,
    "rounds": {"physics": args.rounds, "updates": args.rounds, "end_to_end": args.e2e_rounds},
    "ratios": [],
  }
  return result


def _in_process_rows(args, rows, result, gemm) -> None:
  """Physics and update-only rows: compiled together in this process, timed in rounds."""
  # This process's rows, physics and update only: all compiled first, together.
  with _section(result, "compile"):
    physics_programs = {
      f"physics {n} {bare}": physics_program(
        args.task, n, args.physics_steps, bare, args.physics_actions
      )
      for n, bare in rows["physics"]
    }
    update_programs, flops, priors = {}, {}, {}
    for i, row in enumerate(rows["updates"]):
      prior, priors[i] = bench_prior(row["config"], args.prior)
      update_programs[i], flops[i] = update_program(
        row["config"], row["seeds"], args.updates, prior
      )
    executables, seconds = compile_all(physics_programs | update_programs, args.compile_threads)
    print(f"compiled {len(executables)} programs of this process", flush=True)

  with _section(result, "physics"):
    timed = run_rounds(physics_programs, executables, args.rounds, gemm)
    result["physics"] = []
    for n, bare in rows["physics"]:
      t = timed[f"physics {n} {bare}"]
      row = next((p for p in result["physics"] if p["envs"] == n), None)
      if row is None:
        row = {"envs": n}
        result["physics"].append(row)
      which = "bare_step" if bare else "tapjax_env"
      row |= {which: float(np.median(t["rates"])), f"{which}_rounds": t["rates"]}
      row[f"{which}_compile_s"] = seconds[f"physics {n} {bare}"][0]
    for p in result["physics"]:
      _log(f"physics, {p['envs']} envs", p)
      if "bare_step" in p:
        what = f"{p['envs']} envs: tapjax env speed / the bare step's"
        ratio = ratio_of_rounds(p["tapjax_env_rounds"], p["bare_step_rounds"])
        result["ratios"].append({"section": "physics", "ratio": what, **ratio})

  with _section(result, "updates"):
    timed = run_rounds(update_programs, executables, args.rounds, gemm)
    result["updates"] = []
    for i, row in enumerate(rows["updates"]):
      t, dt = timed[i], row["matmul_dtype"]
      gflops = [rate * flops[i] / 1e9 for rate in t["rates"]]
      fraction = [g / gemm.around(dt, t["gemm_start"], r) for r, g in enumerate(gflops)]
      u = {k: v for k, v in row.items() if k != "config"} | (
        {"prior": priors[i]} if priors[i] else {}
      )
      u |= {
        "updates_per_s": float(np.median(t["rates"])),
        "updates_per_s_rounds": t["rates"],
        "gflop_per_update": flops[i] / 1e9,
        "gflops": float(np.median(gflops)),
        "gflops_rounds": gflops,
        "gemm_fraction": float(np.median(fraction)),
        "gemm_fraction_rounds": fraction,
        "compile_s": seconds[i][0],
      }
      result["updates"].append(u)
      _log(f"update {_label(u)}, {u['seeds']} seeds, {dt}", u)
    result["ratios"] += row_ratios(result["updates"], "updates_per_s_rounds", "updates")
  del executables, timed, physics_programs, update_programs  # their memory, before the children


def _end_to_end_rows(args, rows, result, gemm) -> None:
  """End-to-end rows: all of one algo in ONE child process, timed in interleaved rounds."""
  result["end_to_end"], result["end_to_end_process"] = [], {}
  with _section(result, "end_to_end"):
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows["end_to_end"]:
      groups.setdefault(row["algo"], []).append(row)
    for algo, group in groups.items():
      payload = {
        "mode": "rounds",
        "configs": {str(i): json.loads(row["config"].to_json()) for i, row in enumerate(group)},
        "rounds": args.e2e_rounds,
        "threads": args.compile_threads,
        "gemm": args.matmul_dtypes,
        "prior": args.prior,
      }
      print(f"end to end, {algo}: {len(group)} rows in one process ...", flush=True)
      child = _e2e_subprocess(payload)
      for dt, samples in child["gemm_samples"].items():
        gemm.samples[dt] += samples
      gemm.seconds += child["gemm_s"]
      for i, row in enumerate(group):
        e = {k: v for k, v in row.items() if k != "config"} | child["rows"][str(i)]
        result["end_to_end"].append(e)
        _log(f"end to end {_label(e)}, {e['seeds']} seeds, {e['matmul_dtype']}", e)
      result["end_to_end_process"][algo] = {
        "programs": len(group),
        "compile_wall_s": child["compile_wall_s"],
        "peak_rss_gib": child["peak_rss_gib"],
      }
      result["ratios"] += row_ratios(
        result["end_to_end"][-len(group) :], "seed_steps_per_s_rounds", "end_to_end"
      )


def _memory_row(args, rows, result) -> None:
  """One config alone in its own child process at the paper's buffers: RSS and compile (if
  ``--memory`` names one)."""
  if rows["memory"] is not None:
    with _section(result, "memory"):
      m = rows["memory"]
      payload = {"mode": "memory", "config": json.loads(m["config"].to_json())}
      payload |= {"chunks": args.chunks, "prior": args.prior}
      print("memory and compile, one config alone ...", flush=True)
      e = _e2e_subprocess(payload)
      result["memory"] = {k: v for k, v in m.items() if k != "config"} | e
      _log("memory and compile", result["memory"])


def _scaling_rows(args, rows, result) -> None:
  """One config's seeds, a grid of them, and the grid sharded, in one child process."""
  import jax

  result["scaling"] = []
  if rows["scaling"]:
    with _section(result, "scaling"):
      cpu = jax.default_backend() == "cpu"
      n_dev = args.scaling_devices
      result["scaling_process"] = f" with {n_dev} forced XLA host devices" if cpu else ""
      payload = {
        "mode": "rounds",
        "configs": {label: json.loads(c.to_json()) for label, c in rows["scaling"]},
        "rounds": args.e2e_rounds,
        "threads": args.compile_threads,
        "gemm": [],
        "prior": None,
      }
      print("scaling ...", flush=True)
      child = _e2e_subprocess(payload, n_dev if cpu else 0)
      for label, _ in rows["scaling"]:
        e = {"row": label, "buffer_size": args.scaling_buffer, **child["rows"][label]}
        result["scaling"].append(e)
        _log(f"scaling, {label}", e)
      one = result["scaling"][0]["seed_steps_per_s_rounds"]
      key = "seed_steps_per_s_rounds"
      for e in result["scaling"][1:]:
        what = f"{e['row']}: seed-steps/s / one config's"
        result["ratios"].append(
          {"section": "scaling", "ratio": what, **ratio_of_rounds(e[key], one)}
        )
      if len(result["scaling"]) == 3:
        what = "sharded grid: seed-steps/s / the grid's on 1 device"
        sharded, grid = result["scaling"][2][key], result["scaling"][1][key]
        result["ratios"].append(
          {"section": "scaling", "ratio": what, **ratio_of_rounds(sharded, grid)}
        )


def main(argv: list[str] | None = None) -> dict[str, Any]:
  args = parse_args(argv)
  from tapjax.envs import file_safe

  if args.suites is not None:
    return _suites_main(args, argv)
  if args._e2e is not None:  # child process of _e2e_subprocess
    payload = json.loads(args._e2e)
    if "mode" not in payload:  # a bare config, as before: end_to_end of it
      result = end_to_end(TrainConfig.from_dict(payload), args.chunks, args.prior)
    else:
      result = _child(payload)
    print(json.dumps(result))
    return {}
  name = file_safe(args.task)
  outputs = [check_out_dir(args.out) / f"{name}.{ext}" for ext in ("json", "md")]
  existing = [str(p) for p in outputs if p.exists()]
  if existing and not args.overwrite:  # checked before any timing
    raise TapjaxError(
      f"{' and '.join(existing)} already exist; pass --overwrite to replace them, or another --out"
    )
  rows = plan(args)
  result = _header(args, argv)
  if rows["scaling"]:
    result["rounds"]["scaling"] = args.e2e_rounds
  t_all = time.perf_counter()
  result["section_s"] = {}
  gemm = GemmSamples(args.matmul_dtypes)
  _in_process_rows(args, rows, result, gemm)
  _end_to_end_rows(args, rows, result, gemm)
  _memory_row(args, rows, result)
  _scaling_rows(args, rows, result)
  result["gemm_samples"] = gemm.samples
  result["gemm_gflops"] = {dt: float(np.median(v)) for dt, v in gemm.samples.items()}
  result["gemm_range"] = {dt: [min(v), max(v)] for dt, v in gemm.samples.items()}
  result["gemm_s"] = gemm.seconds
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
