"""Where the time of TD3 Base's training step goes, on tapjax's humanoid_walk and on
Playground's: an XLA profile of each task's ``train_chunk`` (issue 32's cost check).

    .venv/bin/python experiments/suite_ports/humanoid_profile.py   # -> humanoid_profile.csv

For each task: the trainer's ``train_chunk`` (TD3 Base, 10 seeds, start steps 0 so every step
updates, 20 steps per call, 2e5-transition buffers), compiled once, called once to warm up,
then called ``CALLS`` times under ``jax.profiler.trace``. The env's step (tapjax's wrapper:
the port's physics, observation, reward and the fresh reset draw) is traced inside
``jax.named_scope("env_step")`` (this script wraps ``make_env`` as the trainer calls it; names
change only HLO metadata, not the program), so every XLA:CPU op event of the trace (a fusion or
a wrapped op, named as in the compiled HLO) whose instruction's ``op_name`` holds that scope
is physics and every other one is learning (action, replay, update); events whose name is not
an instruction of the module are "unattributed". Times are self times: an event's duration
minus that of the events nested in it on its thread (a ``while`` op's event encloses its
body's). Reported per task: the summed op time per
class in ms per env step of the 10 seeds, and the 8 costliest ops of each task with the JAX
op (name stack) each came from.
"""

from __future__ import annotations

import collections
import csv
import glob
import gzip
import json
import re
import tempfile
from pathlib import Path

import jax
import numpy as np

from tapjax import envs, sweep, trainer
from tapjax.config import TrainConfig, resolve
from tapjax.train import compile_trainer, make_trainer

OUT = Path(__file__).with_name("humanoid_profile.csv")
TASKS = {"tapjax": "humanoid_walk", "playground": "playground/humanoid_walk"}
SEEDS, CHUNK, BUFFER, CALLS = 10, 20, 200_000, 2
SCOPE = "env_step"
INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = .*?metadata=\{([^}]*)\}")


def source_of(hlo: str) -> dict[str, str]:
  """HLO instruction name -> its ``op_name`` (JAX's name stack)."""
  out = {}
  for line in hlo.splitlines():
    m = INSTRUCTION.match(line)
    if m:
      f = re.search(r'op_name="([^"]*)"', m.group(2))
      out[m.group(1)] = f.group(1) if f else ""
  return out


def kind(op_name: str | None) -> str:
  if op_name is None:
    return "unattributed"
  return "physics" if SCOPE in op_name else "learning"


def self_times(events: list[dict], sources: dict[str, str]) -> collections.Counter:
  """Op name -> summed self time (ms): each complete event's duration minus that of the
  events nested in it on its thread (a ``while`` op's event encloses its body's ops), over the
  events that are instructions of the module (or XLA:CPU's fusion names)."""
  prefixes = ("fusion", "wrapped_", "ynn_fusion", "xnn_fusion")
  ops = [
    e
    for e in events
    if e.get("ph") == "X" and (e["name"] in sources or e["name"].startswith(prefixes))
  ]
  by_thread = collections.defaultdict(list)
  for e in ops:
    by_thread[(e.get("pid"), e.get("tid"))].append(e)
  out = collections.Counter()
  for evs in by_thread.values():
    evs.sort(key=lambda e: (e["ts"], -e.get("dur", 0)))
    stack: list[tuple[float, str]] = []  # (end, name) of the enclosing events
    for e in evs:
      start, dur = e["ts"], e.get("dur", 0)
      while stack and stack[-1][0] <= start:
        stack.pop()
      out[e["name"]] += dur / 1e3
      if stack:  # the immediate parent's self time loses this event's
        out[stack[-1][1]] -= dur / 1e3
      stack.append((start + dur, e["name"]))
  return out


def scoped_make_env(task, episode_length=1000):
  env = envs.make_env(task, episode_length)

  def step(state, action):
    with jax.named_scope(SCOPE):
      return env.step(state, action)

  return env._replace(step=step)


def profile(task: str) -> tuple[dict[str, float], list[tuple[str, float]]]:
  config = TrainConfig(
    task=task, shaping="base", seeds=SEEDS, steps=BUFFER, start_steps=0, chunk_steps=CHUNK,
    buffer_size=BUFFER, progress=False,
  )  # fmt: skip
  compiled = compile_trainer(make_trainer(resolve(config)))
  seeds = np.arange(SEEDS, dtype=np.int32)
  states = compiled.init(seeds)
  hp = sweep.hparams(config, SEEDS)
  executable = compiled.train_chunk.lower(states, hp).compile()
  sources = source_of(executable.as_text())
  states, _ = executable(states, hp)
  jax.block_until_ready(states)
  with tempfile.TemporaryDirectory() as d:
    with jax.profiler.trace(d, create_perfetto_trace=True):
      for _ in range(CALLS):
        states, _ = executable(states, hp)
        jax.block_until_ready(states)
    (path,) = glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)
    events = json.load(gzip.open(path))["traceEvents"]
  per_op = self_times(events, sources)
  steps = CALLS * CHUNK
  by_kind = collections.Counter()
  by_op = collections.Counter()
  for name, ms in per_op.items():
    by_kind[kind(sources.get(name))] += ms / steps
    by_op[name] += ms / steps
  top = [
    (name, ms, kind(sources.get(name)), sources.get(name) or "")
    for name, ms in by_op.most_common(8)
  ]
  return dict(by_kind), top


def main() -> None:
  trainer.make_env = scoped_make_env  # the trainer's own call, in a named scope
  rows = []
  for suite, task in TASKS.items():
    by_kind, top = profile(task)
    total = sum(by_kind.values())
    print(f"{suite} ({task}): op time {total:.1f} ms per step of {SEEDS} seeds", flush=True)
    for k in ("physics", "learning", "unattributed"):
      v = by_kind.get(k, 0.0)
      print(f"  {k}: {v:.1f} ms ({v / total:.0%})")
      rows.append([suite, k, f"{v:.2f}", f"{v / total:.3f}"])
    for name, ms, k, op_name in top:
      print(f"  {ms:7.2f} ms  {name} ({k}): ...{op_name[-90:]}")
      rows.append([suite, f"op {name}: {op_name}", f"{ms:.2f}", f"{ms / total:.3f}"])
  with OUT.open("w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["suite", "class_or_op", "ms_per_step_of_10_seeds", "share"])
    w.writerows(rows)
  print(f"wrote {OUT}")


if __name__ == "__main__":
  main()
