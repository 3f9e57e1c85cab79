"""Where a training run's compile time goes: tracing, lowering and XLA's passes, per program.

    PYTHONPATH=. .venv/bin/python benchmarks/compile_breakdown.py [--task humanoid_walk]
        [--algo td3] [--shaping tap-self] [--seeds 10] [--chunk-steps 200] [--repeats 1]
        [--variant NAME=XLA_FLAGS ...] [--tree NAME=CHECKOUT ...] [--out DIR]

A run compiles four programs ahead of time (``tapjax.trainer.precompile``): ``init``,
``collect_chunk`` (the random start-up steps), ``train_chunk`` and ``evaluate``; init is traced
by the ``jax.eval_shape`` that comes first, which counts as its trace. For each, a child process
times JAX's three stages (``jit(f).trace``: Python tracing to a jaxpr; ``.lower()``: jaxpr to
StableHLO; ``.compile()``: XLA) and records the XLA compile with ``jax.profiler`` (C++ spans
only, no Python tracer): XLA:CPU's HLO pass pipelines (through and after layout assignment, with
their largest passes), kernel emission (``ThunkEmitter``, where the fusion emitters run) and
LLVM code generation (``Codegen``). Each variant (default: the trainer's own flags) runs twice
in a row with one fresh persistent compilation cache: first cold (every program a cache miss),
then warm (a second process reading the same cache), and the cache's hits and misses are counted
(``jax.monitoring``). With several variants the cold/warm pairs are interleaved (A B A B for
``--repeats 2``) so the machine's drift falls on both. ``--tree NAME=CHECKOUT`` is a variant
that runs another checkout's tapjax (first on PYTHONPATH, this venv's packages): before/after a
change. Writes ``compile_breakdown.json`` and ``compile_breakdown.md`` to --out (default
benchmarks/).

Written for issue 36's question "where do the 90-140 s per humanoid config go"; the profiler is
the only tool that splits ``.compile()`` (``jax.log_compiles`` reports the three stages only).
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Phases of XLA:CPU's compile, as its profiler spans name them (jaxlib 0.10).
PHASES = {
  "HLO passes through layout assignment": "hlo_before_layout",
  "HLO passes after layout assignment": "hlo_after_layout",
  "ThunkEmitter::EmitEntryComputation": "kernel_emission",
  "Codegen": "llvm_codegen",
}


def _child(args: argparse.Namespace) -> dict:
  """One process: compiles the programs in order, timing and profiling each."""
  import jax
  from jax import monitoring

  from tapjax.config import TrainConfig, resolve
  from tapjax.plan import make_plan
  from tapjax.trainer import compile_trainer

  events = collections.Counter()
  monitoring.register_event_listener(lambda name, **kw: events.update([name]))
  jax.config.update("jax_compilation_cache_dir", args.cache)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
  config = resolve(
    TrainConfig(
      task=args.task,
      algo=args.algo,
      shaping=args.shaping,
      seeds=args.seeds,
      steps=args.chunk_steps * 10,
      start_steps=args.chunk_steps,
      chunk_steps=args.chunk_steps,
      eval_every=args.chunk_steps * 10,
      buffer_size=10_000,
      progress=False,
    )
  )
  plan = make_plan(config, prior=None)
  compiled = compile_trainer(plan.trainer)
  t = time.perf_counter()  # traces init, as precompile does first (init's trace below is 0)
  abstract = jax.eval_shape(compiled.init, plan.seeds, plan.prior_params)
  t_shape = time.perf_counter() - t
  inputs = {
    "init": (plan.seeds, plan.prior_params),
    "collect_chunk": (abstract,),
    "train_chunk": (abstract, plan.hp),
    "evaluate": (abstract,),
  }
  options = jax.profiler.ProfileOptions()
  options.python_tracer_level = 0
  rows = []
  for name in inputs:
    fn = getattr(compiled, name)
    before = dict(events)
    t0 = time.perf_counter()
    traced = fn.trace(*inputs[name])
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    trace_dir = tempfile.mkdtemp(prefix=f"tapjax-compile-{name}-")
    jax.profiler.start_trace(trace_dir, create_perfetto_trace=True, profiler_options=options)
    t3 = time.perf_counter()
    lowered.compile()
    t4 = time.perf_counter()
    jax.profiler.stop_trace()
    phases = _phases(trace_dir)
    shutil.rmtree(trace_dir, ignore_errors=True)
    delta = {k: events[k] - before.get(k, 0) for k in events if events[k] != before.get(k, 0)}
    rows.append(
      dict(
        program=name,
        trace_s=t1 - t0 + (t_shape if name == "init" else 0.0),
        lower_s=t2 - t1,
        compile_s=t4 - t3,
        stablehlo_lines=lowered.as_text().count("\n"),
        cache_hits=delta.get("/jax/compilation_cache/cache_hits", 0),
        cache_misses=delta.get("/jax/compilation_cache/cache_misses", 0),
        **phases,
      )
    )
  return dict(rows=rows)


def _phases(trace_dir: str) -> dict:
  """Seconds per XLA phase and the largest HLO passes, from the profile's compile thread(s):
  each span's nesting is recovered from its interval on its thread."""
  (path,) = Path(trace_dir).rglob("*.trace.json.gz")
  spans = [
    e
    for e in json.load(gzip.open(path))["traceEvents"]
    if e.get("ph") == "X" and not e["name"].startswith("$")
  ]
  threads = collections.defaultdict(list)
  for e in spans:
    threads[(e["pid"], e["tid"])].append(e)
  phases = collections.Counter()
  passes = collections.Counter()
  xla_total = 0.0
  workers = 0.0  # busy time of the codegen worker threads (``TaskDispatcher::dispatch``)
  for es in threads.values():
    es.sort(key=lambda e: (e["ts"], -e["dur"]))
    stack: list[dict] = []
    for e in es:
      while stack and stack[-1]["ts"] + stack[-1]["dur"] <= e["ts"]:
        stack.pop()
      names = [s["name"].split(" (")[0] for s in stack]
      name = e["name"].split(" (")[0]
      stack.append(e)
      seconds = e["dur"] / 1e6
      if name == "TaskDispatcher::dispatch" and not names:
        workers += seconds
      if name == "PjRtCpuClient::Compile" and not names:
        xla_total += seconds
      if name in PHASES and "PjRtCpuClient::Compile" in names:
        phases[PHASES[name]] += seconds
      if names and names[-1] in (
        "HLO passes through layout assignment",
        "HLO passes after layout assignment",
      ):
        passes[name] += seconds
  out = dict(xla_s=xla_total, **{v: phases[v] for v in PHASES.values()})
  out["xla_other_s"] = xla_total - sum(phases.values())
  out["codegen_workers_s"] = workers
  out["top_passes"] = [[n, round(s, 2)] for n, s in passes.most_common(6)]
  return out


def main() -> None:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="humanoid_walk")
  p.add_argument("--algo", default="td3")
  p.add_argument("--shaping", default="tap-self")
  p.add_argument("--seeds", type=int, default=10)
  p.add_argument("--chunk-steps", type=int, default=200)
  p.add_argument("--repeats", type=int, default=1)
  p.add_argument("--variant", action="append", default=[], metavar="NAME=XLA_FLAGS")
  p.add_argument("--tree", action="append", default=[], metavar="NAME=CHECKOUT")
  p.add_argument("--out", type=Path, default=Path("benchmarks"))
  p.add_argument("--render", type=Path, metavar="JSON", help="rewrite the .md of a saved .json")
  p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
  p.add_argument("--cache", help=argparse.SUPPRESS)
  args = p.parse_args()
  if args.child:
    print("RESULT " + json.dumps(_child(args)), flush=True)
    return
  if args.render:
    saved = json.loads(args.render.read_text())
    args.render.with_suffix(".md").write_text(_markdown(saved["meta"], saved["runs"]))
    return
  here = str(Path(__file__).resolve().parents[1])
  variants = [("default", "", here)]
  for option, given in (("--variant", args.variant), ("--tree", args.tree)):
    for v in given:
      name, sep, value = v.partition("=")
      if not sep or not name:
        raise SystemExit(f"compile_breakdown: {option} wants NAME=VALUE, got {v!r}")
      if option == "--tree" and not (Path(value) / "tapjax/__init__.py").exists():
        raise SystemExit(f"compile_breakdown: --tree {v}: no tapjax/ there")
      variants.append((name, value, here) if option == "--variant" else (name, "", value))
  runs = []
  t_start = time.perf_counter()
  for rep in range(args.repeats):
    for name, flags, tree in variants:
      cache = tempfile.mkdtemp(prefix="tapjax-compile-cache-")
      for phase in ("cold", "warm"):
        env = dict(os.environ, PYTHONPATH=tree)
        if flags:
          env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flags).strip()
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--cache", cache]
        cmd += ["--task", args.task, "--algo", args.algo, "--shaping", args.shaping]
        cmd += ["--seeds", str(args.seeds), "--chunk-steps", str(args.chunk_steps)]
        t = time.perf_counter()
        proc = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
        wall = time.perf_counter() - t
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode or not lines:
          raise SystemExit(f"compile_breakdown: child failed:\n{proc.stderr[-3000:]}")
        result = json.loads(lines[-1][len("RESULT ") :])
        runs.append(
          dict(variant=name, flags=flags, tree=tree, repeat=rep, phase=phase, wall_s=wall, **result)
        )
        total = sum(r["trace_s"] + r["lower_s"] + r["compile_s"] for r in result["rows"])
        print(
          f"{name} {phase} rep {rep}: {total:.1f} s in all programs (process {wall:.1f} s)",
          flush=True,
        )
  meta = dict(
    command="PYTHONPATH=. .venv/bin/python " + " ".join(sys.argv),
    date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    cpu=_cpu(),
    wall_s=time.perf_counter() - t_start,
    config=dict(
      task=args.task,
      algo=args.algo,
      shaping=args.shaping,
      seeds=args.seeds,
      chunk_steps=args.chunk_steps,
    ),
  )
  args.out.mkdir(parents=True, exist_ok=True)
  (args.out / "compile_breakdown.json").write_text(json.dumps(dict(meta=meta, runs=runs), indent=1))
  (args.out / "compile_breakdown.md").write_text(_markdown(meta, runs))
  print(f"wrote {args.out / 'compile_breakdown.md'}")


def _cpu() -> str:
  for line in Path("/proc/cpuinfo").read_text().splitlines():
    if line.startswith("model name"):
      return line.split(":", 1)[1].strip() + f", {os.cpu_count()} cores"
  return "unknown"


def _total(run: dict, key: str | None = None) -> float:
  keys = ("trace_s", "lower_s", "compile_s") if key is None else (key,)
  return sum(r[k] for r in run["rows"] for k in keys)


def _markdown(meta: dict, runs: list[dict]) -> str:
  c = meta["config"]
  out = [
    f"# Compile breakdown: {c['task']} {c['algo']} {c['shaping']}, {c['seeds']} members, "
    f"chunk {c['chunk_steps']}",
    "",
    f"Command: `{meta['command']}`; {meta['date']}; {meta['cpu']}; whole run "
    f"{meta['wall_s']:.0f} s. One process per variant and cache state; seconds. The machine "
    "drifts 25-40% within an hour: compare variants only within one run, by their repeats.",
    "",
    "| variant | cache | repeats | all programs: trace + lower + compile | trace | lower | "
    "compile (XLA) |",
    "|---|---|---:|---|---:|---:|---:|",
  ]
  for name in dict.fromkeys(r["variant"] for r in runs):
    for phase in ("cold", "warm"):
      mine = [r for r in runs if r["variant"] == name and r["phase"] == phase]
      tot = sorted(_total(r) for r in mine)
      med = statistics.median(tot)
      spread = f" ({tot[0]:.1f}-{tot[-1]:.1f})" if len(tot) > 1 else ""
      parts = [
        f"{sum(_total(r, k) for r in mine) / len(mine):.1f}"
        for k in ("trace_s", "lower_s", "compile_s")
      ]
      out.append(
        f"| {name} | {phase} | {len(mine)} | {med:.1f}{spread} | " + " | ".join(parts) + " |"
      )
  out += [
    "",
    "Per program. `xla` is `.compile()` as the profiler's `PjRtCpuClient::Compile` span "
    "measures it (0 on a cache hit), split into HLO passes through / after layout "
    "assignment, kernel emission (`ThunkEmitter`), LLVM code generation (`Codegen`: its wall "
    "time; `workers` is the CPU time of its parallel worker threads, where the fusion "
    "emitters' `FusionCompiler` runs) and `other`, the rest of the span.",
    "",
    "| variant | cache | program | trace | lower | compile | xla | HLO before layout | HLO after "
    "layout | kernels | LLVM | workers | other | StableHLO lines | hits/misses |",
    "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
  ]
  for run in runs:
    for r in run["rows"]:
      out.append(
        f"| {run['variant']} r{run['repeat']} | {run['phase']} | {r['program']} | "
        f"{r['trace_s']:.1f} | {r['lower_s']:.1f} | {r['compile_s']:.1f} | {r['xla_s']:.1f} | "
        f"{r['hlo_before_layout']:.1f} | {r['hlo_after_layout']:.1f} | "
        f"{r['kernel_emission']:.1f} | {r['llvm_codegen']:.1f} | "
        f"{r['codegen_workers_s']:.1f} | {r['xla_other_s']:.1f} | "
        f"{r['stablehlo_lines']} | {r['cache_hits']}/{r['cache_misses']} |"
      )
  out += ["", "Largest HLO passes (seconds), cold runs:", ""]
  for run in runs:
    if run["phase"] == "cold":
      for r in run["rows"]:
        passes = ", ".join(f"{n} {s}" for n, s in r["top_passes"])
        out.append(f"- {run['variant']} r{run['repeat']} {r['program']}: {passes}")
  return "\n".join(out) + "\n"


if __name__ == "__main__":
  main()
