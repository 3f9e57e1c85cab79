"""Where an update's time goes: a JAX profiler trace of the update-only benchmark, per op.

    PYTHONPATH=. .venv/bin/python benchmarks/profile_update.py [--task humanoid_walk] [--top 12]

For float32 and bfloat16 matmuls (TD3 Base, 10 seeds, 20 updates per call, as ``tapjax bench``
times them), traces three calls with ``jax.profiler`` and sums each executed XLA op's duration.
Ops are grouped into YNNPACK dots (XLA:CPU's fast matmul library), other dots (XLA's own,
Eigen), converts (fusions whose name says convert: float32 <-> bfloat16), gathers (replay
sampling) and the rest (Adam, the loss, activations). Times are per update step of all 10
seeds, summed over XLA's two worker threads, so they add up to more than the wall time. Prints
the groups and the slowest dots with their shapes and achieved GFLOP/s.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import tempfile
from pathlib import Path

import jax
import numpy as np

import tapjax.bench as bench
from tapjax.config import TrainConfig

UPDATES, CALLS = 20, 3


def _trace_updates(config: TrainConfig) -> tuple[dict[str, float], str, float]:
  """(op name -> microseconds per update step, compiled HLO text, updates/s)."""
  captured = {}
  original_jit, original_time = jax.jit, bench._median_time

  def recording_jit(*args, **kwargs):
    captured["jitted"] = original_jit(*args, **kwargs)
    return captured["jitted"]

  def traced_time(fn, reps):
    fn()
    with tempfile.TemporaryDirectory() as d:
      with jax.profiler.trace(d, create_perfetto_trace=True):
        for _ in range(CALLS):
          fn()
      trace = next(Path(d).rglob("*.trace.json.gz"))
      captured["events"] = json.load(gzip.open(trace))["traceEvents"]
    captured["box"] = next(c.cell_contents for c in fn.__closure__ if c.cell_contents)
    return original_time(fn, reps)

  jax.jit, bench._median_time = recording_jit, traced_time
  try:
    rate = bench.updates(config, 10, UPDATES, reps=3)["updates_per_s"]
  finally:
    jax.jit, bench._median_time = original_jit, original_time
  per_op = collections.Counter()
  for e in captured["events"]:
    if e.get("ph") == "X":
      per_op[e["name"]] += e["dur"] / (CALLS * UPDATES)
  hlo = captured["jitted"].lower(captured["box"][0]).compile().as_text()
  return per_op, hlo, rate


def _dots(hlo: str) -> dict[str, tuple[float, str]]:
  """YNN fusion name -> (FLOPs, shape description) of the dot it runs."""
  types = dict(re.findall(r"%?([\w.\-]+): (\w+\[[\d,]*\])", hlo))
  types.update(re.findall(r"%(\S+) = (\w+\[[\d,]*\])", hlo))
  bodies = {}
  for m in re.finditer(r"\n%(\S+) \([^)]*\) -> \S+ \{(.*?)\n\}", hlo, re.S):
    dot = re.search(
      r"= (\w+)\[([\d,]*)\]\S* dot\(%(\S+), %(\S+)\), .*?lhs_contracting_dims=\{(\d+)", m.group(2)
    )
    if dot:
      bodies[m.group(1)] = dot.groups()
  found = {}
  for m in re.finditer(r"%(ynn_fusion\S*) = .*?calls=%([^,\s]+)", hlo):
    if m.group(2) not in bodies:
      continue
    _, out, lhs, rhs, contract = bodies[m.group(2)]
    lhs_t, rhs_t = types.get(lhs, "?"), types.get(rhs, "?")
    k = int(re.findall(r"\d+", lhs_t.split("[")[1])[int(contract)]) if "[" in lhs_t else 0
    flops = 2.0 * np.prod([int(d) for d in out.split(",")]) * k
    found[m.group(1)] = (flops, f"{lhs_t} x {rhs_t}")
  return found


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument("--top", type=int, default=12)
  args = parser.parse_args()
  for dt in ("float32", "bfloat16"):
    per_op, hlo, rate = _trace_updates(TrainConfig(task=args.task, shaping="base", matmul_dtype=dt))
    dots = _dots(hlo)
    ops = dict(re.findall(r"%(\S+) = \S+ (\w[\w-]*)\(", hlo))  # XLA op name -> opcode
    groups = collections.Counter()
    for name, us in per_op.items():
      if name not in ops:
        continue  # runtime bookkeeping (executor, thread pool, Python)
      if name.startswith("ynn_fusion"):
        groups["YNNPACK dots"] += us
      elif ops[name] == "dot":
        groups["other dots"] += us
      elif "convert" in name:
        groups["converts"] += us
      elif "gather" in name:
        groups["gathers"] += us
      else:
        groups["rest"] += us
    print(f"\n== {args.task}, TD3 Base, 10 seeds, {dt} matmuls: {rate:.1f} updates/s")
    print("ms per update step (10 seeds), summed over threads:")
    for g, us in groups.most_common():
      print(f"  {g:14s} {us / 1e3:6.2f}")
    print(f"  {'total':14s} {sum(groups.values()) / 1e3:6.2f}")
    rows = sorted(((per_op[n], f, d) for n, (f, d) in dots.items() if n in per_op), reverse=True)
    print(f"slowest {args.top} YNNPACK dots:")
    for us, flops, desc in rows[: args.top]:
      print(f"  {us / 1e3:5.2f} ms {flops / us / 1e3:6.0f} GFLOP/s  {desc}")


if __name__ == "__main__":
  main()
